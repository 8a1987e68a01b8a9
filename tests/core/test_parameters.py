"""Parameter sets: validation, conversions both ways, ROS 2 parameter-file loading."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rtds_core.beam_modes import clamped_free_eigenvalue
from rtds_core.parameters import (
    BeamProperties,
    EquationParameters,
    ExperimentParameters,
    ParameterError,
    load_parameters,
)
from rtds_core.validation import run_sample_count

PRESETS = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"


def _rig() -> ExperimentParameters:
    return ExperimentParameters(BeamProperties(), 5.0, 1.0, 3500.0, 6.0, 2.0, 0.017)


def test_beam_derived_quantities_from_first_principles() -> None:
    beam = BeamProperties()
    inertia = 0.05 * 0.005**3 / 12
    mass_per_length = 7850 * 0.05 * 0.005
    assert beam.flexural_rigidity_n_m2 == pytest.approx(2.1e11 * inertia)
    assert beam.reference_angular_frequency_rad_per_s == pytest.approx(math.sqrt(2.1e11 * inertia / mass_per_length))
    # first natural frequency of the cantilever: 1.8751^2 sqrt(EI / (m L^4))
    assert beam.natural_angular_frequency_rad_per_s(1) == pytest.approx(
        clamped_free_eigenvalue(1) ** 2 * math.sqrt(2.1e11 * inertia / mass_per_length))
    assert beam.tip_mass_kg == pytest.approx(mass_per_length / 4)


def test_experiment_to_equation_follows_section_2_definitions() -> None:
    rig = _rig()
    eq = rig.to_equation()
    omega0 = rig.beam.reference_angular_frequency_rad_per_s
    assert eq.zeta == pytest.approx(1.0 / (2 * 5.0 * omega0))
    assert eq.kappa == pytest.approx(math.sqrt(3500.0 / (5.0 * omega0**2)))
    assert eq.mu_star == pytest.approx(rig.beam.mass_kg / 5.0 / 4.0)
    assert eq.v == pytest.approx(eq.mu_star * clamped_free_eigenvalue(1) ** 4)
    assert eq.alpha_star == pytest.approx(6.0 / (5.0 * omega0**2) / 2.0)
    assert eq.omega == pytest.approx(2 * math.pi * 2.0 / omega0)
    assert eq.delay == pytest.approx(0.017 * omega0)
    # v / mu* = (omega_1 / omega_0)^2 ... and the single-mode tip stiffness in MSD units equals v
    assert rig.beam.tip_stiffness_n_per_m / (5.0 * omega0**2) == pytest.approx(eq.v)


def test_conversion_round_trip() -> None:
    rig = _rig()
    back = rig.to_equation().to_experiment(rig.beam)
    for name in ("msd_mass_kg", "msd_damping_n_s_per_m", "msd_stiffness_n_per_m", "forcing_amplitude_n",
                 "forcing_frequency_hz", "delay_s"):
        assert getattr(back, name) == pytest.approx(getattr(rig, name), rel=1e-12)
    eq = EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, alpha_star=1.0, omega=5.0, delay=0.2)
    again = eq.to_experiment().to_equation()
    for name in ("zeta", "kappa", "mu_star", "v", "alpha_star", "omega", "delay"):
        assert getattr(again, name) == pytest.approx(getattr(eq, name), rel=1e-12)


@pytest.mark.parametrize(
    ("factory", "name"),
    [
        (lambda: ExperimentParameters(BeamProperties(), -5.0, 1.0, 3500.0, 6.0, 2.0, 0.017), "msd.mass_kg"),
        (lambda: ExperimentParameters(BeamProperties(), 5.0, float("nan"), 3500.0, 6.0, 2.0, 0.017),
         "msd.damping_n_s_per_m"),
        (lambda: ExperimentParameters(BeamProperties(), 5.0, 1.0, 3500.0, 6.0, 2.0, -0.1), "transfer.delay_s"),
        (lambda: BeamProperties(thickness_m=0.0), "beam.thickness_m"),
        (lambda: BeamProperties(length_m="1"), "beam.length_m"),
        (lambda: EquationParameters(zeta=0.003, kappa=-5.4, mu_star=0.6), "kappa"),
        (lambda: EquationParameters(zeta=0.003, kappa=5.4, mu_star=float("inf")), "mu_star"),
        (lambda: EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, v=7.0).to_experiment(), "v must equal"),
    ],
)
def test_invalid_values_name_the_parameter(factory: object, name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        factory()  # type: ignore[operator]


def test_presets_load_as_the_paper_states() -> None:
    section5 = load_parameters(PRESETS / "paper_section5.yaml")
    assert isinstance(section5, EquationParameters)
    assert (section5.zeta, section5.kappa, section5.mu_star, section5.alpha_star, section5.omega) == (
        0.003, 5.4, 0.6, 1.0, 5.0)
    rig = load_parameters(PRESETS / "paper_experiment.yaml")
    assert isinstance(rig, ExperimentParameters)
    assert (rig.msd_mass_kg, rig.msd_damping_n_s_per_m, rig.msd_stiffness_n_per_m) == (5.0, 1.0, 3500.0)
    assert (rig.forcing_amplitude_n, rig.forcing_frequency_hz, rig.delay_s) == (6.0, 2.0, 0.017)
    assert (rig.beam.length_m, rig.beam.width_m, rig.beam.thickness_m) == (1.0, 0.05, 0.005)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: [unclosed", "malformed YAML"),
        ("- just a list", "expected a ROS 2 parameter file"),
        ("/**:\n  params: {}\n", "no 'ros__parameters'"),
        ("/**:\n  ros__parameters:\n    msd: {mass_kg: 5.0}\n", "missing parameter msd.damping_n_s_per_m"),
        ("/**:\n  ros__parameters:\n    equation: {zeta: 0.1, kappa: 2}\n", "missing parameter equation.mu_star"),
        ("/**:\n  ros__parameters:\n    equation: {zeta: 0.1, kappa: 2, mu_star: 0.1}\n    msd: {mass_kg: 1}\n",
         "not both"),
        ("/**:\n  ros__parameters:\n    equation: {zeta: abc, kappa: 2, mu_star: 0.1}\n", "zeta must be a real number"),
    ],
)
def test_bad_files_give_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message):
        load_parameters(path)


def test_missing_file_is_a_parameter_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="not found"):
        load_parameters(tmp_path / "nope.yaml")


@pytest.mark.parametrize(("duration", "message"), [
    (0.0, "duration_s must be > 0, got 0"), (-1.0, "duration_s must be > 0"), (float("nan"), "must be finite"),
    ("10", "must be a real number"), (0.0004, "shorter than half a sample period"),
])
def test_a_run_without_a_sample_is_refused_naming_the_duration(duration: object, message: str) -> None:
    """msd_node's duration_s and rtds_experiment's --duration go through this one rule."""
    with pytest.raises(ParameterError, match=message):
        run_sample_count(duration, 0.001)


def test_run_sample_count_rounds_to_the_sample_grid() -> None:
    assert run_sample_count(10.0, 0.001) == 10000
    assert run_sample_count(0.0006, 0.001) == 1
    assert run_sample_count(2.5, 0.002, name="--duration") == 1250
    assert run_sample_count(2.5, name="--duration") == 0  # duration checked, no sample period yet
