"""Sample-by-sample components of the substructured loop: numerical MSD, transfer delay, beam.

The discrete-time loop (sample period h, sample k at t_k = k h) that the ROS node graph runs and that
``rtds_core.closed_loop.run_closed_loop`` is the reference of:

* numerical substructure (MSD): ``M x'' + C x' + K x = A sin(2 pi f t) - F(t)``, F the force the
  actuator applies on the beam (load cell), in N;
* transfer system: the beam tip follows the MSD displacement delayed by tau >= h (any real tau);
* physical substructure: the beam returns F.

Per sample: ``F_{k+1}`` comes from the beam driven by the delayed command at ``t_{k+1} - tau`` (needs
commands up to index k only, because tau >= h); the MSD then advances k -> k+1 with ``F_k`` and
``F_{k+1}`` and publishes ``command_{k+1} = (x, v, a)_{k+1}``. Before t = 0 everything is at rest.

One copy of every formula: the per-sample arithmetic lives in the small ``@njit`` kernels of this
module (``msd_advance``, ``delay_read``, ``ring_push``, ``single_mode_force``, ...). The Python
steppers call them (a numba function is callable from Python), and the compiled closed loop in
``closed_loop.py`` calls the very same functions on the steppers' precomputed coefficient arrays,
so the two paths execute identical machine arithmetic.

No ROS imports; the per-sample methods never log and allocate nothing beyond the returned tuple.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt
import scipy.linalg

from rtds_core.validation import checked_number

FloatArray = npt.NDArray[np.float64]
_Function = TypeVar("_Function", bound=Callable[..., Any])

#: Tolerance (in samples) below which a delay, or a delayed query time, counts as on the sample grid.
GRID_TOLERANCE_SAMPLES = 1e-9
#: Tolerance (in samples) below which a query time of ``DelayLine.delayed`` is taken as the sample time k h
#: (1e-6 samples: a 1 kHz loop's nanosecond time stamps are on the grid).
QUERY_TOLERANCE_SAMPLES = 1e-6


def typed_njit(function: _Function) -> _Function:
    """``numba.njit(cache=True)`` that keeps the Python signature for mypy."""
    return cast(_Function, numba.njit(cache=True)(function))


class Command(NamedTuple):
    """Interface command of one sample: time (s) and displacement (m), velocity (m/s), acceleration (m/s^2).

    In equation units (``loop_from_equation``) all four are nondimensional.
    """

    time_s: float
    displacement_m: float
    velocity_m_per_s: float
    acceleration_m_per_s2: float


class BeamStepper(Protocol):
    """The physical substructure as seen by the loop: prescribed tip motion in, tip force out.

    After ``reset()`` the beam is at rest and undeformed at t_0 = 0 with zero tip force (F_0 = 0).
    ``step`` is then called once per sample k = 1, 2, ..., in order, with the prescribed tip state at the
    END of the sample (t_k), and returns the force (N) the actuator applies on the beam at that instant.
    """

    def step(
        self, tip_displacement_m: float, tip_velocity_m_per_s: float, tip_acceleration_m_per_s2: float, /
    ) -> float: ...

    def reset(self) -> None: ...


class NumericalStepper(Protocol):
    """The numerical substructure as seen by the loop (MsdStepper, rtds_core.linear_stepper.LinearModelStepper):
    ``start(F_0)`` gives command_0, then ``advance(F_{k+1})`` command_{k+1} of the interface DOF, once per sample."""

    @property
    def index(self) -> int: ...

    @property
    def sample_period_s(self) -> float: ...

    def start(self, force_n: float) -> Command: ...

    def advance(self, next_force_n: float) -> Command: ...


# --- numerical substructure (MSD) ----------------------------------------------------------------

# Layout of MsdStepper.coefficients, shape (MSD_COEFFICIENT_COUNT,):
#   [0:4]   Phi = expm(A h) row-major (x_x, x_v, v_x, v_v)          state transition
#   [4:6]   response (x, v) to cos(omega t_k)                        sinusoid, exact
#   [6:8]   response (x, v) to sin(omega t_k)
#   [8:10]  response (x, v) to F_k                                   first-order hold, exact integral
#   [10:12] response (x, v) to F_{k+1}
#   [12:16] M, C, K, A                                               acceleration of the published command
#   [16:18] omega = 2 pi f (rad/s), h (s)
MSD_COEFFICIENT_COUNT = 18


@typed_njit
def forcing_phase(angular_frequency: float, sample_period: float, index: int) -> tuple[float, float]:
    """(sin, cos) of omega t_index with t_index = index * h (no phase accumulation, no drift)."""
    phase = angular_frequency * (index * sample_period)
    return math.sin(phase), math.cos(phase)


@typed_njit
def msd_acceleration(coefficients: FloatArray, sin_phase: float, x: float, v: float, force: float) -> float:
    """a = (A sin(omega t) - F - C v - K x) / M, m/s^2."""
    c = coefficients
    acceleration: float = (c[15] * sin_phase - force - c[13] * v - c[14] * x) / c[12]
    return acceleration


@typed_njit
def msd_advance(
    coefficients: FloatArray,
    next_index: int,
    x: float,
    v: float,
    sin_phase: float,
    cos_phase: float,
    force: float,
    next_force: float,
) -> tuple[float, float, float, float, float]:
    """One exact MSD sample k -> k+1 = ``next_index`` under a first-order-hold interface force.

    Inputs: state (x m, v m/s) at t_k, sin/cos(omega t_k), forces F_k and F_{k+1} (N).
    Returns (x, v, a, sin(omega t_{k+1}), cos(omega t_{k+1})) at t_{k+1}.
    """
    c = coefficients
    x1 = c[0] * x + c[1] * v + c[4] * cos_phase + c[6] * sin_phase + c[8] * force + c[10] * next_force
    v1 = c[2] * x + c[3] * v + c[5] * cos_phase + c[7] * sin_phase + c[9] * force + c[11] * next_force
    sin1, cos1 = forcing_phase(c[16], c[17], next_index)
    return x1, v1, msd_acceleration(c, sin1, x1, v1, next_force), sin1, cos1


def msd_coefficients(
    mass: float, damping: float, stiffness: float, amplitude: float, angular_frequency: float, sample_period: float
) -> FloatArray:
    """Exact one-sample discretisation of M x'' + C x' + K x = A sin(omega t) - F(t), F linear in the sample.

    One 6x6 matrix exponential of the augmented autonomous system (state x, v; sinusoid generator
    c = cos(omega t), s = sin(omega t); force value u0 and increment u1 = F_{k+1} - F_k with u0' = u1 / h)
    yields the transition matrix, the exact sinusoid response and the exact integral of the
    force ramp. Returns the array described by the layout above, shape (18,).
    """
    h = sample_period
    generator = np.zeros((6, 6))
    generator[0, 1] = 1.0
    generator[1, 0] = -stiffness / mass
    generator[1, 1] = -damping / mass
    generator[1, 3] = amplitude / mass
    generator[1, 4] = -1.0 / mass
    generator[2, 3] = -angular_frequency
    generator[3, 2] = angular_frequency
    generator[4, 5] = 1.0 / h
    propagator = scipy.linalg.expm(generator * h)
    out = np.empty(MSD_COEFFICIENT_COUNT)
    out[0:4] = propagator[0:2, 0:2].ravel()
    out[4:6] = propagator[0:2, 2]
    out[6:8] = propagator[0:2, 3]
    out[8:10] = propagator[0:2, 4] - propagator[0:2, 5]
    out[10:12] = propagator[0:2, 5]
    out[12:16] = (mass, damping, stiffness, amplitude)
    out[16:18] = (angular_frequency, h)
    out.setflags(write=False)
    return out


class MsdStepper:
    """The numerical substructure M x'' + C x' + K x = A sin(2 pi f t) - F(t), advanced one sample at a time.

    Discretisation: EXACT for the linear ODE over one sample (matrix exponential of the homogeneous
    part, exact response to the sinusoid, exact integral of the force's first-order hold); the only
    approximation is the linear interpolation of F between F_k and F_{k+1}: local error O(h^3),
    global error O(h^2) for a smooth F, and no error at all for an F that is linear in time.

    Units: mass kg, damping N s/m, stiffness N/m, amplitude N, frequency Hz, sample period s.
    """

    def __init__(
        self,
        mass_kg: float,
        damping_n_s_per_m: float,
        stiffness_n_per_m: float,
        forcing_amplitude_n: float,
        forcing_frequency_hz: float,
        sample_period_s: float,
    ) -> None:
        self.mass_kg = checked_number("mass_kg", mass_kg, positive=True)
        self.damping_n_s_per_m = checked_number("damping_n_s_per_m", damping_n_s_per_m, non_negative=True)
        self.stiffness_n_per_m = checked_number("stiffness_n_per_m", stiffness_n_per_m, positive=True)
        self.forcing_amplitude_n = checked_number("forcing_amplitude_n", forcing_amplitude_n)
        self.forcing_frequency_hz = checked_number("forcing_frequency_hz", forcing_frequency_hz, non_negative=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        self.angular_frequency_rad_per_s = 2.0 * math.pi * self.forcing_frequency_hz
        #: Precomputed one-sample coefficients, shape (18,), read-only (layout in the module source).
        self.coefficients: FloatArray = msd_coefficients(
            self.mass_kg,
            self.damping_n_s_per_m,
            self.stiffness_n_per_m,
            self.forcing_amplitude_n,
            self.angular_frequency_rad_per_s,
            self.sample_period_s,
        )
        self._index = 0
        self._x = 0.0
        self._v = 0.0
        self._sin = 0.0
        self._cos = 1.0
        self._force = 0.0
        self._started = False
        # Compile (or load from cache) now rather than at the first real-time sample.
        msd_advance(self.coefficients, 1, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)

    @property
    def index(self) -> int:
        """Index k of the last published command."""
        return self._index

    def start(self, force_n: float, displacement_m: float = 0.0, velocity_m_per_s: float = 0.0) -> Command:
        """Sample k = 0 (t = 0) with interface force F_0 (N); rest state unless x_0, v_0 are given."""
        self._index = 0
        self._x = float(displacement_m)
        self._v = float(velocity_m_per_s)
        self._sin, self._cos = forcing_phase(self.angular_frequency_rad_per_s, self.sample_period_s, 0)
        self._force = float(force_n)
        self._started = True
        acceleration = msd_acceleration(self.coefficients, self._sin, self._x, self._v, self._force)
        return Command(0.0, self._x, self._v, acceleration)

    def export_state(self, out: FloatArray) -> None:
        """Write the state after the last command into ``out``, shape (6,): index k, x_k (m), v_k (m/s),
        sin and cos of omega t_k, F_k (N) (``msd_advance``'s inputs; for a compiled caller that advances it)."""
        if not self._started:
            raise RuntimeError("MsdStepper.export_state called before start()")
        out[:] = (self._index, self._x, self._v, self._sin, self._cos, self._force)

    def import_state(self, state: FloatArray) -> None:
        """The inverse of ``export_state``: continue from that state (after the caller advanced it)."""
        if not self._started:
            raise RuntimeError("MsdStepper.import_state called before start()")
        self._index = int(state[0])
        self._x, self._v, self._sin, self._cos, self._force = (float(value) for value in state[1:6])

    def advance(self, next_force_n: float) -> Command:
        """Advance k -> k+1 with F_{k+1} = ``next_force_n`` (N); returns command_{k+1}."""
        if not self._started:
            raise RuntimeError("MsdStepper.advance called before start()")
        next_index = self._index + 1
        x, v, a, self._sin, self._cos = msd_advance(
            self.coefficients, next_index, self._x, self._v, self._sin, self._cos, self._force, next_force_n
        )
        self._index = next_index
        self._x = x
        self._v = v
        self._force = next_force_n
        return Command(next_index * self.sample_period_s, x, v, a)


# --- transfer system (delay line) ----------------------------------------------------------------


@typed_njit
def hermite_weights(theta: float, sample_period: float, out: FloatArray) -> None:
    """Quintic Hermite weights at fraction ``theta`` in [0, 1] of a sample of length h; fills ``out`` (3, 6).

    With samples (x0, v0, a0) at t_j and (x1, v1, a1) at t_j + h, the interpolant at t_j + theta h is

        y = x0 + H3 (x1 - x0) + h (H1 v0 + H4 v1) + h^2 (H2 a0 + H5 a1)     (H0 = 1 - H3 eliminated)

    with H1 = th - 6 th^3 + 8 th^4 - 3 th^5, H2 = (th^2 - 3 th^3 + 3 th^4 - th^5) / 2,
    H3 = 10 th^3 - 15 th^4 + 6 th^5, H4 = -4 th^3 + 7 th^4 - 3 th^5, H5 = (th^3 - 2 th^4 + th^5) / 2;
    velocity and acceleration are its first and second time derivatives. Row r of ``out`` gives
    displacement, velocity, acceleration as weights on (x0, v0, a0, x1 - x0, v1, a1).
    """
    t = theta
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    t5 = t4 * t
    h = sample_period
    h2 = h * h
    out[0, 0] = 1.0
    out[0, 1] = h * (t - 6.0 * t3 + 8.0 * t4 - 3.0 * t5)
    out[0, 2] = h2 * 0.5 * (t2 - 3.0 * t3 + 3.0 * t4 - t5)
    out[0, 3] = 10.0 * t3 - 15.0 * t4 + 6.0 * t5
    out[0, 4] = h * (-4.0 * t3 + 7.0 * t4 - 3.0 * t5)
    out[0, 5] = h2 * 0.5 * (t3 - 2.0 * t4 + t5)
    out[1, 0] = 0.0
    out[1, 1] = 1.0 - 18.0 * t2 + 32.0 * t3 - 15.0 * t4
    out[1, 2] = h * 0.5 * (2.0 * t - 9.0 * t2 + 12.0 * t3 - 5.0 * t4)
    out[1, 3] = (30.0 * t2 - 60.0 * t3 + 30.0 * t4) / h
    out[1, 4] = -12.0 * t2 + 28.0 * t3 - 15.0 * t4
    out[1, 5] = h * 0.5 * (3.0 * t2 - 8.0 * t3 + 5.0 * t4)
    out[2, 0] = 0.0
    out[2, 1] = (-36.0 * t + 96.0 * t2 - 60.0 * t3) / h
    out[2, 2] = 1.0 - 9.0 * t + 18.0 * t2 - 10.0 * t3
    out[2, 3] = (60.0 * t - 180.0 * t2 + 120.0 * t3) / h2
    out[2, 4] = (-24.0 * t + 84.0 * t2 - 60.0 * t3) / h
    out[2, 5] = 3.0 * t - 12.0 * t2 + 10.0 * t3


@typed_njit
def hermite_apply(
    weights: FloatArray, x0: float, v0: float, a0: float, x1: float, v1: float, a1: float
) -> tuple[float, float, float]:
    """Interpolated (displacement, velocity, acceleration) from ``hermite_weights`` and the two samples."""
    w = weights
    dx = x1 - x0
    x = x0 + w[0, 1] * v0 + w[0, 2] * a0 + w[0, 3] * dx + w[0, 4] * v1 + w[0, 5] * a1
    v = w[1, 1] * v0 + w[1, 2] * a0 + w[1, 3] * dx + w[1, 4] * v1 + w[1, 5] * a1
    a = w[2, 1] * v0 + w[2, 2] * a0 + w[2, 3] * dx + w[2, 4] * v1 + w[2, 5] * a1
    return x, v, a


@typed_njit
def delay_source_index(index: int, whole_samples: int, on_grid: bool) -> int:
    """Index j of the older bracketing sample for the delayed time t_index - tau (tau = whole [+ frac] h)."""
    return index - whole_samples if on_grid else index - whole_samples - 1


@typed_njit
def ring_push(ring: FloatArray, mask: int, index: int, x: float, v: float, a: float) -> None:
    """Store sample ``index`` in the ring buffer ``ring`` (capacity = mask + 1, a power of two; shape (capacity, 3))."""
    row = index & mask
    ring[row, 0] = x
    ring[row, 1] = v
    ring[row, 2] = a


@typed_njit
def delay_read(
    ring: FloatArray, mask: int, source_index: int, on_grid: bool, weights: FloatArray
) -> tuple[float, float, float]:
    """Delayed (x, v, a) between samples j = ``source_index`` and j + 1 (only j when on the grid).

    Rest (zeros) when j < 0, i.e. when the delayed time is before t = 0. Bounds are the caller's job.
    """
    if source_index < 0:
        return 0.0, 0.0, 0.0
    r0 = source_index & mask
    if on_grid:
        return ring[r0, 0], ring[r0, 1], ring[r0, 2]
    r1 = (source_index + 1) & mask
    return hermite_apply(weights, ring[r0, 0], ring[r0, 1], ring[r0, 2], ring[r1, 0], ring[r1, 1], ring[r1, 2])


class DelayLine:
    """The transfer system: commands pushed once per sample, read back delayed by ``delay_s``.

    ``delayed(t)`` returns the command at t - delay by quintic Hermite interpolation between the two
    bracketing samples t_j <= t - delay <= t_j + h, using displacement, velocity and acceleration at
    both ends (exact for polynomials of degree <= 5, error O(h^6) for smooth signals); the returned
    velocity and acceleration are the interpolant's derivatives. On-grid delayed times (integer
    delays in samples, within ``GRID_TOLERANCE_SAMPLES``) return the stored sample bit for bit.
    Before t = 0 the history is at rest (zeros).

    Storage is a ring buffer of ``capacity`` samples (power of two >= whole delay samples + 2 +
    ``extra_history_samples``). Asking for a time whose bracketing samples are not yet pushed (which is
    what a delay shorter than one sample period means) or were already overwritten raises LookupError.
    """

    def __init__(self, delay_s: float, sample_period_s: float, extra_history_samples: int = 0) -> None:
        self.delay_s = checked_number("delay_s", delay_s, non_negative=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        if extra_history_samples < 0:
            raise ValueError(f"extra_history_samples must be >= 0, got {extra_history_samples}")
        samples = self.delay_s / self.sample_period_s
        whole = math.floor(samples)
        fraction = samples - whole
        if fraction > 1.0 - GRID_TOLERANCE_SAMPLES:
            whole, fraction = whole + 1, 0.0
        self.on_grid: bool = fraction < GRID_TOLERANCE_SAMPLES
        #: Delay in samples, tau / h.
        self.delay_samples: float = samples
        #: floor(tau / h) (after snapping to the grid).
        self.whole_samples: int = int(whole)
        #: Position of t_k - tau inside its sample interval: (1 - fraction), or 0 on the grid.
        self.theta: float = 0.0 if self.on_grid else 1.0 - fraction
        #: Hermite weights at ``theta``, shape (3, 6), see ``hermite_weights``.
        self.weights: FloatArray = np.zeros((3, 6))
        hermite_weights(self.theta, self.sample_period_s, self.weights)
        self.weights.setflags(write=False)
        needed = self.whole_samples + 2 + int(extra_history_samples)
        self.capacity: int = 1 << max(needed - 1, 1).bit_length()
        self.mask: int = self.capacity - 1
        self._ring: FloatArray = np.zeros((self.capacity, 3))
        self._scratch: FloatArray = np.zeros((3, 6))
        self._count = 0
        delay_read(self._ring, self.mask, 0, self.on_grid, self.weights)  # compile / load from cache now

    @property
    def count(self) -> int:
        """Number of commands pushed since construction or ``reset``."""
        return self._count

    @property
    def buffer(self) -> FloatArray:
        """The ring buffer itself, shape (capacity, 3): row j & mask holds sample j (x, v, a). For a compiled
        caller that pushes with ``ring_push`` and reads with ``delay_read``; it then sets ``count``."""
        return self._ring

    def set_count(self, count: int) -> None:
        """After a compiled caller pushed samples up to ``count - 1`` into ``buffer`` itself."""
        self._count = int(count)

    def reset(self) -> None:
        """Forget all samples (back to the at-rest history)."""
        self._ring[:] = 0.0
        self._count = 0

    def push(self, command: Command) -> None:
        """Append the command of sample k = ``count``; its time must be k h (checked to 1e-6 h)."""
        index = self._count
        if abs(command.time_s - index * self.sample_period_s) > 1e-6 * self.sample_period_s:
            raise ValueError(
                f"DelayLine.push: expected the command of sample {index} (t = {index * self.sample_period_s:g} s), "
                f"got t = {command.time_s:g} s"
            )
        self.push_values(command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2)

    def push_values(self, displacement: float, velocity: float, acceleration: float) -> None:
        """``push`` of the command of sample ``count`` as plain numbers (the caller keeps the samples in order)."""
        index = self._count
        ring_push(self._ring, self.mask, index, displacement, velocity, acceleration)
        self._count = index + 1

    def _check_available(self, first: int, last: int, time_s: float) -> None:
        if last >= self._count:
            raise LookupError(
                f"DelayLine: command at t = {time_s:g} s - {self.delay_s:g} s needs sample {last}, but only "
                f"{self._count} samples were pushed (in the loop: the delay must be at least one sample period, "
                f"{self.sample_period_s:g} s)"
            )
        if first < self._count - self.capacity:
            raise LookupError(
                f"DelayLine: sample {first} needed at t = {time_s:g} s was already discarded "
                f"(ring buffer of {self.capacity} samples; raise extra_history_samples)"
            )

    def delayed_at(self, index: int) -> Command:
        """Delayed command for the sample time t_index = index h, i.e. the command at t_index - tau."""
        source = delay_source_index(index, self.whole_samples, self.on_grid)
        time_s = index * self.sample_period_s
        if source >= 0:
            self._check_available(source, source if self.on_grid else source + 1, time_s)
        x, v, a = delay_read(self._ring, self.mask, source, self.on_grid, self.weights)
        return Command(time_s, x, v, a)

    def delayed(self, time_s: float) -> Command:
        """Command at ``time_s - delay_s`` (s); rest before t = 0.

        Query times within ``QUERY_TOLERANCE_SAMPLES`` of a sample time k h are ``delayed_at(k)`` bit for bit
        (what the loop uses); other times interpolate with weights computed for that time (no allocation).
        """
        position = time_s / self.sample_period_s
        nearest = round(position)
        if abs(position - nearest) < QUERY_TOLERANCE_SAMPLES:
            return self.delayed_at(int(nearest))
        return self._read((time_s - self.delay_s) / self.sample_period_s, time_s)

    def delayed_by(self, index: int, delay_s: float) -> Command:
        """Command at t_index - ``delay_s`` for a delay that changes from sample to sample (jitter, a trace);
        ``delay_s`` must be >= one sample period for the command to have been pushed."""
        return self._read(index - delay_s / self.sample_period_s, index * self.sample_period_s)

    def _read(self, delayed_position: float, time_s: float) -> Command:
        """The command at sample position ``delayed_position`` (fractional; rest before 0), stamped ``time_s``."""
        if delayed_position < 0.0:
            return Command(time_s, 0.0, 0.0, 0.0)
        source = math.floor(delayed_position)
        theta = delayed_position - source
        if theta > 1.0 - GRID_TOLERANCE_SAMPLES:
            source, theta = source + 1, 0.0
        on_grid = theta < GRID_TOLERANCE_SAMPLES
        self._check_available(source, source if on_grid else source + 1, time_s)
        hermite_weights(theta, self.sample_period_s, self._scratch)
        x, v, a = delay_read(self._ring, self.mask, source, on_grid, self._scratch)
        return Command(time_s, x, v, a)


# --- physical substructure: single-mode beam ------------------------------------------------------


@typed_njit
def single_mode_force(tip_mass: float, tip_damping: float, tip_stiffness: float, x: float, v: float, a: float) -> float:
    """Tip force of the single-mode beam for a prescribed tip motion: m a + c v + k x (N)."""
    return tip_mass * a + tip_damping * v + tip_stiffness * x


class SingleModeBeamStepper:
    """First-mode beam as a tip-equivalent mass-spring(-damper): F = m a + c v + k x (+ k3 x^3, optional).

    With the delayed MSD displacement as tip motion this makes the loop exactly eq. (2.6). Stateless
    (``reset`` does nothing) but implements ``BeamStepper``. Units: kg, N/m, N s/m.
    """

    def __init__(self, tip_mass_kg: float, tip_stiffness_n_per_m: float, tip_damping_n_s_per_m: float = 0.0,
                 tip_cubic_stiffness_n_per_m3: float = 0.0) -> None:
        self.tip_mass_kg = checked_number("tip_mass_kg", tip_mass_kg, non_negative=True)
        self.tip_stiffness_n_per_m = checked_number("tip_stiffness_n_per_m", tip_stiffness_n_per_m)
        self.tip_damping_n_s_per_m = checked_number("tip_damping_n_s_per_m", tip_damping_n_s_per_m, non_negative=True)
        #: optional hardening (> 0) or softening (< 0) cubic tip spring k3 x^3 (N/m^3): a rig-side nonlinearity
        self.tip_cubic_stiffness_n_per_m3 = checked_number("tip_cubic_stiffness_n_per_m3", tip_cubic_stiffness_n_per_m3)
        single_mode_force(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # compile / load from cache now

    def step(self, tip_displacement_m: float, tip_velocity_m_per_s: float, tip_acceleration_m_per_s2: float) -> float:
        """Tip force (N) for the tip state at the end of the sample."""
        if self.tip_cubic_stiffness_n_per_m3:
            return single_mode_force(self.tip_mass_kg, self.tip_damping_n_s_per_m, self.tip_stiffness_n_per_m,
                                     tip_displacement_m, tip_velocity_m_per_s, tip_acceleration_m_per_s2) \
                + self.tip_cubic_stiffness_n_per_m3 * tip_displacement_m**3
        return single_mode_force(
            self.tip_mass_kg,
            self.tip_damping_n_s_per_m,
            self.tip_stiffness_n_per_m,
            tip_displacement_m,
            tip_velocity_m_per_s,
            tip_acceleration_m_per_s2,
        )

    def reset(self) -> None:
        """Nothing to reset (the single-mode beam force is an algebraic function of the tip motion)."""
