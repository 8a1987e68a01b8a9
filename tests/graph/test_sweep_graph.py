"""Sweeps through the node graph: ``rtds_experiment --sweep-frequency/--sweep-delay`` and ``rtds_analyze DIR``.

Each point is a full graph run (three processes, stepped mode) recorded into its own bag; the analysis
measures the steady forced amplitude of every bag (least squares at the forcing frequency) and compares it
with rtds_core's exact linear response, computed here independently of the analysis code.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from harness import EXPERIMENT, INSTALL, preset_parameters, run_isolated, single_mode_loop

from rtds_analysis.bag import custom_data
from rtds_core.parameters import TIP_VALUE_1, ExperimentParameters
from rtds_core.response import exact_steady_response
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

ANALYZE = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "rtds_analyze"
SWEEP_TIMEOUT_S = 400.0


def run_sweep(out: Path, domain_id: int, preset: str, option: str, spec: str, duration: float,
              delay: float | None = None, safety: bool = True) -> dict[str, object]:
    argv = [str(EXPERIMENT), "--preset", preset, option, spec, "--duration", repr(duration), "--mode", "stepped",
            "--domain-id", str(domain_id), "--out", str(out), "--json", *([] if safety else ["--no-safety"])]
    if delay is not None:
        argv += ["--delay", repr(delay)]
    result = run_isolated(argv, SWEEP_TIMEOUT_S, listing=out.with_name(out.name + "_shm.txt"))
    assert result.returncode == 0, result.stderr[-3000:]
    manifest: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return manifest


def analyse(folder: Path) -> dict[str, object]:
    result = subprocess.run([str(ANALYZE), str(folder), "--json"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    summary: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return summary


def exact_amplitude_m(frequency_hz: float, delay_s: float) -> float:
    params = preset_parameters("paper_experiment", delay_s)
    assert isinstance(params, ExperimentParameters)
    equation = dataclasses.replace(params, forcing_frequency_hz=frequency_hz).to_equation()
    loop = single_mode_loop(equation)
    response = exact_steady_response(loop, equation.alpha_star, equation.omega, equation.delay)
    return TIP_VALUE_1 * float(response.amplitude)


def test_frequency_sweep_of_the_rig_follows_the_exact_response(tmp_path: Path, ros_domain_id: int) -> None:
    """paper_experiment at 17 ms, 1.5-3 Hz: every point's measured amplitude within 1 % of the exact linear
    response at its own frequency, and the forcing really changed from run to run (the spectrum's peak)."""
    frequencies = [1.5, 2.25, 3.0]
    out = tmp_path / "sweep"
    manifest = run_sweep(out, ros_domain_id, "paper_experiment", "--sweep-frequency", "1.5:3:3", 40.0)
    assert manifest["ok"] and manifest["kind"] == "frequency"
    points = manifest["points"]
    assert isinstance(points, list) and [p["frequency"] for p in points] == pytest.approx(frequencies)
    for point in points:  # each bag records the parameters it ran with
        recorded = json.loads(custom_data(Path(point["bag"]))["rtds.parameters"])
        assert recorded["forcing.frequency_hz"] == pytest.approx(point["frequency"])
        assert recorded["transfer.delay_s"] == pytest.approx(0.017)
    summary = analyse(out)
    analysed = summary["points"]
    assert isinstance(analysed, list) and len(analysed) == 3
    expected = [exact_amplitude_m(f, 0.017) for f in frequencies]
    assert min(expected[1] / expected[0], expected[2] / expected[1]) > 1.1  # distinct points: a real sweep
    for point, amplitude in zip(analysed, expected, strict=True):
        print(f"\n{point['frequency']} Hz: measured {point['steady_amplitude']:.6g} m, exact {amplitude:.6g} m, "
              f"multiple scales {point['multiple_scales_amplitude']:.6g} m, strongest peak "
              f"{point['strongest_peak_frequency']:.4g} Hz")
        assert point["regime"] == "periodic"
        assert point["strongest_peak_frequency"] == pytest.approx(point["frequency"], abs=0.05)
        assert point["theory_steady_amplitude"] == pytest.approx(amplitude, rel=1e-9)
        assert point["steady_amplitude"] == pytest.approx(amplitude, rel=0.01)
    figures = summary["figures"]
    assert isinstance(figures, list) and Path(figures[0]).name == "amplitude_response.png"
    assert Path(figures[0]).stat().st_size > 10_000
    assert "| 2 | 3 |" in Path(str(summary["report"])).read_text()


def test_delay_sweep_finds_the_stability_loss(tmp_path: Path, ros_domain_id: int) -> None:
    """paper_section5 at delays 0.2 and 1.2: the first run is periodic and the theory stable, the second
    grows at the rate of the rightmost root (2 %), and has no steady amplitude."""
    out = tmp_path / "sweep"
    # a sweep into the instability, studied as such: --no-safety (the guard would stop the growing run)
    manifest = run_sweep(out, ros_domain_id, "paper_section5", "--sweep-delay", "0.2:1.2:2", 40.0, safety=False)
    assert manifest["ok"] and manifest["kind"] == "delay"
    summary = analyse(out)
    stable, growing = summary["points"]  # type: ignore[misc]
    params = preset_parameters("paper_section5", 1.2)
    root = complex(rightmost_roots(single_mode_loop(params), 1.2, count=1).roots[0])
    assert stable["delay"] == pytest.approx(0.2) and growing["delay"] == pytest.approx(1.2)
    assert stable["theory_stable"] is True and stable["regime"] == "periodic"
    assert stable["steady_amplitude"] is not None
    assert growing["theory_stable"] is False and growing["regime"] == "growing"
    assert growing["steady_amplitude"] is None and growing["relative_difference"] is None
    assert growing["growth_rate"] == pytest.approx(root.real, rel=0.02)
    assert np.isfinite(summary["max_relative_difference"])  # type: ignore[arg-type]


@pytest.mark.parametrize("arguments", [
    ["--sweep-frequency", "1:2:3", "--sweep-delay", "0.1:0.2:2"],
    ["--sweep-frequency", "2:1:3"],
    ["--sweep-delay", "0:1:3"],
])
def test_bad_sweep_options_are_refused_in_one_line(tmp_path: Path, arguments: list[str]) -> None:
    result = subprocess.run([str(EXPERIMENT), "--preset", "paper_section5", *arguments, "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) <= 3, result.stderr
    assert not (tmp_path / "sweep.json").exists()
