"""transfer_node with forward prediction and an actuator lag: the graph equals the compensated reference loop,
and paper_section5 shows what the compensated theory (rtds_core CompensatedLoop) predicts.

Runs are the installed ``rtds_experiment --compensation-order N --compensation-horizon H
--compensation-spacing-samples M --actuator-lag T --json`` (stepped mode).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from harness import (
    EXPERIMENT,
    SAMPLE_PERIOD,
    STEPPED_TIMEOUT_S,
    GraphRun,
    envelope_residual,
    log_peak_growth_rate,
    preset_parameters,
    run_isolated,
    single_mode_loop,
    summary_from,
)

from rtds_core.closed_loop import LoopTrajectory, build_loop, run_closed_loop
from rtds_core.compensation import TransferDynamics
from rtds_core.parameters import ExperimentParameters
from rtds_core.response import exact_steady_response
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)


@dataclasses.dataclass(frozen=True)
class Case:
    preset: str
    delay: float
    duration: float
    order: int
    horizon: float  # < 0: the default (delay + lag)
    spacing_samples: int
    lag: float
    adaptation_gain: float = 0.0
    servo: tuple[float, float] = (0.0, 0.7)  # natural frequency (rad/s or per time unit), damping ratio

    @property
    def dynamics(self) -> TransferDynamics:
        return TransferDynamics(self.order, self.horizon, self.spacing_samples, self.lag, self.adaptation_gain,
                                servo_natural_frequency_rad_per_s=self.servo[0], servo_damping_ratio=self.servo[1])


# paper_section5 just past its critical delay (0.426): the uncompensated loop grows; a second-order prediction
# over 0.1071 with fit points 0.1 apart and an actuator lag of 0.3 is stable (the one window a scan found).
STABILISED = Case("paper_section5", 0.45, 60.0, 2, 0.1071, 100, 0.3)
# the same loop at 0.5 with a first-order prediction over the whole delay + lag: unstable, theory says so
FAILING = Case("paper_section5", 0.5, 24.0, 1, -1.0, 200, 0.1)
# the physical rig, 17 ms and a 5 ms actuator lag, second-order prediction over 22 ms from points 20 ms apart
RIG = Case("paper_experiment", 0.017, 20.0, 2, -1.0, 20, 0.005)
# the same rig predicting from points 10 ms apart with a 2 ms lag: the prediction's high-frequency gain makes a
# 33 Hz root grow (2.84 /s); the sampled loop converges to that root as h^2 (tests/core/test_compensation.py)
RIG_FAILING = Case("paper_experiment", 0.017, 10.0, 2, -1.0, 10, 0.002)
# the rig with an adaptive horizon that starts from 0 (first order, points 10 ms apart, no lag)
ADAPTIVE = Case("paper_experiment", 0.017, 20.0, 1, 0.0, 10, 0.0, 0.002)
# the rig with a second-order servo (100 rad/s, damping 0.7) instead of the lag, second-order prediction
SERVO = Case("paper_experiment", 0.017, 10.0, 2, -1.0, 20, 0.0, 0.0, (100.0, 0.7))
#: the cases whose loop grows (the theory says so, the tests below check the rate): studies of the instability,
#: run with --no-safety (the instability guard, the limits would stop them: tests/graph/test_safety_stop.py)
GROWING = (FAILING, RIG_FAILING)


def run_case(case: Case, out: Path, domain_id: int) -> GraphRun:
    out.mkdir(parents=True, exist_ok=True)
    argv = [str(EXPERIMENT), "--preset", case.preset, "--delay", repr(case.delay), "--duration", repr(case.duration),
            "--mode", "stepped", "--domain-id", str(domain_id), "--out", str(out), "--json",
            "--timeout", repr(STEPPED_TIMEOUT_S - 30.0), "--compensation-order", str(case.order),
            "--compensation-spacing-samples", str(case.spacing_samples), "--actuator-lag", repr(case.lag)]
    if case.horizon >= 0:
        argv += ["--compensation-horizon", repr(case.horizon)]
    if case in GROWING:
        argv.append("--no-safety")
    if case.adaptation_gain:
        argv += ["--compensation-adaptation-gain", repr(case.adaptation_gain)]
    if case.servo[0]:
        argv += ["--ros-param", f"actuator.servo_natural_frequency_rad_per_s:={case.servo[0]!r}",
                 "--ros-param", f"actuator.servo_damping_ratio:={case.servo[1]!r}"]
    result = run_isolated(argv, STEPPED_TIMEOUT_S, listing=out / "shm_after.txt")
    graph = GraphRun(summary_from(result, out), result, out)
    graph.check_completed()
    return graph


_RUNS: dict[Case, GraphRun] = {}


@pytest.fixture
def case_run(tmp_path_factory: pytest.TempPathFactory, ros_domain_id: int):  # type: ignore[no-untyped-def]
    def get(case: Case) -> GraphRun:
        if case not in _RUNS:
            _RUNS[case] = run_case(case, tmp_path_factory.mktemp("compensated"), ros_domain_id)
        return _RUNS[case]
    return get


def forced_amplitude(t: np.ndarray, x: np.ndarray, omega: float, root: complex) -> tuple[float, float]:
    """Least squares x ~ forced sinusoid at omega + the free motion of the (stable) rightmost root + offset;
    returns (forced amplitude, rms residual)."""
    decay = np.exp(root.real * t)
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), decay * np.sin(root.imag * t),
                             decay * np.cos(root.imag * t), np.ones_like(t)])
    coefficients, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(np.hypot(coefficients[0], coefficients[1])), float(np.sqrt(np.mean((x - basis @ coefficients) ** 2)))


def compensated_reference(case: Case, samples: int) -> LoopTrajectory:
    loop = build_loop(preset_parameters(case.preset, case.delay), SAMPLE_PERIOD)  # type: ignore[arg-type]
    dynamics = case.dynamics
    return run_closed_loop(loop.msd, loop.delay_line, loop.beam, samples,
                           predictor=dynamics.predictor(case.delay, SAMPLE_PERIOD),
                           actuator=dynamics.actuator(SAMPLE_PERIOD))


def theory(case: Case):  # type: ignore[no-untyped-def]
    params = preset_parameters(case.preset, case.delay)
    if isinstance(params, ExperimentParameters):
        equation, unit = params.to_equation(), params.time_unit_s
    else:
        equation, unit = params, 1.0
    base = single_mode_loop(equation)
    return equation, base, case.dynamics.theory(base, equation.delay, SAMPLE_PERIOD, unit)


@pytest.mark.parametrize("case", [STABILISED, FAILING, RIG, RIG_FAILING, ADAPTIVE, SERVO],
                         ids=["stabilised", "failing", "rig", "rig_failing", "adaptive", "servo"])
def test_compensated_graph_equals_the_compensated_reference(case_run, case: Case) -> None:  # type: ignore[no-untyped-def]
    """Predictor before the delay line and lag after it, in transfer_node, sample for sample as
    ``run_closed_loop(..., predictor=, actuator=)`` (<= 1e-9 of the running amplitude)."""
    run = case_run(case)
    summary = run.summary
    transfer = summary["nodes"]["transfer_node"]
    assert int(float(transfer["compensation_order"])) == case.order
    samples = int(summary["samples"])
    ref = compensated_reference(case, samples)
    table = run.table
    residuals = {
        "displacement": envelope_residual(table["displacement"], ref.displacement_m),
        "force": envelope_residual(table["force"], ref.force_n),
        "actuator_displacement": envelope_residual(table["actuator_displacement"][1:], ref.delayed_displacement_m[1:]),
    }
    print(f"{case}: {samples} samples, residuals {residuals}")
    assert max(residuals.values()) <= 1e-9, residuals
    # and the compensation did something: the actuator no longer follows the plain delayed command
    plain = build_loop(preset_parameters(case.preset, case.delay), SAMPLE_PERIOD)  # type: ignore[arg-type]
    uncompensated = run_closed_loop(plain.msd, plain.delay_line, plain.beam, samples)
    assert envelope_residual(table["displacement"], uncompensated.displacement_m) > 1e-3


def test_section5_compensation_stabilises_just_past_the_critical_delay_as_predicted(case_run) -> None:  # type: ignore[no-untyped-def]
    """At tau = 0.45 the plain loop grows (theory), the compensated one is stable (theory); the graph's periodic
    response then has the compensated theory's amplitude within 1%. It is NOT the delay-free response: the
    prediction restores stability only with a lag that keeps the response ~60 % below the delay-free one
    (printed and checked: the compensated theory says how far, and the graph agrees)."""
    equation, base, compensated = theory(STABILISED)
    assert rightmost_roots(base, equation.delay, 1).roots[0].real > 0.0
    root = complex(rightmost_roots(compensated, equation.delay, 1).roots[0])
    decay = root.real
    assert decay < 0.0
    run = case_run(STABILISED)
    t, x = run.table["time_s"], run.table["displacement"]
    window = t >= 30.0
    amplitude, rms = forced_amplitude(t[window], x[window], equation.omega, root)
    s = 1j * equation.omega
    expected = abs(equation.alpha_star * (1.0 + s * compensated.actuator_time_constant)
                   / complex(compensated.characteristic(s, equation.delay)))
    delay_free = float(exact_steady_response(base, equation.alpha_star, equation.omega, 1e-12).amplitude)
    print(f"compensated amplitude {amplitude:.6g}, compensated theory {expected:.6g}, delay-free {delay_free:.6g} "
          f"(compensated / delay-free - 1 = {amplitude / delay_free - 1:+.3f}); fit rms {rms:.2e}; root {decay:.4f}")
    assert rms < 0.01 * expected  # the model explains the window to the precision the claim needs
    assert amplitude == pytest.approx(expected, rel=0.01)
    assert abs(amplitude / delay_free - 1.0) > 0.3


def test_section5_compensation_that_the_theory_calls_unstable_grows_at_its_rate(case_run) -> None:  # type: ignore[no-untyped-def]
    """Where prediction fails (here: a first-order prediction over the whole 0.5 + 0.1 of delay and lag), the
    theory says so: the graph's displacement grows at the compensated loop's rightmost root (log-peak slope,
    2 %) and oscillates at its frequency (peak spacing, 2 %)."""
    case = FAILING
    equation, _, compensated = theory(case)
    params = preset_parameters(case.preset, case.delay)
    unit = params.time_unit_s if isinstance(params, ExperimentParameters) else 1.0
    roots = rightmost_roots(compensated, equation.delay, 2).roots / unit  # per s (or per equation time unit)
    rate = float(roots[0].real)
    assert rate > 0.5
    run = case_run(case)
    t, x = run.table["time_s"], run.table["displacement"]
    start = 8.0 / (rate - roots[1].real)
    inside = (t >= start) & np.isfinite(x)
    measured, peaks = log_peak_growth_rate(t[inside], x[inside])
    spacing = float(np.median(np.diff(t[inside][np.flatnonzero(
        (x[inside][1:-1] > x[inside][:-2]) & (x[inside][1:-1] >= x[inside][2:])) + 1])))
    print(f"{case}: growth {measured:.5f} from {peaks} peaks, theory {rate:.5f}; frequency "
          f"{2 * math.pi / spacing:.4f}, theory {roots[0].imag:.4f}")
    assert peaks >= 10
    assert abs(measured - rate) <= 0.02 * rate
    assert 2 * math.pi / spacing == pytest.approx(roots[0].imag, rel=0.02)


def test_rig_compensation_amplitude_matches_the_compensated_theory(case_run) -> None:  # type: ignore[no-untyped-def]
    """paper_experiment at 17 ms with a 5 ms lag (stable with or without prediction). The theory, in SI:
    X = A / (K - M w^2 + i C w + (k_tip - m_tip w^2) E(i w)), E = exp(-i w tau) C(i w) / (1 + i w T). The
    graph's forced amplitude must match it within 1%; the lightly damped free motion (the rightmost root) is
    fitted alongside as a nuisance term. The theory also says this prediction brings the response closer to
    the delay-free one than the plain delay does."""
    equation, _, compensated = theory(RIG)
    params = preset_parameters(RIG.preset, RIG.delay)
    assert isinstance(params, ExperimentParameters)
    unit = params.time_unit_s
    omega = 2 * math.pi * params.forcing_frequency_hz
    transfer = complex(compensated.transfer(1j * omega * unit, equation.delay))
    beam = params.beam

    def amplitude(e: complex) -> float:
        return abs(params.forcing_amplitude_n / (params.msd_stiffness_n_per_m - params.msd_mass_kg * omega**2
                                                 + 1j * params.msd_damping_n_s_per_m * omega
                                                 + (beam.tip_stiffness_n_per_m - beam.tip_mass_kg * omega**2) * e))

    expected = amplitude(transfer)
    plain, free = amplitude(np.exp(-1j * omega * RIG.delay)), amplitude(1.0)
    print(f"rig theory: compensated {expected:.6e} m ({expected / free - 1:+.2e} from delay-free), plain "
          f"{plain:.6e} m ({plain / free - 1:+.2e})")
    assert abs(expected / free - 1) < abs(plain / free - 1)
    root = rightmost_roots(compensated, equation.delay, 1).roots[0] / unit
    assert root.real < 0.0
    run = case_run(RIG)
    t, x = run.table["time_s"], run.table["displacement"]
    window = t >= 5.0
    measured, residual = forced_amplitude(t[window], x[window], omega, complex(root))
    print(f"rig graph: forced amplitude {measured:.6e} m, fit rms {residual:.2e} m")
    assert residual < 0.01 * expected  # the model explains the window to the precision the claim needs
    assert measured == pytest.approx(expected, rel=0.01)


def test_adaptive_horizon_converges_to_the_rig_delay(case_run) -> None:  # type: ignore[no-untyped-def]
    """The horizon starts at 0 and adapts from the actuator's displacement: after 20 s it is within one sample
    (1 ms) of the 17 ms the actuator has, and it is the reference loop's final horizon to the last bit."""
    run = case_run(ADAPTIVE)
    transfer = run.summary["nodes"]["transfer_node"]
    horizon = float(transfer["compensation_horizon_s"])
    assert float(transfer["compensation_unobserved"]) == 0.0
    loop = build_loop(preset_parameters(ADAPTIVE.preset, ADAPTIVE.delay), SAMPLE_PERIOD)  # type: ignore[arg-type]
    predictor = ADAPTIVE.dynamics.predictor(ADAPTIVE.delay, SAMPLE_PERIOD)
    assert predictor is not None
    run_closed_loop(loop.msd, loop.delay_line, loop.beam, int(run.summary["samples"]), predictor=predictor)
    print(f"adaptive horizon: graph {horizon:.9g} s, reference {predictor.horizon_s:.9g} s (started at 0)")
    assert horizon == pytest.approx(predictor.horizon_s, rel=1e-8)  # the status prints 9 significant digits
    assert abs(horizon - ADAPTIVE.delay) < SAMPLE_PERIOD
