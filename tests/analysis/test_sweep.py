"""rtds_analysis.sweep and the sweep theory (ROS-free): synthetic bags of known amplitude, bad manifests."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from synthetic import PARAMETERS, one_line_error, run_cli, synthetic_sweep

from rtds_analysis.signals import AnalysisError
from rtds_analysis.sweep import analyse_sweep, read_manifest, write_sweep_figure, write_sweep_report
from rtds_analysis.theory_comparison import theory_amplitudes
from rtds_core.characteristic import SingleModeLoop
from rtds_core.parameters import TIP_VALUE_1, EquationParameters, parameters_from_mapping
from rtds_core.response import exact_steady_response, multiple_scales_response


def test_theory_amplitudes_of_an_equation_run_are_rtds_core_at_omega_two_pi_f() -> None:
    params = EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, alpha_star=1.0, omega=5.0, delay=0.2)
    loop = SingleModeLoop(params.zeta, params.kappa, params.mu_star, params.v)
    frequencies = np.linspace(0.7, 1.0, 7)
    exact, scales = theory_amplitudes(params, frequencies, 0.2)
    np.testing.assert_allclose(exact, exact_steady_response(loop, 1.0, 2 * np.pi * frequencies, 0.2).amplitude,
                               rtol=1e-14)
    np.testing.assert_allclose(scales, multiple_scales_response(loop, 1.0, 2 * np.pi * frequencies, 0.2).amplitude,
                               rtol=1e-14)
    delays = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(theory_amplitudes(params, 5.0 / (2 * np.pi), delays)[0],
                               exact_steady_response(loop, 1.0, 5.0, delays).amplitude, rtol=1e-14)


def test_theory_amplitudes_of_an_si_run_convert_hz_seconds_and_the_tip_displacement() -> None:
    params = parameters_from_mapping(PARAMETERS, source="test")
    for frequency, delay in [(1.5, 0.017), (3.0, 0.095)]:
        equation = dataclasses.replace(params, forcing_frequency_hz=frequency, delay_s=delay).to_equation()  # type: ignore[arg-type]
        loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
        expected = TIP_VALUE_1 * float(exact_steady_response(loop, equation.alpha_star, equation.omega,
                                                             equation.delay).amplitude)
        assert float(theory_amplitudes(params, frequency, delay)[0]) == pytest.approx(expected, rel=1e-13)




def test_a_sweep_is_analysed_point_by_point_against_the_theory(tmp_path: Path) -> None:
    synthetic_sweep(tmp_path / "sweep", [2.0, 2.0])
    moved = tmp_path / "moved"
    shutil.move(tmp_path / "sweep", moved)  # bag paths in the manifest are resolved relative to the folder
    result = analyse_sweep(moved, progress=False)
    params = parameters_from_mapping(PARAMETERS, source="test")
    exact, scales = theory_amplitudes(params, 2.0, 0.017)
    for point in result["points"]:
        assert point["steady_amplitude"] == pytest.approx(1e-3, rel=1e-3)
        assert point["theory_steady_amplitude"] == pytest.approx(float(exact), rel=1e-12)
        assert point["multiple_scales_amplitude"] == pytest.approx(float(scales), rel=1e-12)
        assert point["relative_difference"] == pytest.approx(1e-3 / float(exact) - 1.0, rel=1e-3)
        assert point["strongest_peak_frequency"] == pytest.approx(2.0, abs=0.01)
    curves = result["_curves"]
    assert curves["x"].size == curves["exact"].size > 100
    figure = write_sweep_figure(result, tmp_path)
    report = write_sweep_report(result, moved, tmp_path, figure)
    assert figure.stat().st_size > 10_000 and "| 1 | 2 | 0.017 |" in report.read_text()


@pytest.mark.graph  # starts a child process
def test_bad_manifests_are_refused(tmp_path: Path) -> None:
    with pytest.raises(AnalysisError, match="not a sweep manifest"):
        read_manifest(tmp_path)
    (tmp_path / "sweep.json").write_text(json.dumps({"kind": "height", "points": [{"bag": "x"}]}))
    with pytest.raises(AnalysisError, match="kind must be"):
        read_manifest(tmp_path)
    (tmp_path / "sweep.json").write_text(json.dumps({"kind": "delay", "points": [{"index": 0, "bag": None}]}))
    with pytest.raises(AnalysisError, match=r"points \[0\] have no bag"):
        read_manifest(tmp_path)
    (tmp_path / "sweep.json").write_text("{not json")
    one_line_error(run_cli(str(tmp_path)), "not a sweep manifest")
