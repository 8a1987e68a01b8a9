"""analysis_node's online delay estimate (J1: cross-correlation of measured tip against commanded displacement),
on stepped runs of the graph (``rtds_experiment --online-analysis``): for a constant delay it must equal the
injected delay within one sample period, also for a delay that is not a whole number of samples; with forward
prediction it must see the smaller delay the actuator really has, as the compensated theory says."""

from __future__ import annotations

import cmath
import json
from pathlib import Path

import pytest
from harness import CONFIG, EXPERIMENT, run_isolated

from rtds_core.characteristic import SingleModeLoop
from rtds_core.compensation import TransferDynamics
from rtds_core.parameters import EquationParameters, ExperimentParameters, load_parameters
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

SAMPLE_PERIOD_S = 1e-3  # both presets


def run_with_analysis(tmp_path: Path, domain_id: int, delay: float, extra: list[str],
                      preset: str = "paper_experiment", duration: float = 12.0) -> dict[str, str]:
    out = tmp_path / "run"
    argv = [str(EXPERIMENT), "--preset", preset, "--mode", "stepped", "--delay", repr(delay),
            "--duration", repr(duration), "--online-analysis", "--domain-id", str(domain_id), "--out", str(out),
            "--json", "--timeout", "90", *extra]
    result = run_isolated(argv, 150.0, listing=tmp_path / "shm_after.txt")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    status: dict[str, str] = summary["nodes"]["analysis_node"]
    assert status["message"] == "finished", status
    return status


@pytest.mark.parametrize("delay", [0.017, 0.0125])
def test_online_estimate_equals_a_constant_delay_within_one_sample(tmp_path: Path, ros_domain_id: int,
                                                                    delay: float) -> None:
    status = run_with_analysis(tmp_path, ros_domain_id, delay, [])
    estimate = float(status["estimated_delay"])
    print(f"delay {delay}: estimated {estimate:.6f} from {status['estimation_samples']} samples; J2 "
          f"{status['tracking_rms_error_percent']} %")
    # the observer sees its whole 10 s window (the loop waits for its readers, the sensors come with their writers'
    # depth, it drains after the end marker): the last 10 000 commands against the tip, less the delay's shift
    # (before those three: longest gap-free stretches of 967 to 9983 samples, 190 encoder samples in a row lost)
    assert int(status["estimation_missed_samples"]) == 0, status
    assert int(status["estimation_samples"]) >= 10_000 - round(delay / SAMPLE_PERIOD_S) - 1, status
    assert abs(estimate - delay) < SAMPLE_PERIOD_S
    # the stated rig is stable at every delay: its 4.2 Hz start-up transient is a decaying free oscillation,
    # not a Hopf frequency
    assert status["regime"] == "periodic" and status["hopf_frequency"] == "none", status
    assert status["free_oscillation.state"] == "decaying", status
    assert float(status["free_oscillation.frequency"]) == pytest.approx(4.21, abs=0.05)


def test_online_delay_and_hopf_frequency_past_the_hopf_point(tmp_path: Path, ros_domain_id: int) -> None:
    """Section 5 at delay 0.9 (past the first crossing): the forcing period is 1.26 time units, so a search up
    to 0.45 of it cannot reach 0.9; the growing Hopf mode (0.833 cycles/unit) is one spectral peak with the
    0.796 forcing in the window, the root fit of the free response separates it."""
    params = load_parameters(CONFIG / "paper_section5.yaml")
    assert isinstance(params, EquationParameters)
    theory_root = rightmost_roots(SingleModeLoop(params.zeta, params.kappa, params.mu_star, params.v), 0.9,
                                  count=1).roots[0]
    status = run_with_analysis(tmp_path, ros_domain_id, 0.9, ["--no-safety"], "paper_section5", 15.0)
    print({k: v for k, v in status.items() if "peak" not in k})
    assert status["regime"] == "growing" and status["free_oscillation.state"] == "growing", status
    assert status["hopf_frequency_source"] == "identified root", status
    assert float(status["hopf_frequency"]) == pytest.approx(theory_root.imag / (2 * cmath.pi), rel=1e-3)
    assert float(status["estimation_period_ambiguity"]) == pytest.approx(2 * cmath.pi / params.omega)
    assert abs(float(status["estimated_delay"]) - 0.9) < SAMPLE_PERIOD_S, status  # the preset's 0.001 too


def test_online_estimate_sees_what_the_prediction_removes(tmp_path: Path, ros_domain_id: int) -> None:
    """17 ms + a 5 ms lag, predicted over 12 ms (order 2, points 20 ms apart): at the forcing frequency the
    transfer's phase delay -arg E(i w) / w (CompensatedLoop.transfer) is ~10 ms; the estimate must be within
    one sample of it, and well below the 17 ms injected. (J1 searches lags >= 0: a prediction over the whole
    22 ms leads by 1.4 ms, which J1 reports as 0.)"""
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    assert isinstance(params, ExperimentParameters)
    equation, unit = params.to_equation(), params.time_unit_s
    base = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    loop = TransferDynamics(2, 0.012, 20, 0.005).theory(base, equation.delay, SAMPLE_PERIOD_S, unit)
    omega = 2 * cmath.pi * params.forcing_frequency_hz
    phase_delay = -cmath.phase(complex(loop.transfer(1j * omega * unit, equation.delay))) / omega
    status = run_with_analysis(tmp_path, ros_domain_id, 0.017, ["--compensation-order", "2",
                                                               "--compensation-horizon", "0.012",
                                                               "--compensation-spacing-samples", "20",
                                                               "--actuator-lag", "0.005"])
    assert "estimated_delay" in status, status.get("delay_estimation")
    estimate = float(status["estimated_delay"])
    print(f"compensated: estimated {estimate:.6f} s, theory's phase delay at the forcing {phase_delay:.6f} s")
    assert abs(estimate - phase_delay) < SAMPLE_PERIOD_S
    assert estimate < 0.017 - 5 * SAMPLE_PERIOD_S
