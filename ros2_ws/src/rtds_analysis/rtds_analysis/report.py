"""What rtds_analyze writes and prints about an analysed run: the JSON-ready summary (``public``), report.md
and the one summary line.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


def public(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def frequency_unit(time_unit: str) -> str:
    """Hz for SI runs (time unit s), else cycles per equation time unit."""
    return "Hz" if time_unit == "s" else f"cycles per {time_unit}"


def write_report(result: dict[str, Any], bag: Path, out: Path, figures: list[Path], time_unit: str,
                 extra_rows: Sequence[tuple[str, Any]] = ()) -> Path:
    """report.md in ``out``: the table of the run's quantities (then ``extra_rows``: (quantity, value)) and the
    figures; returns its path."""
    def fmt(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, dict):
            return ", ".join(f"{k} {fmt(v)}" for k, v in value.items())
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    free = result["free_oscillation"]
    hopf = result["hopf_frequency"]
    length_unit = "m" if time_unit == "s" else "equation units"  # the interface displacement
    hz = frequency_unit(time_unit)
    rows = [("regime", result["regime"]), (f"forcing frequency ({hz})", result["forcing_frequency"]),
            (f"Hopf frequency ({hz})",
             f"{fmt(hopf)} (from the {result['hopf_frequency_source']})" if hopf is not None else
             "none (no sustained or growing free oscillation)"),
            (f"free oscillation: frequency ({hz}), growth rate (1/{time_unit}), amplitude, state",
             "none" if free is None else f"{fmt(free['frequency'])}, {fmt(free['growth_rate'])}, "
             f"{fmt(free['amplitude'])}, {free['state']}"),
            (f"envelope growth rate (1/{time_unit})", result["growth_rate"]),
            (f"steady forced amplitude ({length_unit})", result["steady_amplitude"]),
            (f"theory: steady forced amplitude ({length_unit})", result["theory_steady_amplitude"]),
            (f"loop delay ({time_unit})", result["loop_delay"]), ("loop delay from", result["loop_delay_source"])]
    quality = result["fit_quality"]
    if result["identified_roots"] is None:
        rows.append(("identified roots", f"not trustworthy: {quality['reason']}"))
    else:
        rows.append(("root fit: model order, residual / free RMS, pole shift under order + 2",
                     f"{quality['model_order']}, {fmt(quality['residual_ratio'])} (trusted <= "
                     f"{fmt(quality['residual_ratio_max'])}), {fmt(quality['pole_shift'])} (trusted <= "
                     f"{fmt(quality['pole_shift_max'])})"))
        for i, root in enumerate(result["identified_roots"]):
            match = root["theory_match"]
            rows.append((f"identified root {i + 1}: root, amplitude; nearest theory root, relative error (%)",
                         f"{fmt(root['real'])}{root['imag']:+.6g}i, {fmt(root['amplitude'])}; " + (
                             f"{fmt(match['real'])}{match['imag']:+.6g}i, {100 * root['relative_error']:.3g}"
                             if match is not None else "no theory")))
    rows += [("theory rightmost root", result["theory_root"] if result.get("theory_note") is None
              else result["theory_note"]),
             ("tracking J1 (ms) / J2 (%) / J3 (%)", result["tracking"]), *extra_rows]
    lines = [f"# Analysis of `{bag}`", "", "| quantity | value |", "|---|---|"]
    lines += [f"| {name} | {fmt(value)} |" for name, value in rows]
    lines += ["", "Roots: real part 1/time unit, imaginary part rad/time unit.", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def summary_line(result: dict[str, Any], unit: str) -> str:
    """rtds_analyze's one line: regime, forcing and Hopf frequency, the free oscillation, growth, loop delay."""
    def number(value: float | None, digits: int = 4) -> str:
        return "none" if value is None else f"{value:.{digits}g}"

    free = result["free_oscillation"]
    hopf = result["hopf_frequency"]
    hopf_text = "Hopf none" if hopf is None else \
        f"Hopf {number(hopf)} {frequency_unit(unit)} (from the {result['hopf_frequency_source']})"
    free_text = "no free oscillation" if free is None else (
        f"{free['state']} free oscillation {number(free['frequency'])} {frequency_unit(unit)} (rate "
        f"{number(free['growth_rate'])} "
        f"1/{unit})")
    roots = result["identified_roots"]
    root_text = "identified roots: not trustworthy" if roots is None else f"{len(roots)} identified root(s)"
    return (f"{result['regime']}; forcing {number(result['forcing_frequency'])} {frequency_unit(unit)}, {hopf_text}, "
            f"{free_text}, "
            f"growth {number(result['growth_rate'])} 1/{unit}, loop delay {number(result['loop_delay'], 5)} {unit}; "
            f"{root_text}")
