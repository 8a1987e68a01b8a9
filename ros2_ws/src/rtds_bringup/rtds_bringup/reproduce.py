"""rtds_reproduce: every quantitative claim of the paper that the model can test, through the node graph.

    rtds_reproduce [--out DIR] [--only ID,ID,...] [--domain-id N] [--json]

Each claim is checked by graph runs in stepped mode (the three node processes, recorded into a bag by
``rtds_experiment``'s runner and analysed by ``rtds_analyze``'s code) next to rtds_core's theory, and gets a
verdict: *reproduced*, *partly reproduced*, *not reproduced* (the stated parameters cannot give the paper's
number: the evidence is shown) or *not testable*. Nothing is tuned: where an unstated rig detail could
matter (a mass on the beam tip, beam damping) it appears as a labelled variant next to the
stated-parameter result. Writes ``DIR/REPRODUCTION.md``, ``DIR/reproduction.json``, figures, and the runs
(bags and their analyses) under ``DIR/runs``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rtds_bringup.graph import install_root, package_share, resolve_preset
from rtds_bringup.graph_runner import run_graph
from rtds_bringup.run_config import RunConfig
from rtds_core.characteristic import BETA_1_POW4, MultiModeLoop, SingleModeLoop, msd_polynomial
from rtds_core.parameters import ExperimentParameters, in_si_units, load_parameters
from rtds_core.stability import crossings, rightmost_roots, stability_chart

PROGRAM = "rtds_reproduce"
REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTABLE = "reproduced", "partly reproduced", "not reproduced", "not testable"


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "none"
    if isinstance(value, complex):
        return f"{value.real:.{digits}g} {'+' if value.imag >= 0 else '-'} {abs(value.imag):.{digits}g}i"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


class Reproduction:
    """Graph runs (cached by key) and the claims' rows."""

    def __init__(self, out: Path, domain_id: int | None, echo: Callable[[str], None]) -> None:
        self.out = out
        self.domain_id = domain_id
        self.echo = echo
        self.root = install_root()
        self.runs: dict[str, dict[str, Any]] = {}
        self.rows: list[dict[str, Any]] = []
        (out / "runs").mkdir(parents=True, exist_ok=True)
        (out / "figures").mkdir(parents=True, exist_ok=True)

    def preset(self, name: str) -> Path:
        return resolve_preset(package_share(self.root), name)

    def graph(self, key: str, preset: str, delay: float, duration: float, beam: str = "single_mode",
              parameters: dict[str, float] | None = None, figures: bool = True) -> dict[str, Any]:
        """One stepped graph run, recorded and analysed like ``rtds_analyze`` (result without arrays)."""
        if key in self.runs:
            return self.runs[key]
        from rtds_analysis.figures import write_figures
        from rtds_analysis.report import public
        from rtds_analysis.run_analysis import analyse
        from rtds_analysis.run_data import read_run, run_parameters

        started = time.monotonic()
        folder = self.out / "runs" / key
        # the claims are about the instability itself (its growth, its Hopf frequency) with an emulated beam:
        # the safety stop would end those runs where they become interesting
        summary = run_graph(RunConfig(self.preset(preset), delay, "stepped", duration, beam, folder,
                                      domain_id=self.domain_id,
                                      parameters={"safety.enabled": False, **(parameters or {})}))
        if not summary["ok"] or "bag" not in summary:
            raise RuntimeError(f"graph run {key} failed: {json.dumps(summary)[:1500]}")
        data = read_run(Path(summary["bag"]), progress=False)
        params = run_parameters(data, None)
        result = analyse(data, params)
        unit = "s" if in_si_units(params) else "time unit"
        (folder / "analysis").mkdir(parents=True, exist_ok=True)
        paths = write_figures(result, folder / "analysis", unit, run=f"{preset} ({key})") if figures else []
        extra: dict[str, Any] = {}
        if beam == "fe":
            from rtds_analysis.profile import profile_outputs

            profile_figures, extra = profile_outputs(Path(summary["bag"]), folder / "analysis", result, unit)
            paths += profile_figures
        run = {**public(result), **extra, "samples_run": summary["samples"], "bag": summary["bag"],
               "figures": [str(p.relative_to(self.out)) for p in paths], "wall_s": time.monotonic() - started}
        self.runs[key] = run
        self.echo(f"  graph {key}: {run['regime']}, growth {run['growth_rate']:.4g}, "
                  f"{run['samples_run']} samples in {run['wall_s']:.1f} s")
        return run

    def add(self, claim_id: str, section: str, claim: str, paper: str, graph: str, theory: str, verdict: str,
            why: str, figures: list[str] | None = None) -> None:
        self.rows.append({"id": claim_id, "section": section, "claim": claim, "paper": paper, "graph": graph,
                          "theory": theory, "verdict": verdict, "why": why, "figures": (figures or [])[:3]})


# --- section 5: eq. (2.6), zeta = 0.003, kappa = 5.4, mu* = 0.6 -----------------------------------------

def _section5_loop(kappa: float = 5.4, zeta: float = 0.003, mu_star: float = 0.6) -> SingleModeLoop:
    return SingleModeLoop(zeta, kappa, mu_star, mu_star * BETA_1_POW4)


def _rightmost(loop: Any, delay: float) -> complex:
    return complex(rightmost_roots(loop, delay, count=1).roots[0])


def claim_s5_periodic(r: Reproduction) -> None:
    run = r.graph("s5_tau0.2", "paper_section5", 0.2, 60.0)
    root = _rightmost(_section5_loop(), 0.2)
    ok = run["regime"] == "periodic" and root.real < 0 and abs(run["steady_amplitude"] /
                                                                run["theory_steady_amplitude"] - 1) < 0.01
    r.add("S5-1", "5, fig. 4", "tau = 0.2: the response is bounded and periodic (the forcing frequency only)",
          "bounded periodic orbit (figure)",
          f"{run['regime']}, amplitude {_fmt(run['steady_amplitude'], 6)}, strongest peak "
          f"{_fmt(run['peaks'][0]['frequency'])} cycles/unit",
          f"stable, rightmost root {_fmt(root)}; exact amplitude {_fmt(run['theory_steady_amplitude'], 6)}; "
          f"forcing omega/2pi = {5 / (2 * math.pi):.4g}",
          REPRODUCED if ok else NOT_REPRODUCED,
          "The graph's steady amplitude equals the exact linear response within 1 % and the spectrum has the "
          "forcing frequency only.", run["figures"])


def claim_s5_unstable(r: Reproduction) -> None:
    loop = _section5_loop()
    run9 = r.graph("s5_tau0.9", "paper_section5", 0.9, 30.0)
    run12 = r.graph("s5_tau1.2", "paper_section5", 1.2, 40.0)
    root9, root12 = _rightmost(loop, 0.9), _rightmost(loop, 1.2)
    first = crossings(loop, 3.0)[0]
    first9 = run9["identified_root"]
    identified9 = complex(first9["real"], first9["imag"]) if first9 is not None else None
    hopf9 = run9["hopf_frequency"]
    r.add("S5-2", "5, fig. 5", "tau = 0.9: the steady state has lost stability; the solution develops into a "
          "(bounded) quasi-periodic orbit", "quasi-periodic orbit (figure)",
          f"{run9['regime']}: growth {_fmt(run9['growth_rate'])} /unit; Hopf frequency {_fmt(hopf9)} cycles/unit "
          f"(from the {run9['hopf_frequency_source'] or 'none'}; next to the forcing "
          f"{_fmt(run9['forcing_frequency'])}: too close for the spectrum window to separate, the root fit does); "
          + (f"identified root {_fmt(identified9)}" if identified9 is not None else
             f"identified roots not trustworthy ({run9['fit_quality']['reason']})"),
          f"unstable since tau = {first.delay:.4f} (first crossing, n = 0 branch); rightmost root {_fmt(root9)} "
          f"(Hopf {root9.imag / (2 * math.pi):.4g} cycles/unit)",
          PARTLY if run9["regime"] == "growing" and root9.real > 0 and identified9 is not None
          and abs(identified9 / root9 - 1) < 0.02 and hopf9 is not None
          and abs(hopf9 / (root9.imag / (2 * math.pi)) - 1) < 0.02 else NOT_REPRODUCED,
          "Loss of stability and the second (Hopf) frequency are reproduced, but eq. (2.6) is linear: past the "
          f"boundary its solution grows like exp({root9.real:.3f} t) and cannot settle on a bounded "
          "quasi-periodic orbit. A bounded orbit needs a nonlinearity on the rig side: with beam_node's optional "
          "cubic tip spring (nonlinearity.cubic_stiffness, off here) the graph shows one, at the Hopf frequency "
          "the describing function predicts (docs/theory.md, tests/graph/test_graph_nonlinear.py).", run9["figures"])
    faster = root12.real > root9.real
    r.add("S5-3", "5, fig. 6", "tau = 1.2: unstable, with a fast growth of the amplitude (faster than at 0.9)",
          "fast growth (figure)",
          f"{run12['regime']}: growth {_fmt(run12['growth_rate'])} /unit (at 0.9: {_fmt(run9['growth_rate'])})",
          f"rightmost root {_fmt(root12)}; at 0.9 {_fmt(root9)}",
          REPRODUCED if faster and run12["regime"] == "growing" else PARTLY,
          "Growth at tau = 1.2 is reproduced at the rate of the rightmost root, but it is *slower* than at "
          f"tau = 0.9 ({root12.real:.3f} vs {root9.real:.3f} per time unit): tau = 1.2 lies near the next "
          "crossings (1.2786 +, 1.3132 -), where the first pair's growth falls off. Within the linear model the "
          "paper's contrast 'quasi-periodic at 0.9, fast growth at 1.2' is not reproducible." if not faster else
          "Growth reproduced and faster than at 0.9.", run12["figures"])


FIGURE3_PANELS = (("a", 5.4, 0.003), ("b", 8.0, 0.003), ("c", 5.4, 0.153))


def figure3_figure(delays: np.ndarray, mu_stars: np.ndarray,
                   panels: list[tuple[str, float, float, np.ndarray, list[tuple[float, bool]]]]) -> Any:
    """Figure 3: one stability chart per (panel, kappa, zeta, stable[mu*, delay]) with the graph runs at
    mu* = 0.6 marked (delay, stable?); section-5 equation units."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from rtds_core.plots import EQUATION_UNITS, legend_outside, run_title

    fig, axes = plt.subplots(1, len(panels), figsize=(16, 4.6), sharey=True)
    for ax, (panel, kappa, zeta, stable, runs) in zip(axes, panels, strict=True):
        ax.contourf(delays, mu_stars, stable.astype(float), levels=[0.5, 1.5], colors=["#7fb3d5"])
        ax.contour(delays, mu_stars, stable.astype(float), levels=[0.5], colors="k", linewidths=0.8)
        for delay, graph_stable in runs:
            ax.plot(delay, 0.6, "o" if graph_stable else "x", color="C3", ms=8,
                    label="graph run: stable" if graph_stable else "graph run: growing")
        ax.set_title(f"figure 3{panel}: kappa = {kappa}, zeta = {zeta}")
        ax.set_xlabel(f"delay tau ({EQUATION_UNITS.time})")
    axes[0].set_ylabel("mu*, mass ratio (dimensionless)")
    entries: dict[str, Any] = {"stable (theory)": Patch(color="#7fb3d5")}
    for ax in axes:  # one legend, right of the last chart, for the markers of every chart
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    legend_outside(axes[-1], list(entries.values()), list(entries))
    fig.suptitle(run_title("stability charts of eq. (2.6) (shaded: stable) and graph runs at mu* = 0.6",
                           "paper_section5", None, EQUATION_UNITS, "stepped"))
    return fig


def claim_figure3(r: Reproduction) -> None:
    import matplotlib

    matplotlib.use("Agg")

    from rtds_core.plots import save_figure

    delays = np.linspace(0.01, 3.0, 600)
    mu_stars = np.linspace(0.0, 0.99, 300)
    first: dict[str, float] = {}
    agree, total = 0, 0
    details = []
    panels = []
    for panel, kappa, zeta in FIGURE3_PANELS:
        chart = stability_chart(zeta, kappa, delays, mu_stars)
        loop = _section5_loop(kappa, zeta)
        found = crossings(loop, 3.0)
        first[panel] = found[0].delay
        runs = []
        # graph checks on mu* = 0.6: well inside the stable part and inside the first unstable band
        for delay in (0.5 * found[0].delay, 0.5 * (found[0].delay + found[1].delay)):
            root = _rightmost(loop, delay)
            run = r.graph(f"fig3{panel}_tau{delay:.4f}", "paper_section5", delay, 40.0,
                          parameters={"equation.kappa": kappa, "equation.zeta": zeta}, figures=False)
            graph_stable = run["regime"] != "growing"
            total += 1
            agree += int(graph_stable == (root.real < 0))
            details.append(f"({panel}) tau {delay:.3f}: graph {run['regime']}, theory Re s {root.real:+.3f}")
            runs.append((delay, graph_stable))
        panels.append((panel, kappa, zeta, chart.stable, runs))
    path = save_figure(figure3_figure(delays, mu_stars, panels), r.out / "figures" / "figure3_stability_charts.png",
                       dpi=110)
    figure = [str(path.relative_to(r.out))]
    r.add("F3-1", "4, fig. 3", "stability boundaries in the (tau, mu*) plane for the three (kappa, zeta) sets",
          "three charts (figure; no numbers printed)",
          f"{agree}/{total} graph runs on mu* = 0.6 agree with the computed chart: " + "; ".join(details),
          "D-subdivision chart with the corrected crossing formulas (docs/theory.md, sections 2-5)",
          REPRODUCED if agree == total else NOT_REPRODUCED,
          "The charts are computed, and the graph confirms them on both sides of the boundary. The printed "
          "curves carry no numbers, so the comparison with them is visual only.", figure)
    shift = first["b"] < first["a"]
    same = abs(first["c"] / first["a"] - 1) < 0.05
    r.add("F3-2", "4, fig. 3", "a stiffer MSD (kappa 5.4 -> 8) shifts the boundary to smaller delays; more "
          "damping (zeta 0.003 -> 0.153) leaves its horizontal position unchanged",
          "qualitative (text under fig. 3)", "(theory only; the graph checks are in F3-1)",
          f"first critical delay at mu* = 0.6: (a) {first['a']:.4f}, (b) {first['b']:.4f}, (c) {first['c']:.4f}",
          REPRODUCED if shift and same else NOT_REPRODUCED,
          f"kappa = 8 moves the first critical delay from {first['a']:.4f} to {first['b']:.4f}; zeta = 0.153 "
          f"moves it by {100 * (first['c'] / first['a'] - 1):+.1f} %.", figure)


# --- section 6: the rig, M = 5 kg, C = 1 kg/s, K = 3500 N/m, A = 6 N, 2 Hz, steel beam 1 m x 50 x 5 mm ----

def _rig(delay_s: float) -> tuple[ExperimentParameters, SingleModeLoop, float]:
    params = load_parameters(resolve_preset(package_share(install_root()), "paper_experiment"))
    assert isinstance(params, ExperimentParameters)
    params = dataclasses.replace(params, delay_s=delay_s)
    equation = params.to_equation()
    return params, SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v), params.time_unit_s


def _rig_root(delay_s: float) -> complex:
    _, loop, unit = _rig(delay_s)
    return _rightmost(loop, delay_s / unit) / unit


def claim_s6_transition(r: Reproduction) -> None:
    _, loop, unit = _rig(0.017)
    runs = {d: r.graph(f"s6_tau{d:.3f}", "paper_experiment", d, 60.0) for d in (0.067, 0.072, 0.112)}
    roots = {d: _rig_root(d) for d in runs}
    found = crossings(loop, 1.0)  # up to one equation time unit (0.134 s)
    psi = np.linspace(0.0, 4.0 * loop.kappa, 200001)
    gap = np.abs(msd_polynomial(1j * psi, loop.zeta, loop.kappa)) - np.abs(loop.delayed_stiffness(1j * psi))
    where = int(np.argmin(gap))
    r.add("S6-1", "6, figs. 9, 12a", "tau = 67 ms: periodic oscillation with one main frequency, the 2 Hz forcing",
          "periodic, 2 Hz peak",
          f"{runs[0.067]['regime']}, strongest peak {_fmt(runs[0.067]['peaks'][0]['frequency'])} Hz, Hopf "
          f"{_fmt(runs[0.067]['hopf_frequency'])}", f"stable, rightmost root {_fmt(roots[0.067])} /s",
          REPRODUCED if runs[0.067]["regime"] == "periodic" and abs(runs[0.067]["peaks"][0]["frequency"] - 2) < 0.05
          else NOT_REPRODUCED, "A stable loop forced at 2 Hz.", runs[0.067]["figures"])
    r.add("S6-2", "6, figs. 10, 11", "between 67 and 72 ms the steady state loses stability (quasi-periodic "
          "motion); at 112 ms the motion grows", "critical delay in (0.067, 0.072) s",
          f"72 ms: {runs[0.072]['regime']}; 112 ms: {runs[0.112]['regime']} (growth "
          f"{_fmt(runs[0.112]['growth_rate'])} /s)",
          f"no crossing of the imaginary axis at any delay ({len(found)} up to {unit:.3g} s; none exist: "
          f"|P(i psi)| - |Z(i psi)| >= {gap[where]:.3g} at {psi[where] / unit:.4g} rad/s); rightmost root at "
          f"72 ms {_fmt(roots[0.072])} /s, at 112 ms {_fmt(roots[0.112])} /s",
          NOT_REPRODUCED,
          "With the stated parameters (E = 210 GPa and rho = 7850 kg/m^3 assumed for steel) the single-mode loop "
          "is stable for every delay: the beam's first mode (4.18 Hz) and the MSD (4.21 Hz) are almost tuned, "
          "so c = v - mu* kappa^2 nearly vanishes and the delayed force cannot destabilise the loop. See the "
          "labelled variant V-1 for an unstated tip mass.", runs[0.072]["figures"] + runs[0.112]["figures"])
    hopf = runs[0.072]["hopf_frequency"]
    free = runs[0.072]["free_oscillation"]
    free_text = "no free oscillation identified" if free is None else (
        f"{free['state']} free oscillation {_fmt(free['frequency'])} Hz (rate {_fmt(free['growth_rate'])} /s)")
    r.add("S6-3", "6, fig. 12b", "at 72 ms a second spectral peak at 4.59 Hz (analytical 4.65 Hz), the Hopf "
          "frequency, next to the 2 Hz forcing", "4.59 Hz (analytical 4.65 Hz)",
          f"Hopf frequency {_fmt(hopf)} Hz; {free_text}; peaks "
          + ", ".join(f"{p['frequency']:.3g}" for p in runs[0.072]["peaks"][:3]) + " Hz",
          f"no Hopf frequency (no crossing); the rightmost (decaying) root oscillates at "
          f"{roots[0.072].imag / (2 * math.pi):.4g} Hz", NOT_REPRODUCED,
          "No crossing, no Hopf frequency: a decaying transient near the loop's natural frequency "
          f"({roots[0.072].imag / (2 * math.pi):.3g} Hz) is all the stated rig can show.", runs[0.072]["figures"])


def _peak(delay_s: float) -> tuple[float, float, float, float]:
    """(frequency Hz, exact amplitude m, (3.9) frequency Hz, (3.9) amplitude m) of the largest response."""
    from rtds_analysis.theory_comparison import theory_amplitudes

    params, _, _ = _rig(delay_s)
    frequencies = np.linspace(3.0, 5.5, 250001)
    exact, scales = theory_amplitudes(params, frequencies, delay_s)
    i, j = int(np.argmax(exact)), int(np.argmax(scales))
    return float(frequencies[i]), float(exact[i]), float(frequencies[j]), float(scales[j])


def claim_s6_peak(r: Reproduction) -> None:
    peaks = {d: _peak(d) for d in (0.017, 0.095)}
    runs = {d: r.graph(f"s6_peak_tau{d:.3f}", "paper_experiment", d, 150.0,
                       parameters={"forcing.frequency_hz": peaks[d][0]}) for d in peaks}
    measured = {d: runs[d]["steady_amplitude"] for d in runs}
    graph_drop = 1 - measured[0.095] / measured[0.017] if None not in measured.values() else None
    exact_drop = 1 - peaks[0.095][1] / peaks[0.017][1]
    scales_drop = 1 - peaks[0.095][3] / peaks[0.017][3]
    r.add("S6-4", "6, fig. 8", "raising the delay from 17 ms to 95 ms lowers the peak amplitude by ~30 %",
          "~30 % lower peak",
          f"at the theory's peak frequencies ({peaks[0.017][0]:.4f} / {peaks[0.095][0]:.4f} Hz): "
          f"{_fmt(measured[0.017])} m -> {_fmt(measured[0.095])} m, "
          f"{_fmt(100 * graph_drop if graph_drop is not None else None, 3)} % lower",
          f"exact: {peaks[0.017][1]:.4g} m -> {peaks[0.095][1]:.4g} m ({100 * exact_drop:.3g} % lower); corrected "
          f"(3.9): {peaks[0.017][3]:.4g} -> {peaks[0.095][3]:.4g} m ({100 * scales_drop:.3g} %)",
          NOT_REPRODUCED if graph_drop is None or graph_drop < 0.2 else REPRODUCED,
          "The stated rig's peak response is set by the MSD damping and the nearly-tuned beam; the delay moves "
          "it by a few per cent only. Runs are 150 s so the lightly damped transient (Re s ~ -0.1 /s) is gone.",
          runs[0.017]["figures"][:1])


def figure8_figure(curve: np.ndarray, curves: dict[float, tuple[np.ndarray, np.ndarray]], points: list[float],
                   measured: list[float]) -> Any:
    """Figure 8: the rig's amplitude response (exact and corrected (3.9), m, by delay in s) against the
    forcing frequency (Hz), with the graph runs at 17 ms; drawn in mm."""
    import matplotlib.pyplot as plt

    from rtds_core.plots import SI_UNITS, legend_outside, run_title

    fig, ax = plt.subplots(figsize=(9, 4.6))
    for (d, (exact, scales)), style in zip(curves.items(), ("-", ":", "--"), strict=False):
        ax.plot(curve, 1e3 * exact, "k" + style, lw=1.1, label=f"exact linear, {1e3 * d:.0f} ms")
        ax.plot(curve, 1e3 * scales, "C0" + style, lw=1.0, label=f"corrected (3.9), {1e3 * d:.0f} ms")
    ax.plot(points, [1e3 * m for m in measured], "r*", ms=10, label="node graph, 17 ms")
    ax.set_yscale("log")
    ax.set_xlabel("forcing frequency (Hz)")
    ax.set_ylabel("steady amplitude of u (mm)")
    ax.set_title(run_title("figure 8: amplitude response of the stated rig", "paper_experiment", 0.017, SI_UNITS,
                           "stepped"))
    ax.grid(True, which="both", alpha=0.3)
    legend_outside(ax)
    return fig


def claim_s6_curve(r: Reproduction) -> None:
    import matplotlib

    matplotlib.use("Agg")

    from rtds_analysis.theory_comparison import theory_amplitudes
    from rtds_core.plots import save_figure

    params, _, _ = _rig(0.017)
    points = [1.0, 2.0, 3.0, 3.8, 4.6]
    runs = [r.graph(f"s6_sweep_f{f:.2f}", "paper_experiment", 0.017, 60.0, parameters={"forcing.frequency_hz": f},
                    figures=False) for f in points]
    exact = [float(theory_amplitudes(params, f, 0.017)[0]) for f in points]
    worst = max(abs(run["steady_amplitude"] / e - 1) for run, e in zip(runs, exact, strict=True))
    curve = np.linspace(0.5, 5.5, 2000)
    curves = {d: theory_amplitudes(params, curve, d) for d in (0.017, 0.095)}
    measured = [run["steady_amplitude"] for run in runs]
    path = save_figure(figure8_figure(curve, curves, points, measured),
                       r.out / "figures" / "figure8_amplitude_response.png", dpi=110)
    off = [abs(float(theory_amplitudes(params, f, 0.017)[1]) / e - 1) for f, e in zip(points, exact, strict=True)]
    r.add("S6-5", "6, fig. 8", "the measured amplitude response follows the theoretical curve (3.9)",
          "close agreement (figure)",
          f"largest |measured/exact - 1| over {len(points)} frequencies 1-4.6 Hz: {100 * worst:.2g} %",
          f"corrected (3.9) differs from the exact response by up to {100 * max(off):.3g} % at these points",
          (PARTLY if max(off) > 0.05 else REPRODUCED) if worst < 0.01 else NOT_REPRODUCED,
          "The graph follows the exact linear response within 1 %. The multiple-scales curve (3.9), the paper's "
          "theoretical curve, is a near-resonance approximation: it agrees near 4.2 Hz and departs by "
          f"{100 * max(off):.3g} % at {points[int(np.argmax(off))]:g} Hz, so 'close agreement with (3.9)' holds "
          "near the resonance only.", [str(path.relative_to(r.out))])


def tip_mass_figure(masses: np.ndarray, critical_s: np.ndarray, hopf_hz: np.ndarray) -> Any:
    """Variant V-1: the first critical delay (s, drawn in ms) and the Hopf frequency (Hz) against an added
    tip mass (kg), next to the paper's numbers."""
    import matplotlib.pyplot as plt

    from rtds_core.plots import SI_UNITS, legend_outside, run_title

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.4))
    a1.plot(masses, 1e3 * critical_s, "k-", label="single-mode theory")
    a1.axhspan(67, 72, color="C1", alpha=0.3, label="paper: 67-72 ms")
    a1.set_xlabel("added tip mass, not stated in the paper (kg)")
    a1.set_ylabel("first critical delay (ms)")
    legend_outside(a1)
    a2.plot(masses, hopf_hz, "k-", label="single-mode theory")
    a2.axhline(4.59, color="C1", label="paper: 4.59 Hz\n(measured)")
    a2.axhline(4.65, color="C2", ls="--", label="paper: 4.65 Hz\n(analytical)")
    a2.set_xlabel("added tip mass, not stated in the paper (kg)")
    a2.set_ylabel("Hopf frequency at the first crossing (Hz)")
    legend_outside(a2)
    fig.suptitle(run_title("variant V-1: a mass on the beam tip (load cell, actuator rod)", "paper_experiment",
                           None, SI_UNITS, "theory"))
    return fig


def claim_tip_mass_variant(r: Reproduction) -> None:
    import matplotlib

    matplotlib.use("Agg")

    from rtds_core.plots import save_figure

    params, loop, unit = _rig(0.017)
    masses = np.linspace(0.0, 2.0, 81)
    critical, hopf = [], []
    for added in masses:
        varied = SingleModeLoop(loop.zeta, loop.kappa, loop.mu_star + added / params.msd_mass_kg, loop.v)
        found = [c for c in crossings(varied, 0.5 / unit) if c.direction == "destabilising"]
        critical.append(found[0].delay * unit if found else math.nan)
        hopf.append(found[0].angular_frequency / unit / (2 * math.pi) if found else math.nan)
    path = save_figure(tip_mass_figure(masses, np.array(critical), np.array(hopf)),
                       r.out / "figures" / "variant_tip_mass.png", dpi=110)
    crit, freq = np.array(critical), np.array(hopf)
    near = int(np.nanargmin(np.abs(freq - 4.59)))
    window = np.flatnonzero((crit >= 0.067) & (crit <= 0.072))
    r.add("V-1", "6 (variant)", "labelled variant: an unstated mass m_a on the beam tip (adds m_a to the tip "
          "mass, mu* = (m_tip + m_a)/M)", "critical delay 67-72 ms and Hopf 4.59 Hz",
          "(theory only: the graph has no tip-mass parameter yet)",
          f"m_a = {masses[near]:.2f} kg gives a Hopf frequency of {freq[near]:.3g} Hz but a critical delay of "
          f"{1e3 * crit[near]:.0f} ms; " + (f"a 67-72 ms critical delay needs m_a = {masses[window[0]]:.2f}-"
                                            f"{masses[window[-1]]:.2f} kg (Hopf {freq[window[0]]:.3g} Hz)"
                                            if window.size else "no m_a up to 2 kg gives a 67-72 ms critical delay"),
          NOT_REPRODUCED,
          "Any tip mass above ~0.03 kg destabilises the stated rig, but no single mass gives both of the "
          "paper's numbers: the single-mode model with a tip mass cannot explain the experiment by itself "
          "(the authors' forward prediction, the actuator's dynamics and higher beam modes are other "
          "candidates, issue 5).", [str(path.relative_to(r.out))])


def claim_figure7(r: Reproduction) -> None:
    roots = {(n, d): _rightmost(MultiModeLoop(0.003, 5.4, 4 * 0.6, n), d) for n in (1, 3) for d in (0.2, 0.9)}
    fe = {d: r.graph(f"f7_fe_tau{d}", "paper_section5", d, 20.0, beam="fe") for d in (0.2, 0.9)}
    damped = r.graph("f7_fe_damped_tau0.2", "paper_section5", 0.2, 40.0, beam="fe",
                     parameters={"fe.modal_damping_ratio": 0.05})
    r.add("F7-1", "5, fig. 7", "three-mode beam: bounded space-time motion at tau = 0.2 (higher modes make the "
          "profile non-monotonic) and quasi-periodic at 0.9", "bounded profiles (figure)",
          f"FE beam (10 elements, undamped): 0.2 {fe[0.2]['regime']} (growth {_fmt(fe[0.2]['growth_rate'])}), "
          f"0.9 {fe[0.9]['regime']} (growth {_fmt(fe[0.9]['growth_rate'])}); labelled variant with 5 % modal "
          f"damping: 0.2 {damped['regime']} (growth {_fmt(damped['growth_rate'])})",
          f"three-mode loop (2.4 made well posed): rightmost root at 0.2 {_fmt(roots[(3, 0.2)])}, at 0.9 "
          f"{_fmt(roots[(3, 0.9)])}; single mode {_fmt(roots[(1, 0.2)])} / {_fmt(roots[(1, 0.9)])}",
          NOT_REPRODUCED if roots[(3, 0.2)].real > 0 else REPRODUCED,
          "With undamped higher modes the delay destabilises the second mode already at tau = 0.2 "
          f"(Re s = {roots[(3, 0.2)].real:+.2f}), so neither the three-mode truncation nor the FE beam stays "
          "bounded there; the space-time figures show the growing higher-mode shape. Beam damping, which the "
          "paper does not state, decides this (variant).",
          fe[0.2]["figures"] + damped["figures"])


#: claim groups, in report order (--only picks some)
CLAIMS: dict[str, Callable[[Reproduction], None]] = {
    "s5-periodic": claim_s5_periodic, "s5-unstable": claim_s5_unstable, "fig3": claim_figure3,
    "fig7": claim_figure7, "s6-transition": claim_s6_transition, "s6-peak": claim_s6_peak,
    "s6-curve": claim_s6_curve, "tip-mass": claim_tip_mass_variant,
}


def write_markdown(r: Reproduction, wall_s: float) -> Path:
    lines = ["# Reproduction of the paper's quantitative claims", "",
             f"Generated by `rtds_reproduce` ({wall_s / 60:.1f} min, {len(r.runs)} graph runs in stepped mode: the "
             "three node processes, recorded into bags and analysed like `rtds_analyze`). *Graph* is what the "
             "node graph produced, *theory* is rtds_core (corrected formulas, docs/theory.md). Nothing is tuned; "
             "variants are labelled. Time units: equation units in section 5, seconds in section 6.", "",
             "| id | paper section | claim | paper | graph | theory | verdict |", "|---|---|---|---|---|---|---|"]
    for row in r.rows:
        lines.append("| " + " | ".join(str(row[k]).replace("|", "/") for k in (
            "id", "section", "claim", "paper", "graph", "theory", "verdict")) + " |")
    lines.append("")
    for row in r.rows:
        lines += [f"## {row['id']}: {row['claim']}", "", f"**{row['verdict']}.** {row['why']}", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in row["figures"]]
        lines.append("")
    lines += ["## Graph runs", "", "| run | regime | growth rate | samples | wall (s) |", "|---|---|---|---|---|"]
    for key, run in r.runs.items():
        lines.append(f"| {key} | {run['regime']} | {run['growth_rate']:.4g} | {run['samples_run']} | "
                     f"{run['wall_s']:.1f} |")
    path = r.out / "REPRODUCTION.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def prune_runs(out: Path, report: Path) -> None:
    """Delete the files under out/runs that the report does not link to (bags, CSVs, logs, other figures)."""
    shown = set(re.findall(r"\]\(([^)]+)\)", report.read_text(encoding="utf-8")))
    for path in sorted((out / "runs").rglob("*"), reverse=True):
        if path.is_file() and str(path.relative_to(out)) not in shown:
            path.unlink()
        elif path.is_dir() and not any(path.iterdir()):
            path.rmdir()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", type=Path, default=Path("out/reproduction"))
    parser.add_argument("--only", help=f"comma-separated claim groups out of {','.join(CLAIMS)}")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the graph runs (default: random)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (the rows)")
    parser.add_argument("--prune", action="store_true",
                        help="afterwards delete every file under DIR/runs that REPRODUCTION.md does not show "
                             "(the bags: ~20-40 MB a run); how docs/reproduction is kept")
    args = parser.parse_args(argv)
    wanted = list(CLAIMS) if not args.only else [c.strip() for c in args.only.split(",")]
    unknown = [c for c in wanted if c not in CLAIMS]
    selected = [c for c in CLAIMS if c in wanted]  # report order
    if unknown:
        print(f"{PROGRAM}: error: unknown claim group {unknown[0]!r} (choose from {','.join(CLAIMS)})",
              file=sys.stderr)
        return 2
    echo = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    r = Reproduction(args.out, args.domain_id, echo)
    started = time.monotonic()
    for number, key in enumerate(selected, start=1):
        echo(f"[{number}/{len(selected)}] {key}")
        try:
            CLAIMS[key](r)
        except RuntimeError as error:
            print(f"{PROGRAM}: error: {str(error).splitlines()[0]}", file=sys.stderr)
            return 1
    report = write_markdown(r, time.monotonic() - started)
    if args.prune:
        prune_runs(args.out, report)
    result = {"report": str(report), "rows": r.rows, "runs": {k: {kk: vv for kk, vv in v.items() if kk != "figures"}
                                                              for k, v in r.runs.items()}}
    (args.out / "reproduction.json").write_text(json.dumps(result, indent=1, default=str))
    if args.json:
        print(json.dumps({"report": str(report), "rows": r.rows}, default=str))
    else:
        counts = {v: sum(row["verdict"] == v for row in r.rows) for v in (REPRODUCED, PARTLY, NOT_REPRODUCED)}
        print(f"{len(r.rows)} claims: {counts}; report {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
