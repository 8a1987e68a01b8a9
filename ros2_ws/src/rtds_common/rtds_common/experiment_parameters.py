"""The experiment parameters every rtds node declares (the keys of the bringup presets).

``units`` selects the parameter set: ``SI`` (the physical experiment: beam.*, msd.*, forcing.*,
transfer.delay_s) or ``equation`` (eq. 2.6 in its own time unit: equation.*). Ranges are coarse
plausibility bounds checked by ROS; the physics checks (e.g. delay >= one sample) are rtds_core's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node

from rtds_common.rclpy_private import parameter_overrides
from rtds_common.runtime import ParameterSpec, declare_parameters
from rtds_core.closed_loop import FE_ELEMENT_COUNT, FE_MODAL_DAMPING_RATIO, LoopComponents, build_loop
from rtds_core.compensation import TransferDynamics
from rtds_core.parameters import (
    AnyParameters,
    ExperimentParameters,
    LinearExperiment,
    experiment_from_mapping,
    parameters_from_mapping,
)
from rtds_core.safety import SafetyLimits, reference_motion
from rtds_core.transfer_models import MISSING_SAMPLE_POLICIES, DelayProfile, SampleLoss, SampleReordering
from rtds_core.validation import ParameterError

EXPERIMENT_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("units", "SI", "'SI' (physical experiment) or 'equation' (eq. 2.6, nondimensional time)"),
    ParameterSpec("sample_period_s", 1e-3, "loop sample period (s, or equation time units)", 1e-6, 1.0),
    ParameterSpec("beam.youngs_modulus_pa", 2.1e11, "beam Young's modulus (Pa)", 1e6, 1e13),
    ParameterSpec("beam.density_kg_per_m3", 7850.0, "beam density (kg/m^3)", 1.0, 1e5),
    ParameterSpec("beam.length_m", 1.0, "beam length, clamp to actuator (m)", 1e-3, 100.0),
    ParameterSpec("beam.width_m", 0.05, "beam width (m)", 1e-5, 10.0),
    ParameterSpec("beam.thickness_m", 0.005, "beam thickness (m)", 1e-6, 10.0),
    ParameterSpec("msd.mass_kg", 5.0, "numerical MSD mass M (kg)", 1e-9, 1e9),
    ParameterSpec("msd.damping_n_s_per_m", 1.0, "numerical MSD damping C (N s/m)", 0.0, 1e9),
    ParameterSpec("msd.stiffness_n_per_m", 3500.0, "numerical MSD stiffness K (N/m)", 1e-9, 1e12),
    ParameterSpec("numerical.mass_matrix_kg", None, "n-DOF numerical substructure instead of msd.*: mass matrix M, "
                  "n*n values row-major, symmetric positive definite (kg)"),
    ParameterSpec("numerical.damping_matrix_n_s_per_m", None, "n-DOF: damping matrix C, n*n row-major, symmetric "
                  "positive semidefinite (N s/m)"),
    ParameterSpec("numerical.stiffness_matrix_n_per_m", None, "n-DOF: stiffness matrix K, n*n row-major, symmetric "
                  "positive semidefinite (N/m)"),
    ParameterSpec("numerical.interface_dof", None, "n-DOF: 0-based index of the DOF the actuator follows (the beam's "
                  "force acts on it)"),
    ParameterSpec("numerical.load_vector", None, "n-DOF: n values l; the external force is forcing.amplitude_n l "
                  "sin(2 pi forcing.frequency_hz t)"),
    ParameterSpec("forcing.amplitude_n", 6.0, "forcing amplitude A of A sin(2 pi f t) (N)", -1e9, 1e9),
    ParameterSpec("forcing.frequency_hz", 2.0, "forcing frequency f (Hz)", 0.0, 1e5),
    ParameterSpec("transfer.delay_s", 0.017, "transfer-system delay tau (s); >= one sample", 0.0, 100.0),
    ParameterSpec("equation.zeta", 0.003, "eq. 2.6 damping ratio zeta", 0.0, 100.0),
    ParameterSpec("equation.kappa", 5.4, "eq. 2.6 stiffness parameter kappa", 1e-9, 1e6),
    ParameterSpec("equation.mu_star", 0.6, "eq. 2.6 rescaled mass ratio mu* (< 1)", 0.0, 0.999999),
    ParameterSpec("equation.alpha_star", 1.0, "eq. 2.6 forcing amplitude alpha*", -1e9, 1e9),
    ParameterSpec("equation.omega", 5.0, "eq. 2.6 forcing angular frequency omega", 0.0, 1e6),
    ParameterSpec("equation.delay", 0.2, "eq. 2.6 delay tau (equation time units)", 0.0, 1e6),
)

BEAM_MODEL_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("beam_model", "single_mode", "emulated beam: 'single_mode' (eq. 2.6) or 'fe' (finite elements)"),
    ParameterSpec("fe.element_count", FE_ELEMENT_COUNT, "FE beam: number of Hermite-cubic elements", 1, 200),
    ParameterSpec("fe.modal_damping_ratio", FE_MODAL_DAMPING_RATIO,
                  "FE beam: damping ratio of the tip-constrained modes", 0.0, 1.0),
)


TRANSFER_DYNAMICS_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("compensation.order", -1,
                  "polynomial forward prediction of the command: -1 = off, 0-3 = order of the extrapolating polynomial",
                  -1, 3),
    ParameterSpec("compensation.horizon_s", -1.0,
                  "prediction horizon (s, or equation time units); < 0: the delay plus actuator.time_constant_s",
                  -1.0, 100.0),
    ParameterSpec("compensation.point_spacing_samples", 1,
                  "the prediction's fit points are this many samples apart (larger: less high-frequency gain)",
                  1, 100000),
    ParameterSpec("compensation.adaptation_gain", 0.0,
                  "> 0: the prediction horizon adapts online to the actuator's delay (time constant ~1 / gain "
                  "samples; e.g. 0.002); 0 = fixed horizon", 0.0, 1.0),
    ParameterSpec("compensation.max_horizon_s", -1.0,
                  "upper bound of the adapted horizon (s, or equation time units); < 0: 4 x (delay + lag)",
                  -1.0, 100.0),
    ParameterSpec("actuator.time_constant_s", 0.0,
                  "first-order actuator lag T after the delay (s, or equation time units); 0 = none", 0.0, 100.0),
    ParameterSpec("actuator.servo_natural_frequency_rad_per_s", 0.0,
                  "second-order servo after the delay instead of the lag: natural frequency w (rad/s, or rad per "
                  "equation time unit); 0 = none", 0.0, 1e6),
    ParameterSpec("actuator.servo_damping_ratio", 0.7, "damping ratio of the second-order servo", 0.0, 10.0),
    ParameterSpec("actuator.stroke_limit_m", 0.0, "actuator stroke: |x| beyond it sits at the end stop (m, or "
                  "equation units); 0 = none", 0.0, 1e6),
    ParameterSpec("actuator.velocity_limit_m_per_s", 0.0, "actuator velocity limit (clips); 0 = none", 0.0, 1e9),
    ParameterSpec("actuator.acceleration_limit_m_per_s2", 0.0, "actuator acceleration limit (clips); 0 = none",
                  0.0, 1e12),
)


TRANSFER_MODEL_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("delay.model", "constant",
                  "'constant' (the delay), 'jitter' (delay + bounded seeded jitter) or 'trace' (delay.trace_file)"),
    ParameterSpec("delay.jitter_s", 0.0, "jitter bound J: tau_k = delay + J u_k, u_k uniform in [-1, 1] (s, or "
                  "equation time units)", 0.0, 100.0),
    ParameterSpec("delay.seed", 0, "seed of the jitter", 0, 2**31 - 1),
    ParameterSpec("delay.trace_file", "", "text file of 'time delay' rows (s, or equation time units), linear "
                  "between rows, held beyond the ends"),
    ParameterSpec("loss.drop_probability", 0.0, "test option: each MSD command is lost with this probability",
                  0.0, 0.99),
    ParameterSpec("loss.seed", 0, "seed of the losses", 0, 2**31 - 1),
    ParameterSpec("loss.missing_sample", "hold", "what replaces a lost command: 'hold' (the last position, at rest) "
                  "or 'extrapolate' (the last command carried on at constant acceleration)"),
    ParameterSpec("loss.reorder_probability", 0.0,
                  "test option: each MSD command is delivered after the next one with this probability (seeded with "
                  "loss.seed + 1), as a network that reorders would", 0.0, 0.99),
    ParameterSpec("loss.resequence_depth", 0,
                  "commands that arrive ahead of the next expected one are kept (up to this many) and put back in "
                  "order; 0 = strict: each is rejected (a resequencer trusts the stamps of what it keeps: off unless "
                  "the network reorders; the loop topics' single reliable writer never does)", 0, 1000),
    ParameterSpec("fault.clock_jump_s", 0.0,
                  "test option, real time: the transfer node's wall clock steps forward by this much (s) at "
                  "fault.clock_jump_at_s into the run, as an NTP step would", 0.0, 10.0),
    ParameterSpec("fault.clock_jump_at_s", 1.0, "when the clock steps (s after the transfer node's first sample)",
                  0.0, 1e6),
)


SAFETY_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("safety.enabled", True, "limits, instability guard and watchdog latch an emergency stop; false only "
                  "for a study of the instability itself with an emulated beam"),
    ParameterSpec("safety.independent_force_check", False, "stepped: also read interface_force and check the "
                  "beam's measured force itself, independently of the MSD (use it with a lab driver); false: the force "
                  "the MSD integrated, carried in each command, is checked (no second reader of interface_force on "
                  "the loop's critical path). Real time always reads interface_force"),
    ParameterSpec("safety.limit_factor", 10.0, "derived limits = this factor x the preset's steady motion "
                  "(rtds_core.safety.reference_motion)", 1e-3, 1e6),
    ParameterSpec("safety.displacement_limit", 0.0, "|commanded displacement| limit (m, or equation units); "
                  "0 = derived", 0.0, 1e6),
    ParameterSpec("safety.velocity_limit", 0.0, "|commanded velocity| limit (m/s, or equation units); 0 = derived",
                  0.0, 1e9),
    ParameterSpec("safety.force_limit", 0.0, "|measured interface force| limit (N, or equation units); 0 = derived",
                  0.0, 1e12),
    ParameterSpec("safety.instability_guard", True, "stop when the displacement envelope keeps growing above "
                  "safety.envelope_factor x the steady amplitude"),
    ParameterSpec("safety.envelope_factor", 2.5, "the instability guard acts above this multiple of the steady "
                  "amplitude (below safety.limit_factor: it stops before the stroke limit)", 1e-3, 1e6),
    ParameterSpec("safety.guard_window_periods", 1.0, "the guard's window, in periods of the reference frequency",
                  0.01, 1000.0),
    ParameterSpec("safety.safe_position", 0.0, "where the actuator is ramped to after an emergency stop (m, or "
                  "equation units)", -1e6, 1e6),
    ParameterSpec("safety.ramp_duration_s", 0.0, "duration of the safe ramp (s, or equation time units); "
                  "0 = 2 / omega_ref", 0.0, 3600.0),
    ParameterSpec("safety.max_late_fraction", 0.2, "realtime: stop the test when more than this fraction of the "
                  "samples within safety.late_window_s were late (their command had not arrived); 0 = never", 0.0, 1.0),
    ParameterSpec("safety.late_window_s", 1.0, "realtime: the window of safety.max_late_samples (s)", 1e-3, 3600.0),
)


@dataclass(frozen=True)
class SafetySettings:
    """The transfer node's safety: the limits and how it stops (None limits: safety off)."""

    limits: SafetyLimits | None
    safe_position: float
    ramp_duration: float
    max_late_samples: int  # 0: never stop for late samples
    late_window_samples: int


def safety_settings(values: dict[str, Any], setup: ExperimentSetup) -> SafetySettings:
    """``SafetySettings`` from the declared ``SAFETY_SPECS`` values and the preset (derived defaults)."""
    h = setup.sample_period
    window = max(1, round(float(values["safety.late_window_s"]) / h))
    late = (math.ceil(float(values["safety.max_late_fraction"]) * window), window)
    if not values["safety.enabled"]:
        return SafetySettings(None, float(values["safety.safe_position"]), 1.0, *late)
    x_given, v_given, f_given = (float(values[f"safety.{k}_limit"]) for k in ("displacement", "velocity", "force"))
    try:
        reference = reference_motion(setup.parameters)
    except ParameterError:
        if min(x_given, v_given, f_given) <= 0.0:
            raise
        reference = None
    if reference is None:
        limits = SafetyLimits(x_given, v_given, f_given, math.inf, 1)
        ramp = float(values["safety.ramp_duration_s"])
        if not ramp:
            raise ParameterError("parameter safety.ramp_duration_s must be set when the limits are not derived")
    else:
        limits = SafetyLimits.derived(reference, h, float(values["safety.limit_factor"]),
                                      float(values["safety.envelope_factor"]), x_given, v_given, f_given,
                                      window_periods=float(values["safety.guard_window_periods"]),
                                      instability_guard=bool(values["safety.instability_guard"]))
        ramp = float(values["safety.ramp_duration_s"]) or 2.0 / reference.angular_frequency
    safe = float(values["safety.safe_position"])
    if abs(safe) >= limits.displacement:
        raise ParameterError(f"parameter safety.safe_position = {safe:g} is not inside the displacement limit "
                             f"{limits.displacement:g}")
    return SafetySettings(limits, safe, max(ramp, h), *late)


def transfer_models(values: dict[str, Any], delay_s: float,
                    sample_period_s: float) -> tuple[DelayProfile | None, SampleLoss | None]:
    """The delay profile (None for a constant delay) and the sample loss (None without losses) from the
    declared ``TRANSFER_MODEL_SPECS`` values."""
    try:
        model = values["delay.model"]
        if model == "constant" and float(values["delay.jitter_s"]) != 0.0:
            raise ValueError("delay.jitter_s is set but delay.model is 'constant' (set delay.model:=jitter)")
        if model != "trace" and values["delay.trace_file"]:
            raise ValueError("delay.trace_file is set but delay.model is not 'trace'")
        profile = None
        if model != "constant":
            profile = DelayProfile(model, delay_s, sample_period_s, float(values["delay.jitter_s"]),
                                   int(values["delay.seed"]), values["delay.trace_file"] or None)
        if values["loss.missing_sample"] not in MISSING_SAMPLE_POLICIES:
            raise ValueError(f"loss.missing_sample must be one of {', '.join(MISSING_SAMPLE_POLICIES)}, got "
                             f"{values['loss.missing_sample']!r}")
        loss = None
        if float(values["loss.drop_probability"]) > 0.0:
            loss = SampleLoss(float(values["loss.drop_probability"]), int(values["loss.seed"]),
                              values["loss.missing_sample"], sample_period_s)
    except ValueError as error:
        raise ParameterError(f"delay/loss parameters: {error}") from None
    return profile, loss


#: what transfer_node holds of an incoming command: displacement, velocity, acceleration and the force it carries
#: (None: not checked there)
CommandValues = tuple[float, float, float, float | None]


def sample_reordering(values: dict[str, Any]) -> SampleReordering[CommandValues] | None:
    """The injected reordering of the declared ``loss.reorder_probability`` (None: none)."""
    probability = float(values["loss.reorder_probability"])
    return SampleReordering(probability, int(values["loss.seed"]) + 1) if probability > 0.0 else None


def transfer_dynamics(values: dict[str, Any]) -> TransferDynamics:
    """The compensator and actuator lag from the declared ``TRANSFER_DYNAMICS_SPECS`` values."""
    try:
        return TransferDynamics(int(values["compensation.order"]), float(values["compensation.horizon_s"]),
                                int(values["compensation.point_spacing_samples"]),
                                float(values["actuator.time_constant_s"]),
                                float(values["compensation.adaptation_gain"]),
                                float(values["compensation.max_horizon_s"]),
                                float(values["actuator.servo_natural_frequency_rad_per_s"]),
                                float(values["actuator.servo_damping_ratio"]),
                                float(values["actuator.stroke_limit_m"]),
                                float(values["actuator.velocity_limit_m_per_s"]),
                                float(values["actuator.acceleration_limit_m_per_s2"]))
    except ValueError as error:
        raise ParameterError(f"compensation/actuator parameters: {error}") from None


@dataclass(frozen=True)
class ExperimentSetup:
    parameters: AnyParameters
    sample_period: float
    values: dict[str, Any]

    @property
    def delay(self) -> float:
        p = self.parameters
        return p.delay_s if isinstance(p, (ExperimentParameters, LinearExperiment)) else p.delay

    def loop(self, beam: str = "single_mode", element_count: int = FE_ELEMENT_COUNT,
             damping_ratio: float = FE_MODAL_DAMPING_RATIO) -> LoopComponents:
        if beam not in ("single_mode", "fe"):
            raise ParameterError(f"parameter beam_model must be 'single_mode' or 'fe', got {beam!r}")
        try:
            return build_loop(self.parameters, self.sample_period, beam,  # type: ignore[arg-type]
                              fe_element_count=element_count, fe_modal_damping_ratio=damping_ratio)
        except ValueError as error:
            raise ParameterError(str(error)) from None


def declare_experiment(node: Node) -> ExperimentSetup:
    """Declare the shared experiment parameters and build the validated parameter set."""
    values = declare_parameters(node, EXPERIMENT_SPECS)
    units = values["units"]
    if units not in ("SI", "equation"):
        raise ParameterError(f"parameter units must be 'SI' or 'equation', got {units!r}")
    numerical = {k: v for k, v in values.items() if k.startswith("numerical.") and v is not None}
    if not numerical:
        prefix = ("equation.",) if units == "equation" else ("beam.", "msd.", "forcing.", "transfer.")
        chosen = {k: v for k, v in values.items() if k.startswith(prefix)}
        return ExperimentSetup(parameters_from_mapping(chosen, source=node.get_name()), values["sample_period_s"],
                               values)
    if units == "equation":
        raise ParameterError("parameter units is 'equation', but numerical.* parameters (an n-DOF model in SI) are "
                             "given")
    # msd.* always have their defaults: only those given (the start's overrides) can clash with numerical.*
    given = {k: v for k, v in parameter_overrides(node).items() if k.startswith(("msd.", "equation."))}
    chosen = {k: v for k, v in values.items() if k.startswith(("beam.", "forcing.", "transfer."))}
    return ExperimentSetup(experiment_from_mapping({**chosen, **numerical, **given}, source="parameters"),
                           values["sample_period_s"], values)
