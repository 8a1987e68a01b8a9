"""rtds_core.tip_substructure and the n-DOF loop with the n-mode and the FE beam, against independent computations.

* the n-mode tip against rtds_core.characteristic.MultiModeLoop (the same beam written as mu / G(s) in the MSD's
  units, another formulation and another state space): its dynamic stiffness, crossings and rightmost roots for a
  1-DOF model (the MSD);
* the FE tip's dynamic stiffness against a direct condensation, frequency by frequency (test_fe_beam.py's);
* Z'(s) against a central difference; Z(s) / s^2 against the limit mass;
* the loop's determinant form, receptance form and state space at tau = 0 (each from its own formula);
* the rightmost roots against the argument principle, plain and with prediction and the first-order lag;
* the growth of the reference loop (rtds_core.closed_loop.run_closed_loop) with the FE beam stepper against the
  FE theory's root at the frequency the simulation grows at.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigvals
from test_fe_beam import condensed_dynamic_stiffness

from rtds_core import stability
from rtds_core.characteristic import CompensatedLoop, MultiModeLoop
from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.compensation import TransferDynamics
from rtds_core.fe_beam import FiniteElementBeam, modal_damping_matrix
from rtds_core.linear_loop import LinearLoop
from rtds_core.linear_model import LinearModel, shear_frame
from rtds_core.parameters import BeamProperties, ExperimentParameters, LinearExperiment, load_experiment
from rtds_core.tip_substructure import TipSubstructure

pytestmark = pytest.mark.unit

BEAM = BeamProperties()
CONFIG = "ros2_ws/src/rtds_bringup/config"


def _msd_as_one_dof() -> tuple[LinearModel, ExperimentParameters]:
    params = load_experiment(f"{CONFIG}/paper_experiment.yaml")
    assert isinstance(params, ExperimentParameters)
    model = LinearModel(np.array([[params.msd_mass_kg]]), np.array([[params.msd_damping_n_s_per_m]]),
                        np.array([[params.msd_stiffness_n_per_m]]), 0, np.array([1.0]))
    return model, params


def _samples(count: int = 30, seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=count) * 4 + 1j * rng.normal(size=count) * 60


def test_one_mode_is_the_single_mode() -> None:
    one, single = TipSubstructure.modal(BEAM, 1), TipSubstructure.single_mode(BEAM)
    np.testing.assert_allclose(one.mass, single.mass, rtol=1e-14)
    np.testing.assert_allclose(one.stiffness, single.stiffness, rtol=1e-14)


@pytest.mark.parametrize("modes", [2, 3])
def test_the_n_mode_tip_with_one_dof_is_the_multi_mode_loop(modes: int) -> None:
    model, params = _msd_as_one_dof()
    equation = params.to_equation()
    theirs = MultiModeLoop(equation.zeta, equation.kappa, equation.mu, modes)
    mine = LinearLoop.from_experiment(model, params.beam, TipSubstructure.modal(params.beam, modes))
    s = _samples()
    np.testing.assert_allclose(mine.tip.dynamic_stiffness(s)[0], theirs.delayed_stiffness(s), rtol=1e-10)
    assert mine.neutral_coefficient == pytest.approx(theirs.neutral_coefficient, rel=1e-13)
    np.testing.assert_allclose(stability.crossing_frequencies(mine), stability.crossing_frequencies(theirs),
                               rtol=1e-9)
    for delay in (0.05, 0.6):
        a, b = stability.rightmost_roots(mine, delay, 4), stability.rightmost_roots(theirs, delay, 4)
        # (roots on the neutral chain, Re ~ ln|mu_eff| / tau, are many with one real part: which of them are the
        # fourth depends on the collocation; the others are compared)
        apart = b.roots.real > b.neutral_asymptote + 1.0
        assert np.count_nonzero(apart) >= 2
        np.testing.assert_allclose(a.roots[apart], b.roots[apart], rtol=1e-8)
        assert a.unstable_count == b.unstable_count


def test_the_fe_tip_is_the_fe_beams_condensation() -> None:
    fe = FiniteElementBeam(BEAM.flexural_rigidity_n_m2, BEAM.mass_per_length_kg_per_m, BEAM.length_m,
                           element_count=6)
    damping = modal_damping_matrix(fe, 0.02)
    tip = TipSubstructure.finite_element(BEAM, 6, 0.02)
    omega = np.array([3.0, 40.0, 150.0, 900.0, 5000.0])
    direct = [condensed_dynamic_stiffness(fe, float(w), damping) for w in omega]  # tests/core/test_fe_beam.py's
    np.testing.assert_allclose(tip.dynamic_stiffness(1j * omega)[0], direct, rtol=1e-10)
    # the tip feels the mass of the Schur complement at high frequency (and the single mode's m L / 4 is not it)
    s = 1j * 1e9
    assert tip.dynamic_stiffness(s)[0] / s**2 == pytest.approx(tip.limit_mass, rel=1e-6)
    assert tip.limit_mass < TipSubstructure.single_mode(BEAM).limit_mass


@pytest.mark.parametrize("tip", [TipSubstructure.modal(BEAM, 3), TipSubstructure.finite_element(BEAM, 5, 0.01)],
                         ids=["modal3", "fe5"])
def test_the_tip_stiffness_derivative_is_its_slope(tip: TipSubstructure) -> None:
    s = _samples(12, seed=2)
    step = 1e-6 * (1.0 + np.abs(s))
    value, slope = tip.dynamic_stiffness(s)
    numeric = (tip.dynamic_stiffness(s + step)[0] - tip.dynamic_stiffness(s - step)[0]) / (2.0 * step)
    np.testing.assert_allclose(slope, numeric, rtol=1e-6)
    assert np.all(np.isfinite(value))


def _frame_loops() -> dict[str, LinearLoop]:
    frame = shear_frame(3)
    return {"modal2": LinearLoop.from_experiment(frame, BEAM, TipSubstructure.modal(BEAM, 2)),
            "modal3": LinearLoop.from_experiment(frame, BEAM, TipSubstructure.modal(BEAM, 3)),
            "fe4": LinearLoop.from_experiment(frame, BEAM, TipSubstructure.finite_element(BEAM, 4, 0.01))}


@pytest.mark.parametrize("name", ["modal2", "modal3", "fe4"])
def test_the_three_forms_agree_and_vanish_at_the_coupled_eigenvalues(name: str) -> None:
    loop = _frame_loops()[name]
    s = _samples(40, seed=3)
    for delay in (0.05, 0.7):
        np.testing.assert_allclose(loop.determinant_characteristic(s, delay),
                                   loop.characteristic(s, delay) * loop.entire_factor(s), rtol=1e-8)
    # tau = 0: d/dt [(I - D) X] = (A0 + A1) X, the coupled model of both substructures without delay
    d, a0, a1 = loop.state_space()
    roots = eigvals(np.linalg.solve(np.eye(d.shape[0]) - d, a0 + a1))
    roots = roots[np.abs(roots) < 1e4]  # those the receptance form is well conditioned at
    assert np.max(np.abs(loop.characteristic(roots, 0.0))) < 1e-7
    scale = np.abs(loop.entire_factor(roots))
    assert np.all(np.abs(loop.determinant_characteristic(roots, 0.0)) < 1e-7 * (1.0 + scale))


@pytest.mark.parametrize("name", ["modal2", "modal3", "fe4"])
def test_rightmost_roots_are_roots_and_their_count_is_the_argument_principles(name: str) -> None:
    loop = _frame_loops()[name]
    for delay in (0.02, 0.3, 1.1):
        report = stability.rightmost_roots(loop, delay, 4)
        assert np.max(np.abs(loop.characteristic(report.roots, delay))) < 1e-8
        counted = stability.argument_principle_count(loop, delay)
        wider = stability.argument_principle_count(loop, delay, radius=3.0 * loop.root_bound())
        assert report.unstable_count == counted == wider, (delay, report.unstable_count, counted, wider)


@pytest.mark.parametrize(("weights", "spacing", "lag"), [((2.0, -1.0), 0.1, 0.0), ((2.0, -1.0), 0.1, 0.05),
                                                         ((1.0,), 0.1, 0.08)])
def test_compensated_roots_with_the_n_mode_tip_are_roots_and_counted(weights: tuple[float, ...], spacing: float,
                                                                     lag: float) -> None:
    loop = CompensatedLoop(_frame_loops()["modal2"], weights, spacing, lag)
    for delay in (0.1, 0.5):
        report = stability.rightmost_roots(loop, delay, 4)
        assert np.max(np.abs(loop.characteristic(report.roots, delay))) < 1e-7
        assert report.unstable_count == stability.argument_principle_count(loop, delay), delay


def test_the_fe_beams_growth_in_the_reference_loop_is_the_fe_theorys_root() -> None:
    """The example frame at 17 ms with beam_node's FE beam (10 elements, undamped): the beam's second mode makes it
    grow near 18 Hz, far faster than the single-mode theory's 3.3 Hz root; the FE theory has that root."""
    params = load_experiment(f"{CONFIG}/three_storey_frame.yaml")
    assert isinstance(params, LinearExperiment)
    h = 1e-3
    components = build_loop(params, h, "fe", fe_element_count=10)
    trajectory = run_closed_loop(components.msd, components.delay_line, components.beam, 6000)
    x = np.asarray(trajectory.displacement_m)
    t = np.arange(x.size) * h
    envelope = [np.max(np.abs(x[(t >= a) & (t < a + 1.0)])) for a in (2.0, 5.0)]
    simulated = np.log(envelope[1] / envelope[0]) / 3.0
    tail = x[t >= 4.0]
    spectrum = np.abs(np.fft.rfft(tail * np.hanning(tail.size)))
    frequency_hz = float(np.fft.rfftfreq(tail.size, h)[np.argmax(spectrum)])
    loop = LinearLoop.from_experiment(params.model, params.beam, TipSubstructure.finite_element(params.beam, 10))
    roots = stability.rightmost_roots(loop, params.delay_s / loop.time_unit_s, 8).roots / loop.time_unit_s
    nearest = roots[np.argmin(np.abs(roots.imag / (2 * np.pi) - frequency_hz))]
    print(f"simulated growth {simulated:.4f} /s at {frequency_hz:.2f} Hz; FE theory {nearest:.4f}")
    assert 17.0 < frequency_hz < 19.0
    assert simulated == pytest.approx(nearest.real, rel=0.02)
    single = LinearLoop.from_experiment(params.model, params.beam)
    assert stability.rightmost_roots(single, params.delay_s / single.time_unit_s, 1).roots[0].real < 0.1 * simulated


def test_the_prediction_that_cures_the_single_mode_loop_makes_the_fe_beams_second_mode_grow_faster() -> None:
    """The README's cure (order-1 prediction every 20 samples) with the FE beam damped at 2 %: the reference loop
    with the transfer system's predictor grows at the compensated FE theory's root near 18 Hz."""
    params = load_experiment(f"{CONFIG}/three_storey_frame.yaml")
    assert isinstance(params, LinearExperiment)
    h, delay_s = 1e-3, params.delay_s
    dynamics = TransferDynamics(1, -1.0, 20, 0.0)
    components = build_loop(params, h, "fe", fe_element_count=10, fe_modal_damping_ratio=0.02)
    trajectory = run_closed_loop(components.msd, components.delay_line, components.beam, 4000,
                                 predictor=dynamics.predictor(delay_s, h), actuator=dynamics.actuator(h))
    x = np.asarray(trajectory.displacement_m)
    t = np.arange(x.size) * h
    envelope = [np.max(np.abs(x[(t >= a) & (t < a + 0.5)])) for a in (1.5, 3.5)]
    simulated = np.log(envelope[1] / envelope[0]) / 2.0
    loop = LinearLoop.from_experiment(params.model, params.beam,
                                      TipSubstructure.finite_element(params.beam, 10, 0.02))
    unit = loop.time_unit_s
    report = stability.rightmost_roots(dynamics.theory(loop, delay_s / unit, h, unit), delay_s / unit, 2)
    root = report.roots[0] / unit
    print(f"simulated growth {simulated:.4f} /s; compensated FE theory {root:.4f}")
    assert 17.0 < root.imag / (2 * np.pi) < 19.5
    assert simulated == pytest.approx(root.real, rel=0.03)


def test_where_the_collocation_cannot_resolve_every_unstable_root_the_count_is_the_argument_principles() -> None:
    """The undamped 10-element FE beam has right-half-plane roots up to |s| ~ 6600 (equation units) at 17 ms,
    beyond what the capped collocation resolves: it found 14 of them, the winding number counts 22; the report
    says so (``resolved``) and gives the winding number. The single-mode loop is resolved."""
    params = load_experiment(f"{CONFIG}/three_storey_frame.yaml")
    assert isinstance(params, LinearExperiment)
    loop = LinearLoop.from_experiment(params.model, params.beam, TipSubstructure.finite_element(params.beam, 10))
    delay = params.delay_s / loop.time_unit_s
    report = stability.rightmost_roots(loop, delay, 4)
    assert not report.resolved
    assert report.unstable_count == stability.argument_principle_count(loop, delay, points=100_000) == 22
    single = LinearLoop.from_experiment(params.model, params.beam)
    assert stability.rightmost_roots(single, params.delay_s / single.time_unit_s, 2).resolved
