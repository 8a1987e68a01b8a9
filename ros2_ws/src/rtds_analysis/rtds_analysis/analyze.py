"""rtds_analyze: offline analysis of a recorded run (a rosbag2 bag, MCAP or sqlite3).

    rtds_analyze BAG [--json] [--out DIR] [--params FILE] [--start T] [--end T]

Reads ``interface_command`` (commanded interface displacement, the MSD's output) and the measured tip
displacement (``interface_force`` positions, else ``encoder``) from the bag (topics found by name, any
namespace), plus /diagnostics (the nodes' final figures: injected delay, execution lag) and the run's
parameters (stored by rtds_experiment in the bag's custom data, or ``--params`` for other bags).

Quantities (frequencies in cycles per time unit, Hz for SI runs; roots: real part 1/time unit, imaginary
part rad/time unit):
* over the *spectrum window* (the second half of [start, end] unless --start is given): amplitude spectrum
  and peaks, forcing frequency (from the parameters), envelope growth rate, regime (``growing`` when the
  envelope grows by > 20 %; ``quasi-periodic`` when a free oscillation is sustained or growing; else
  ``periodic``, also with a decaying transient), Hopf frequency (``hopf_frequency``: that of a sustained or
  growing free oscillation, from the spectrum where it resolves it and from the identified root where it
  does not, ``hopf_frequency_source``; null for a decaying one), steady forced amplitude (null when growing);
* over [start, end]: the roots of the free response (response minus its forced sinusoid; matrix pencil with
  model-order selection, rtds_analysis.signals.identify_roots), ``identified_roots`` strongest first, each
  with its amplitude, the nearest of the theory's rightmost roots (``theory_match``) and |s - s_theory| /
  |s_theory| (``relative_error``); ``fit_quality`` (residual RMS / free-response RMS, trusted <= 0.2, and
  the strongest root's shift when the model order grows by 2, trusted <= 2 % of |s|; when not trustworthy
  ``identified_roots`` is null and ``reason`` says why); ``identified_root``: the first of them;
  ``free_oscillation``: the strongest oscillating root (frequency, growth rate, amplitude, state growing /
  sustained / decaying over the spectrum window; without a trustworthy fit the strongest non-harmonic peak,
  ``source`` says which); the RTHS-benchmark tracking criteria J1 (ms), J2 (%),
  J3 (%) of measured against commanded;
* loop delay: injected delay + the beam's median execution lag (from /diagnostics; J1 if absent), and the
  theory (rtds_core rightmost roots and exact forced amplitude) at that delay (``theory_beam``: an n-DOF model's run
  with the FE beam is compared with the FE beam's theory, rtds_analysis.theory_comparison.run_tip).
Writes report.md and PNG figures (time series, phase portrait (u(t), u(t - tau)), spectrum with the peaks
labelled, synchronisation subspace) into --out (default: BAG_analysis next to the bag). With profile messages
on ``beam_profile`` (FE beam) also ``space_time.png`` and ``profile_snapshots.png`` and ``profile_samples`` in
the JSON (rtds_analysis/profile.py); with every DOF of an n-DOF model on ``numerical_state`` also
``numerical_state.png``, ``dof_amplitudes.png`` and ``numerical_state`` in the JSON (each DOF's steady amplitude
against the theory's: rtds_analysis/numerical_state.py); without them nothing changes.
Bad input (not a bag, missing topics, empty or truncated bag) is one line on stderr, exit 2.
``rtds_analyze SWEEP_DIR`` analyses a sweep instead (see rtds_analysis.sweep): amplitude response figure.

This module is the command line; the work is in rtds_analysis.run_data (the run read from its bag),
run_analysis (the quantities above), theory_comparison (the theory at the loop delay), figures and report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rtds_analysis import sweep
from rtds_analysis.bag import BagError
from rtds_analysis.figures import write_figures
from rtds_analysis.numerical_state import numerical_state_outputs, report_rows
from rtds_analysis.profile import profile_outputs
from rtds_analysis.report import public, summary_line, write_report
from rtds_analysis.run_analysis import analyse
from rtds_analysis.run_data import read_run, run_parameters
from rtds_analysis.signals import AnalysisError
from rtds_core.parameters import in_si_units
from rtds_core.validation import ParameterError

PROGRAM = "rtds_analyze"


class UsageError(Exception):
    pass


def _main_sweep(args: argparse.Namespace) -> int:
    """rtds_analyze SWEEP_DIR: every point analysed, the amplitude response against the theory."""
    try:
        result = sweep.analyse_sweep(args.bag, progress=not args.json)
        out = args.out if args.out is not None else args.bag / "analysis"
        out.mkdir(parents=True, exist_ok=True)
        figure = sweep.write_sweep_figure(result, out, run=args.bag.name)
        report = sweep.write_sweep_report(result, args.bag, out, figure)
    except (BagError, AnalysisError, ParameterError, UsageError) as error:
        return _fail(error)
    summary = {**sweep.public_sweep(result), "report": str(report), "figures": [str(figure)]}
    return _finish(summary, out / "sweep_analysis.json", args.json,
                   f"sweep of {len(result['points'])} points ({result['kind']}); largest |measured/exact - 1| "
                   f"{result['max_relative_difference']}; report {report}")


def _fail(error: Exception) -> int:
    print(f"{PROGRAM}: error: {str(error).splitlines()[0]}", file=sys.stderr)
    return 2


def _finish(summary: dict[str, Any], path: Path, as_json: bool, line: str) -> int:
    """Write the summary JSON next to the report and print it (--json) or one line."""
    path.write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary) if as_json else line)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("bag", type=Path, help="a bag, or a sweep folder (holding sweep.json from rtds_experiment)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, help="folder for report.md and the figures (default BAG_analysis)")
    parser.add_argument("--params", type=Path, help="parameter file of the run (bags without rtds custom data)")
    parser.add_argument("--start", type=float, help="slice start (time units from sample 0)")
    parser.add_argument("--end", type=float, help="slice end (time units from sample 0)")
    args = parser.parse_args(argv)
    if sweep.is_sweep(args.bag):
        return _main_sweep(args)
    try:
        data = read_run(args.bag, progress=not args.json)
        params = run_parameters(data, args.params)
        result = analyse(data, params, args.start, args.end)
        out = args.out if args.out is not None else args.bag.with_name(args.bag.name + "_analysis")
        out.mkdir(parents=True, exist_ok=True)
        unit = "s" if in_si_units(params) else "time unit"
        preset = data.custom.get("rtds.preset")
        run = f"{preset}, bag {args.bag.name}" if preset else args.bag.name
        figures = write_figures(result, out, unit, run=run)
        profile_figures, profile_summary = profile_outputs(args.bag, out, result, unit)  # FE beam: beam_profile
        state_figures, state_summary = numerical_state_outputs(args.bag, out, result, params, run)  # n-DOF model
        figures += profile_figures + state_figures
        report = write_report(result, args.bag, out, figures, unit, report_rows(state_summary))
    except (BagError, AnalysisError, ParameterError, UsageError) as error:
        return _fail(error)
    summary = {**public(result), **profile_summary, **state_summary, "report": str(report),
               "figures": [str(p) for p in figures]}
    return _finish(summary, out / "analysis.json", args.json, summary_line(result, unit) + f"; report {report}")


if __name__ == "__main__":
    sys.exit(main())
