"""Typed, validated parameter sets: the physical experiment and its nondimensional form.

Physical experiment (SI units, section 6 of the paper): a clamped-free beam (E, rho, L, width,
thickness) is the physical substructure; the numerical MSD (M, C, K) is forced by A sin(2 pi f t);
the transfer system delays the interface displacement by ``delay_s``.

Nondimensional form (section 2), time unit 1/omega_0:

    omega_0^2 = E I / (m L^4)       (m = rho * width * thickness, mass per unit length)
    zeta = C / (2 M omega_0),  kappa^2 = K / (M omega_0^2),  mu = m L / M,
    mu* = mu / u_1(1)^2,  v = mu* beta_1^4,  alpha = A / (M omega_0^2),  alpha* = alpha / u_1(1),
    omega = 2 pi f / omega_0,  tau = omega_0 delay_s.

``alpha`` has the unit of length (metres): the paper rescales time and position along the beam but
not displacement. ``q`` of eq. (2.6) is the first modal coordinate; the tip displacement is
``u_1(1) q``.

Validation happens here, once, with messages that name the parameter (``ParameterError``).
YAML files use the ROS 2 parameter-file layout (``/**: ros__parameters: {...}``) so that the nodes
load the very same file with ``--ros-args --params-file``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from rtds_core.beam_modes import clamped_free_eigenvalue, tip_value
from rtds_core.linear_model import NUMERICAL_KEYS, LinearModel, linear_model_from_mapping, model_parameters
from rtds_core.validation import ParameterError, checked_number

__all__ = ["BeamProperties", "EquationParameters", "ExperimentParameters", "ParameterError", "load_parameters"]


BETA_1 = clamped_free_eigenvalue(1)
TIP_VALUE_1 = tip_value(1)


@dataclass(frozen=True)
class BeamProperties:
    """Rectangular steel-like clamped-free beam; SI units."""

    youngs_modulus_pa: float = 2.1e11
    density_kg_per_m3: float = 7850.0
    length_m: float = 1.0
    width_m: float = 0.05
    thickness_m: float = 0.005

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, checked_number(f"beam.{f.name}", getattr(self, f.name), positive=True))

    @property
    def second_moment_of_area_m4(self) -> float:
        return self.width_m * self.thickness_m**3 / 12.0

    @property
    def flexural_rigidity_n_m2(self) -> float:
        return self.youngs_modulus_pa * self.second_moment_of_area_m4

    @property
    def mass_per_length_kg_per_m(self) -> float:
        return self.density_kg_per_m3 * self.width_m * self.thickness_m

    @property
    def mass_kg(self) -> float:
        return self.mass_per_length_kg_per_m * self.length_m

    @property
    def reference_angular_frequency_rad_per_s(self) -> float:
        """omega_0 = sqrt(E I / (m L^4)); the k-th natural frequency is beta_k^2 omega_0."""
        return math.sqrt(self.flexural_rigidity_n_m2 / (self.mass_per_length_kg_per_m * self.length_m**4))

    def natural_angular_frequency_rad_per_s(self, mode_number: int = 1) -> float:
        return clamped_free_eigenvalue(mode_number) ** 2 * self.reference_angular_frequency_rad_per_s

    @property
    def tip_mass_kg(self) -> float:
        """First-mode tip-equivalent mass m L / u_1(1)^2 (= m L / 4)."""
        return self.mass_kg / TIP_VALUE_1**2

    @property
    def tip_stiffness_n_per_m(self) -> float:
        """First-mode tip-equivalent stiffness: tip_mass * omega_1^2 (= beta_1^4 E I / (4 L^3))."""
        return self.tip_mass_kg * self.natural_angular_frequency_rad_per_s(1) ** 2


@dataclass(frozen=True)
class EquationParameters:
    """Coefficients of eq. (2.6) in the equation's own time unit (nondimensional).

    ``v`` defaults to mu* beta_1^4 (the physical single-mode beam); another value describes a
    different delayed stiffness and has no physical counterpart in ``to_experiment``.
    """

    zeta: float
    kappa: float
    mu_star: float
    alpha_star: float = 1.0
    omega: float = 1.0
    delay: float = 0.0
    v: float = float("nan")

    def __post_init__(self) -> None:
        object.__setattr__(self, "zeta", checked_number("zeta", self.zeta, non_negative=True))
        object.__setattr__(self, "kappa", checked_number("kappa", self.kappa, positive=True))
        object.__setattr__(self, "mu_star", checked_number("mu_star", self.mu_star, non_negative=True))
        object.__setattr__(self, "alpha_star", checked_number("alpha_star", self.alpha_star))
        object.__setattr__(self, "omega", checked_number("omega", self.omega, non_negative=True))
        object.__setattr__(self, "delay", checked_number("delay", self.delay, non_negative=True))
        if isinstance(self.v, float) and math.isnan(self.v):
            object.__setattr__(self, "v", self.mu_star * BETA_1**4)
        object.__setattr__(self, "v", checked_number("v", self.v))

    @property
    def mu(self) -> float:
        """Beam-to-MSD mass ratio m L / M = mu* u_1(1)^2."""
        return self.mu_star * TIP_VALUE_1**2

    @property
    def alpha(self) -> float:
        """Forcing amplitude of the tip-displacement equation: alpha* u_1(1)."""
        return self.alpha_star * TIP_VALUE_1

    @property
    def has_physical_beam(self) -> bool:
        return math.isclose(self.v, self.mu_star * BETA_1**4, rel_tol=1e-12, abs_tol=1e-15)

    def to_experiment(self, beam: BeamProperties | None = None) -> ExperimentParameters:
        """Physical experiment with this nondimensional form, for a given beam (default: the paper's)."""
        beam = beam or BeamProperties()
        if not self.has_physical_beam:
            raise ParameterError("v must equal mu_star * beta_1^4 for a physical single-mode beam")
        if self.mu_star <= 0.0:
            raise ParameterError("mu_star must be > 0 to define a physical MSD mass")
        omega0 = beam.reference_angular_frequency_rad_per_s
        mass = beam.mass_kg / self.mu
        return ExperimentParameters(
            beam=beam,
            msd_mass_kg=mass,
            msd_damping_n_s_per_m=2.0 * self.zeta * mass * omega0,
            msd_stiffness_n_per_m=self.kappa**2 * mass * omega0**2,
            forcing_amplitude_n=self.alpha * mass * omega0**2,
            forcing_frequency_hz=self.omega * omega0 / (2.0 * math.pi),
            delay_s=self.delay / omega0,
        )


#: attribute -> (ROS parameter name, constraint keyword of checked_number or "" for any finite value)
_EXPERIMENT_CONSTRAINTS = {
    "msd_mass_kg": ("msd.mass_kg", "positive"),
    "msd_damping_n_s_per_m": ("msd.damping_n_s_per_m", "non_negative"),
    "msd_stiffness_n_per_m": ("msd.stiffness_n_per_m", "positive"),
    "forcing_amplitude_n": ("forcing.amplitude_n", ""),
    "forcing_frequency_hz": ("forcing.frequency_hz", "non_negative"),
    "delay_s": ("transfer.delay_s", "non_negative"),
}


@dataclass(frozen=True)
class ExperimentParameters:
    """The physical test (SI): beam, numerical MSD, sinusoidal forcing, transfer-system delay."""

    beam: BeamProperties
    msd_mass_kg: float
    msd_damping_n_s_per_m: float
    msd_stiffness_n_per_m: float
    forcing_amplitude_n: float
    forcing_frequency_hz: float
    delay_s: float

    def __post_init__(self) -> None:
        for attribute, (name, constraint) in _EXPERIMENT_CONSTRAINTS.items():
            value = checked_number(name, getattr(self, attribute), **{constraint: True} if constraint else {})
            object.__setattr__(self, attribute, value)

    @property
    def time_unit_s(self) -> float:
        """Seconds per unit of the equation's time: 1 / omega_0."""
        return 1.0 / self.beam.reference_angular_frequency_rad_per_s

    def to_equation(self) -> EquationParameters:
        omega0 = self.beam.reference_angular_frequency_rad_per_s
        mu = self.beam.mass_kg / self.msd_mass_kg
        mu_star = mu / TIP_VALUE_1**2
        alpha = self.forcing_amplitude_n / (self.msd_mass_kg * omega0**2)
        return EquationParameters(
            zeta=self.msd_damping_n_s_per_m / (2.0 * self.msd_mass_kg * omega0),
            kappa=math.sqrt(self.msd_stiffness_n_per_m / (self.msd_mass_kg * omega0**2)),
            mu_star=mu_star,
            alpha_star=alpha / TIP_VALUE_1,
            omega=2.0 * math.pi * self.forcing_frequency_hz / omega0,
            delay=self.delay_s * omega0,
        )


@dataclass(frozen=True)
class LinearExperiment:
    """The physical test with an n-DOF numerical substructure (rtds_core.linear_model, ``numerical.*``) in place of
    the MSD (SI): beam, model, forcing A sin(2 pi f t) on the load vector, transfer-system delay."""

    beam: BeamProperties
    model: LinearModel
    forcing_amplitude_n: float
    forcing_frequency_hz: float
    delay_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "forcing_amplitude_n", checked_number("forcing.amplitude_n", self.forcing_amplitude_n))
        object.__setattr__(self, "forcing_frequency_hz", checked_number("forcing.frequency_hz",
                                                                        self.forcing_frequency_hz, non_negative=True))
        object.__setattr__(self, "delay_s", checked_number("transfer.delay_s", self.delay_s, non_negative=True))

    @property
    def time_unit_s(self) -> float:
        """Seconds per unit of the equation's time: 1 / omega_0 (of the beam, as ExperimentParameters)."""
        return 1.0 / self.beam.reference_angular_frequency_rad_per_s


#: any parameter set a run can have
AnyParameters = ExperimentParameters | EquationParameters | LinearExperiment


def in_si_units(params: AnyParameters | None) -> bool:
    """Whether a run with these parameters is in SI units (s, m, N): every set but the equation's (and no set: a
    bag without parameters is taken as SI)."""
    return not isinstance(params, EquationParameters)


# --- YAML (ROS 2 parameter file layout) -------------------------------------------------------

PHYSICAL_KEYS = {
    "beam.youngs_modulus_pa": "youngs_modulus_pa",
    "beam.density_kg_per_m3": "density_kg_per_m3",
    "beam.length_m": "length_m",
    "beam.width_m": "width_m",
    "beam.thickness_m": "thickness_m",
}
EXPERIMENT_KEYS = {
    "msd.mass_kg": "msd_mass_kg",
    "msd.damping_n_s_per_m": "msd_damping_n_s_per_m",
    "msd.stiffness_n_per_m": "msd_stiffness_n_per_m",
    "forcing.amplitude_n": "forcing_amplitude_n",
    "forcing.frequency_hz": "forcing_frequency_hz",
    "transfer.delay_s": "delay_s",
}
EQUATION_KEYS = {
    "equation.zeta": "zeta",
    "equation.kappa": "kappa",
    "equation.mu_star": "mu_star",
    "equation.v": "v",
    "equation.alpha_star": "alpha_star",
    "equation.omega": "omega",
    "equation.delay": "delay",
}


def flatten_parameters(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to ROS-style dotted names: {'msd': {'mass_kg': 5}} -> {'msd.mass_kg': 5}."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, name + "."))
        else:
            flat[name] = value
    return flat


def read_ros_parameter_file(path: str | Path) -> dict[str, Any]:
    """All ``ros__parameters`` of a ROS 2 parameter YAML file, merged over its node entries, flattened.

    Raises ParameterError (with the file name) when the file is missing or not such a file.
    """
    file_path = Path(path)
    try:
        document = yaml.safe_load(file_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParameterError(f"parameter file not found: {file_path}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ParameterError(f"cannot read parameter file {file_path}: {error}") from None
    except yaml.YAMLError as error:
        first_line = str(error).splitlines()[0] if str(error) else "syntax error"
        raise ParameterError(f"malformed YAML in {file_path}: {first_line}") from None
    if not isinstance(document, dict) or not document:
        raise ParameterError(f"{file_path}: expected a ROS 2 parameter file ('/**: ros__parameters: ...')")
    merged: dict[str, Any] = {}
    for node_name, node_entry in document.items():
        if not isinstance(node_entry, dict) or not isinstance(node_entry.get("ros__parameters"), dict):
            raise ParameterError(f"{file_path}: entry {node_name!r} has no 'ros__parameters' mapping")
        merged.update(flatten_parameters(node_entry["ros__parameters"]))
    return merged


LINEAR_EXPERIMENT_KEYS = ("forcing.amplitude_n", "forcing.frequency_hz", "transfer.delay_s")


def experiment_from_mapping(flat: dict[str, Any], source: str = "parameters") -> AnyParameters:
    """``parameters_from_mapping``, or the ``LinearExperiment`` of a mapping with ``numerical.*`` keys (with
    ``beam.*``, ``forcing.*``, ``transfer.delay_s``; ``msd.*`` or ``equation.*`` as well are refused)."""
    if not any(key in flat for key in NUMERICAL_KEYS):
        return parameters_from_mapping(flat, source)
    if any(key in flat for key in EQUATION_KEYS):
        raise ParameterError(f"{source}: give either equation.* or numerical.* parameters, not both")
    model = linear_model_from_mapping(flat, source)
    assert model is not None
    missing = [key for key in LINEAR_EXPERIMENT_KEYS if key not in flat]
    if missing:
        raise ParameterError(f"{source}: missing parameter {missing[0]}")
    beam = BeamProperties(**{attr: flat[key] for key, attr in PHYSICAL_KEYS.items() if key in flat})
    return LinearExperiment(beam, model, flat["forcing.amplitude_n"], flat["forcing.frequency_hz"],
                            flat["transfer.delay_s"])


def write_preset_with_model(base: str | Path, model: LinearModel, path: str | Path) -> Path:
    """Write ``path``: the preset ``base`` (a physical one: beam, forcing, transfer) with ``model`` as its n-DOF
    numerical substructure (``numerical.*``; its ``msd.*`` dropped)."""
    document = yaml.safe_load(Path(base).read_text(encoding="utf-8"))
    for entry in document.values():
        entry["ros__parameters"].pop("msd", None)
        entry["ros__parameters"]["numerical"] = model_parameters(model)
    out = Path(path)
    out.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return out


def load_experiment(path: str | Path) -> AnyParameters:
    """``load_parameters``, and the n-DOF ``LinearExperiment`` of a ``numerical.*`` preset."""
    return experiment_from_mapping(read_ros_parameter_file(path), source=str(path))


def parameters_from_mapping(
    flat: dict[str, Any], source: str = "parameters"
) -> ExperimentParameters | EquationParameters:
    """Build the experiment (physical keys) or the equation set (``equation.*`` keys) from flat names
    (``experiment_from_mapping`` also reads an n-DOF ``numerical.*`` set)."""
    if any(key in flat for key in NUMERICAL_KEYS):
        raise ParameterError(f"{source}: an n-DOF numerical substructure (numerical.*) is not modelled here: this "
                             "needs msd.* or equation.* parameters")
    has_equation = any(key in flat for key in EQUATION_KEYS)
    has_experiment = any(key in flat for key in EXPERIMENT_KEYS)
    if has_equation and has_experiment:
        raise ParameterError(f"{source}: give either equation.* or msd/forcing/transfer parameters, not both")
    if has_equation:
        values = {attr: flat[key] for key, attr in EQUATION_KEYS.items() if key in flat}
        for required in ("equation.zeta", "equation.kappa", "equation.mu_star"):
            if required not in flat:
                raise ParameterError(f"{source}: missing parameter {required}")
        return EquationParameters(**values)
    missing = [key for key in EXPERIMENT_KEYS if key not in flat]
    if missing:
        raise ParameterError(f"{source}: missing parameter {missing[0]}")
    beam = BeamProperties(**{attr: flat[key] for key, attr in PHYSICAL_KEYS.items() if key in flat})
    return ExperimentParameters(beam=beam, **{attr: flat[key] for key, attr in EXPERIMENT_KEYS.items()})


def load_parameters(path: str | Path) -> ExperimentParameters | EquationParameters:
    """Read a preset/parameter YAML file (ROS 2 layout) into a validated parameter set."""
    return parameters_from_mapping(read_ros_parameter_file(path), source=str(path))


def equation_form(params: ExperimentParameters | EquationParameters,
                  delay: float | None) -> tuple[EquationParameters, float, float]:
    """(eq. 2.6 parameters at ``delay`` (time units of the run; None: the run's own delay), seconds per
    equation time unit (1 for an equation-units run), interface displacement per unit of q (u_1(1) for a
    physical run, whose MSD integrates the tip displacement in m; 1 in equation units))."""
    if isinstance(params, ExperimentParameters):
        at = params if delay is None else dataclasses.replace(params, delay_s=delay)
        return at.to_equation(), params.time_unit_s, TIP_VALUE_1
    return (params if delay is None else dataclasses.replace(params, delay=delay)), 1.0, 1.0
