"""Forward prediction, actuator lag and the theory of the compensated loop (rtds_core.compensation,
characteristic.CompensatedLoop, stability.rightmost_roots on it) against independent computations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import find_peaks

from rtds_core.characteristic import CompensatedLoop, MultiModeLoop, SingleModeLoop
from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.compensation import (
    FirstOrderActuator,
    PolynomialPredictor,
    SecondOrderActuator,
    TransferDynamics,
    extrapolation_weights,
)
from rtds_core.parameters import ExperimentParameters, load_parameters
from rtds_core.stability import argument_principle_count, generator_eigenvalues, rightmost_roots
from rtds_core.steppers import Command, DelayLine, MsdStepper, SingleModeBeamStepper

SECTION5 = SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=0.6)
CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"


@pytest.mark.parametrize("order", [0, 1, 2, 3])
@pytest.mark.parametrize(("horizon", "spacing"), [(0.017, 0.001), (0.5, 0.1), (0.0, 0.3)])
def test_extrapolation_weights_are_exact_for_polynomials_of_the_order(order: int, horizon: float,
                                                                      spacing: float) -> None:
    weights = extrapolation_weights(order, horizon, spacing)
    nodes = -spacing * np.arange(order + 1)
    rng = np.random.default_rng(order)
    for _ in range(3):
        coefficients = rng.normal(size=order + 1)
        assert weights @ np.polyval(coefficients, nodes) == pytest.approx(np.polyval(coefficients, horizon),
                                                                          rel=1e-9, abs=1e-9)
    # one degree more is not reproduced (unless the horizon is a node): the order is what it says
    if horizon > 0.0:
        coefficients = np.zeros(order + 2)
        coefficients[0] = 1.0
        assert abs(weights @ np.polyval(coefficients, nodes) - horizon ** (order + 1)) > 1e-6 * horizon ** (order + 1)


@pytest.mark.parametrize("order", [-1, 4, 1.5, True])
def test_extrapolation_order_out_of_range_is_refused(order: object) -> None:
    with pytest.raises(ValueError, match="order"):
        extrapolation_weights(order, 0.1, 0.01)  # type: ignore[arg-type]


def test_predictor_applies_the_weights_to_past_commands_with_a_rest_history() -> None:
    h = 0.01
    predictor = PolynomialPredictor(2, 0.05, 3, h)
    weights = extrapolation_weights(2, 0.05, 3 * h)
    signal = np.sin(np.arange(40) * 0.3) + 2.0
    outputs = [predictor.predict(Command(k * h, signal[k], 2 * signal[k], 3 * signal[k])) for k in range(40)]
    for k in range(40):
        past = [signal[k - 3 * j] if k - 3 * j >= 0 else 0.0 for j in range(3)]
        expected = float(np.dot(weights, past))
        assert outputs[k].displacement_m == pytest.approx(expected, abs=1e-12)
        assert outputs[k].velocity_m_per_s == pytest.approx(2 * expected, abs=1e-12)
        assert outputs[k].acceleration_m_per_s2 == pytest.approx(3 * expected, abs=1e-12)
        assert outputs[k].time_s == k * h
    predictor.reset()
    assert predictor.predict(Command(0.0, 1.0, 0.0, 0.0)).displacement_m == pytest.approx(weights[0])


def test_first_order_actuator_is_exact_for_a_ramp_and_a_step() -> None:
    time_constant, h = 0.05, 0.001
    actuator = FirstOrderActuator(time_constant, h)
    # unit ramp u = t from rest: x = t - T (1 - exp(-t / T)), v = 1 - exp(-t / T), a = exp(-t / T) / T
    for k in range(1, 200):
        t = k * h
        out = actuator.step(Command(t, t, 1.0, 0.0))
        decay = math.exp(-t / time_constant)
        assert out.displacement_m == pytest.approx(t - time_constant * (1.0 - decay), abs=1e-13)
        assert out.velocity_m_per_s == pytest.approx(1.0 - decay, abs=1e-10)
        assert out.acceleration_m_per_s2 == pytest.approx(decay / time_constant, rel=1e-9)
    # a held input: the state relaxes to it as exp(-t / T)
    actuator.reset()
    held = [actuator.step(Command(k * h, 1.0, 0.0, 0.0)).displacement_m for k in range(1, 400)]
    later = [1.0 - x for x in held[100:300:50]]
    ratios = np.array(later[1:]) / np.array(later[:-1])
    assert ratios == pytest.approx(math.exp(-50 * h / time_constant), rel=1e-9)


@pytest.mark.parametrize("delay", [0.2, 0.5, 0.9])
def test_uncompensated_chain_has_the_plain_loops_roots(delay: float) -> None:
    """Weights (1,) and no lag: the multi-delay collocation must give eq. (2.6)'s own roots (an independent
    code path: barycentric reads and a generalised eigenproblem instead of the single-delay splice)."""
    plain = rightmost_roots(SECTION5, delay, 4)
    chained = rightmost_roots(CompensatedLoop(SECTION5), delay, 4)
    np.testing.assert_allclose(chained.roots, plain.roots, atol=1e-10)
    assert chained.unstable_count == plain.unstable_count
    beam = MultiModeLoop(0.003, 5.4, 2.4, 3)
    np.testing.assert_allclose(rightmost_roots(CompensatedLoop(beam), delay, 3).roots,
                               rightmost_roots(beam, delay, 3).roots, atol=1e-9)


CASES = [  # (delay, order, horizon, spacing, lag): stable and unstable, neutral and retarded
    (0.45, 2, 0.1071, 0.1, 0.3),
    (0.5, 1, 0.6, 0.2, 0.1),
    (0.3, 1, 0.05, 0.2, 0.0),
    (0.9, 0, 0.9, 0.1, 0.05),
]


def _compensated(delay: float, order: int, horizon: float, spacing: float, lag: float) -> CompensatedLoop:
    return CompensatedLoop(SECTION5, tuple(extrapolation_weights(order, horizon, spacing)), spacing, lag)


@pytest.mark.parametrize("case", CASES)
def test_compensated_roots_are_zeros_and_the_count_matches_the_argument_principle(
        case: tuple[float, int, float, float, float]) -> None:
    delay = case[0]
    loop = _compensated(*case)
    report = rightmost_roots(loop, delay, 4)
    residual = np.abs(loop.characteristic(report.roots, delay)) / (1.0 + np.abs(report.roots) ** 3)
    assert residual.max() < 1e-12
    assert report.unstable_count == argument_principle_count(loop, delay, points=80000)
    # the state-space form (written separately from the characteristic function) has the same roots
    eig = generator_eigenvalues(loop, delay, 120)
    for root in report.roots[:2]:
        assert np.min(np.abs(eig - root)) < 1e-6 * (1.0 + abs(root))


class _DisplacedMsd(MsdStepper):
    """Starts from x0 = 1e-3 (the free response of an unforced loop)."""

    def start(self, force_n: float, displacement_m: float = 1e-3, velocity_m_per_s: float = 0.0) -> Command:
        return super().start(force_n, displacement_m, velocity_m_per_s)


def _free_response(case: tuple[float, int, float, float, float], h: float, duration: float,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The sampled loop (steppers) from x0 = 1e-3 without forcing: delay line, predictor and actuator."""
    delay, order, horizon, spacing, lag = case
    msd = _DisplacedMsd(1.0, 2.0 * SECTION5.zeta, SECTION5.kappa**2, 0.0, 0.0, h)
    dynamics = TransferDynamics(order, horizon, round(spacing / h), lag)
    beam = SingleModeBeamStepper(SECTION5.mu_star, SECTION5.v)
    samples = round(duration / h)
    line = DelayLine(delay, h)
    predictor, actuator = dynamics.predictor(delay, h), dynamics.actuator(h)
    trajectory = run_closed_loop(msd, line, beam, samples, predictor=predictor, actuator=actuator)
    return trajectory.time_s, trajectory.displacement_m


@pytest.mark.parametrize("case", CASES)
def test_sampled_compensated_loop_grows_or_decays_at_the_rightmost_root(
        case: tuple[float, int, float, float, float]) -> None:
    """Direct integration of the compensated loop (the steppers the nodes run, h = 1e-3) against the theory:
    the log of the peaks has the rightmost root's slope, their spacing its frequency."""
    delay = case[0]
    roots = rightmost_roots(_compensated(*case), delay, 2).roots
    gap = roots[0].real - roots[1].real
    start = min(12.0 / gap, 60.0)
    time, x = _free_response(case, 1e-3, start + 12.0 * 2 * math.pi / roots[0].imag)
    late = time > start
    peaks, _ = find_peaks(x[late])
    slope, _ = np.polyfit(time[late][peaks], np.log(x[late][peaks]), 1)
    assert slope == pytest.approx(roots[0].real, abs=0.02 * abs(roots[0].real) + 2e-3)
    period = float(np.median(np.diff(time[late][peaks])))
    assert 2 * math.pi / period == pytest.approx(roots[0].imag, rel=5e-3)


def test_prediction_without_lag_is_refused_when_its_neutral_gain_reaches_one() -> None:
    loop = _compensated(0.5, 2, 0.5, 0.1, 0.0)
    assert loop.neutral_coefficient == pytest.approx(0.6 * np.sum(np.abs(extrapolation_weights(2, 0.5, 0.1))))
    with pytest.raises(ValueError, match="neutral gain"):
        rightmost_roots(loop, 0.5)


def test_order_zero_and_no_lag_run_equals_the_plain_loop_bit_for_bit() -> None:
    h = 1e-3
    msd = MsdStepper(1.0, 0.006, 5.4**2, 1.0, 5.0 / (2 * math.pi), h)
    beam = SingleModeBeamStepper(0.6, SECTION5.v)
    plain = run_closed_loop(msd, DelayLine(0.2, h), beam, 3000)
    chained = run_closed_loop(msd, DelayLine(0.2, h), beam, 3000,
                              predictor=TransferDynamics(0, 0.2).predictor(0.2, h))
    np.testing.assert_array_equal(chained.displacement_m, plain.displacement_m)


def test_transfer_dynamics_theory_uses_the_same_weights_as_its_predictor() -> None:
    dynamics = TransferDynamics(2, -1.0, 50, 0.02)
    h = 1e-3
    predictor = dynamics.predictor(0.3, h)
    assert predictor is not None and predictor.horizon_s == pytest.approx(0.32)
    theory = dynamics.theory(SECTION5, 0.3, h)
    np.testing.assert_allclose(theory.prediction_weights, predictor.weights)
    assert theory.point_spacing == pytest.approx(0.05)
    assert theory.actuator_time_constant == 0.02
    with pytest.raises(ValueError, match="order"):
        TransferDynamics(4)


def test_sampled_rig_with_failing_prediction_converges_to_the_compensated_root_as_h_squared() -> None:
    """paper_experiment (17 ms) with a second-order prediction from points 10 ms apart and a 2 ms lag: the
    theory's rightmost root is unstable at 33 Hz, close to the axis (Re / Im ~ 1.4 %), so the sampled loop's
    O(h^2) phase error shows in its growth rate: the error must fall 4x per halving of h."""
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    assert isinstance(params, ExperimentParameters)
    equation, unit = params.to_equation(), params.time_unit_s
    base = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    errors = []
    for h in (1e-3, 5e-4, 2.5e-4):
        dynamics = TransferDynamics(2, -1.0, round(0.01 / h), 0.002)
        root = rightmost_roots(dynamics.theory(base, equation.delay, h, unit), equation.delay, 1).roots[0] / unit
        assert root.real > 2.0 and root.imag == pytest.approx(209.65, rel=1e-3)
        loop = build_loop(params, h)
        run = run_closed_loop(loop.msd, loop.delay_line, loop.beam, round(10.0 / h),
                              predictor=dynamics.predictor(params.delay_s, h), actuator=dynamics.actuator(h))
        late = run.time_s >= 7.0
        magnitude = np.abs(run.displacement_m[late])
        peaks = np.flatnonzero((magnitude[1:-1] > magnitude[:-2]) & (magnitude[1:-1] >= magnitude[2:])) + 1
        slope, _ = np.polyfit(run.time_s[late][peaks], np.log(magnitude[peaks]), 1)
        errors.append(slope - root.real)
    print(f"growth rate errors at h = 1, 0.5, 0.25 ms: {errors}")
    assert errors[2] < 0.02 * 2.84
    assert 3.5 < errors[0] / errors[1] < 4.5 and 3.5 < errors[1] / errors[2] < 4.5


def test_adaptive_horizon_moves_towards_the_actuators_delay_and_resets() -> None:
    """The rig at 17 ms (pure delay) with the horizon starting at 0: after 20 s it is within one sample of
    17 ms; with a 5 ms lag it settles above (the lag's delay adds); reset() returns to the initial horizon;
    a gain of 0 never moves it."""
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    assert isinstance(params, ExperimentParameters)
    h = 1e-3
    finals = {}
    for lag in (0.0, 0.005):
        dynamics = TransferDynamics(1, 0.0, 10, lag, 0.002)
        loop = build_loop(params, h)
        predictor = dynamics.predictor(params.delay_s, h)
        assert predictor is not None and predictor.horizon_s == 0.0
        run_closed_loop(loop.msd, loop.delay_line, loop.beam, 20000, predictor=predictor,
                        actuator=dynamics.actuator(h))
        finals[lag] = predictor.horizon_s
        predictor.reset()
        assert predictor.horizon_s == 0.0
    print(f"adapted horizons: {finals}")
    assert abs(finals[0.0] - 0.017) < h
    assert finals[0.005] > finals[0.0] + 0.002
    fixed = TransferDynamics(1, 0.01, 10, 0.0, 0.0).predictor(0.017, h)
    assert fixed is not None
    loop = build_loop(params, h)
    run_closed_loop(loop.msd, loop.delay_line, loop.beam, 2000, predictor=fixed)
    assert fixed.horizon_s == 0.01


def test_second_order_servo_is_exact_for_a_linearly_interpolated_input() -> None:
    """scipy.signal.lsim with linear interpolation of the input is the same exact integral: equal to rounding."""
    from scipy import signal

    w, zeta, h = 60.0, 0.4, 1e-3
    servo = SecondOrderActuator(w, zeta, h)
    t = np.arange(0, 600) * h
    u = np.sin(7.0 * t) + 0.3 * np.sign(np.sin(23.0 * t))
    outputs = np.array([servo.step_values(float(value), 0.0) for value in u[1:]])
    system = signal.lti([[0.0, 1.0], [-w * w, -2 * zeta * w]], [[0.0], [w * w]], np.eye(2), [[0.0], [0.0]])
    _, y, _ = signal.lsim(system, np.concatenate([[0.0], u[1:]]), t, interp=True)
    np.testing.assert_allclose(outputs[:, 0], y[1:, 0], atol=1e-10)
    np.testing.assert_allclose(outputs[:, 1], y[1:, 1], atol=1e-8)
    np.testing.assert_allclose(outputs[:, 2], w * w * (u[1:] - outputs[:, 0]) - 2 * zeta * w * outputs[:, 1])


SERVO_CASES = [(0.45, 2, 0.1071, 0.1, 8.0, 0.7), (0.5, 1, -1.0, 0.2, 12.0, 0.5)]


@pytest.mark.parametrize("case", SERVO_CASES)
def test_servo_loop_roots_match_the_argument_principle_and_the_sampled_loop(
        case: tuple[float, int, float, float, float, float]) -> None:
    delay, order, horizon, spacing, frequency, damping = case
    dynamics = TransferDynamics(order, horizon, round(spacing / 1e-3), 0.0, servo_natural_frequency_rad_per_s=frequency,
                                servo_damping_ratio=damping)
    loop = dynamics.theory(SECTION5, delay, 1e-3)
    report = rightmost_roots(loop, delay, 2)
    assert report.unstable_count == argument_principle_count(loop, delay, points=80000)
    eig = generator_eigenvalues(loop, delay, 120)
    assert np.min(np.abs(eig - report.roots[0])) < 1e-6 * (1.0 + abs(report.roots[0]))
    roots = report.roots
    h = 1e-3
    msd = _DisplacedMsd(1.0, 2.0 * SECTION5.zeta, SECTION5.kappa**2, 0.0, 0.0, h)
    beam = SingleModeBeamStepper(SECTION5.mu_star, SECTION5.v)
    start = min(12.0 / (roots[0].real - roots[1].real), 60.0)
    duration = start + 12.0 * 2 * math.pi / roots[0].imag
    run = run_closed_loop(msd, DelayLine(delay, h), beam, round(duration / h),
                          predictor=dynamics.predictor(delay, h), actuator=dynamics.actuator(h))
    late = run.time_s > start
    peaks, _ = find_peaks(run.displacement_m[late])
    slope, _ = np.polyfit(run.time_s[late][peaks], np.log(run.displacement_m[late][peaks]), 1)
    print(f"servo {case}: root {roots[0]:.5f}, sampled slope {slope:.5f}")
    assert slope == pytest.approx(roots[0].real, abs=0.02 * abs(roots[0].real) + 2e-3)
