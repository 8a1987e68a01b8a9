"""rtds_experiment: start the node graph as separate processes on this host, run it, stop it, report.

    rtds_experiment --preset paper_section5|paper_experiment|FILE.yaml --delay SECONDS
                    --mode stepped|realtime --duration SECONDS [--beam single_mode|fe] [--out DIR] [--json]
    rtds_experiment ... --sweep-frequency F1:F2:N | --sweep-delay D1:D2:N   (one run per point, sweep.json)

The three nodes are the executables ``ros2 run`` starts (install/<pkg>/lib/<pkg>/<exe>), each with
``--ros-args --params-file PRESET`` and a few ``-p`` overrides. This process records the loop topics
(raw CDR) and /diagnostics, waits for every node's final status, and writes ``trajectory.csv`` and
``summary.json`` into the output folder. The graph runs on its own ROS_DOMAIN_ID with discovery limited
to this host. ``--delay`` is in seconds for an SI preset and in equation time units for an equation one.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from rtds_bringup.graph import UsageError, install_root, package_share, resolve_preset
from rtds_bringup.graph_runner import PROGRAM, run_graph, run_sweep
from rtds_bringup.outcome import outcome_line, run_outcome
from rtds_bringup.run_config import RunConfig, RunConfigError
from rtds_common.monitor import DEFAULT_MONITOR_RATE_HZ
from rtds_core.arguments import parse_range
from rtds_core.parameters import ParameterError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def safety_parameters(no_safety: bool, ros_params: Sequence[str]) -> dict[str, bool]:
    """The transfer node's safety parameters of ``--no-safety`` and the ``--ros-param`` assignments: with a lab
    driver (``driver:=...`` other than ``emulated``: a physical beam) the transfer node also reads the load cell
    itself, independently of the MSD (``safety.independent_force_check``), and ``--no-safety`` is refused."""
    lab_driver = any(a.startswith("driver:=") and a != "driver:=emulated" for a in ros_params)
    if no_safety:
        if lab_driver:
            raise UsageError("--no-safety is for an emulated beam only, not with a lab driver")
        return {"safety.enabled": False}
    return {"safety.independent_force_check": True} if lab_driver else {}


# the transfer_node parameter each --compensation-* / --actuator-lag option sets (checked by its declared range)
TRANSFER_OPTIONS = {"compensation_order": "compensation.order", "compensation_horizon": "compensation.horizon_s",
                    "compensation_spacing_samples": "compensation.point_spacing_samples",
                    "compensation_adaptation_gain": "compensation.adaptation_gain",
                    "actuator_lag": "actuator.time_constant_s"}

# the rtds_experiment option of each RunConfig field whose option is not --field-name
OPTION_OF_FIELD = {"sample_period_s": "--sample-period", "timeout_s": "--timeout", "monitor_rate_hz": "--monitor-rate",
                   "bag": "--no-bag", "parameters": "--ros-param", "extra": "--ros-param"}


def option_of_field(name: str) -> str:
    """The rtds_experiment option that sets RunConfig field ``name``."""
    return OPTION_OF_FIELD.get(name, "--" + name.replace("_", "-"))


def _transfer_parameters(args: argparse.Namespace) -> dict[str, float | int | bool]:
    """The transfer_node parameters of the --compensation-* and --actuator-lag options, each checked against the
    range the node declares for it (the node would refuse the same values at its start)."""
    given = {option: getattr(args, option) for option in TRANSFER_OPTIONS if getattr(args, option) is not None}
    if not given:
        return {}
    # the node's own declarations (numba and scipy come with them: loaded only when these options are given)
    from rtds_common.experiment_parameters import TRANSFER_DYNAMICS_SPECS

    specs = {spec.name: spec for spec in TRANSFER_DYNAMICS_SPECS}
    chosen: dict[str, float | int | bool] = {}
    for option, value in given.items():
        name = TRANSFER_OPTIONS[option]
        try:
            specs[name].check(value)
        except ParameterError as error:
            raise UsageError(f"--{option.replace('_', '-')}: {error}") from None
        chosen[name] = value
    if "compensation.order" not in chosen and any(name.startswith("compensation.") for name in chosen):
        raise UsageError("--compensation-horizon/-spacing-samples/-adaptation-gain need --compensation-order")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--preset", required=True, help="paper_section5, paper_experiment or a YAML file")
    parser.add_argument("--delay", type=float, help="transfer delay (s for SI presets, equation units otherwise)")
    parser.add_argument("--mode", choices=("stepped", "realtime"), default="stepped")
    parser.add_argument("--duration", type=float, default=10.0, help="run length (s or equation units)")
    parser.add_argument("--beam", choices=("single_mode", "fe"), default="single_mode")
    parser.add_argument("--sample-period", type=float, help="override sample_period_s")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: random 120-220)")
    parser.add_argument("--out", type=Path, default=Path("out/experiment"))
    parser.add_argument("--attach", action="store_true",
                        help="start no nodes: record a graph started elsewhere (current ROS_DOMAIN_ID)")
    parser.add_argument("--timeout", type=float, help="give up after this many seconds (wall clock)")
    parser.add_argument("--rt-priority", type=int, default=20,
                        help="realtime: SCHED_FIFO priority of the nodes (0 = normal scheduling; default 20)")
    parser.add_argument("--no-bag", action="store_true", help="do not record a bag (only trajectory.csv)")
    parser.add_argument("--online-analysis", action="store_true",
                        help="also start analysis_node (its spectra and statuses go into the bag)")
    parser.add_argument("--sweep-frequency", type=parse_range, metavar="F1:F2:N",
                        help="one run per forcing frequency (Hz; cycles per time unit for equation presets), "
                             "each recorded in OUT/point_NN, manifest OUT/sweep.json (rtds_analyze OUT)")
    parser.add_argument("--sweep-delay", type=parse_range, metavar="D1:D2:N",
                        help="one run per delay (same units as --delay), like --sweep-frequency")
    parser.add_argument("--compensation-order", type=int, choices=(0, 1, 2, 3),
                        help="transfer_node: polynomial forward prediction of this order (default: none)")
    parser.add_argument("--compensation-horizon", type=float,
                        help="prediction horizon (s or equation units; default: delay + actuator lag)")
    parser.add_argument("--compensation-spacing-samples", type=int, help="samples between the prediction's fit points")
    parser.add_argument("--compensation-adaptation-gain", type=float,
                        help="> 0: the prediction horizon adapts online (e.g. 0.002; time constant ~1/gain samples)")
    parser.add_argument("--actuator-lag", type=float, help="first-order actuator time constant (s or equation units)")
    parser.add_argument("--no-safety", action="store_true",
                        help="safety.enabled:=false: no limits, instability guard or watchdog stop; only for a study "
                             "of the instability itself with an emulated beam (refused with a lab driver)")
    parser.add_argument("--inject-kill", metavar="NODE:SECONDS",
                        help="fault test: SIGKILL msd_node, transfer_node or beam_node SECONDS after the loop started")
    parser.add_argument("--ros-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="any further ROS parameter for the nodes (repeatable), e.g. delay.model:=jitter")
    parser.add_argument("--managed", action="store_true",
                        help="lifecycle-managed nodes (autostart:=false): this process configures and activates them, "
                             "and deactivates and shuts them down after the run")
    parser.add_argument("--runs", type=int, default=1,
                        help="with --managed: this many runs in the same processes (OUT/run_NN each, OUT/runs.json)")
    parser.add_argument("--deactivate", metavar="NODE:SECONDS",
                        help="with --managed: deactivate NODE SECONDS after the loop started (transfer_node: the safe "
                             "stop of a deactivate; beam_node: a stopped rig)")
    parser.add_argument("--restart-after", type=float, metavar="SECONDS",
                        help="with --deactivate: activate that node again SECONDS later (the loop must not resume)")
    parser.add_argument("--reset-between-runs", action="store_true",
                        help="with --runs: call transfer_node's safety_reset before each later run (after an emergency "
                             "stop the next run is refused without it)")
    parser.add_argument("--monitor-rate", type=float, default=DEFAULT_MONITOR_RATE_HZ, metavar="HZ",
                        help="republish each recorded topic at most HZ times a second on monitor/<topic>, for plots "
                             "and ros2 topic echo (docs/observing.md); 0: off (default %(default)g)")
    parser.add_argument("--json", action="store_true")
    try:
        args = parser.parse_args(argv)
        transfer = _transfer_parameters(args)
        extra: list[str] = []
        transfer.update(safety_parameters(args.no_safety, args.ros_param))
        for assignment in args.ros_param:
            if ":=" not in assignment or not assignment.split(":=", 1)[0]:
                raise UsageError(f"--ros-param expects NAME:=VALUE, got {assignment!r}")
            extra += ["-p", assignment]
        inject_kill = _node_and_seconds("--inject-kill", args.inject_kill) if args.inject_kill is not None else None
        deactivate = _node_and_seconds("--deactivate", args.deactivate) if args.deactivate is not None else None
        if args.sweep_frequency and args.sweep_delay:
            raise UsageError("--sweep-frequency and --sweep-delay cannot be combined")
        for option, sweep in (("--sweep-frequency", args.sweep_frequency), ("--sweep-delay", args.sweep_delay)):
            if sweep and sweep[0] <= 0:
                raise UsageError(f"{option} must start above 0")
        for option, asked in (("--inject-kill", inject_kill), ("--managed", args.managed), ("--attach", args.attach)):
            if asked and (args.sweep_frequency or args.sweep_delay):  # RunConfig is one run: it checks the rest
                raise UsageError(f"{option} is one run: not with a sweep")
        root = install_root()
        preset = resolve_preset(package_share(root), args.preset)
        config = RunConfig(preset, args.delay, args.mode, args.duration, args.beam, args.out, domain_id=args.domain_id,
                           sample_period_s=args.sample_period, extra=tuple(extra), timeout_s=args.timeout,
                           attach=args.attach, rt_priority=args.rt_priority, bag=not args.no_bag,
                           online_analysis=args.online_analysis, parameters=transfer, inject_kill=inject_kill,
                           managed=args.managed, runs=args.runs, deactivate=deactivate,
                           restart_after=args.restart_after, reset_between_runs=args.reset_between_runs,
                           monitor_rate_hz=args.monitor_rate)
        sweep = args.sweep_frequency or args.sweep_delay
        if sweep:
            kind = "frequency" if args.sweep_frequency else "delay"
            manifest = run_sweep(config, kind, np.linspace(*sweep),
                                 echo=None if args.json else (lambda line: print(line, flush=True)))
            failed_points = [point for point in manifest["points"] if not point["ok"]]
            if args.json:
                print(json.dumps(manifest))
            if failed_points:  # the last line: the outcome and the first failure's reason
                first = failed_points[0]
                print(f"{PROGRAM}: FAILED: {len(failed_points)} of {len(manifest['points'])} runs failed, the first "
                      f"(point {first['index']}): {first['stop_reason']}; manifest {manifest['manifest']}",
                      file=sys.stderr, flush=True)
            elif not args.json:  # stdout stays one JSON document with --json
                print(f"{PROGRAM}: ok: sweep of {len(manifest['points'])} runs; manifest {manifest['manifest']} "
                      f"(analyse with: rtds_analyze {args.out})", flush=True)
            return 0 if manifest["ok"] else 1
        summary = run_graph(config)
    except RunConfigError as error:  # named by the options that set the fields
        print(f"{PROGRAM}: error: {error.named(option_of_field)}", file=sys.stderr)
        return 2
    except (UsageError, ParameterError) as error:
        print(f"{PROGRAM}: error: {str(error).splitlines()[0]}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    runs = summary.get("runs", [summary])
    for run in runs:
        if not args.json:
            unit = "s" if run.get("delay_unit") == "s" else "equation time units"
            print(("" if "run" not in run else f"run {run['run']}: ")
                  + f"{run['samples_done']} of {run['samples_planned'] or '?'} samples, mode {run['mode']}, delay "
                  f"{run['delay']} {unit}, measured loop delay {run['measured_loop_delay']:.6g} {unit}"
                  + "".join(f"; wrote {path}" for path in (run["csv"], run.get("bag")) if path and Path(path).exists()),
                  flush=True)
    failed = [run for run in runs if not run["ok"]]
    if failed:  # the last line on the terminal: the outcome, the reason, the next step
        print(("" if len(runs) == 1 else f"run {failed[0].get('run', 1)} of {len(runs)}: ")
              + outcome_line(PROGRAM, run_outcome(failed[0])), file=sys.stderr, flush=True)
    elif not args.json:
        print(outcome_line(PROGRAM, run_outcome(runs[-1])) + ("" if len(runs) == 1 else f" (each of {len(runs)} runs)"),
              flush=True)
    return 0 if summary["ok"] else 1


def _node_and_seconds(option: str, value: str) -> tuple[str, float]:
    """NODE:SECONDS of --inject-kill / --deactivate (RunConfig checks the node and the seconds)."""
    node_name, _, seconds = value.partition(":")
    try:
        return node_name, float(seconds)
    except ValueError:
        raise UsageError(f"{option} expects NODE:SECONDS, got {value!r}") from None


if __name__ == "__main__":
    sys.exit(main())
