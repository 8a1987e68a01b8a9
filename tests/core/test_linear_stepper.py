"""rtds_core.linear_stepper: the n-DOF numerical substructure's exact one-sample discretisation.

Proofs: n = 1 is the MSD stepper bit for bit; for a force that is linear in time (the hold is then exact) every
DOF equals an independent high-accuracy integration of the ODE; the reference loop runs it in place of the MSD.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rtds_core.closed_loop import run_closed_loop
from rtds_core.linear_model import LinearModel, shear_frame
from rtds_core.linear_stepper import LinearModelStepper, linear_acceleration, linear_advance
from rtds_core.steppers import DelayLine, MsdStepper, SingleModeBeamStepper

pytestmark = pytest.mark.unit

H_S = 1e-3


def _three_storey() -> LinearModel:
    """The three-storey shear frame with a load that differs per floor."""
    frame = shear_frame(3)
    return LinearModel(frame.mass_matrix_kg, frame.damping_matrix_n_s_per_m, frame.stiffness_matrix_n_per_m, 2,
                       np.array([1.0, 0.5, 0.25]))


def test_one_dof_is_the_msd_stepper_bit_for_bit() -> None:
    linear = LinearModelStepper(LinearModel.mass_spring_damper(5.0, 1.0, 3500.0), 6.0, 2.0, H_S)
    msd = MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, H_S)
    assert linear.start(0.25) == msd.start(0.25)
    forces = np.random.default_rng(7).normal(size=3000)
    for force in forces:
        assert linear.advance(float(force)) == msd.advance(float(force))


def test_every_dof_is_exact_for_a_force_linear_in_time() -> None:
    model = _three_storey()
    amplitude_n, frequency_hz = 3.0, 2.5
    slope_n_per_s, offset_n = 4.0, -0.5
    stepper = LinearModelStepper(model, amplitude_n, frequency_hz, H_S)
    samples = 400
    stepper.start(offset_n)
    for k in range(1, samples + 1):
        command = stepper.advance(offset_n + slope_n_per_s * k * H_S)
    n, b = model.size, model.interface_vector
    mass_inverse = np.linalg.inv(model.mass_matrix_kg)
    omega = 2 * math.pi * frequency_hz

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        x, v = y[:n], y[n:]
        force = amplitude_n * model.load_vector * math.sin(omega * t) - b * (offset_n + slope_n_per_s * t)
        return np.concatenate([v, mass_inverse @ (force - model.damping_matrix_n_s_per_m @ v
                                                   - model.stiffness_matrix_n_per_m @ x)])

    exact = solve_ivp(rhs, (0.0, samples * H_S), np.zeros(2 * n), method="DOP853", rtol=1e-13, atol=1e-16).y[:, -1]
    scale = np.max(np.abs(exact))
    np.testing.assert_allclose(stepper.displacements_m, exact[:n], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(stepper.velocities_m_per_s, exact[n:], rtol=0, atol=1e-10 * np.max(np.abs(exact[n:])))
    acceleration = rhs(samples * H_S, exact)[n:]
    np.testing.assert_allclose(stepper.accelerations_m_per_s2, acceleration, rtol=0,
                               atol=1e-9 * np.max(np.abs(acceleration)))
    i = model.interface_dof
    assert command.displacement_m == stepper.displacements_m[i]
    assert command.acceleration_m_per_s2 == stepper.accelerations_m_per_s2[i]


def test_the_reference_loop_runs_it_and_one_dof_equals_the_msd_loop() -> None:
    def loop(numerical: LinearModelStepper | MsdStepper) -> np.ndarray:
        trajectory = run_closed_loop(numerical, DelayLine(0.017, H_S), SingleModeBeamStepper(0.49, 338.0), 2000)
        return np.stack([trajectory.displacement_m, trajectory.force_n])

    linear = loop(LinearModelStepper(LinearModel.mass_spring_damper(5.0, 1.0, 3500.0), 6.0, 2.0, H_S))
    np.testing.assert_array_equal(linear, loop(MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, H_S)))
    storey = loop(LinearModelStepper(_three_storey(), 6.0, 2.0, H_S))
    assert np.all(np.isfinite(storey)) and np.max(np.abs(storey[0])) > 0.0


def test_advance_before_start_is_refused() -> None:
    stepper = LinearModelStepper(_three_storey(), 1.0, 1.0, H_S)
    with pytest.raises(RuntimeError, match="before start"):
        stepper.advance(0.0)


def test_a_copy_runs_the_originals_kernel_signature_and_keeps_its_own_state() -> None:
    """msd_node warms up on a deep copy before its deadline loop: the copy must call the kernels with the same array
    types (a new numba signature is a compile of its own, seconds on a cold cache, that made the loop start late)."""
    stepper = LinearModelStepper(_three_storey(), 1.0, 2.0, H_S)
    stepper.start(0.0)
    stepper.advance(0.5)
    signatures = (len(linear_advance.signatures), len(linear_acceleration.signatures))
    clone = copy.deepcopy(stepper)
    clone.start(0.0)
    clone.advance(1.0)
    assert (len(linear_advance.signatures), len(linear_acceleration.signatures)) == signatures
    before = stepper.displacements_m
    clone.advance(2.0)
    np.testing.assert_array_equal(stepper.displacements_m, before)  # its own state
    assert stepper.index == 1 and clone.index == 2
