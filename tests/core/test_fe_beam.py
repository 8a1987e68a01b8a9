"""Finite-element cantilever with prescribed tip displacement, checked against independent computations.

References used here (none taken from fe_beam's own output):
* analytic clamped-free frequencies beta_k^2 omega_0 (rtds_core.beam_modes);
* clamped-pinned frequencies from tan(b) = tanh(b), solved here;
* the exact continuous tip dynamic stiffness from the beam ODE w'''' = beta^4 w (4x4 solve, below);
* the modal n-mode model ``MultiModeLoop.delayed_stiffness`` (rtds_core.characteristic);
* closed-form static results: 3 E I / L^3, the cubic static shape, the static-shape mass 33/140 m L.
"""

from __future__ import annotations

import inspect
import itertools
import math
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
import pytest
import scipy.linalg
from scipy.optimize import brentq

from rtds_core.beam_modes import clamped_free_eigenvalue, clamped_free_eigenvalues
from rtds_core.characteristic import MultiModeLoop
from rtds_core.fe_beam import FiniteElementBeam, PrescribedTipBeamStepper
from rtds_core.parameters import BeamProperties

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

BEAM = BeamProperties()
EI = BEAM.flexural_rigidity_n_m2
MASS_PER_LENGTH = BEAM.mass_per_length_kg_per_m
LENGTH = BEAM.length_m
OMEGA_0 = BEAM.reference_angular_frequency_rad_per_s
STATIC_STIFFNESS = 3.0 * EI / LENGTH**3


# --- independent references ------------------------------------------------------------------


def exact_tip_dynamic_stiffness(omega: float) -> float:
    """Continuous undamped cantilever, tip deflection prescribed (= 1 m) at angular frequency omega > 0.

    w(xi) = A cosh(l xi) + B sinh(l xi) + C cos(l xi) + D sin(l xi), l^4 = m omega^2 L^4 / EI, xi = x / L;
    w(0) = w'(0) = 0, w''(1) = 0, w(1) = 1. The force applied on the beam at the tip is -EI w'''(L).
    """
    lam = float((MASS_PER_LENGTH * omega**2 * LENGTH**4 / EI) ** 0.25)
    ch, sh, c, s = math.cosh(lam), math.sinh(lam), math.cos(lam), math.sin(lam)
    system = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [ch, sh, -c, -s], [ch, sh, c, s]])
    coefficients = np.linalg.solve(system, np.array([0.0, 0.0, 0.0, 1.0]))
    third_derivative = lam**3 * float(np.dot([sh, ch, s, -c], coefficients)) / LENGTH**3
    return -EI * third_derivative


def clamped_pinned_eigenvalue(mode_number: int) -> float:
    """k-th root of tan(b) = tanh(b) (b > 0): the tip-constrained (clamped-pinned) beam."""
    low = mode_number * math.pi + 0.1
    high = mode_number * math.pi + 0.5 * math.pi - 1e-12
    return float(brentq(lambda b: math.sin(b) - math.cos(b) * math.tanh(b), low, high, xtol=1e-15))


def condensed_dynamic_stiffness(beam: FiniteElementBeam, omega: float, damping: FloatArray | None = None) -> complex:
    """K - omega^2 M + i omega C condensed on the tip DOF: direct Schur complement written here."""
    c = np.zeros_like(beam.mass_matrix) if damping is None else damping
    d = beam.stiffness_matrix - omega**2 * beam.mass_matrix + 1j * omega * c
    p = beam.tip_displacement_index
    keep = [i for i in range(beam.dof_count) if i != p]
    d_ff = d[np.ix_(keep, keep)]
    return complex(d[p, p] - d[p, keep] @ np.linalg.solve(d_ff, d[keep, p]))


def frequency_points() -> FloatArray:
    """Nondimensional omega / omega_0 away from the poles (clamped-pinned) and zeros (clamped-free) of Z."""
    singular = sorted(
        [clamped_pinned_eigenvalue(k) ** 2 for k in (1, 2, 3, 4)] + [float(b) ** 2 for b in clamped_free_eigenvalues(5)]
    )
    between = [math.sqrt(a * b) for a, b in itertools.pairwise(singular)]
    return np.array([0.3, 1.0, 2.0, *between[:6]])


FREQUENCY_POINTS = frequency_points()


def smooth_step(tau_values: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quintic 0 -> 1 on tau in [0, 1] with zero first and second derivatives at both ends: (s, s', s'')."""
    tau = np.asarray(tau_values, dtype=np.float64)
    t = np.clip(tau, 0.0, 1.0)
    inside = (tau > 0.0) & (tau < 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t * t)
    ds = np.where(inside, 30.0 * t * t * (1.0 - t) ** 2, 0.0)
    dds = np.where(inside, 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t), 0.0)
    return s, ds, dds


def run(stepper: PrescribedTipBeamStepper, x: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
    """Tip reaction for the prescribed samples at t_1, t_2, ... (index 0 of the inputs is t_1)."""
    return np.array([stepper.step(float(xi), float(vi), float(ai)) for xi, vi, ai in zip(x, v, a, strict=True)])


# --- construction ----------------------------------------------------------------------------


def test_matrices_shape_symmetry_and_total_mass() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, element_count=7)
    assert beam.mass_matrix.shape == beam.stiffness_matrix.shape == (14, 14)
    assert beam.tip_displacement_index == 12
    np.testing.assert_allclose(beam.mass_matrix, beam.mass_matrix.T, rtol=0, atol=0)
    np.testing.assert_allclose(beam.stiffness_matrix, beam.stiffness_matrix.T, rtol=0, atol=0)
    # Consistent mass = exact kinetic-energy integral: a unit deflection of every node (zero rotations) is
    # interpolated as 1 except on the first element, where it is 3 xi^2 - 2 xi^3 (integral of its square: 13/35).
    h = LENGTH / 7
    ones = np.zeros(14)
    ones[0::2] = 1.0
    expected = MASS_PER_LENGTH * ((LENGTH - h) + h * 13.0 / 35.0)
    assert float(ones @ beam.mass_matrix @ ones) == pytest.approx(expected, rel=1e-12)
    assert beam == FiniteElementBeam(EI, MASS_PER_LENGTH, LENGTH, 7)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"flexural_rigidity_n_m2": 0.0}, "flexural_rigidity_n_m2"),
        ({"flexural_rigidity_n_m2": -1.0}, "flexural_rigidity_n_m2"),
        ({"mass_per_length_kg_per_m": float("nan")}, "mass_per_length_kg_per_m"),
        ({"mass_per_length_kg_per_m": "2"}, "mass_per_length_kg_per_m"),
        ({"length_m": float("inf")}, "length_m"),
        ({"length_m": -0.5}, "length_m"),
        ({"element_count": 0}, "element_count"),
        ({"element_count": 2.5}, "element_count"),
        ({"element_count": True}, "element_count"),
    ],
)
def test_invalid_beam_arguments_name_the_parameter(kwargs: dict[str, object], name: str) -> None:
    arguments: dict[str, object] = {
        "flexural_rigidity_n_m2": EI,
        "mass_per_length_kg_per_m": MASS_PER_LENGTH,
        "length_m": LENGTH,
        "element_count": 4,
    }
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=name):
        FiniteElementBeam(**arguments)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"sample_period_s": 0.0}, "sample_period_s"),
        ({"sample_period_s": float("nan")}, "sample_period_s"),
        ({"modal_damping_ratio": -0.01}, "modal_damping_ratio"),
        ({"rayleigh_mass_per_s": -1.0}, "rayleigh_mass_per_s"),
        ({"rayleigh_stiffness_s": float("inf")}, "rayleigh_stiffness_s"),
        ({"modal_damping_ratio": 0.02, "rayleigh_stiffness_s": 1e-4}, "modal_damping_ratio"),
    ],
)
def test_invalid_stepper_arguments_name_the_parameter(kwargs: dict[str, float], name: str) -> None:
    arguments: dict[str, float] = {"sample_period_s": 1e-3, **kwargs}
    with pytest.raises(ValueError, match=name):
        PrescribedTipBeamStepper(FiniteElementBeam.from_beam(BEAM, 3), **arguments)


def test_frequency_count_is_validated() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 2)
    with pytest.raises(ValueError, match="count"):
        beam.natural_angular_frequencies_rad_per_s(5)
    with pytest.raises(ValueError, match="count"):
        beam.natural_angular_frequencies_rad_per_s(0)


# --- spectra ---------------------------------------------------------------------------------


def test_natural_frequencies_converge_with_fourth_order() -> None:
    counts = [2, 4, 8, 16]
    exact = np.array([clamped_free_eigenvalue(k) ** 2 * OMEGA_0 for k in (1, 2, 3)])
    errors = np.array(
        [FiniteElementBeam.from_beam(BEAM, n).natural_angular_frequencies_rad_per_s(3) / exact - 1.0 for n in counts]
    )
    assert np.all(errors > 0.0)  # consistent mass: Rayleigh-Ritz upper bounds
    orders = np.log2(errors[:-1] / errors[1:])  # rows: (2->4, 4->8, 8->16), columns: modes 1..3
    # Asymptotic range: mode 1 from 2 elements on, mode 2 from 4, mode 3 from 8 elements.
    assert np.all((orders[:, 0] > 3.5) & (orders[:, 0] < 4.5)), orders
    assert np.all((orders[1:, 1] > 3.5) & (orders[1:, 1] < 4.5)), orders
    assert 3.5 < orders[2, 2] < 4.5, orders
    assert np.all(errors[-1] < np.array([2e-7, 1e-5, 1e-4])), errors[-1]


def test_constrained_frequencies_are_clamped_pinned() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 16)
    exact = np.array([clamped_pinned_eigenvalue(k) ** 2 * OMEGA_0 for k in (1, 2, 3)])
    np.testing.assert_allclose(beam.constrained_natural_angular_frequencies_rad_per_s(3), exact, rtol=2e-4)


# --- tip dynamic stiffness (frequency domain) ------------------------------------------------


def test_static_tip_stiffness_is_three_ei_over_l_cubed_not_the_single_mode_value() -> None:
    for n in (1, 3, 10):
        beam = FiniteElementBeam.from_beam(BEAM, n)
        static = condensed_dynamic_stiffness(beam, 0.0)
        assert static.real == pytest.approx(STATIC_STIFFNESS, rel=1e-10)
        assert beam.static_tip_stiffness_n_per_m == pytest.approx(STATIC_STIFFNESS, rel=1e-14)
    # The single-mode tip model is stiffer by beta_1^4 / 12 (about 3 %): it is the first mode, not the statics.
    ratio = BEAM.tip_stiffness_n_per_m / STATIC_STIFFNESS
    assert ratio == pytest.approx(clamped_free_eigenvalue(1) ** 4 / 12.0, rel=1e-12)
    assert ratio == pytest.approx(1.0302, abs=1e-4)


def test_low_frequency_force_is_close_to_single_mode_tip_model() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 10)
    omega_1 = BEAM.natural_angular_frequency_rad_per_s(1)
    omegas = np.linspace(0.0, 0.5 * omega_1, 11)
    fe = beam.tip_dynamic_stiffness_n_per_m(omegas)
    single_mode = BEAM.tip_stiffness_n_per_m - omegas**2 * BEAM.tip_mass_kg
    assert np.max(np.abs(fe - single_mode) / np.abs(fe)) < 0.04
    # Second-order term: the mass of the static (cubic) shape, 33/140 m L, against m L / 4 for the single mode.
    small = 1e-3 * omega_1
    static_shape_mass = (STATIC_STIFFNESS - condensed_dynamic_stiffness(beam, small).real) / small**2
    assert static_shape_mass == pytest.approx(33.0 / 140.0 * BEAM.mass_kg, rel=1e-5)


def test_library_dynamic_stiffness_matches_direct_condensation() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 6)
    stepper = PrescribedTipBeamStepper(beam, 1e-3, rayleigh_mass_per_s=3.0, rayleigh_stiffness_s=2e-4)
    damping = 3.0 * beam.mass_matrix + 2e-4 * beam.stiffness_matrix
    np.testing.assert_allclose(stepper.damping_matrix, damping, rtol=1e-14, atol=1e-14)
    omegas = FREQUENCY_POINTS * OMEGA_0
    direct = np.array([condensed_dynamic_stiffness(beam, w, damping) for w in omegas])
    np.testing.assert_allclose(stepper.tip_dynamic_stiffness_n_per_m(omegas), direct, rtol=1e-9)
    assert stepper.tip_dynamic_stiffness_n_per_m(omegas.reshape(3, 3)).shape == (3, 3)


def test_fe_dynamic_stiffness_converges_to_exact_continuous_beam() -> None:
    omegas = FREQUENCY_POINTS * OMEGA_0
    exact = np.array([exact_tip_dynamic_stiffness(w) for w in omegas])
    # Sanity of the reference: static limit 3 EI / L^3.
    assert exact_tip_dynamic_stiffness(1e-3 * OMEGA_0) == pytest.approx(STATIC_STIFFNESS, rel=1e-6)
    errors = []
    for n in (10, 20, 40):
        beam = FiniteElementBeam.from_beam(BEAM, n)
        fe = np.array([condensed_dynamic_stiffness(beam, w) for w in omegas])
        assert np.all(np.abs(fe.imag) < 1e-9 * np.abs(fe.real))
        errors.append(float(np.max(np.abs(fe.real - exact) / np.abs(exact))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 3.5) & (orders < 4.5)), (errors, orders)
    assert errors[-1] < 2e-4


def test_fe_dynamic_stiffness_matches_multi_mode_model_as_modes_are_added() -> None:
    """Z_FE(omega) / (M omega_0^2) vs mu / G(i omega / omega_0), M = 1 kg, mu = m L / M."""
    msd_mass_kg = 1.0
    mu = BEAM.mass_kg / msd_mass_kg
    beam = FiniteElementBeam.from_beam(BEAM, 40)
    fe = np.array([condensed_dynamic_stiffness(beam, w * OMEGA_0) for w in FREQUENCY_POINTS])
    fe_nondim = fe / (msd_mass_kg * OMEGA_0**2)
    errors = []
    for modes in (1, 2, 4, 8, 16, 32, 64):
        modal = MultiModeLoop(zeta=0.0, kappa=1.0, mu=mu, mode_count=modes).delayed_stiffness(1j * FREQUENCY_POINTS)
        errors.append(float(np.max(np.abs(modal - fe_nondim) / np.abs(fe_nondim))))
    assert all(later < earlier for earlier, later in itertools.pairwise(errors)), errors
    assert errors[0] > 1.0  # one mode cannot represent the higher poles
    assert errors[-1] < 1e-4, errors


# --- time stepping ---------------------------------------------------------------------------


def test_quasi_static_ramp_gives_static_stiffness_and_cubic_shape() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 10)
    h, duration, amplitude = 1e-3, 5.0, 0.01
    stepper = PrescribedTipBeamStepper(beam, h)
    t = h * np.arange(1, round((duration + 0.5) / h) + 1)
    s, ds, dds = smooth_step(t / duration)
    x, v, a = amplitude * s, amplitude * ds / duration, amplitude * dds / duration**2
    force = run(stepper, x, v, a)
    assert np.max(np.abs(force - STATIC_STIFFNESS * x)) < 1e-3 * STATIC_STIFFNESS * amplitude
    assert force[-1] == pytest.approx(STATIC_STIFFNESS * amplitude, rel=1e-4)
    # Static shape under a tip load: w(x) = X x^2 (3 L - x) / (2 L^3).
    positions = np.linspace(0.0, LENGTH, 23).reshape(23, 1)
    deflection = stepper.deflection_m(positions)
    assert deflection.shape == (23, 1)
    expected = amplitude * positions**2 * (3.0 * LENGTH - positions) / (2.0 * LENGTH**3)
    np.testing.assert_allclose(deflection, expected, rtol=0, atol=1e-5 * amplitude)
    assert stepper.deflection_m(LENGTH) == pytest.approx(amplitude, rel=1e-14)
    assert stepper.state.displacement[beam.tip_displacement_index] == amplitude
    assert stepper.state.time_s == pytest.approx(t[-1], rel=1e-12)
    with pytest.raises(ValueError, match="positions_m"):
        stepper.deflection_m([-0.1])


def _steady_sine_force(
    beam: FiniteElementBeam, h: float, omega: float, damping: dict[str, float]
) -> tuple[complex, PrescribedTipBeamStepper]:
    """Complex amplitude (N per m of tip amplitude) of the steady tip force for x = X sin(omega t), smooth start."""
    stepper = PrescribedTipBeamStepper(beam, h, **damping)
    amplitude, ramp, duration, window = 1e-3, 0.5, 4.0, 1.0
    t = h * np.arange(1, round(duration / h) + 1)
    e, de, dde = smooth_step(t / ramp)
    de, dde = de / ramp, dde / ramp**2
    sin, cos = np.sin(omega * t), np.cos(omega * t)
    x = amplitude * e * sin
    v = amplitude * (de * sin + e * omega * cos)
    a = amplitude * (dde * sin + 2.0 * de * omega * cos - e * omega**2 * sin)
    force = run(stepper, x, v, a)
    last = t > duration - window
    basis = np.column_stack([sin[last], cos[last]])
    (in_phase, quadrature), *_ = np.linalg.lstsq(basis, force[last], rcond=None)
    # R = X (Re Z sin + Im Z cos) for x = X sin.
    return complex(in_phase, quadrature) / amplitude, stepper


@pytest.mark.parametrize(
    "damping",
    [{"modal_damping_ratio": 0.05}, {"rayleigh_mass_per_s": 10.0, "rayleigh_stiffness_s": 5e-4}],
    ids=["modal", "rayleigh"],
)
def test_newmark_steady_state_matches_frequency_domain_with_second_order(damping: dict[str, float]) -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 8)
    omega = 40.0  # rad/s, well below the first constrained mode (about 115 rad/s)
    assert omega < 0.5 * beam.constrained_natural_angular_frequencies_rad_per_s(1)[0]
    errors = []
    reference = measured = 0j
    for h in (2e-3, 1e-3, 5e-4):
        measured, stepper = _steady_sine_force(beam, h, omega, damping)
        if "rayleigh_mass_per_s" in damping:
            c = (
                damping["rayleigh_mass_per_s"] * beam.mass_matrix
                + damping["rayleigh_stiffness_s"] * beam.stiffness_matrix
            )
        else:
            c = np.asarray(stepper.damping_matrix)  # its modal property is checked in the damping tests below
        reference = condensed_dynamic_stiffness(beam, omega, c)
        errors.append(abs(measured - reference) / abs(reference))
    assert abs(reference.imag) > 1e-3 * abs(reference)  # the damping shows in the phase ...
    assert measured.imag == pytest.approx(reference.imag, rel=2e-3)  # ... and the stepper reproduces it
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.8) & (orders < 2.2)), (errors, orders)
    assert errors[-1] < 1e-4, errors


# --- damping ---------------------------------------------------------------------------------


def _damped_free_dof_eigenvalues(beam: FiniteElementBeam, damping: FloatArray) -> ComplexArray:
    keep = [i for i in range(beam.dof_count) if i != beam.tip_displacement_index]
    m = beam.mass_matrix[np.ix_(keep, keep)]
    k = beam.stiffness_matrix[np.ix_(keep, keep)]
    c = damping[np.ix_(keep, keep)]
    size = len(keep)
    companion = np.block([[np.zeros((size, size)), np.eye(size)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    values = scipy.linalg.eigvals(companion)
    return np.asarray(values[values.imag > 0.0], dtype=np.complex128)


def test_modal_damping_ratio_of_every_constrained_mode() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 6)
    zeta = 0.03
    stepper = PrescribedTipBeamStepper(beam, 1e-3, modal_damping_ratio=zeta)
    damping = stepper.damping_matrix
    np.testing.assert_allclose(damping, damping.T, rtol=0, atol=1e-12 * np.max(np.abs(damping)))
    poles = _damped_free_dof_eigenvalues(beam, np.asarray(damping))
    assert poles.size == beam.dof_count - 1
    np.testing.assert_allclose(-poles.real / np.abs(poles), zeta, rtol=1e-7)
    free = np.ix_(beam.free_indices, beam.free_indices)
    undamped = np.sqrt(scipy.linalg.eigh(beam.stiffness_matrix[free], beam.mass_matrix[free], eigvals_only=True))
    np.testing.assert_allclose(np.sort(np.abs(poles)), undamped, rtol=1e-7)


def test_modal_damping_leaves_quasi_static_motion_undamped_and_is_mesh_independent() -> None:
    # Nodal values (w, w') of the exact static shape under a tip load, w(x) = x^2 (3 L - x) / (2 L^3).
    beam = FiniteElementBeam.from_beam(BEAM, 6)
    nodes = np.linspace(0.0, LENGTH, 7)[1:]
    shape = np.empty(12)
    shape[0::2] = nodes**2 * (3.0 * LENGTH - nodes) / (2.0 * LENGTH**3)
    shape[1::2] = 3.0 * nodes * (2.0 * LENGTH - nodes) / (2.0 * LENGTH**3)
    damping = PrescribedTipBeamStepper(beam, 1e-3, modal_damping_ratio=0.05).damping_matrix
    assert np.max(np.abs(damping @ shape)) < 1e-10 * np.max(np.abs(damping))
    # The damped tip dynamic stiffness converges under mesh refinement (imaginary part included).
    values = [
        PrescribedTipBeamStepper(FiniteElementBeam.from_beam(BEAM, n), 1e-3, modal_damping_ratio=0.05)
        .tip_dynamic_stiffness_n_per_m(40.0)
        .item()
        for n in (8, 16, 32)
    ]
    assert abs(values[0].imag) > 1e-3 * abs(values[0])
    assert abs(values[2] - values[1]) < 0.1 * abs(values[1] - values[0])
    assert values[2].imag == pytest.approx(values[1].imag, rel=1e-4)


def test_rayleigh_damping_ratios() -> None:
    beam = FiniteElementBeam.from_beam(BEAM, 5)
    alpha, beta = 4.0, 3e-4
    stepper = PrescribedTipBeamStepper(beam, 1e-3, rayleigh_mass_per_s=alpha, rayleigh_stiffness_s=beta)
    poles = _damped_free_dof_eigenvalues(beam, np.asarray(stepper.damping_matrix))
    poles = poles[np.abs(poles) < 1e4]  # the underdamped ones
    omega = np.abs(poles)
    np.testing.assert_allclose(-poles.real / omega, alpha / (2.0 * omega) + beta * omega / 2.0, rtol=1e-7)


def test_free_decay_of_constrained_modes_has_requested_damping_ratio() -> None:
    """Tip pulse, then tip held at zero: log decrement of the first two constrained modal coordinates."""
    beam = FiniteElementBeam.from_beam(BEAM, 8)
    zeta, h = 0.02, 1e-4
    stepper = PrescribedTipBeamStepper(beam, h, modal_damping_ratio=zeta)
    free = beam.free_indices
    m_ff = beam.mass_matrix[np.ix_(free, free)]
    omega_sq, modes = scipy.linalg.eigh(beam.stiffness_matrix[np.ix_(free, free)], m_ff)
    pulse = 0.02
    t = h * np.arange(1, 8001)
    phase = 2.0 * np.pi * np.clip(t / pulse, 0.0, 1.0)
    inside = t < pulse
    x = 1e-3 * 0.5 * (1.0 - np.cos(phase))
    v = np.where(inside, 1e-3 * 0.5 * np.sin(phase) * 2.0 * np.pi / pulse, 0.0)
    a = np.where(inside, 1e-3 * 0.5 * np.cos(phase) * (2.0 * np.pi / pulse) ** 2, 0.0)
    coordinates = []
    for xi, vi, ai in zip(x, v, a, strict=True):
        stepper.step(float(xi), float(vi), float(ai))
        coordinates.append(modes[:, :2].T @ m_ff @ stepper.state.displacement[free])
    eta = np.array(coordinates)[t > 2.0 * pulse]
    for mode in (0, 1):
        signal = eta[:, mode]
        peaks = np.flatnonzero((signal[1:-1] > signal[:-2]) & (signal[1:-1] >= signal[2:]) & (signal[1:-1] > 0)) + 1
        # Parabolic interpolation of each sampled maximum.
        y0, y1, y2 = signal[peaks - 1], signal[peaks], signal[peaks + 1]
        tops = y1 - 0.125 * (y2 - y0) ** 2 / (y2 - 2.0 * y1 + y0)
        decrement = float(np.mean(np.log(tops[:-1] / tops[1:])))
        measured = decrement / math.sqrt(4.0 * math.pi**2 + decrement**2)
        assert len(peaks) > 10
        assert measured == pytest.approx(zeta, rel=1e-3), (mode, measured, math.sqrt(omega_sq[mode]))


# --- interface, state, cost ------------------------------------------------------------------


@runtime_checkable
class TipSubstructure(Protocol):
    def step(
        self, tip_displacement_m: float, tip_velocity_m_per_s: float, tip_acceleration_m_per_s2: float
    ) -> float: ...

    def reset(self) -> None: ...


def test_structural_interface_reset_and_state_copy() -> None:
    stepper = PrescribedTipBeamStepper(FiniteElementBeam.from_beam(BEAM, 4), 1e-3, modal_damping_ratio=0.01)
    assert isinstance(stepper, TipSubstructure)
    assert list(inspect.signature(stepper.step).parameters) == [
        "tip_displacement_m",
        "tip_velocity_m_per_s",
        "tip_acceleration_m_per_s2",
    ]
    assert stepper.step(0.0, 0.0, 0.0) == 0.0
    stepper.reset()
    inputs = [(1e-3 * math.sin(0.1 * k), 0.0, 0.0) for k in range(1, 50)]
    first = [stepper.step(*values) for values in inputs]
    snapshot = stepper.state
    snapshot.displacement[:] = 99.0
    assert not np.any(stepper.state.displacement == 99.0)
    stepper.reset()
    assert stepper.time_s == 0.0
    assert not np.any(stepper.state.displacement)
    assert [stepper.step(*values) for values in inputs] == first
    with pytest.raises(ValueError, match="finite"):
        stepper.step(float("nan"), 0.0, 0.0)
