"""The discrete-time substructured loop over the steppers: the reference the ROS node graph must equal.

Sample sequence (sample period h, t_k = k h, rest before t = 0):

* k = 0: the beam is at rest after ``reset()``, F_0 = 0 (force of the at-rest tip); the MSD starts from
  rest with F_0 and publishes command_0, which the delay line stores;
* k -> k + 1: the delay line gives the command at t_{k+1} - tau (needs commands <= k, since tau >= h);
  the beam steps to that tip state and returns F_{k+1}; the MSD advances with F_k, F_{k+1} and
  publishes command_{k+1} = (x, v, a)_{k+1}, which the delay line stores.

``run_closed_loop`` is that plain loop over any ``BeamStepper``. ``run_single_mode_loop_compiled`` is
the same loop for the single-mode beam as one numba kernel: it consumes the steppers' precomputed
coefficient arrays and calls the same ``@njit`` per-sample functions as the steppers (steppers.py), so
every formula exists once. Builders make the three steppers from ``ExperimentParameters`` (SI) or
``EquationParameters`` (equation units).

Accuracy against the continuous neutral DDE (eq. 2.6, rest history; tests/core/test_closed_loop.py):
displacement and velocity converge as O(h^2) in the max norm (the first-order hold of F is the only
approximation of order below 6). The acceleration is O(h^2) except in the few samples next to the
breakpoints t = j tau (j >= 2), where it is O(h): q''' jumps at t = 0 and the neutral term carries that
kink of q'' to every t = j tau, inside the interval that the delayed read interpolates.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from rtds_core.compensation import ActuatorLimits, FirstOrderActuator, PolynomialPredictor, SecondOrderActuator
from rtds_core.guarded_transfer import GuardedTransfer, SafeStopSettings
from rtds_core.linear_stepper import LinearModelStepper
from rtds_core.parameters import (
    AnyParameters,
    BeamProperties,
    EquationParameters,
    ExperimentParameters,
    LinearExperiment,
)
from rtds_core.safety import Trip
from rtds_core.steppers import (
    BeamStepper,
    Command,
    DelayLine,
    MsdStepper,
    NumericalStepper,
    SingleModeBeamStepper,
    delay_read,
    delay_source_index,
    forcing_phase,
    msd_acceleration,
    msd_advance,
    ring_push,
    single_mode_force,
    typed_njit,
)
from rtds_core.transfer_models import DelayProfile, SampleLoss
from rtds_core.transfer_system import TransferSystem

FloatArray = npt.NDArray[np.float64]
BeamKind = Literal["single_mode", "fe"]
#: the FE beam's defaults (beam_node's fe.element_count and fe.modal_damping_ratio): 10 elements, undamped
FE_ELEMENT_COUNT = 10
FE_MODAL_DAMPING_RATIO = 0.0


@dataclass(frozen=True)
class SafetyStop:
    """How a guarded run stopped (``run_closed_loop(..., safety=...)``).

    ``trip``: the latched trip; ``forwarded``: the last sample that went to the actuator before the stop;
    ``ramp``: the actuator's commands from sample forwarded + 1 on (the safe ramp, sent with the safe-stop
    frame). The trajectory ends at sample ``forwarded``, the last one the MSD can integrate: the first force of the
    ramp stops it (in the node graph the transfer node's stop status may stop it earlier)."""

    trip: Trip
    forwarded: int
    ramp: tuple[Command, ...]


@dataclass(frozen=True)
class LoopTrajectory:
    """Samples k = 0 .. N of one closed-loop run; every array has shape (N + 1,).

    SI units for a loop built from ``ExperimentParameters`` (nondimensional for ``loop_from_equation``):

    * ``time_s``: t_k = k h;
    * ``displacement_m``, ``velocity_m_per_s``, ``acceleration_m_per_s2``: the MSD commands;
    * ``delayed_displacement_m``, ``delayed_velocity_m_per_s``, ``delayed_acceleration_m_per_s2``: what
      the beam was told at t_k (the command at t_k - tau);
    * ``force_n``: F_k, the force the actuator applies on the beam.
    """

    time_s: FloatArray
    displacement_m: FloatArray
    velocity_m_per_s: FloatArray
    acceleration_m_per_s2: FloatArray
    delayed_displacement_m: FloatArray
    delayed_velocity_m_per_s: FloatArray
    delayed_acceleration_m_per_s2: FloatArray
    force_n: FloatArray
    stop: SafetyStop | None = None  # a guarded run that an emergency stop ended

    @classmethod
    def empty(cls, sample_count: int) -> LoopTrajectory:
        """Uninitialised arrays for ``sample_count`` steps (shape (sample_count + 1,))."""
        a, b, c, d, e, f, g, h = (np.empty(sample_count + 1) for _ in range(8))
        return cls(a, b, c, d, e, f, g, h)

    def ended(self, last: int, stop: SafetyStop) -> LoopTrajectory:
        """The samples 0 .. last, with the stop that ended them."""
        n = last + 1
        return LoopTrajectory(self.time_s[:n], self.displacement_m[:n], self.velocity_m_per_s[:n],
                              self.acceleration_m_per_s2[:n], self.delayed_displacement_m[:n],
                              self.delayed_velocity_m_per_s[:n], self.delayed_acceleration_m_per_s2[:n],
                              self.force_n[:n], stop)


@dataclass(frozen=True)
class LoopComponents:
    """The three steppers of one loop (``msd``: the numerical substructure, an MsdStepper or, for an n-DOF model, a
    LinearModelStepper)."""

    msd: MsdStepper | LinearModelStepper
    delay_line: DelayLine
    beam: BeamStepper


def _check_loop(msd: NumericalStepper, delay_line: DelayLine, sample_count: int) -> None:
    if isinstance(sample_count, bool) or not isinstance(sample_count, (int, np.integer)) or sample_count < 0:
        raise ValueError(f"sample_count must be an integer >= 0, got {sample_count!r}")
    if not math.isclose(msd.sample_period_s, delay_line.sample_period_s, rel_tol=1e-12):
        raise ValueError(
            f"sample periods differ: msd {msd.sample_period_s:g} s, delay line {delay_line.sample_period_s:g} s"
        )
    if delay_line.whole_samples < 1:
        raise ValueError(
            f"delay_s = {delay_line.delay_s:g} s is shorter than one sample period ({delay_line.sample_period_s:g} s)"
        )


def run_closed_loop(msd: NumericalStepper, delay_line: DelayLine, beam: BeamStepper, sample_count: int, *,
                    predictor: PolynomialPredictor | None = None,
                    actuator: FirstOrderActuator | SecondOrderActuator | None = None,
                    delay_profile: DelayProfile | None = None,
                    loss: SampleLoss | None = None,
                    limits: ActuatorLimits | None = None,
                    safety: SafeStopSettings | None = None) -> LoopTrajectory:
    """Run the loop for ``sample_count`` steps from rest (resets the delay line, the beam, and the predictor,
    actuator and loss when given: command -> loss -> predictor -> delay line (``delay_profile``: tau_k per
    sample, else the line's own delay) -> actuator -> its limits -> beam; transfer_system.py, the chain
    transfer_node runs too).

    ``safety``: the chain runs under the safety monitor as transfer_node runs it (guarded_transfer.py), in the
    rounds of the stepped graph: the beam steps every sample the transfer system has released, the MSD computes
    a command for each (one message each way), the commands go in, each with the force it integrated checked
    first, and then everything they let the chain release (up to the newest + lookahead) is checked and released
    (the next round). An emergency stop ends that round's commands (the rest are not taken) and the trajectory
    at the last forwarded sample; ``stop`` holds the trip and the safe ramp the beam was sent after it. Without a
    trip the samples are those of the plain loop (the release order changes no value).

    This is THE reference: a node graph built from the same steppers must reproduce it sample for sample.
    Returns arrays of shape (sample_count + 1,), see ``LoopTrajectory`` (``delayed_*``: the actuator's motion).
    """
    _check_loop(msd, delay_line, sample_count)
    transfer = TransferSystem(delay_line, predictor, actuator, limits, delay_profile, loss)
    transfer.reset()
    guarded = GuardedTransfer.from_settings(transfer, safety)
    beam.reset()
    n = int(sample_count)
    out = LoopTrajectory.empty(n)
    released: deque[Command] = deque()  # the actuator's samples the beam has not stepped yet
    stop: SafetyStop | None = None

    def take(round_commands: list[tuple[int, Command, float]]) -> SafetyStop | None:
        """One round's commands in (transfer_node with one message), then what they release: the stop, if any."""
        trip = None
        for k, command, force in round_commands:
            trip = guarded.admit(k, command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2,
                                 force)
            if trip is not None:
                break
            transfer.observe(k)  # the actuator at this same sample k (adaptive horizon)
        if trip is None:
            commands, trip = guarded.release_up_to(guarded.pushed + transfer.lookahead)
            released.extend(commands)
        if trip is None:
            return None
        guarded.start_ramp()
        forwarded = guarded.released
        return SafetyStop(trip, forwarded, tuple(guarded.ramp_commands()[1]))

    force = 0.0
    command = msd.start(force)
    _record(out, 0, command.time_s, command, delay_line.delayed_at(0), force)
    stop = take([(0, command, force)])
    k = 0
    while k < n:
        if not released:  # the next sample is the ramp's: the MSD stops before its force
            assert stop is not None
            return out.ended(k, stop)
        round_commands = []
        while released and k < n:
            k += 1
            tip = released.popleft()
            force = beam.step(tip.displacement_m, tip.velocity_m_per_s, tip.acceleration_m_per_s2)
            command = msd.advance(force)
            _record(out, k, command.time_s, command, tip, force)
            round_commands.append((k, command, force))
        if stop is None:
            stop = take(round_commands)
        else:  # stopped: the commands and their forces are checked only (the reset's condition)
            for j, command, force in round_commands:
                guarded.admit(j, command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2,
                              force)
    if stop is not None:
        return out.ended(n, stop)
    return out


def _record(
    out: LoopTrajectory,
    k: int,
    time_s: float,
    command: tuple[float, float, float, float],
    tip: tuple[float, float, float, float],
    force: float,
) -> None:
    out.time_s[k] = time_s
    out.displacement_m[k] = command[1]
    out.velocity_m_per_s[k] = command[2]
    out.acceleration_m_per_s2[k] = command[3]
    out.delayed_displacement_m[k] = tip[1]
    out.delayed_velocity_m_per_s[k] = tip[2]
    out.delayed_acceleration_m_per_s2[k] = tip[3]
    out.force_n[k] = force


@typed_njit
def _single_mode_loop_kernel(
    msd_coefficients: FloatArray,
    delay_weights: FloatArray,
    whole_samples: int,
    on_grid: bool,
    mask: int,
    tip_mass: float,
    tip_damping: float,
    tip_stiffness: float,
    sample_count: int,
    time: FloatArray,
    x_out: FloatArray,
    v_out: FloatArray,
    a_out: FloatArray,
    dx_out: FloatArray,
    dv_out: FloatArray,
    da_out: FloatArray,
    f_out: FloatArray,
) -> None:
    """``run_closed_loop`` for the single-mode beam, with the steppers' own per-sample functions."""
    h = msd_coefficients[17]
    ring = np.zeros((mask + 1, 3))
    force = 0.0
    x = 0.0
    v = 0.0
    sin_phase, cos_phase = forcing_phase(msd_coefficients[16], h, 0)
    a = msd_acceleration(msd_coefficients, sin_phase, x, v, force)
    ring_push(ring, mask, 0, x, v, a)
    time[0] = 0.0
    x_out[0] = x
    v_out[0] = v
    a_out[0] = a
    dx_out[0] = 0.0
    dv_out[0] = 0.0
    da_out[0] = 0.0
    f_out[0] = force
    for k in range(1, sample_count + 1):
        source = delay_source_index(k, whole_samples, on_grid)
        dx, dv, da = delay_read(ring, mask, source, on_grid, delay_weights)
        next_force = single_mode_force(tip_mass, tip_damping, tip_stiffness, dx, dv, da)
        x, v, a, sin_phase, cos_phase = msd_advance(msd_coefficients, k, x, v, sin_phase, cos_phase, force, next_force)
        force = next_force
        ring_push(ring, mask, k, x, v, a)
        time[k] = k * h
        x_out[k] = x
        v_out[k] = v
        a_out[k] = a
        dx_out[k] = dx
        dv_out[k] = dv
        da_out[k] = da
        f_out[k] = force


def run_single_mode_loop_compiled(
    msd: MsdStepper, delay_line: DelayLine, beam: SingleModeBeamStepper, sample_count: int
) -> LoopTrajectory:
    """``run_closed_loop`` for a ``SingleModeBeamStepper`` as one compiled kernel (benchmarks, long runs).

    Reads only the steppers' parameters and precomputed coefficients (their states are untouched) and
    equals ``run_closed_loop`` sample for sample (same per-sample functions). Arrays of shape
    (sample_count + 1,), see ``LoopTrajectory``.
    """
    if not isinstance(beam, SingleModeBeamStepper):
        raise TypeError(f"beam must be a SingleModeBeamStepper, got {type(beam).__name__}")
    if beam.tip_cubic_stiffness_n_per_m3:
        raise ValueError("the compiled kernel is linear: use run_closed_loop for a cubic tip stiffness")
    _check_loop(msd, delay_line, sample_count)
    out = LoopTrajectory.empty(int(sample_count))
    _single_mode_loop_kernel(
        msd.coefficients,
        delay_line.weights,
        delay_line.whole_samples,
        delay_line.on_grid,
        delay_line.mask,
        beam.tip_mass_kg,
        beam.tip_damping_n_s_per_m,
        beam.tip_stiffness_n_per_m,
        int(sample_count),
        out.time_s,
        out.displacement_m,
        out.velocity_m_per_s,
        out.acceleration_m_per_s2,
        out.delayed_displacement_m,
        out.delayed_velocity_m_per_s,
        out.delayed_acceleration_m_per_s2,
        out.force_n,
    )
    return out


# --- builders --------------------------------------------------------------------------------------


def _check_delay(delay: float, sample_period: float, name: str) -> None:
    if not (math.isfinite(sample_period) and sample_period > 0.0):
        raise ValueError(f"sample period must be finite and > 0, got {sample_period!r}")
    if delay < sample_period * (1.0 - 1e-9):
        raise ValueError(f"{name} = {delay:g} must be at least one sample period ({sample_period:g})")


def _fe_beam_stepper(
    flexural_rigidity: float, mass_per_length: float, length: float, sample_period: float, element_count: int,
    modal_damping_ratio: float,
) -> BeamStepper:
    from rtds_core.fe_beam import FiniteElementBeam, PrescribedTipBeamStepper

    beam = FiniteElementBeam(flexural_rigidity, mass_per_length, length, element_count=element_count)
    return PrescribedTipBeamStepper(
        beam, sample_period, modal_damping_ratio=modal_damping_ratio if modal_damping_ratio > 0.0 else None
    )


def _physical_beam_stepper(properties: BeamProperties, sample_period_s: float, beam: BeamKind, fe_element_count: int,
                           fe_modal_damping_ratio: float) -> BeamStepper:
    """The physical beam's stepper (SI): single mode (first-mode tip mass and stiffness) or FE (module doc)."""
    if beam == "single_mode":
        return SingleModeBeamStepper(properties.tip_mass_kg, properties.tip_stiffness_n_per_m)
    if beam == "fe":
        return _fe_beam_stepper(properties.flexural_rigidity_n_m2, properties.mass_per_length_kg_per_m,
                                properties.length_m, sample_period_s, fe_element_count, fe_modal_damping_ratio)
    raise ValueError(f"beam must be 'single_mode' or 'fe', got {beam!r}")


def loop_from_experiment(
    params: ExperimentParameters,
    sample_period_s: float = 1e-3,
    beam: BeamKind = "single_mode",
    *,
    fe_element_count: int = FE_ELEMENT_COUNT,
    fe_modal_damping_ratio: float = FE_MODAL_DAMPING_RATIO,
) -> LoopComponents:
    """Steppers of the physical experiment (SI units).

    ``beam="single_mode"``: the first-mode tip-equivalent mass m L / u_1(1)^2 and stiffness
    (``BeamProperties.tip_mass_kg``, ``tip_stiffness_n_per_m``), undamped. ``beam="fe"``: the Hermite-cubic
    FE cantilever with ``fe_element_count`` elements and a prescribed tip (``rtds_core.fe_beam``), with
    ``fe_modal_damping_ratio`` on its tip-constrained modes (0: undamped).
    Raises ValueError if the delay is shorter than one sample period.
    """
    _check_delay(params.delay_s, sample_period_s, "transfer.delay_s")
    msd = MsdStepper(
        params.msd_mass_kg,
        params.msd_damping_n_s_per_m,
        params.msd_stiffness_n_per_m,
        params.forcing_amplitude_n,
        params.forcing_frequency_hz,
        sample_period_s,
    )
    beam_stepper = _physical_beam_stepper(params.beam, sample_period_s, beam, fe_element_count, fe_modal_damping_ratio)
    return LoopComponents(msd, DelayLine(params.delay_s, sample_period_s), beam_stepper)


def loop_from_equation(
    params: EquationParameters,
    sample_period: float = 1e-3,
    beam: BeamKind = "single_mode",
    *,
    fe_element_count: int = FE_ELEMENT_COUNT,
    fe_modal_damping_ratio: float = FE_MODAL_DAMPING_RATIO,
) -> LoopComponents:
    """Steppers of eq. (2.6) in equation units (time unit 1 / omega_0, everything nondimensional).

    M = 1, C = 2 zeta, K = kappa^2, A = alpha*, forcing frequency omega / (2 pi), delay tau; single-mode
    beam with tip mass mu* and tip stiffness v. ``beam="fe"``: the FE beam in the same units (length 1,
    E I = mass per length = mu, so omega_0 = 1 and the beam's mass is mu = m L / M); it needs the physical
    v = mu* beta_1^4. Raises ValueError if tau is shorter than one sample.
    """
    _check_delay(params.delay, sample_period, "equation.delay")
    msd = MsdStepper(
        1.0, 2.0 * params.zeta, params.kappa**2, params.alpha_star, params.omega / (2.0 * math.pi), sample_period
    )
    beam_stepper: BeamStepper
    if beam == "single_mode":
        beam_stepper = SingleModeBeamStepper(params.mu_star, params.v)
    elif beam == "fe":
        if not params.has_physical_beam:
            raise ValueError("beam='fe' needs v = mu_star * beta_1^4 (a physical beam)")
        beam_stepper = _fe_beam_stepper(params.mu, params.mu, 1.0, sample_period, fe_element_count,
                                        fe_modal_damping_ratio)
    else:
        raise ValueError(f"beam must be 'single_mode' or 'fe', got {beam!r}")
    return LoopComponents(msd, DelayLine(params.delay, sample_period), beam_stepper)


def loop_from_linear_experiment(
    params: LinearExperiment,
    sample_period_s: float = 1e-3,
    beam: BeamKind = "single_mode",
    *,
    fe_element_count: int = FE_ELEMENT_COUNT,
    fe_modal_damping_ratio: float = FE_MODAL_DAMPING_RATIO,
) -> LoopComponents:
    """Steppers of the physical experiment with an n-DOF numerical substructure (SI units): the
    ``LinearModelStepper``, the delay line, and the beam as ``loop_from_experiment`` builds it."""
    _check_delay(params.delay_s, sample_period_s, "transfer.delay_s")
    numerical = LinearModelStepper(params.model, params.forcing_amplitude_n, params.forcing_frequency_hz,
                                   sample_period_s)
    beam_stepper = _physical_beam_stepper(params.beam, sample_period_s, beam, fe_element_count, fe_modal_damping_ratio)
    return LoopComponents(numerical, DelayLine(params.delay_s, sample_period_s), beam_stepper)


def build_loop(
    params: AnyParameters,
    sample_period: float,
    beam: BeamKind = "single_mode",
    *,
    fe_element_count: int = FE_ELEMENT_COUNT,
    fe_modal_damping_ratio: float = FE_MODAL_DAMPING_RATIO,
) -> LoopComponents:
    """``loop_from_experiment``, ``loop_from_equation`` or ``loop_from_linear_experiment``, by the kind of
    parameter set."""
    if isinstance(params, LinearExperiment):
        return loop_from_linear_experiment(params, sample_period, beam, fe_element_count=fe_element_count,
                                           fe_modal_damping_ratio=fe_modal_damping_ratio)
    if isinstance(params, ExperimentParameters):
        return loop_from_experiment(params, sample_period, beam, fe_element_count=fe_element_count,
                                    fe_modal_damping_ratio=fe_modal_damping_ratio)
    return loop_from_equation(params, sample_period, beam, fe_element_count=fe_element_count,
                              fe_modal_damping_ratio=fe_modal_damping_ratio)
