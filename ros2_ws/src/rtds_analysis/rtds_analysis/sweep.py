"""Sweeps: the amplitude response of a set of recorded runs against the theory (the paper's figure 8).

``rtds_experiment --sweep-frequency F1:F2:N`` (or ``--sweep-delay D1:D2:N``) runs the graph once per point
and writes ``sweep.json`` next to the points' bags; ``rtds_analyze DIR`` (DIR holding ``sweep.json``)
analyses every bag like a single run and writes, into ``DIR/analysis`` (or --out):

* ``amplitude_response.png``: the measured steady forced amplitude of the commanded interface displacement
  (stars) against the forcing frequency (or the delay), with the exact linear response and the corrected
  multiple-scales curve (3.9) of rtds_core at the points' loop delay (frequency sweep) or frequency (delay
  sweep); growing runs have no steady amplitude and are marked on the axis;
* ``sweep_report.md`` (table: point, frequency, delay, regime, measured and theory amplitudes, relative
  difference) and ``sweep_analysis.json`` (the same as JSON, also printed by --json).

Frequencies in cycles per time unit (Hz for SI runs); amplitudes in the run's displacement unit (m for SI).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rtds_analysis.run_analysis import analyse
from rtds_analysis.run_data import read_run, run_parameters
from rtds_analysis.signals import AnalysisError
from rtds_analysis.theory_comparison import theory_amplitudes
from rtds_core.parameters import in_si_units

MANIFEST = "sweep.json"  # the manifest rtds_experiment --sweep-* writes
CURVE_POINTS = 400


def is_sweep(path: Path) -> bool:
    return path.is_dir() and (path / MANIFEST).is_file()


def read_manifest(folder: Path) -> dict[str, Any]:
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        points = manifest["points"]
        kind = manifest["kind"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise AnalysisError(f"{folder / MANIFEST} is not a sweep manifest ({error})") from None
    if kind not in ("frequency", "delay") or not points:
        raise AnalysisError(f"{folder / MANIFEST}: kind must be frequency or delay, with points")
    missing = [p.get("index") for p in points if not p.get("bag")]
    if missing:
        raise AnalysisError(f"{folder / MANIFEST}: points {missing} have no bag (run without --no-bag)")
    return dict(manifest)


def _bag_path(folder: Path, recorded: str) -> Path:
    """The point's bag: as recorded, else relative to the sweep folder (a moved or copied sweep)."""
    path = Path(recorded)
    if path.exists():
        return path
    return folder / path.parent.name / path.name


def analyse_sweep(folder: Path, progress: bool = True) -> dict[str, Any]:
    """Analyse every point of the sweep in ``folder``; JSON-ready dict (plus "_curves" arrays)."""
    manifest = read_manifest(folder)
    kind = manifest["kind"]
    points: list[dict[str, Any]] = []
    params = None
    total = len(manifest["points"])
    for number, point in enumerate(manifest["points"], start=1):
        bag = _bag_path(folder, point["bag"])
        data = read_run(bag, progress=False)
        params = run_parameters(data, None)
        if params is None:
            raise AnalysisError(f"{bag}: no run parameters in the bag's custom data")
        result = analyse(data, params)
        exact, scales = theory_amplitudes(params, point["frequency"], result["loop_delay"])
        measured = result["steady_amplitude"]
        points.append({
            "index": point["index"], "bag": str(bag), "frequency": point["frequency"],
            "delay": point["delay"], "loop_delay": result["loop_delay"], "regime": result["regime"],
            "steady_amplitude": measured, "theory_steady_amplitude": float(exact),
            "multiple_scales_amplitude": float(scales),
            "relative_difference": (None if measured is None else float(measured / exact - 1.0)),
            "theory_stable": result["theory_stable"], "growth_rate": result["growth_rate"],
            "strongest_peak_frequency": result["peaks"][0]["frequency"] if result["peaks"] else None,
            "mode": result["mode"],
        })
        if progress:
            print(f"\r[sweep] {number}/{total} analysed", end="", flush=True)
    if progress:
        print(flush=True)
    assert params is not None
    swept = np.array([p[kind] for p in points])
    curve_x = np.linspace(swept.min(), swept.max(), CURVE_POINTS)
    if kind == "frequency":  # at the loop delay the points were run at (their median)
        fixed = float(np.median([p["loop_delay"] for p in points]))
        exact_curve, scales_curve = theory_amplitudes(params, curve_x, fixed)
    else:  # delay sweep: the theory at the nominal delays, at the sweep's forcing frequency
        fixed = float(points[0]["frequency"])
        exact_curve, scales_curve = theory_amplitudes(params, fixed, curve_x)
    worst = [abs(p["relative_difference"]) for p in points if p["relative_difference"] is not None]
    return {
        "kind": kind,
        "units": "SI" if in_si_units(params) else "equation",
        "fixed": {"delay" if kind == "frequency" else "frequency": fixed},
        "points": points,
        "max_relative_difference": max(worst) if worst else None,
        "_curves": {"x": curve_x, "exact": exact_curve, "multiple_scales": scales_curve},
    }


def sweep_figure(result: dict[str, Any], run: str = "") -> Any:
    """The amplitude response figure of a sweep (matplotlib Figure): mm against Hz (or s) for SI runs, the
    equation's units otherwise; the title names ``run`` (the sweep folder), the fixed delay or frequency
    and the mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rtds_core.plots import legend_outside, plot_units, run_title

    units = plot_units(result["units"] == "SI")
    scale = units.length_per_unit
    kind = result["kind"]
    curves = result["_curves"]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(curves["x"], scale * curves["exact"], "k-", lw=1.2, label="exact linear response\n(rtds_core)")
    ax.plot(curves["x"], scale * curves["multiple_scales"], "C0--", lw=1.0,
            label="multiple scales,\ncorrected (3.9)")
    steady = [p for p in result["points"] if p["steady_amplitude"] is not None]
    ax.plot([p[kind] for p in steady], [scale * p["steady_amplitude"] for p in steady], "r*", ms=10,
            label="node graph (measured)")
    growing = [p for p in result["points"] if p["steady_amplitude"] is None]
    if growing:
        ax.plot([p[kind] for p in growing], [scale * float(np.nanmin(curves["exact"]))] * len(growing), "rx", ms=9,
                label="node graph: growing\n(no steady amplitude)")
    ax.set_yscale("log")
    ax.set_xlabel(f"forcing frequency ({units.frequency})" if kind == "frequency" else f"delay ({units.time})")
    ax.set_ylabel(f"steady amplitude of u ({units.length})")
    modes = sorted({str(p["mode"]) for p in result["points"] if p.get("mode")})
    fixed_name, fixed_value = next(iter(result["fixed"].items()))
    if fixed_name == "delay":
        title = run_title("amplitude response (frequency sweep)", run, fixed_value, units, ", ".join(modes))
    else:
        title = run_title(f"amplitude response (delay sweep), forcing {fixed_value:.4g} {units.frequency}", run,
                          None, units, ", ".join(modes))
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    legend_outside(ax)
    return fig


def write_sweep_figure(result: dict[str, Any], out: Path, run: str = "") -> Path:
    """sweep_figure saved as ``amplitude_response.png`` in ``out``."""
    from rtds_core.plots import save_figure

    return save_figure(sweep_figure(result, run), out / "amplitude_response.png")


def write_sweep_report(result: dict[str, Any], folder: Path, out: Path, figure: Path) -> Path:
    def fmt(value: Any) -> str:
        return "-" if value is None else (f"{value:.6g}" if isinstance(value, float) else str(value))

    lines = [f"# Sweep `{folder}` ({result['kind']})", "",
             "| point | frequency | delay | loop delay | regime | measured amplitude | exact theory | "
             "multiple scales | measured/exact - 1 |", "|---|---|---|---|---|---|---|---|---|"]
    for p in result["points"]:
        lines.append("| " + " | ".join(fmt(p[k]) for k in (
            "index", "frequency", "delay", "loop_delay", "regime", "steady_amplitude", "theory_steady_amplitude",
            "multiple_scales_amplitude", "relative_difference")) + " |")
    lines += ["", f"Largest |measured/exact - 1|: {fmt(result['max_relative_difference'])}.",
              "Frequencies in cycles per time unit (Hz for SI runs); amplitudes in the run's displacement unit.",
              "", f"![amplitude response]({figure.name})", ""]
    path = out / "sweep_report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def public_sweep(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if not k.startswith("_")}
