"""rtds_theory: the installed executable, its JSON contract, units and one-line errors."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtds_core.characteristic import SingleModeLoop
from rtds_core.cli import main
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.linear_model import LinearModel
from rtds_core.parameters import (
    ExperimentParameters,
    LinearExperiment,
    experiment_from_mapping,
    load_parameters,
    read_ros_parameter_file,
)
from rtds_core.stability import argument_principle_count, rightmost_roots
from rtds_core.tip_substructure import TipSubstructure

REPO = Path(__file__).resolve().parents[2]
EXECUTABLE = REPO / "ros2_ws" / "install" / "rtds_core" / "lib" / "rtds_core" / "rtds_theory"
PRESETS = REPO / "ros2_ws" / "src" / "rtds_bringup" / "config"
SECTION5_ARGS = ["--zeta", "0.003", "--kappa", "5.4", "--mu-star", "0.6"]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(EXECUTABLE), *args], capture_output=True, text=True, timeout=120, check=False)


@pytest.mark.graph  # the installed executable (make setup builds it)
def test_installed_executable_prints_crossings_json() -> None:
    result = _run("crossings", *SECTION5_ARGS, "--max-delay", "3", "--json")
    assert result.returncode == 0, result.stderr
    payload = json.loads(result.stdout)
    delays = [c["delay"] for c in payload["crossings"]]
    assert delays == sorted(delays) and len(delays) == 6
    loop = SingleModeLoop(0.003, 5.4, 0.6)
    for c in payload["crossings"]:
        assert c["direction"] in ("destabilising", "stabilising")
        assert abs(complex(loop.characteristic(1j * c["angular_frequency"], c["delay"]))) < 1e-10


@pytest.mark.graph  # the installed executable (make setup builds it)
def test_installed_executable_bad_argument_is_one_line_exit_2() -> None:
    result = _run("roots", *SECTION5_ARGS, "--delay", "minus-one")
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr


def test_roots_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["roots", *SECTION5_ARGS, "--delay", "0.9", "--count", "4", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    roots = payload["roots"]
    assert len(roots) == 4 and payload["unstable_count"] == 2
    assert all(r["imag"] >= 0 for r in roots)
    assert [r["real"] for r in roots] == sorted((r["real"] for r in roots), reverse=True)
    loop = SingleModeLoop(0.003, 5.4, 0.6)
    for r in roots:
        assert abs(complex(loop.characteristic(complex(r["real"], r["imag"]), 0.9))) < 1e-10


def test_v_option_changes_the_delayed_stiffness(capsys: pytest.CaptureFixture[str]) -> None:
    main(["crossings", *SECTION5_ARGS, "--v", "3.0", "--max-delay", "3", "--json"])
    payload = json.loads(capsys.readouterr().out)
    loop = SingleModeLoop(0.003, 5.4, 0.6, 3.0)
    for c in payload["crossings"]:
        assert abs(complex(loop.characteristic(1j * c["angular_frequency"], c["delay"]))) < 1e-10


def test_physical_params_answer_in_seconds_and_hz(capsys: pytest.CaptureFixture[str]) -> None:
    preset = PRESETS / "paper_experiment.yaml"
    assert main(["roots", "--params", str(preset), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    rig = load_parameters(preset)
    assert isinstance(rig, ExperimentParameters)
    assert payload["delay"] == pytest.approx(0.017)
    eq = rig.to_equation()
    omega0 = rig.beam.reference_angular_frequency_rad_per_s
    first = payload["roots"][0]
    # the dimensional root divided by omega_0 is a root of the nondimensional equation
    s = complex(first["real"], first["imag"]) / omega0
    assert abs(complex(SingleModeLoop(eq.zeta, eq.kappa, eq.mu_star).characteristic(s, eq.delay))) < 1e-10
    assert first["frequency_hz"] == pytest.approx(first["imag"] / (2 * math.pi))


def test_param_file_delay_override_is_in_seconds(capsys: pytest.CaptureFixture[str]) -> None:
    main(["roots", "--params", str(PRESETS / "paper_experiment.yaml"), "--delay", "0.05", "--json"])
    assert json.loads(capsys.readouterr().out)["delay"] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "argv",
    [
        ["roots", "--kappa", "5.4", "--delay", "1"],
        ["roots", *SECTION5_ARGS],
        ["roots", "--zeta", "0.003", "--kappa", "5.4", "--mu-star", "1.0", "--delay", "1"],
        ["roots", *SECTION5_ARGS, "--delay", "nan"],
        ["roots", *SECTION5_ARGS, "--delay", "-1"],
        ["crossings", *SECTION5_ARGS, "--max-delay", "0"],
        ["chart", *SECTION5_ARGS, "--delay-range", "3:1:10"],
        ["roots", "--params", "/no/such/file.yaml", "--delay", "1"],
        ["roots", "--params", str(PRESETS / "paper_section5.yaml"), "--zeta", "0.1"],
        ["roots", *SECTION5_ARGS, "--delay", "0.5", "--actuator-lag", "0.1"],
        ["roots", *SECTION5_ARGS, "--delay", "0.5", "--compensation-order", "2"],  # neutral gain >= 1, no lag
        ["roots", *SECTION5_ARGS, "--delay", "0.5", "--compensation-order", "1", "--compensation-spacing-samples", "0"],
        ["chart", *SECTION5_ARGS, "--compensation-order", "1", "--actuator-lag", "0.1"],  # 250000 points
        ["roots", *SECTION5_ARGS, "--delay", "0.5", "--compensation-order", "1", "--servo-frequency", "10",
         "--actuator-lag", "0.1"],  # two actuator models
        ["nonsense"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtds_theory: error:")


def test_chart_writes_png_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chart", *SECTION5_ARGS, "--delay-range", "0.05:3:60", "--mu-star-range", "0:0.95:40",
                 "--out", str(tmp_path), "--json", "--rows"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert Path(payload["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "stability_chart.json").exists()
    row = next(r for r in payload["rows"] if abs(r["mu_star"] - 0.6) < 0.02)
    assert row["switch_delays"], "mu* near 0.6 switches stability within 0..3"


def test_response_writes_png_and_matches_theory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["response", *SECTION5_ARGS, "--delays", "0.2", "--omega-range", "4:7:31", "--out",
                 str(tmp_path), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    loop = SingleModeLoop(0.003, 5.4, 0.6)
    omega = np.array(payload["angular_frequency"])
    exact = np.array(payload["series"][0]["exact_amplitude"])
    np.testing.assert_allclose(exact, 1.0 / np.abs(loop.characteristic(1j * omega, 0.2)), rtol=1e-12)
    assert Path(payload["png"]).exists()


def test_report_for_section5(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", "--params", str(PRESETS / "paper_section5.yaml"), "--delays", "0.9", "--out",
                 str(tmp_path), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert Path(payload["report"]).exists()
    by_delay = {round(r["delay"], 6): r for r in payload["delays"]}
    assert by_delay[0.2]["stable"] and not by_delay[0.9]["stable"]
    # the simulated growth rate is the rightmost root's real part
    assert by_delay[0.9]["growth_rate_simulated"] == pytest.approx(by_delay[0.9]["rightmost_root"]["real"], rel=1e-3)
    assert by_delay[0.2]["steady_amplitude_simulated"] == pytest.approx(by_delay[0.2]["steady_amplitude_exact"],
                                                                        rel=1e-4)
    for figure in payload["figures"].values():
        assert Path(figure).read_bytes()[:4] == b"\x89PNG"


def test_compensated_roots_are_those_of_the_transfer_chain(capsys: pytest.CaptureFixture[str]) -> None:
    """--compensation-* and --actuator-lag give CompensatedLoop's roots, built as transfer_node builds its chain
    (TransferDynamics, spacing in samples of the preset's sample period)."""
    from rtds_core.compensation import TransferDynamics
    from rtds_core.stability import rightmost_roots

    preset = str(PRESETS / "paper_section5.yaml")
    assert main(["roots", "--params", preset, "--delay", "0.45", "--compensation-order", "2", "--compensation-horizon",
                 "0.1071", "--compensation-spacing-samples", "100", "--actuator-lag", "0.3", "--count", "2",
                 "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    loop = TransferDynamics(2, 0.1071, 100, 0.3).theory(SingleModeLoop(0.003, 5.4, 0.6), 0.45, 0.001)
    expected = rightmost_roots(loop, 0.45, 2).roots
    np.testing.assert_allclose([complex(r["real"], r["imag"]) for r in payload["roots"]], expected, atol=1e-12)
    assert payload["stable"] is True
    assert payload["compensation"]["prediction_weights"] == pytest.approx(list(loop.prediction_weights))
    assert payload["compensation"]["point_spacing"] == pytest.approx(0.1)
    # the plain loop at that delay is unstable: the options did change the answer
    assert main(["roots", "--params", preset, "--delay", "0.45", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stable"] is False


def test_physical_compensated_roots_are_in_seconds(capsys: pytest.CaptureFixture[str]) -> None:
    preset = str(PRESETS / "paper_experiment.yaml")
    assert main(["roots", "--params", preset, "--compensation-order", "2", "--compensation-spacing-samples", "10",
                 "--actuator-lag", "0.002", "--count", "1", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    root = payload["roots"][0]
    assert root["real"] == pytest.approx(2.8368, rel=1e-3) and root["frequency_hz"] == pytest.approx(33.37, rel=1e-3)
    assert payload["compensation"]["point_spacing"] == pytest.approx(0.01)
    assert payload["compensation"]["actuator_time_constant"] == pytest.approx(0.002)


def test_compensated_chart_agrees_with_roots_point_by_point(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chart", *SECTION5_ARGS, "--delay-range", "0.3:0.6:7", "--mu-star-range", "0.2:0.6:3",
                 "--compensation-order", "1", "--compensation-horizon", "0.05", "--compensation-spacing-samples", "200",
                 "--actuator-lag", "0.05", "--out", str(tmp_path), "--json", "--rows"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert Path(payload["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from rtds_core.compensation import TransferDynamics
    from rtds_core.stability import rightmost_roots

    stable = []
    for mu in (0.2, 0.4, 0.6):
        for delay in np.linspace(0.3, 0.6, 7):
            loop = TransferDynamics(1, 0.05, 200, 0.05).theory(SingleModeLoop(0.003, 5.4, mu), float(delay), 0.001)
            stable.append(rightmost_roots(loop, float(delay), 1).unstable_count == 0)
    assert payload["stable_fraction"] == pytest.approx(np.mean(stable))
    assert 0.0 < payload["stable_fraction"] < 1.0


THREE_STOREY_PRESET = """# a three-storey shear frame (2 kg floors, 4 kN/m storeys), the beam on its roof
/**:
  ros__parameters:
    sample_period_s: 0.001
    beam: {youngs_modulus_pa: 2.1e+11, density_kg_per_m3: 7850.0, length_m: 1.0, width_m: 0.05, thickness_m: 0.005}
    numerical:
      mass_matrix_kg: [2.0, 0.0, 0.0,  0.0, 2.0, 0.0,  0.0, 0.0, 2.0]
      damping_matrix_n_s_per_m: [%s]
      stiffness_matrix_n_per_m: [8000.0, -4000.0, 0.0,  -4000.0, 8000.0, -4000.0,  0.0, -4000.0, 4000.0]
      interface_dof: 2
      load_vector: [1.0, 0.75, 0.5]
    forcing: {amplitude_n: 3.0, frequency_hz: 2.0}
    transfer: {delay_s: 0.017}
"""


def _three_storey_model() -> LinearModel:
    mass = np.eye(3) * 2.0
    stiffness = np.array([[8000.0, -4000.0, 0.0], [-4000.0, 8000.0, -4000.0], [0.0, -4000.0, 4000.0]])
    return LinearModel(mass, 0.5 * mass + 1e-4 * stiffness, stiffness, 2, np.array([1.0, 0.75, 0.5]))


def _three_storey(tmp_path: Path) -> tuple[Path, LinearLoop]:
    model = _three_storey_model()
    path = tmp_path / "three_storey.yaml"
    path.write_text(THREE_STOREY_PRESET % ", ".join(repr(float(v)) for v in model.damping_matrix_n_s_per_m.ravel()))
    return path, LinearLoop.from_experiment(model, load_parameters(PRESETS / "paper_experiment.yaml").beam)


def test_an_n_dof_preset_answers_crossings_and_roots_in_seconds(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    path, loop = _three_storey(tmp_path)
    assert main(["crossings", "--params", str(path), "--max-delay", "0.03", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["units"]["delay"] == "s" and payload["crossings"]
    for c in payload["crossings"]:  # each a root on the imaginary axis, in SI
        s = 1j * c["angular_frequency"] * loop.time_unit_s
        assert abs(complex(loop.characteristic(s, c["delay"] / loop.time_unit_s))) < 1e-9
        assert c["frequency_hz"] == pytest.approx(c["angular_frequency"] / (2 * math.pi))
    assert main(["roots", "--params", str(path), "--count", "2", "--json"]) == 0  # at the preset's 17 ms
    roots = json.loads(capsys.readouterr().out)
    assert roots["delay"] == pytest.approx(0.017)
    report = rightmost_roots(loop, 0.017 / loop.time_unit_s, 2)
    assert roots["unstable_count"] == report.unstable_count
    assert roots["roots"][0]["real"] == pytest.approx(report.roots[0].real / loop.time_unit_s, rel=1e-12)


@pytest.mark.parametrize(("options", "tip"), [
    (["--modes", "2"], lambda beam: TipSubstructure.modal(beam, 2)),
    (["--fe-elements", "4", "--fe-damping", "0.02"], lambda beam: TipSubstructure.finite_element(beam, 4, 0.02)),
])
def test_an_n_dof_preset_takes_the_n_mode_or_the_fe_beam(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         options: list[str], tip: Any) -> None:
    path, single = _three_storey(tmp_path)
    beam = load_parameters(PRESETS / "paper_experiment.yaml").beam
    loop = LinearLoop.from_experiment(_three_storey_model(), beam, tip(beam))
    assert main(["roots", "--params", str(path), "--count", "2", "--json", *options]) == 0
    roots = json.loads(capsys.readouterr().out)
    report = rightmost_roots(loop, 0.017 / loop.time_unit_s, 2)
    assert roots["unstable_count"] == report.unstable_count
    assert roots["roots"][0]["real"] == pytest.approx(report.roots[0].real / loop.time_unit_s, rel=1e-9)
    # ... a different answer from the single mode's: the second beam mode is in the loop
    assert roots["roots"][0]["imag"] > 100.0 > rightmost_roots(single, 0.017 / single.time_unit_s, 1).roots[0].imag \
        / single.time_unit_s


@pytest.mark.parametrize(("preset", "options", "message"), [
    ("three", ["--modes", "2", "--fe-elements", "4"], "give --modes or --fe-elements, not both"),
    ("three", ["--fe-damping", "0.02"], "--fe-damping needs --fe-elements"),
    ("three", ["--fe-elements", "0"], "--fe-elements must be 1..200 (as beam_node's fe.element_count), got 0"),
    ("msd", ["--fe-elements", "4"], "--fe-elements is modelled for numerical.* presets; an MSD is their 1-DOF case"),
])
def test_bad_beam_options_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], preset: str,
                                       options: list[str], message: str) -> None:
    path = _three_storey(tmp_path)[0] if preset == "three" else PRESETS / "paper_experiment.yaml"
    assert main(["roots", "--params", str(path), *options]) == 2
    error = capsys.readouterr().err.splitlines()
    assert len(error) == 1 and error[0].startswith(f"rtds_theory: error: {message}"), error


def test_an_n_dof_preset_is_refused_in_one_line_by_the_report(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = _three_storey(tmp_path)
    assert main(["report", "--params", str(path), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert error == ("rtds_theory: error: report supports msd.* presets and the equation options; for a "
                     "numerical.* (n-DOF) preset use crossings, roots, chart and response\n")


@pytest.mark.parametrize(("parameter", "values", "label"), [
    ("numerical.stiffness_matrix_n_per_m", (0.6, 1.4, 3), "scale of K (dimensionless)"),
    ("beam.thickness_m", (0.004, 0.006, 3), "beam.thickness_m (m)"),
])
def test_an_n_dof_chart_is_the_argument_principles_count_at_every_point(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], saved_figures: dict[str, Any], figure_check: Any,
        parameter: str, values: tuple[float, float, int], label: str) -> None:
    """Stability over (delay, one parameter), point by point from the rightmost roots; checked here by the
    winding number of the determinant form (another method) at every grid point, each row its own loop."""
    path, _ = _three_storey(tmp_path)
    assert main(["chart", "--params", str(path), "--parameter", parameter, "--parameter-range",
                 ":".join(map(str, values)), "--delay-range", "0.004:0.03:6", "--rows", "--out",
                 str(tmp_path / "out")]) == 0
    payload = json.loads((tmp_path / "out" / "stability_chart.json").read_text())
    assert payload["parameter"] == parameter and payload["grid"] == [6, values[2]]
    preset = read_ros_parameter_file(path)
    delays = np.linspace(0.004, 0.03, 6)
    grid = []
    for row, value in zip(payload["rows"], np.linspace(*values[:2], values[2]), strict=True):
        changed = dict(preset)
        changed[parameter] = [v * value for v in preset[parameter]] if isinstance(preset[parameter], list) \
            else float(value)
        params = experiment_from_mapping(changed)
        assert isinstance(params, LinearExperiment)
        loop = LinearLoop.from_experiment(params.model, params.beam)
        stable = [argument_principle_count(loop, d / loop.time_unit_s) == 0 for d in delays]
        grid.append(stable)
        assert row["value"] == pytest.approx(value)
        assert row["stable_fraction"] == pytest.approx(np.mean(stable)), (value, row)
    assert 0.0 < np.mean(grid) < 1.0  # the chart has both regions
    fig = saved_figures["stability_chart"]
    assert figure_check.problems(fig) == []
    assert fig.axes[0].get_ylabel() == label and "three_storey" in figure_check.titles(fig)


@pytest.mark.parametrize(("options", "message"), [
    ([], "chart of a numerical.* preset needs --parameter NAME"),
    (["--parameter", "beam.colour", "--parameter-range", "1:2:2"], "--parameter beam.colour: not a number or a matrix"),
    (["--parameter", "numerical.interface_dof", "--parameter-range", "0:2:3"],
     "--parameter numerical.interface_dof: the loop's stability does not depend on it continuously"),
    (["--parameter", "numerical.mass_matrix_kg", "--parameter-range", "0:1:2"], "numerical.mass_matrix_kg"),
])
def test_bad_n_dof_chart_options_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              options: list[str], message: str) -> None:
    path, _ = _three_storey(tmp_path)
    assert main(["chart", "--params", str(path), "--delay-range", "0.004:0.03:3", *options, "--out",
                 str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.splitlines()
    assert len(error) == 1 and error[0].startswith("rtds_theory: error: ") and message in error[0], error


def test_an_msd_chart_refuses_the_n_dof_parameter_axis(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["chart", "--params", str(PRESETS / "paper_experiment.yaml"), "--parameter", "beam.length_m",
                 "--parameter-range", "0.9:1.1:3", "--out", str(tmp_path / "out")]) == 2
    assert "--parameter is for numerical.* (n-DOF) presets" in capsys.readouterr().err


def test_an_n_dof_response_gives_every_dof_the_forced_response_in_a_readable_figure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], saved_figures: dict[str, Any],
        figure_check: Any) -> None:
    path, loop = _three_storey(tmp_path)
    assert main(["response", "--params", str(path), "--delays", "0.005", "0.017", "--omega-range", "6:30:25",
                 "--out", str(tmp_path / "out"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    frequency_hz = np.array(payload["frequency_hz"])
    np.testing.assert_allclose(frequency_hz, np.linspace(6, 30, 25) / (2 * math.pi), rtol=1e-12)
    assert [series["delay"] for series in payload["series"]] == [0.005, 0.017]
    for series in payload["series"]:
        assert series["stable"] == (rightmost_roots(loop, series["delay"] / loop.time_unit_s, 1).unstable_count == 0)
        assert sorted(series["amplitude_m"]) == ["0", "1", "2"]
        for f, *amplitudes in zip(frequency_hz, *(series["amplitude_m"][str(d)] for d in range(3)), strict=True):
            np.testing.assert_allclose(amplitudes, np.abs(forced_response_m(loop, f, series["delay"], 3.0)),
                                       rtol=1e-12)
    fig = saved_figures["amplitude_response"]
    assert figure_check.problems(fig) == []
    assert "three_storey" in figure_check.titles(fig)
