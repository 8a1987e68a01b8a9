"""rtds_core.linear_loop with rtds_core.stability: the stability theory of an n-DOF numerical substructure coupled
to the single-mode beam through the delay, proved by independent computations only:

* determinant form vs receptance form, and both vs the state-space eigenvalues at tau = 0;
* collocation + Newton (rightmost roots, right-half-plane count) vs the argument principle on the determinant form,
  on the proven disk and on a disk three times larger;
* the crossing frequencies vs a brute-force scan, and each critical delay's root on the imaginary axis;
* n = 1 vs the single-mode loop (eq. 2.6) to rounding;
* the reference loop's simulated growth vs the rightmost root, and its steady amplitudes vs the forced response.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import eigvals

from rtds_core import stability
from rtds_core.characteristic import CompensatedLoop, SingleModeLoop
from rtds_core.closed_loop import run_closed_loop
from rtds_core.compensation import TransferDynamics
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.linear_model import LinearModel, shear_frame
from rtds_core.linear_stepper import LinearModelStepper
from rtds_core.parameters import BeamProperties
from rtds_core.steppers import Command, DelayLine, SingleModeBeamStepper
from rtds_core.tip_substructure import TipSubstructure

pytestmark = pytest.mark.unit

BEAM = BeamProperties()  # the rig's steel beam


def _random_model(rng: np.random.Generator, n: int) -> LinearModel:
    """A symmetric positive definite M and K, proportional plus a little non-proportional damping."""
    a = rng.normal(size=(n, n))
    mass = a @ a.T / n + np.eye(n)
    b = rng.normal(size=(n, n))
    stiffness = 40.0 * (b @ b.T / n + 0.2 * np.eye(n))
    c = rng.normal(size=(n, n))
    damping = 0.002 * stiffness + 0.01 * mass + 0.005 * c @ c.T
    return LinearModel(mass, damping, stiffness, int(rng.integers(n)), rng.normal(size=n))


def _single_mode_tip(mass: float, stiffness: float) -> TipSubstructure:
    return TipSubstructure(np.array([[mass]]), np.zeros((1, 1)), np.array([[stiffness]]))


def _loops() -> list[LinearLoop]:
    rng = np.random.default_rng(19)
    return [LinearLoop.from_experiment(shear_frame(3), BEAM),
            *(LinearLoop.from_experiment(_random_model(rng, n), BEAM) for n in (2, 5, 8))]


@pytest.mark.parametrize("loop", _loops(), ids=["frame3", "random2", "random5", "random8"])
def test_determinant_and_receptance_forms_agree_and_vanish_at_the_coupled_eigenvalues(loop: LinearLoop) -> None:
    rng = np.random.default_rng(3)
    s = rng.normal(size=40) * 3 + 1j * rng.normal(size=40) * 20
    for delay in (0.05, 0.7):
        det_d = np.linalg.det(loop.dynamic_matrix(s)) / np.linalg.det(loop.mass)
        np.testing.assert_allclose(loop.determinant_characteristic(s, delay), loop.characteristic(s, delay) * det_d,
                                   rtol=1e-9)
    # tau = 0: the beam's tip mass and stiffness simply add to the interface DOF (state-space eigenvalues)
    n, i = loop.size, loop.interface
    mass, stiffness = loop.mass.copy(), loop.stiffness.copy()
    mass[i, i] += loop.tip.mass[0, 0]
    stiffness[i, i] += loop.tip.stiffness[0, 0]
    first_order = np.block([[np.zeros((n, n)), np.eye(n)],
                            [-np.linalg.solve(mass, stiffness), -np.linalg.solve(mass, loop.damping)]])
    roots = eigvals(first_order)
    assert np.max(np.abs(loop.characteristic(roots, 0.0))) < 1e-9
    scale = np.abs(np.linalg.det(loop.dynamic_matrix(roots)) / np.linalg.det(loop.mass))
    assert np.all(np.abs(loop.determinant_characteristic(roots, 0.0)) < 1e-9 * (1.0 + scale))


@pytest.mark.parametrize("loop", _loops(), ids=["frame3", "random2", "random5", "random8"])
def test_rightmost_roots_are_roots_and_their_count_is_the_argument_principles(loop: LinearLoop) -> None:
    for delay in (0.05, 0.3, 1.1, 2.5):
        report = stability.rightmost_roots(loop, delay, 4)
        assert np.max(np.abs(loop.characteristic(report.roots, delay))) < 1e-10
        counted = stability.argument_principle_count(loop, delay)
        wider = stability.argument_principle_count(loop, delay, radius=3.0 * loop.root_bound())
        assert report.unstable_count == counted == wider, (delay, report.unstable_count, counted, wider)
        assert report.neutral_asymptote == pytest.approx(math.log(loop.neutral_coefficient) / delay)


@pytest.mark.parametrize("loop", _loops(), ids=["frame3", "random2", "random5", "random8"])
def test_every_crossing_frequency_is_found_and_each_critical_delay_puts_a_root_on_the_axis(loop: LinearLoop) -> None:
    found = stability.crossing_frequencies(loop)
    # brute force: a fine uniform scan of ln|Z_P G_N| up to the bound
    psi = np.linspace(1e-6, loop.crossing_frequency_bound(), 300_000)
    with np.errstate(all="ignore"):
        sign = np.sign(np.log(np.abs(loop.loop_gain(1j * psi))))
    changes = psi[np.flatnonzero(sign[:-1] * sign[1:] < 0)]
    assert found.size == changes.size, (found, changes)
    np.testing.assert_allclose(found, changes, atol=2.0 * (psi[1] - psi[0]))
    np.testing.assert_allclose(np.abs(loop.loop_gain(1j * found)), 1.0, atol=1e-11)
    for crossing in stability.crossings(loop, 6.0)[:8]:
        s = 1j * crossing.angular_frequency
        assert abs(complex(loop.characteristic(s, crossing.delay))) < 1e-10
        step = 1e-6
        before = stability.rightmost_roots(loop, crossing.delay - step, 1).roots[0].real
        after = stability.rightmost_roots(loop, crossing.delay + step, 1).roots[0].real
        if crossing.direction == "destabilising" and abs(before) < 1e-4:  # the crossing root is the rightmost one
            assert after > before


def test_one_dof_is_the_single_mode_loop_to_rounding() -> None:
    single = SingleModeLoop(0.003, 5.4, 0.6)
    one = LinearLoop(np.array([[1.0]]), np.array([[0.006]]), np.array([[5.4**2]]), 0, np.array([1.0]),
                     _single_mode_tip(0.6, single.v))
    assert one.neutral_coefficient == single.neutral_coefficient
    np.testing.assert_allclose(stability.crossing_frequencies(one), stability.crossing_frequencies(single), rtol=1e-12)
    mine, theirs = stability.crossings(one, 8.0), stability.crossings(single, 8.0)
    assert [(c.direction, c.branch) for c in mine] == [(c.direction, c.branch) for c in theirs]
    np.testing.assert_allclose([c.delay for c in mine], [c.delay for c in theirs], rtol=1e-12)
    for delay in (0.2, 0.9, 1.2):
        a, b = stability.rightmost_roots(one, delay, 6), stability.rightmost_roots(single, delay, 6)
        np.testing.assert_allclose(a.roots, b.roots, atol=1e-12)
        assert a.unstable_count == b.unstable_count


class _Recording:
    """The stepper, with every DOF's displacements (m) after each sample kept."""

    def __init__(self, stepper: LinearModelStepper) -> None:
        self.stepper = stepper
        self.displacements_m: list[np.ndarray] = []
        self.index, self.sample_period_s = 0, stepper.sample_period_s

    def start(self, force_n: float) -> Command:
        return self.stepper.start(force_n)

    def advance(self, next_force_n: float) -> Command:
        command = self.stepper.advance(next_force_n)
        self.index = self.stepper.index
        self.displacements_m.append(self.stepper.displacements_m)
        return command


class _DisplacedStart:
    """The stepper, started from the displacements ``x0_m`` (n,) instead of rest."""

    def __init__(self, stepper: LinearModelStepper, x0_m: np.ndarray) -> None:
        self.stepper, self.x0_m = stepper, x0_m
        self.index, self.sample_period_s = 0, stepper.sample_period_s

    def start(self, force_n: float) -> Command:
        return self.stepper.start(force_n, displacements_m=self.x0_m)

    def advance(self, next_force_n: float) -> Command:
        command = self.stepper.advance(next_force_n)
        self.index = self.stepper.index
        return command


def _growth_rate_per_s(displacement: np.ndarray, sample_period_s: float) -> float:
    """Slope of ln of the envelope (peaks of |x| per window) over the second half of the run (1/s)."""
    half = displacement[displacement.size // 2:]
    window = max(1, half.size // 40)
    peaks = np.abs(half[: window * 40]).reshape(40, window).max(axis=1)
    times = (np.arange(40) * window + window / 2) * sample_period_s
    return float(np.polyfit(times, np.log(peaks), 1)[0])


def test_the_simulated_growth_is_the_rightmost_roots_and_the_steady_amplitudes_the_forced_response() -> None:
    model = shear_frame(3)
    loop = LinearLoop.from_experiment(model, BEAM)
    h = 2e-4
    # the unstable delay: one pair in the right half-plane, its real part the growth rate
    delay_s = 0.040
    report = stability.rightmost_roots(loop, delay_s / loop.time_unit_s, 2)
    assert report.unstable_count == 2
    rate_per_s = report.roots[0].real / loop.time_unit_s
    steps = round(30.0 / h)
    beam = SingleModeBeamStepper(BEAM.tip_mass_kg, BEAM.tip_stiffness_n_per_m)
    seeded = LinearModelStepper(model, 0.01, 2.0, h)  # a small forcing seeds the growing mode
    unstable = run_closed_loop(seeded, DelayLine(delay_s, h), beam, steps)
    simulated = _growth_rate_per_s(unstable.displacement_m, h)
    print(f"growth rate: simulated {simulated:.5f} 1/s, rightmost root {rate_per_s:.5f} 1/s")
    assert simulated == pytest.approx(rate_per_s, rel=0.02)
    # a stable delay: every DOF's steady amplitude is the forced response's
    delay_s, frequency_hz, amplitude_n = 0.005, 2.0, 3.0
    assert stability.rightmost_roots(loop, delay_s / loop.time_unit_s, 1).unstable_count == 0
    h = 1e-3  # the rig's sample period (the hold's amplitude error is O((omega h)^2), 2e-4 here)
    recording = _Recording(LinearModelStepper(model, amplitude_n, frequency_hz, h))
    samples = round(60.0 / h)
    run_closed_loop(recording, DelayLine(delay_s, h), beam, samples)
    # x_j(t) = Re(X_j) sin(omega t) + Im(X_j) cos(omega t): least squares over the last 20 s (40 periods; what
    # is left of the transient, at the loop's own frequency, averages out)
    last = round(20.0 / h)
    t = np.arange(samples - last + 1, samples + 1) * h
    omega = 2 * math.pi * frequency_hz
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t)])
    fitted, *_ = np.linalg.lstsq(basis, np.array(recording.displacements_m[-last:]), rcond=None)
    simulated = fitted[0] + 1j * fitted[1]
    expected = forced_response_m(loop, frequency_hz, delay_s, amplitude_n)
    print(f"steady complex amplitudes: simulated {simulated} m, forced response {expected} m")
    np.testing.assert_allclose(simulated, expected, rtol=5e-4)


def test_a_compensated_one_dof_loop_is_the_compensated_single_mode_loop() -> None:
    single = SingleModeLoop(0.003, 5.4, 0.6)
    one = LinearLoop(np.array([[1.0]]), np.array([[0.006]]), np.array([[5.4**2]]), 0, np.array([1.0]),
                     _single_mode_tip(0.6, single.v))
    for weights, spacing, lag in (((1.2, -0.2), 0.05, 0.0), ((1.5, -0.5), 0.05, 0.1), ((2.2, -1.6, 0.4), 0.1, 0.05)):
        a, b = CompensatedLoop(single, weights, spacing, lag), CompensatedLoop(one, weights, spacing, lag)
        for delay in (0.2, 0.9):
            mine, theirs = stability.rightmost_roots(b, delay, 4), stability.rightmost_roots(a, delay, 4)
            np.testing.assert_allclose(mine.roots, theirs.roots, atol=1e-11)
            assert mine.unstable_count == theirs.unstable_count == stability.argument_principle_count(b, delay)


@pytest.mark.parametrize(("order", "spacing_samples", "lag_s"), [(1, 20, 0.0), (1, 10, 0.002), (2, 40, 0.002),
                                                                  (2, 10, 0.002)])
def test_the_compensated_frame_decays_or_grows_as_its_rightmost_root_says(order: int, spacing_samples: int,
                                                                          lag_s: float) -> None:
    """The three-storey frame at the rig's 17 ms under the transfer system's forward prediction (and lag): the
    theory's unstable count is the argument principle's, and the reference loop's envelope (the chain the transfer
    node runs) decays or grows at the rightmost root's rate."""
    model = shear_frame(3)
    loop = LinearLoop.from_experiment(model, BEAM)
    unit, delay_s, h = loop.time_unit_s, 0.017, 1e-3
    dynamics = TransferDynamics(order, -1.0, spacing_samples, lag_s)
    compensated = dynamics.theory(loop, delay_s / unit, h, unit)
    report = stability.rightmost_roots(compensated, delay_s / unit, 2)
    assert report.unstable_count == stability.argument_principle_count(compensated, delay_s / unit)
    rate_per_s = report.roots[0].real / unit
    duration_s = 30.0 if abs(rate_per_s) < 1.0 else 1.5
    beam = SingleModeBeamStepper(BEAM.tip_mass_kg, BEAM.tip_stiffness_n_per_m)
    # decaying: from a displaced start without forcing; growing: from rest, seeded by a small forcing
    seeded = _DisplacedStart(LinearModelStepper(model, 0.0, 2.0, h), np.array([1e-3, 2e-3, 3e-3])) \
        if rate_per_s < 0 else LinearModelStepper(model, 0.01, 2.0, h)
    run = run_closed_loop(seeded, DelayLine(delay_s, h), beam, round(duration_s / h),
                          predictor=dynamics.predictor(delay_s, h), actuator=dynamics.actuator(h))
    simulated = _growth_rate_per_s(run.displacement_m, h)
    print(f"order {order}, spacing {spacing_samples}, lag {lag_s}: {report.unstable_count} unstable; rate simulated "
          f"{simulated:.4f} 1/s, rightmost root {rate_per_s:.4f} 1/s")
    assert simulated == pytest.approx(rate_per_s, rel=0.05, abs=0.01)
