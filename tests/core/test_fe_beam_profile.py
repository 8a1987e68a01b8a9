"""The FE beam's deflection profile at its nodes (``PrescribedTipBeamStepper.nodal_profile``).

Independent references: the closed-form static cantilever under a tip load F,
w(x) = F x^2 (3 L - x) / (6 E I) (which the Hermite cubics represent exactly), and the quasi-static shape
w(x, t) = w_tip(t) x^2 (3 L - x) / (2 L^3) that a slow tip motion must approach (error ~ (omega / omega_1)^2,
omega_1 the first tip-constrained natural frequency).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from rtds_core.fe_beam import FiniteElementBeam, PrescribedTipBeamStepper
from rtds_core.parameters import BeamProperties

FloatArray = npt.NDArray[np.float64]

BEAM = BeamProperties()
EI = BEAM.flexural_rigidity_n_m2
LENGTH = BEAM.length_m
H = 1e-3


def cantilever_tip_load(x: FloatArray, force_n: float) -> FloatArray:
    return force_n * x**2 * (3.0 * LENGTH - x) / (6.0 * EI)


def static_shape(x: FloatArray) -> FloatArray:
    """Deflection per unit tip deflection of the statically loaded cantilever."""
    return x**2 * (3.0 * LENGTH - x) / (2.0 * LENGTH**3)


def smooth_ramp(t: float, duration: float, height: float) -> tuple[float, float, float]:
    """Quintic smoothstep 0 -> height over [0, duration] with its velocity and acceleration."""
    s = min(max(t / duration, 0.0), 1.0)
    value = height * (10 * s**3 - 15 * s**4 + 6 * s**5)
    velocity = height * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration if s < 1.0 else 0.0
    acceleration = height * (60 * s - 180 * s**2 + 120 * s**3) / duration**2 if s < 1.0 else 0.0
    return value, velocity, acceleration


@pytest.mark.parametrize("elements", [1, 4, 10, 25])
def test_static_tip_load_profile_equals_the_cantilever_formula(elements: int) -> None:
    beam = FiniteElementBeam.from_beam(BEAM, element_count=elements)
    stepper = PrescribedTipBeamStepper(beam, H, modal_damping_ratio=0.7)  # the transient dies out
    force = 5.0  # N at the tip
    tip = force * LENGTH**3 / (3.0 * EI)
    for k in range(1, 2501):
        reaction = stepper.step(*smooth_ramp(k * H, 0.5, tip))
    profile = stepper.nodal_profile()
    np.testing.assert_allclose(profile.positions_m, np.arange(1, elements + 1) * LENGTH / elements, rtol=1e-15)
    expected = cantilever_tip_load(profile.positions_m, force)
    error = float(np.max(np.abs(profile.deflection_m - expected)))
    print(f"{elements} elements: max |w - F x^2 (3L - x)/(6EI)| = {error:.3g} m of tip {tip:.4g} m")
    assert error <= 1e-9 * tip
    assert reaction == pytest.approx(force, rel=1e-9)
    assert np.max(np.abs(profile.velocity_m_per_s)) <= 1e-9 * tip
    assert profile.time_s == pytest.approx(2.5)
    # the nodal values are what the Hermite interpolation of the full state gives at the nodes
    np.testing.assert_allclose(profile.deflection_m, stepper.deflection_m(profile.positions_m), rtol=1e-14)


def test_tip_entry_is_the_prescribed_actuator_state_at_every_step() -> None:
    stepper = PrescribedTipBeamStepper(FiniteElementBeam.from_beam(BEAM, 10), H)
    at_rest = stepper.nodal_profile()
    assert at_rest.time_s == 0.0 and not np.any(at_rest.deflection_m) and not np.any(at_rest.velocity_m_per_s)
    rng = np.random.default_rng(4)
    for _ in range(300):
        x, v, a = (float(value) for value in rng.normal(scale=(1e-3, 1e-2, 1e-1)))
        stepper.step(x, v, a)
        profile = stepper.nodal_profile()
        assert profile.deflection_m.shape == profile.velocity_m_per_s.shape == (10,)
        assert profile.deflection_m[-1] == x and profile.velocity_m_per_s[-1] == v
        state = stepper.state  # and the other nodes are the state's deflection DOFs
        np.testing.assert_array_equal(profile.deflection_m, state.displacement[0::2])
        np.testing.assert_array_equal(profile.velocity_m_per_s, state.velocity[0::2])
    before = profile.deflection_m.copy()
    profile.deflection_m[:] = 0.0  # a copy: changing it does not touch the stepper
    np.testing.assert_array_equal(stepper.nodal_profile().deflection_m, before)
    assert not profile.positions_m.flags.writeable


def quasi_static_error(fraction: float, elements: int = 10) -> float:
    """max over nodes and 2 periods of |w - w_tip s(x)| / A for w_tip = A (1 - cos omega t), omega = fraction
    of the first tip-constrained frequency (undamped beam)."""
    beam = FiniteElementBeam.from_beam(BEAM, elements)
    omega = fraction * float(beam.constrained_natural_angular_frequencies_rad_per_s(1)[0])
    steps = round(2 * 2 * math.pi / omega / H)
    stepper = PrescribedTipBeamStepper(beam, H)
    amplitude = 1e-3
    shape = static_shape(beam.node_positions_m)
    worst = 0.0
    for k in range(1, steps + 1):
        phase = omega * k * H
        stepper.step(amplitude * (1 - math.cos(phase)), amplitude * omega * math.sin(phase),
                     amplitude * omega**2 * math.cos(phase))
        profile = stepper.nodal_profile()
        worst = max(worst, float(np.max(np.abs(profile.deflection_m - profile.deflection_m[-1] * shape))))
    return worst / amplitude


def test_slow_sinusoidal_tip_motion_approaches_the_static_deflection_shape() -> None:
    errors = {fraction: quasi_static_error(fraction) for fraction in (0.08, 0.04, 0.02)}
    print("quasi-static shape error / amplitude:", errors)
    assert errors[0.02] < 2e-3
    # second order in omega: halving the frequency divides the error by about 4
    for fast, slow in ((0.08, 0.04), (0.04, 0.02)):
        assert 2.5 < errors[fast] / errors[slow] < 6.0, errors
