"""Safety of the transfer system: limits, the instability guard, the latched emergency stop, the safe ramp.

Units: those of the run (SI: m, m/s, N, s; ``units: equation``: the equation's own units, force in units
of M omega_0^2 times length, i.e. mu* x'' + v x).

* ``reference_motion(params)``: the steady motion the preset should produce, which the default limits
  scale: the interface displacement amplitude of the exact linear forced response (the larger of the
  delay-free one and the one at the preset's delay), the reference angular frequency (the fastest of the
  forcing, the MSD's sqrt(K/M) and the beam's sqrt(k_tip/m_tip)) and the beam's tip mass and stiffness.
  An n-DOF model (n > 1): the amplitude also holds a bound of the start's free oscillation (its low modes,
  excited by the start from rest, can swing far beyond the steady amplitude), and the MSD's frequency is the
  model's first natural one.
* ``SafetyLimits.derived(reference, ...)``: displacement limit = factor X_ref; velocity limit =
  displacement limit x omega_ref (a sinusoid at omega_ref reaching the one reaches the other); force limit
  = displacement limit x (k_tip + m_tip omega_ref^2) (the largest |m_tip x'' + k_tip x| of that sinusoid).
* ``EnvelopeGuard``: the peak |x| of each window of ``window_samples``; it trips when the peak grew by more
  than ``growth_ratio`` in each of ``growing_windows`` consecutive windows while above ``floor`` (a
  multiple of X_ref below the displacement limit): a growing oscillation is stopped before the stroke
  limit, a start-up transient (which grows towards X_ref, and beats below about 2 X_ref) is not.
* ``SafetyMonitor``: checks every command and measured force; the first crossing latches a ``Trip``
  that stays until ``reset()``, which is refused while the condition holds (``blocking_condition``).
  Each decision is one compiled kernel (``motion_crossing``, ``force_crossed``, ``window_completes``,
  ``window_accumulate``) on the monitor's own arrays (``limit_values``, ``last``, ``EnvelopeGuard.window``):
  the transfer node's compiled hop (rtds_common.compiled_hop) calls the same kernels on the same arrays, so
  there is one copy of each check and of its state.
* ``SafeRamp``: the quintic (minimum-jerk) motion from the actuator's state at the trip (position,
  velocity, acceleration) to rest at the safe position in ``duration``: continuous position, velocity
  and acceleration. From rest it moves |dx| with peak velocity 1.875 |dx| / T and peak acceleration
  5.77 |dx| / T^2; from a velocity v0 it overshoots by at most 0.198 |v0| T. The default T = 2 / omega_ref
  keeps a move of one displacement limit below the velocity limit (0.94 of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from rtds_core.characteristic import SingleModeLoop
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.parameters import (
    AnyParameters,
    ExperimentParameters,
    LinearExperiment,
    equation_form,
)
from rtds_core.response import exact_steady_response
from rtds_core.steppers import Command, typed_njit
from rtds_core.validation import ParameterError

#: kinds of trip (``Trip.kind``)
DISPLACEMENT, VELOCITY, FORCE, INSTABILITY, WATCHDOG, LATE, FAULT = (
    "displacement", "velocity", "force", "instability", "watchdog", "late samples", "fault")

FloatArray = npt.NDArray[np.float64]
#: indexes of ``SafetyMonitor.limit_values`` and ``SafetyMonitor.last`` (displacement, velocity, force)
DISPLACEMENT_INDEX, VELOCITY_INDEX, FORCE_INDEX = 0, 1, 2
#: indexes of ``EnvelopeGuard.window``: samples so far in the current window, their peak |x|
WINDOW_COUNT, WINDOW_PEAK = 0, 1
#: what ``motion_crossing`` returns
NO_CROSSING, DISPLACEMENT_CROSSED, VELOCITY_CROSSED = 0, 1, 2


@typed_njit
def motion_crossing(limit_values: FloatArray, displacement: float, velocity: float) -> int:
    """Which limit a motion crosses: DISPLACEMENT_CROSSED (checked first), VELOCITY_CROSSED or NO_CROSSING."""
    if abs(displacement) > limit_values[DISPLACEMENT_INDEX]:
        return DISPLACEMENT_CROSSED
    if abs(velocity) > limit_values[VELOCITY_INDEX]:
        return VELOCITY_CROSSED
    return NO_CROSSING


@typed_njit
def force_crossed(limit_values: FloatArray, force: float) -> bool:
    """Whether a measured force is beyond the force limit."""
    return bool(abs(force) > limit_values[FORCE_INDEX])


@typed_njit
def window_completes(window: FloatArray, window_samples: int) -> bool:
    """Whether the next sample is the last of the guard's current window (its growth is then evaluated)."""
    return bool(window[WINDOW_COUNT] + 1.0 >= window_samples)


@typed_njit
def window_accumulate(window: FloatArray, window_samples: int, magnitude: float) -> float:
    """Adds |x| to the guard's current window; the window's peak when this sample completed it (the window
    starts again), else -1."""
    if magnitude > window[WINDOW_PEAK]:
        window[WINDOW_PEAK] = magnitude
    window[WINDOW_COUNT] += 1.0
    if window[WINDOW_COUNT] < window_samples:
        return -1.0
    peak = window[WINDOW_PEAK]
    window[WINDOW_COUNT] = 0.0
    window[WINDOW_PEAK] = 0.0
    return float(peak)


@dataclass(frozen=True)
class ReferenceMotion:
    """What the default limits scale (units of the run)."""

    displacement_amplitude: float
    angular_frequency: float  # rad per time unit
    tip_mass: float  # beam tip-equivalent mass m_tip (kg, or M = 1 units)
    tip_stiffness: float  # k_tip (N/m, or M omega_0^2 = 1 units)

    @property
    def force_per_displacement(self) -> float:
        """The largest |m_tip x'' + k_tip x| / X of a sinusoid x = X sin(omega_ref t)."""
        return self.tip_stiffness + self.tip_mass * self.angular_frequency**2


def _linear_reference_motion(params: LinearExperiment) -> ReferenceMotion:
    """``reference_motion`` of an n-DOF model (module doc). n = 1: the MSD's, exactly (an n = 1 ``numerical.*``
    preset stops where the same ``msd.*`` preset would)."""
    model, beam = params.model, params.beam
    if model.size == 1:
        return reference_motion(ExperimentParameters(
            beam, float(model.mass_matrix_kg[0, 0]), float(model.damping_matrix_n_s_per_m[0, 0]),
            float(model.stiffness_matrix_n_per_m[0, 0]), params.forcing_amplitude_n * float(model.load_vector[0]),
            params.forcing_frequency_hz, params.delay_s))
    loop = LinearLoop.from_experiment(model, beam)
    i = model.interface_dof
    undelayed, delayed = (forced_response_m(loop, params.forcing_frequency_hz, delay, params.forcing_amplitude_n)
                          for delay in (0.0, params.delay_s))
    steady = max(abs(complex(undelayed[i])), abs(complex(delayed[i])))
    amplitude = steady + _start_transient_bound(params, undelayed)
    if not (math.isfinite(amplitude) and amplitude > 0.0):
        raise ParameterError("safety limits cannot be derived from a run without forcing (the steady amplitude is "
                             f"{amplitude:g}): set safety.displacement_limit, velocity_limit and force_limit")
    tip_mass, tip_stiffness = beam.tip_mass_kg, beam.tip_stiffness_n_per_m
    first_mode = float(model.natural_angular_frequencies_rad_per_s()[0])
    omega = max(2.0 * math.pi * params.forcing_frequency_hz, first_mode, math.sqrt(tip_stiffness / tip_mass))
    return ReferenceMotion(amplitude, omega, tip_mass, tip_stiffness)


def _start_transient_bound(params: LinearExperiment, steady: npt.NDArray[np.complex128]) -> float:
    """A bound of the interface's free oscillation after a start from rest under the forcing (m): the model with the
    beam's tip mass and stiffness on the interface (no delay), undamped, started with minus its steady state's
    (``steady``: the delay-free forced response of every DOF, m) displacement and velocity; mode j (M-orthonormal
    shape phi_j, angular frequency w_j) then moves the interface by at most |phi_ij| sqrt(eta_j(0)^2 +
    (eta_j'(0) / w_j)^2). A model with many modes below the forcing can swing far beyond its steady amplitude at
    the start."""
    model, beam = params.model, params.beam
    i = model.interface_dof
    mass = model.mass_matrix_kg.copy()
    stiffness = model.stiffness_matrix_n_per_m.copy()
    mass[i, i] += beam.tip_mass_kg
    stiffness[i, i] += beam.tip_stiffness_n_per_m
    omega = 2.0 * math.pi * params.forcing_frequency_hz
    # x_s(t) = Im(X e^{i omega t}): x_s(0) = Im X, x_s'(0) = omega Re X
    squared, shapes = scipy.linalg.eigh(stiffness, mass)
    frequencies = np.sqrt(np.clip(squared, 0.0, None))
    eta = shapes.T @ mass @ (-steady.imag)
    eta_rate = shapes.T @ mass @ (-omega * steady.real)
    reach = np.sqrt(eta**2 + np.divide(eta_rate, frequencies, out=np.full_like(eta_rate, np.inf),
                                       where=frequencies > 0.0) ** 2)
    return float(np.sum(np.abs(shapes[i]) * reach))


def reference_motion(params: AnyParameters) -> ReferenceMotion:
    """The preset's steady motion (module doc); ParameterError when there is no forcing to scale."""
    if isinstance(params, LinearExperiment):
        return _linear_reference_motion(params)
    delayed, time_unit, length = equation_form(params, None)
    loop = SingleModeLoop(delayed.zeta, delayed.kappa, delayed.mu_star, delayed.v)
    amplitudes = exact_steady_response(loop, delayed.alpha_star, delayed.omega, [0.0, delayed.delay]).amplitude
    amplitude = length * float(max(amplitudes))
    if not (math.isfinite(amplitude) and amplitude > 0.0):
        raise ParameterError("safety limits cannot be derived from a run without forcing (the steady amplitude is "
                             f"{amplitude:g}): set safety.displacement_limit, velocity_limit and force_limit")
    omega = max(delayed.omega, delayed.kappa, math.sqrt(delayed.v / delayed.mu_star) if delayed.mu_star > 0 else 0.0)
    mass = params.msd_mass_kg if isinstance(params, ExperimentParameters) else 1.0
    return ReferenceMotion(amplitude, omega / time_unit, delayed.mu_star * mass,
                           delayed.v * mass / time_unit**2)


@dataclass(frozen=True)
class SafetyLimits:
    """Trip thresholds (inf: that check is off) and the instability guard's settings."""

    displacement: float
    velocity: float
    force: float
    envelope_floor: float  # the guard acts only above this envelope (inf: guard off)
    window_samples: int
    growth_ratio: float = 1.01
    growing_windows: int = 3

    def __post_init__(self) -> None:
        for name in ("displacement", "velocity", "force", "envelope_floor"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0.0:
                raise ParameterError(f"safety {name} limit must be > 0, got {value!r}")
        if self.window_samples < 1:
            raise ParameterError(f"safety window must be at least one sample, got {self.window_samples}")
        if not self.growth_ratio > 1.0 or self.growing_windows < 1:
            raise ParameterError("the instability guard needs growth_ratio > 1 and growing_windows >= 1")

    @classmethod
    def derived(cls, reference: ReferenceMotion, sample_period: float, limit_factor: float = 10.0,
                envelope_factor: float = 2.5, displacement: float = 0.0, velocity: float = 0.0, force: float = 0.0,
                window_periods: float = 1.0, growth_ratio: float = 1.01, growing_windows: int = 3,
                instability_guard: bool = True) -> SafetyLimits:
        """Limits from the reference motion (module doc); a given displacement/velocity/force > 0 overrides
        its derived value; the guard watches windows of ``window_periods`` reference periods."""
        if not limit_factor > 0.0 or not envelope_factor > 0.0:
            raise ParameterError("safety limit factors must be > 0")
        x_limit = displacement if displacement > 0.0 else limit_factor * reference.displacement_amplitude
        v_limit = velocity if velocity > 0.0 else x_limit * reference.angular_frequency
        f_limit = force if force > 0.0 else x_limit * reference.force_per_displacement
        window = max(1, round(window_periods * 2.0 * math.pi / reference.angular_frequency / sample_period))
        floor = envelope_factor * reference.displacement_amplitude if instability_guard else math.inf
        return cls(x_limit, v_limit, f_limit, floor, window, growth_ratio, growing_windows)


@dataclass(frozen=True)
class Trip:
    """Why the test was stopped: kind (module constants), sample index, the value and the limit crossed."""

    kind: str
    sample: int
    value: float
    limit: float
    detail: str = ""

    @property
    def reason(self) -> str:
        if self.detail:
            return f"emergency stop at sample {self.sample}: {self.detail}"
        return (f"emergency stop at sample {self.sample}: {self.kind} {self.value:.6g} beyond the limit "
                f"{self.limit:.6g}")


class EnvelopeGuard:
    """Peak |x| per window; trips on sustained growth above the floor (module doc)."""

    def __init__(self, floor: float, window_samples: int, growth_ratio: float, growing_windows: int) -> None:
        self.floor = floor
        self.window_samples = window_samples
        self.growth_ratio = growth_ratio
        self.growing_windows = growing_windows
        #: the current window (WINDOW_COUNT, WINDOW_PEAK): the array the compiled hop adds its samples to
        self.window: FloatArray = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        self.window[:] = 0.0  # in place: a compiled caller holds this array
        self._previous: float | None = None
        self._growing = 0
        self.peaks: list[float] = []  # completed windows

    def add(self, displacement: float) -> str | None:
        """One sample; a description of the growth when it trips, else None."""
        peak = window_accumulate(self.window, self.window_samples, abs(displacement))
        if peak < 0.0:
            return None
        self.peaks.append(peak)
        previous, self._previous = self._previous, peak
        if previous is None or previous <= 0.0 or peak <= self.growth_ratio * previous:
            self._growing = 0
            return None
        self._growing += 1
        if self._growing >= self.growing_windows and peak > self.floor:
            growth = (peak / self.peaks[-1 - self.growing_windows]) ** (1.0 / self.growing_windows)
            return (f"instability: the displacement envelope grew {self.growing_windows} windows in a row "
                    f"(x{growth:.4g} per window of {self.window_samples} samples) to {peak:.6g}, above "
                    f"{self.floor:.6g}")
        return None


def compile_kernels() -> None:
    """Compile the check kernels (or load them from numba's cache) now: a first call inside a real-time loop
    would stall it for as long as that takes (up to seconds on a new install)."""
    limits, window = np.full(3, np.inf), np.zeros(2)
    motion_crossing(limits, 0.0, 0.0)
    force_crossed(limits, 0.0)
    window_completes(window, 2)
    window_accumulate(window, 2, 0.0)


class SafetyMonitor:
    """Checks commands and forces against ``SafetyLimits``; latches the first ``Trip``."""

    def __init__(self, limits: SafetyLimits) -> None:
        compile_kernels()  # before any run starts (a node builds its monitor when it is configured)
        self.limits = limits
        self.guard = EnvelopeGuard(limits.envelope_floor, limits.window_samples, limits.growth_ratio,
                                   limits.growing_windows)
        self.trip: Trip | None = None
        self.trips = 0  # latched trips since start
        #: the limits as the kernels read them (DISPLACEMENT_INDEX, VELOCITY_INDEX, FORCE_INDEX)
        self.limit_values: FloatArray = np.array([limits.displacement, limits.velocity, limits.force])
        #: the last MSD command checked (displacement, velocity) and the last force: the reset's condition
        self.last: FloatArray = np.zeros(3)

    @property
    def last_displacement(self) -> float:
        return float(self.last[DISPLACEMENT_INDEX])

    @property
    def last_velocity(self) -> float:
        return float(self.last[VELOCITY_INDEX])

    @property
    def last_force(self) -> float:
        return float(self.last[FORCE_INDEX])

    def check_command(self, sample: int, displacement: float, velocity: float) -> Trip | None:
        """A command from the MSD (finite: non-finite input is the caller's to reject); the trip it
        causes (None: none new)."""
        self.last[DISPLACEMENT_INDEX], self.last[VELOCITY_INDEX] = displacement, velocity
        limits = self.limits
        crossing = motion_crossing(self.limit_values, displacement, velocity)
        if crossing == DISPLACEMENT_CROSSED:
            return self._latch(Trip(DISPLACEMENT, sample, displacement, limits.displacement))
        if crossing == VELOCITY_CROSSED:
            return self._latch(Trip(VELOCITY, sample, velocity, limits.velocity))
        if self.trip is None:
            growth = self.guard.add(displacement)
            if growth is not None:
                return self._latch(Trip(INSTABILITY, sample, self.guard.peaks[-1], limits.envelope_floor, growth))
        return None

    def check_actuator(self, sample: int, displacement: float, velocity: float) -> Trip | None:
        """What the transfer system is about to send to the actuator (after prediction and actuator
        dynamics): never beyond the displacement and velocity limits."""
        crossing = motion_crossing(self.limit_values, displacement, velocity)
        if crossing == NO_CROSSING:
            return None
        kind, value, limit = (DISPLACEMENT, displacement, self.limits.displacement) \
            if crossing == DISPLACEMENT_CROSSED else (VELOCITY, velocity, self.limits.velocity)
        return self._latch(Trip(kind, sample, value, limit, f"actuator {kind} {value:.6g} beyond the limit "
                                                            f"{limit:.6g}"))

    def check_force(self, sample: int, force: float) -> Trip | None:
        self.last[FORCE_INDEX] = force
        if force_crossed(self.limit_values, force):
            return self._latch(Trip(FORCE, sample, force, self.limits.force))
        return None

    def stop(self, kind: str, sample: int, detail: str) -> Trip | None:
        """A trip from outside the limits (a watchdog, an operator)."""
        return self._latch(Trip(kind, sample, math.nan, math.nan, detail))

    def _latch(self, trip: Trip) -> Trip | None:
        if self.trip is not None:
            return None
        self.trip = trip
        self.trips += 1
        return trip

    def stream_ended(self) -> None:
        """The run is over: the last command and force are no condition for a reset any more (a managed node's
        next run starts from rest)."""
        self.last[:] = 0.0

    def blocking_condition(self) -> str | None:
        """Why a reset is refused now (the latest command or force still beyond a limit), or None."""
        limits = self.limits
        if abs(self.last_displacement) > limits.displacement:
            return f"the commanded displacement {self.last_displacement:.6g} is still beyond {limits.displacement:.6g}"
        if abs(self.last_velocity) > limits.velocity:
            return f"the commanded velocity {self.last_velocity:.6g} is still beyond {limits.velocity:.6g}"
        if abs(self.last_force) > limits.force:
            return f"the measured force {self.last_force:.6g} is still beyond {limits.force:.6g}"
        return None

    def reset(self, extra_condition: str | None = None) -> tuple[bool, str]:
        """Clear the latch unless a condition holds (``extra_condition``: the caller's, e.g. a ramp still
        running or a peer still gone); (accepted, message)."""
        if self.trip is None:
            return True, "not stopped"
        condition = extra_condition or self.blocking_condition()
        if condition is not None:
            return False, f"reset refused: {condition}"
        cleared = self.trip
        self.trip = None
        self.guard.reset()
        return True, f"reset accepted (was: {cleared.reason})"


class SafeRamp:
    """Quintic motion from (x0, v0, a0) to rest at ``target`` over ``duration`` (module doc)."""

    def __init__(self, start: Command, target: float, duration: float) -> None:
        if not duration > 0.0:
            raise ValueError(f"safe ramp duration must be > 0, got {duration!r}")
        x0, v0, a0, T = start.displacement_m, start.velocity_m_per_s, start.acceleration_m_per_s2, duration
        dx = target - x0
        # x(t) = x0 + v0 t + a0 t^2 / 2 + c3 t^3 + c4 t^4 + c5 t^5 with x, x', x'' = target, 0, 0 at T
        self.coefficients = (x0, v0, a0 / 2.0,
                             (10.0 * dx - 6.0 * v0 * T - 1.5 * a0 * T**2) / T**3,
                             (-15.0 * dx + 8.0 * v0 * T + 1.5 * a0 * T**2) / T**4,
                             (6.0 * dx - 3.0 * v0 * T - 0.5 * a0 * T**2) / T**5)
        self.start_time = start.time_s
        self.duration = duration
        self.target = target

    def at(self, time: float) -> Command:
        """The ramp's command at ``time`` (held at rest at the target after the end)."""
        if time - self.start_time >= self.duration:
            return Command(time, self.target, 0.0, 0.0)
        t = max(time - self.start_time, 0.0)
        c0, c1, c2, c3, c4, c5 = self.coefficients
        x = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
        return Command(time, x, v, a)

    def done(self, time: float) -> bool:
        return time - self.start_time >= self.duration
