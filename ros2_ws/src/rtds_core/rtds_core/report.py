"""The stability report of one preset: crossings, roots, chart, forced response and direct simulations.

``write_stability_report`` writes ``report.md`` (Markdown index), ``report.json`` and PNG figures into a
folder. Every number in it is computed here from rtds_core (theory) and checked against a direct
integration of eq. (2.6) (dde.py) at each requested delay: the simulated growth rate next to the
rightmost root, and the simulated steady amplitude next to the exact formula.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_core.characteristic import BETA_1_POW4, MultiModeLoop, SingleModeLoop, msd_polynomial
from rtds_core.dde import simulate_neutral_dde
from rtds_core.parameters import TIP_VALUE_1, EquationParameters
from rtds_core.plots import (
    format_delay,
    plot_amplitude_response,
    plot_rightmost_real_part,
    plot_root_map,
    plot_stability_chart,
    plot_time_series_and_phase,
    plot_units,
    run_title,
)
from rtds_core.response import exact_steady_response, exact_steady_state, multiple_scales_response
from rtds_core.stability import crossings, rightmost_roots, stability_chart

FloatArray = npt.NDArray[np.float64]


def envelope_growth_rate(time: FloatArray, signal: FloatArray) -> float:
    """Slope of log|peaks| of a signal over its samples (1/time unit); nan with fewer than 3 peaks."""
    magnitude = np.abs(signal)
    interior = (magnitude[1:-1] > magnitude[:-2]) & (magnitude[1:-1] >= magnitude[2:]) & (magnitude[1:-1] > 0)
    index = np.flatnonzero(interior) + 1
    if index.size < 3:
        return math.nan
    slope, _ = np.polyfit(time[index], np.log(magnitude[index]), 1)
    return float(slope)


def _minimum_modulus_margin(loop: SingleModeLoop) -> tuple[float, float]:
    """min over psi of |P(i psi)| - |Z(i psi)| and where: > 0 means no crossing can exist."""
    psi = np.linspace(1e-6, 4.0 * loop.kappa + 10.0, 200001)
    margin = np.abs(msd_polynomial(1j * psi, loop.zeta, loop.kappa)) - np.abs(loop.delayed_stiffness(1j * psi))
    k = int(np.argmin(margin))
    return float(margin[k]), float(psi[k])


def write_stability_report(
    equation: EquationParameters,
    time_unit_s: float | None,
    out: Path,
    source: str = "",
    delays: Sequence[float] | None = None,
    max_delay: float | None = None,
) -> dict[str, Any]:
    """Write the report for ``equation`` (delays in output units: s when ``time_unit_s`` is given).

    Returns a summary dict with the report path and the key numbers.
    """
    out.mkdir(parents=True, exist_ok=True)
    scale = 1.0 if time_unit_s is None else time_unit_s  # seconds per equation time unit
    units = plot_units(time_unit_s is not None)
    t_unit = units.time
    # the figures' displacement: the interface (tip) displacement u = u_1(1) q for the SI rig, q otherwise
    length = TIP_VALUE_1 * units.length_per_unit if units.si else 1.0
    displacement = f"u ({units.length})" if units.si else f"q ({units.length})"
    run = Path(source).stem if source else "eq. (2.6)"
    mode = "theory"
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    preset_delay = equation.delay
    requested = [d / scale for d in delays] if delays else []
    analysis_delays = sorted({preset_delay, *requested} - {0.0})
    horizon = (max_delay / scale) if max_delay else max(3.0, 2.5 * max(analysis_delays, default=1.0))
    found = crossings(loop, horizon)
    first_unstable = next((c.delay for c in found if c.direction == "destabilising"), None)

    # Rightmost real part against delay, with crossings marked.
    sweep = np.linspace(horizon / 400, horizon, 400)
    real_parts = np.array([rightmost_roots(loop, float(d), 1).roots[0].real for d in sweep])
    files = {
        "rightmost_real_part": plot_rightmost_real_part(
            sweep * scale, real_parts / scale, [c.delay * scale for c in found], out / "rightmost_real_part.png",
            run_title("Rightmost characteristic root against delay", run, None, units, mode), units),
    }
    # Stability chart around the preset's mu*.
    mu_top = min(0.99, max(0.99, equation.mu_star * 1.5))
    chart_delays = np.linspace(horizon / 500, horizon, 500)
    v_ratio = equation.v / equation.mu_star if equation.mu_star > 0 else BETA_1_POW4
    chart = stability_chart(equation.zeta, equation.kappa, chart_delays, np.linspace(0.0, mu_top, 500), v_ratio)
    files["stability_chart"] = plot_stability_chart(
        chart_delays * scale, chart.mu_star, chart.stable, out / "stability_chart.png",
        run_title(f"Stable region, zeta = {equation.zeta:.4g}, kappa = {equation.kappa:.4g}", run,
                  preset_delay * scale, units, mode), f"delay tau ({units.time})",
        marker=(preset_delay * scale, equation.mu_star))

    rows: list[dict[str, Any]] = []
    roots_for_map = []
    for delay in analysis_delays:
        report = rightmost_roots(loop, delay, 6)
        roots_for_map.append((delay * scale, report.roots / scale, report.neutral_asymptote / scale))
        stable = report.unstable_count == 0
        rightmost = report.roots[0]
        second = report.roots[1] if report.roots.size > 1 else rightmost - 1.0
        # Direct integration from rest: long enough for the rightmost root to dominate (or decay).
        gap = max(rightmost.real - second.real, 1e-3)
        settle = min(25.0 / gap, 4000.0) if not stable else min(30.0 / max(-rightmost.real, 1e-3), 4000.0)
        duration = settle + 12.0 * 2 * math.pi / max(equation.omega, rightmost.imag, 1e-3)
        solution = simulate_neutral_dde(loop, delay, equation.alpha_star, equation.omega, duration, max_step=0.005)
        periodic, _, _ = exact_steady_state(loop, equation.alpha_star, equation.omega, delay, solution.time)
        tail = solution.time > settle
        row: dict[str, Any] = {
            "delay": delay * scale,
            "stable": stable,
            "unstable_count": report.unstable_count,
            "rightmost_root": {"real": rightmost.real / scale, "imag": rightmost.imag / scale},
            "rightmost_frequency_hz": rightmost.imag / scale / (2 * math.pi) if time_unit_s else None,
        }
        if stable:
            exact = float(exact_steady_response(loop, equation.alpha_star, equation.omega, delay).amplitude)
            simulated = float(np.max(np.abs(solution.displacement[tail])))
            row["steady_amplitude_exact"] = exact
            row["steady_amplitude_simulated"] = simulated
            row["steady_amplitude_multiple_scales"] = float(
                multiple_scales_response(loop, equation.alpha_star, equation.omega, delay).amplitude)
        else:
            free = solution.displacement - periodic
            row["growth_rate_simulated"] = envelope_growth_rate(solution.time[tail], free[tail]) / scale
        rows.append(row)
        show = solution.time <= (min(duration, 100.0) if stable else max(20.0, 6.0 / rightmost.real))
        delay_samples = max(1, round(delay / solution.step))
        name = f"time_series_delay_{delay * scale:.4g}".replace(".", "p")
        files[name] = plot_time_series_and_phase(
            solution.time[show] * scale, length * solution.displacement[show], delay_samples, out / f"{name}.png",
            run_title("Eq. (2.6) from rest: " + ("stable, periodic" if stable else
                                                 f"unstable, growth {rightmost.real / scale:.4g} {units.rate}"),
                      run, delay * scale, units, mode),
            displacement, f"t ({units.time})")
    files["root_map"] = plot_root_map(roots_for_map, out / "root_map.png",
                                      run_title("Rightmost roots and neutral asymptotes (dashed)", run, None, units,
                                                mode), units)

    # Amplitude response at the preset delay (and the first-critical neighbourhood).
    omega = np.linspace(0.5 * equation.kappa, 1.5 * equation.kappa, 600)
    curves = []
    for delay in analysis_delays:
        if rightmost_roots(loop, delay, 1).unstable_count:
            continue
        tag = f"delay {format_delay(delay * scale, units)}"
        curves.append((f"exact, {tag}",
                       length * exact_steady_response(loop, equation.alpha_star, omega, delay).amplitude, "-"))
        curves.append((f"multiple scales, {tag}",
                       length * multiple_scales_response(loop, equation.alpha_star, omega, delay).amplitude, "--"))
    if curves:
        frequency = omega / scale / (2 * math.pi) if units.si else omega
        files["amplitude_response"] = plot_amplitude_response(
            frequency, curves, out / "amplitude_response.png",
            run_title(f"Amplitude response of {displacement.split()[0]} (stable delays)", run, None, units, mode),
            f"forcing frequency ({units.frequency})" if units.si
            else f"forcing angular frequency omega ({units.angular_frequency})",
            f"amplitude of {displacement}")

    margin, margin_at = _minimum_modulus_margin(loop)
    multi = []
    if equation.has_physical_beam and equation.mu_star > 0:
        for modes in (1, 2, 3):
            mm = rightmost_roots(MultiModeLoop(equation.zeta, equation.kappa, equation.mu, modes), preset_delay, 3)
            multi.append({"modes": modes, "unstable_count": mm.unstable_count,
                          "rightmost_root": {"real": mm.roots[0].real / scale, "imag": mm.roots[0].imag / scale}})
    summary: dict[str, Any] = {
        "source": source,
        "units": {"delay": t_unit, "rates": units.rate, "angular_frequency": units.angular_frequency,
                  "steady_amplitude": "m (modal coordinate q; tip = u_1(1) q)" if units.si else "equation units"},
        "equation": {"zeta": equation.zeta, "kappa": equation.kappa, "mu_star": equation.mu_star, "v": equation.v,
                     "alpha_star": equation.alpha_star, "omega": equation.omega, "delay": equation.delay},
        "crossings": [{"delay": c.delay * scale, "angular_frequency": c.angular_frequency / scale,
                       "direction": c.direction, "branch": c.branch} for c in found],
        "first_critical_delay": first_unstable * scale if first_unstable is not None else None,
        "delay_independent_stability_margin": {"min_modulus_gap": margin, "at_angular_frequency": margin_at / scale},
        "delays": rows,
        "multi_mode_at_preset_delay": multi,
        "figures": {k: str(v) for k, v in files.items()},
    }
    (out / "report.json").write_text(json.dumps(summary, indent=1))
    markdown = _markdown(summary, files, out)
    (out / "report.md").write_text(markdown)
    summary["report"] = str(out / "report.md")
    return summary


def _markdown(summary: dict[str, Any], files: dict[str, Path], out: Path) -> str:
    unit, rate, rad = summary["units"]["delay"], summary["units"]["rates"], summary["units"]["angular_frequency"]
    si = unit == "s"
    # the table shows the interface (tip) displacement u = u_1(1) q in mm for the SI rig (the JSON keeps q in m)
    amplitude_scale, amplitude_name = (TIP_VALUE_1 * 1e3, "u (mm)") if si else (1.0, "q (equation units)")
    eq = summary["equation"]
    lines = [
        "# rtds stability report",
        "",
        f"Source: `{summary['source']}`. Eq. (2.6): zeta={eq['zeta']:.6g}, kappa={eq['kappa']:.6g}, "
        f"mu*={eq['mu_star']:.6g}, v={eq['v']:.6g}, alpha*={eq['alpha_star']:.6g}, omega={eq['omega']:.6g} "
        "(equation units). Delays below in " + unit + ".",
        "",
        "## Critical delays (corrected formulas, docs/theory.md)",
        "",
    ]
    if summary["crossings"]:
        lines += [f"| delay ({unit}) | angular frequency ({rad}) | direction | branch n |", "|---|---|---|---|"]
        lines += [f"| {c['delay']:.6g} | {c['angular_frequency']:.6g} | {c['direction']} | {c['branch']} |"
                  for c in summary["crossings"]]
    else:
        gap = summary["delay_independent_stability_margin"]
        lines.append(
            "No crossing of the imaginary axis exists: |P(i psi)| > |Z(i psi)| for every psi (smallest gap "
            f"{gap['min_modulus_gap']:.4g} at psi = {gap['at_angular_frequency']:.5g} {rad}), so the "
            "single-mode loop is stable for every delay.")
    lines += ["", "## At the analysed delays (theory vs direct integration of eq. 2.6 from rest)", "",
              f"| delay ({unit}) | RHP roots | rightmost root ({rate}, {rad}) | simulated growth ({rate}) "
              f"| steady amplitude of {amplitude_name}: exact / MS / simulated |",
              "|---|---|---|---|---|"]
    for row in summary["delays"]:
        root = row["rightmost_root"]
        growth = f"{row['growth_rate_simulated']:.6g}" if "growth_rate_simulated" in row else "decays"
        amplitude = (" / ".join(f"{amplitude_scale * row[key]:.6g}" for key in (
            "steady_amplitude_exact", "steady_amplitude_multiple_scales", "steady_amplitude_simulated"))
            if row["stable"] else "none (grows)")
        lines.append(f"| {row['delay']:.6g} | {row['unstable_count']} | {root['real']:+.6g} {root['imag']:+.6g}i "
                     f"| {growth} | {amplitude} |")
    if summary["multi_mode_at_preset_delay"]:
        lines += ["", "## Beam modes at the preset delay (undamped beam, eq. 2.4 in well-posed form)", "",
                  f"| modes | RHP roots | rightmost root ({rate}, {rad}) |", "|---|---|---|"]
        for m in summary["multi_mode_at_preset_delay"]:
            r = m["rightmost_root"]
            lines.append(f"| {m['modes']} | {m['unstable_count']} | {r['real']:+.6g} {r['imag']:+.6g}i |")
        lines += ["", "Undamped higher beam modes are destabilised by almost any delay; a real beam's damping "
                      "decides whether they matter (see docs/theory.md)."]
    lines += ["", "## Figures", ""]
    for name, path in files.items():
        lines.append(f"![{name}]({path.relative_to(out)})")
    return "\n".join(lines) + "\n"
