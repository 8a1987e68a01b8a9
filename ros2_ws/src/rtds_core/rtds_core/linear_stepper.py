"""The n-DOF numerical substructure (rtds_core.linear_model) advanced one sample at a time, exactly.

``M x'' + C x' + K x = A l sin(omega t) - b F(t)`` under the same force hold as the MSD stepper
(rtds_core.steppers.MsdStepper): F linear between F_k and F_{k+1}. One matrix exponential of the augmented
autonomous system (state x, v; sinusoid generator c = cos(omega t), s = sin(omega t); force value u0 and
increment u1 with u0' = u1 / h), in the MSD's layout, gives the transition matrix, the exact sinusoid response and
the exact integral of the force ramp: the only approximation is the hold. For n = 1 the generator is the MSD's,
entry for entry.

The command the loop publishes is the interface DOF's (x_i, v_i, a_i); ``displacements_m`` etc. hold every DOF.
The per-sample arithmetic is one ``@njit`` kernel (``linear_advance``) on the precomputed arrays.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import numpy.typing as npt
import scipy.linalg

from rtds_core.linear_model import LinearModel
from rtds_core.steppers import Command, forcing_phase, typed_njit
from rtds_core.validation import checked_number

FloatArray = npt.NDArray[np.float64]


@typed_njit
def linear_acceleration(inverse_mass: FloatArray, stiffness: FloatArray, damping: FloatArray, load: FloatArray,
                        interface: int, state: FloatArray, sin_phase: float, force: float,
                        out: FloatArray) -> None:
    """``out`` (n,) = M^-1 (A l sin(omega t) - b F - C v - K x) for the state (x, v) = ``state`` (2n,);
    ``load`` is A l (N). For n = 1 the division by m itself (``inverse_mass`` holds 1 / m then)."""
    mass_11 = 1.0 / inverse_mass[0, 0]
    n = load.size
    residual = np.empty(n)
    for j in range(n):
        r = load[j] * sin_phase
        if j == interface:
            r -= force
        for m in range(n):
            r -= damping[j, m] * state[n + m]
        for m in range(n):
            r -= stiffness[j, m] * state[m]
        residual[j] = r
    if n == 1:  # the MSD's arithmetic (steppers.msd_acceleration), bit for bit
        out[0] = residual[0] / mass_11
        return
    for j in range(n):
        a = inverse_mass[j, 0] * residual[0]
        for m in range(1, n):
            a += inverse_mass[j, m] * residual[m]
        out[j] = a


@typed_njit
def linear_advance(transition: FloatArray, inputs: FloatArray, inverse_mass: FloatArray, stiffness: FloatArray,
                   damping: FloatArray, load: FloatArray, interface: int, angular_frequency: float,
                   sample_period: float, next_index: int, state: FloatArray, acceleration: FloatArray,
                   sin_phase: float, cos_phase: float, force: float,
                   next_force: float) -> tuple[float, float, float, float, float]:
    """One exact sample k -> k+1 = ``next_index``: ``state`` (2n,) = (x, v) at t_k is overwritten with t_{k+1}'s,
    ``acceleration`` (n,) with a_{k+1}. ``inputs`` (2n, 4): the responses to cos, sin(omega t_k), F_k, F_{k+1}.
    Returns the interface DOF's (x, v, a) and sin, cos(omega t_{k+1})."""
    size = state.size
    previous = state.copy()
    for row in range(size):  # the MSD kernel's order of the sums (n = 1: steppers.msd_advance, bit for bit)
        value = transition[row, 0] * previous[0]
        for column in range(1, size):
            value += transition[row, column] * previous[column]
        value += inputs[row, 0] * cos_phase
        value += inputs[row, 1] * sin_phase
        value += inputs[row, 2] * force
        value += inputs[row, 3] * next_force
        state[row] = value
    sin1, cos1 = forcing_phase(angular_frequency, sample_period, next_index)
    linear_acceleration(inverse_mass, stiffness, damping, load, interface, state, sin1, next_force, acceleration)
    n = load.size
    return state[interface], state[n + interface], acceleration[interface], sin1, cos1


def linear_coefficients(model: LinearModel, amplitude_n: float, angular_frequency_rad_per_s: float,
                        sample_period_s: float) -> tuple[FloatArray, FloatArray]:
    """(transition (2n, 2n), inputs (2n, 4)) of the exact one-sample discretisation (module doc)."""
    n, h = model.size, sample_period_s
    mass = model.mass_matrix_kg
    size = 2 * n + 4
    c, s, u0, u1 = 2 * n, 2 * n + 1, 2 * n + 2, 2 * n + 3
    generator = np.zeros((size, size))
    generator[:n, n:2 * n] = np.eye(n)
    # M^-1 by solves (n = 1: k / m, c / m, A / m, 1 / m as the MSD's generator has them)
    generator[n:2 * n, :n] = -np.linalg.solve(mass, model.stiffness_matrix_n_per_m)
    generator[n:2 * n, n:2 * n] = -np.linalg.solve(mass, model.damping_matrix_n_s_per_m)
    generator[n:2 * n, s] = np.linalg.solve(mass, amplitude_n * model.load_vector)
    generator[n:2 * n, u0] = -np.linalg.solve(mass, model.interface_vector)
    generator[c, s] = -angular_frequency_rad_per_s
    generator[s, c] = angular_frequency_rad_per_s
    generator[u0, u1] = 1.0 / h
    propagator = scipy.linalg.expm(generator * h)
    transition = np.ascontiguousarray(propagator[:2 * n, :2 * n])
    inputs = np.empty((2 * n, 4))
    inputs[:, 0] = propagator[:2 * n, c]
    inputs[:, 1] = propagator[:2 * n, s]
    inputs[:, 2] = propagator[:2 * n, u0] - propagator[:2 * n, u1]
    inputs[:, 3] = propagator[:2 * n, u1]
    for array in (transition, inputs):
        array.setflags(write=False)
    return transition, inputs


class LinearModelStepper:
    """The numerical substructure of ``model`` under A sin(2 pi f t) l, advanced one sample at a time (module doc).

    The interface of ``rtds_core.steppers.MsdStepper`` (``start``, ``advance``, ``index``, ``sample_period_s``):
    the reference loop runs either. Units: N, Hz, s; the commands are the interface DOF's (m, m/s, m/s^2).
    """

    def __init__(self, model: LinearModel, forcing_amplitude_n: float, forcing_frequency_hz: float,
                 sample_period_s: float) -> None:
        self.model = model
        self.forcing_amplitude_n = checked_number("forcing_amplitude_n", forcing_amplitude_n)
        self.forcing_frequency_hz = checked_number("forcing_frequency_hz", forcing_frequency_hz, non_negative=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        self.angular_frequency_rad_per_s = 2.0 * math.pi * self.forcing_frequency_hz
        self.transition, self.inputs = linear_coefficients(model, self.forcing_amplitude_n,
                                                           self.angular_frequency_rad_per_s, self.sample_period_s)
        self._inverse_mass: FloatArray = np.asarray(np.linalg.inv(model.mass_matrix_kg), dtype=np.float64)
        self._load: FloatArray = np.asarray(self.forcing_amplitude_n * model.load_vector, dtype=np.float64)
        n = model.size
        self._state = np.zeros(2 * n)
        self._acceleration = np.zeros(n)
        self._index = 0
        self._sin, self._cos, self._force = 0.0, 1.0, 0.0
        self._started = False
        self._advance(1, 0.0)  # compile (or load from cache) now, not at the first real-time sample
        self._state[:] = 0.0

    def __deepcopy__(self, memo: dict[int, object]) -> LinearModelStepper:
        """A copy with its own state that shares the read-only coefficient arrays and the model: it calls the kernels
        with the same array types, so a warm-up on a copy loads what the original runs (a deep copy's writable
        arrays are another numba signature: a compile of its own, seconds on a cold cache)."""
        clone = copy.copy(self)
        clone._state = self._state.copy()
        clone._acceleration = self._acceleration.copy()
        return clone

    @property
    def index(self) -> int:
        """Index k of the last published command."""
        return self._index

    @property
    def displacements_m(self) -> FloatArray:
        """x_k of every DOF (m), shape (n,) (a copy)."""
        return self._state[:self.model.size].copy()

    @property
    def velocities_m_per_s(self) -> FloatArray:
        """v_k of every DOF (m/s), shape (n,) (a copy)."""
        return self._state[self.model.size:].copy()

    @property
    def accelerations_m_per_s2(self) -> FloatArray:
        """a_k of every DOF (m/s^2), shape (n,) (a copy)."""
        return self._acceleration.copy()

    def start(self, force_n: float, displacements_m: FloatArray | None = None,
              velocities_m_per_s: FloatArray | None = None) -> Command:
        """Sample k = 0 (t = 0) with interface force F_0 (N); rest unless the DOFs' x_0, v_0 (n,) are given."""
        n = self.model.size
        self._index = 0
        self._state[:n] = 0.0 if displacements_m is None else np.asarray(displacements_m, dtype=np.float64)
        self._state[n:] = 0.0 if velocities_m_per_s is None else np.asarray(velocities_m_per_s, dtype=np.float64)
        self._sin, self._cos = forcing_phase(self.angular_frequency_rad_per_s, self.sample_period_s, 0)
        self._force = float(force_n)
        self._started = True
        linear_acceleration(self._inverse_mass, self.model.stiffness_matrix_n_per_m,
                            self.model.damping_matrix_n_s_per_m, self._load, self.model.interface_dof,
                            self._state, self._sin, self._force, self._acceleration)
        i = self.model.interface_dof
        return Command(0.0, float(self._state[i]), float(self._state[n + i]), float(self._acceleration[i]))

    def _advance(self, next_index: int, next_force: float) -> tuple[float, float, float]:
        x, v, a, self._sin, self._cos = linear_advance(
            self.transition, self.inputs, self._inverse_mass, self.model.stiffness_matrix_n_per_m,
            self.model.damping_matrix_n_s_per_m, self._load, self.model.interface_dof,
            self.angular_frequency_rad_per_s, self.sample_period_s, next_index, self._state, self._acceleration,
            self._sin, self._cos, self._force, next_force)
        return x, v, a

    def advance(self, next_force_n: float) -> Command:
        """Advance k -> k+1 with F_{k+1} = ``next_force_n`` (N); returns the interface DOF's command_{k+1}."""
        if not self._started:
            raise RuntimeError("LinearModelStepper.advance called before start()")
        next_index = self._index + 1
        x, v, a = self._advance(next_index, float(next_force_n))
        self._index = next_index
        self._force = float(next_force_n)
        return Command(next_index * self.sample_period_s, x, v, a)
