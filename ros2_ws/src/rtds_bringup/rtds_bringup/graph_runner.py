"""The graph runner of rtds_experiment: run one configured graph (RunConfig) or a sweep of them, record, summarise.

``run_graph(config)`` starts the nodes rtds_bringup.graph.describe_graph lists as processes (or attaches to a
graph started elsewhere), records the loop topics, the sensors and /diagnostics with rtds_analysis.recorder,
drives the lifecycle of managed nodes, waits for every node's final status, stops the processes, removes the
Fast DDS files its run left in /dev/shm, and writes ``trajectory.csv``, ``summary.json`` and the bag into the
output folder. ``run_sweep`` runs one configuration per point of a frequency or delay sweep. The command line
is rtds_bringup.cli.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rtds_bringup.graph import (
    ANALYSIS_NODE,
    FASTDDS_PROFILE_VARIABLE,
    NODES,
    NodeDescription,
    UsageError,
    fastdds_profile,
    install_root,
    package_share,
    parameter_value,
)
from rtds_bringup.node_parameters import running_parameters
from rtds_bringup.outcome import run_outcome
from rtds_bringup.run_config import RunConfig
from rtds_core.parameters import (
    AnyParameters,
    EquationParameters,
    load_experiment,
    read_ros_parameter_file,
)
from rtds_core.validation import run_sample_count

if TYPE_CHECKING:
    from rtds_analysis.recorder import Recorder

PROGRAM = "rtds_experiment"
END_WAIT_S = 5.0  # after the last final status: wait at most this long for the loop topics' end markers
FAULT_WAIT_S = 15.0  # after a node died without reporting: how long the others get to stop and exit by themselves
END_GRACE_S = 0.3  # then record until nothing arrived for this long
ANALYSIS_READY_TIMEOUT_S = 30.0  # --online-analysis: how long the loop waits for analysis_node's "ready"
ATTACH_FIND_TIMEOUT_S = 60.0  # --attach: how long to wait for a loop node to appear (unless --timeout)


@dataclass
class Recording:
    """Raw loop messages and the nodes' final diagnostics."""

    commands: list[bytes] = field(default_factory=list)
    actuator: list[bytes] = field(default_factory=list)
    forces: list[bytes] = field(default_factory=list)
    statuses: dict[str, dict[str, str]] = field(default_factory=dict)
    scheduling: str = "other"  # the recorder's own scheduling policy while it recorded
    notes: dict[str, Any] = field(default_factory=dict)  # e.g. an injected fault, copied into the summary


def _shm_files_in_use() -> set[str]:
    """Names of /dev/shm files that another live process sharing this /dev/shm has mapped or open (other graphs
    on this host). Fast DDS names its files by port, so a process with a private /dev/shm has files of the same
    names: they are not these and do not count. This process's own mappings do not count either: once its
    context is shut down they are what Fast DDS kept of its participant and of its peers' segments (a killed
    node's included), and an unlinked name stays mapped."""
    names: set[str] = set()
    own = str(os.getpid())
    shm_device = os.stat("/dev/shm").st_dev
    for pid in (p for p in os.listdir("/proc") if p.isdigit() and p != own):
        with contextlib.suppress(OSError):  # a process with a /dev/shm of its own (a private tmpfs) has other
            if os.stat(f"/proc/{pid}/root/dev/shm").st_dev != shm_device:  # files of the same names: not ours
                continue
        with contextlib.suppress(OSError), open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as maps:
            names.update(line.rsplit("/dev/shm/", 1)[1].strip() for line in maps if "/dev/shm/" in line)
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if target.startswith("/dev/shm/"):
                        names.add(target[len("/dev/shm/"):])
    return names


def _decode_all(messages: list[bytes]) -> dict[str, np.ndarray]:
    """Concatenate the samples of recorded JointTrajectory batches: execution times (ns) and fields."""
    from rtds_common.trajectory_codec import FIELDS, decode_trajectory

    columns: dict[str, list[np.ndarray]] = {name: [] for name in ("time_ns", *FIELDS)}
    for data in messages:
        batch = decode_trajectory(data)
        if batch.size == 0:
            continue
        columns["time_ns"].append(batch.sample_times_ns())
        for name in FIELDS:
            value = getattr(batch, name)
            columns[name].append(value if value is not None else np.full(batch.size, np.nan))
    return {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in columns.items()}


def _has_sample(messages: list[bytes]) -> bool:
    """Whether the newest recorded loop message carries samples (not a start probe or the end marker)."""
    from rtds_common.trajectory_codec import TrajectoryFormatError, decode_trajectory

    try:
        return bool(messages) and decode_trajectory(messages[-1]).size > 0
    except TrajectoryFormatError:
        return False


def _sample_grid(command_times_ns: np.ndarray, msd_status: dict[str, str]) -> tuple[int, int, int] | None:
    """(t0 ns, sample period ns, samples n = K + 1) of the run: from msd_node's final status (its epoch,
    period and last sample K) when it reported them, else from the recorded commands (first stamp, first
    spacing, last index); None when nothing was recorded."""
    try:
        t0, period = int(msd_status["epoch_ns"]), int(msd_status["sample_period_ns"])
        return t0, period, int(msd_status["samples"]) + 1
    except (KeyError, ValueError):
        pass
    if command_times_ns.size < 2:
        return None if command_times_ns.size == 0 else (int(command_times_ns[0]), 1, 1)
    t0, period = int(command_times_ns[0]), int(command_times_ns[1] - command_times_ns[0])
    return t0, period, int(np.rint((command_times_ns[-1] - t0) / period)) + 1


def _on_sample_grid(samples: dict[str, np.ndarray], t0_ns: int, period_ns: int, n: int,
                    fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Place decoded samples at their sample index round((t - t0)/h) in arrays of length n (NaN elsewhere)."""
    grid = {name: np.full(n, np.nan) for name in fields}
    index = np.rint((samples["time_ns"] - t0_ns) / period_ns).astype(np.int64)
    keep = (index >= 0) & (index < n)
    for name in fields:
        grid[name][index[keep]] = samples[name][keep]
    return grid


def _new_bag_path(out: Path) -> Path:
    """out/bag_YYYYmmdd_HHMMSS (like ros2 bag record's default name), with _2, _3 ... if taken: a bag is
    never overwritten."""
    base = out / time.strftime("bag_%Y%m%d_%H%M%S")
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


def run_graph(config: RunConfig) -> dict[str, Any]:
    """Run the graph of ``config`` (its nodes as processes, or attached to one started elsewhere), record it,
    and return the summary (also written to ``config.out``; with ``runs`` > 1 the manifest of the runs)."""
    import rclpy
    from rclpy.utilities import try_shutdown

    from rtds_analysis.bag import BagWriter
    from rtds_analysis.recorder import Recorder
    from rtds_common.runtime import LeanLoop, enter_fifo_scheduling
    from rtds_common.topics import ACTUATOR_COMMAND, DIAGNOSTICS, INTERFACE_COMMAND, INTERFACE_FORCE

    params = load_experiment(config.preset)
    equation_units = isinstance(params, EquationParameters)
    delay_key = "equation.delay" if equation_units else "transfer.delay_s"
    root = install_root()
    profile = fastdds_profile(package_share(root))
    domain = config.domain_id if config.domain_id is not None else random.randint(120, 220)
    graph = config.graph(profile)
    if profile.is_file():  # unless the caller chose a profile of their own
        os.environ.setdefault(FASTDDS_PROFILE_VARIABLE, str(profile))  # this recorder's participant
    config.out.mkdir(parents=True, exist_ok=True)
    shm_before = _shm_files()

    if not config.attach:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init(args=[])
    node = rclpy.create_node("rtds_experiment_recorder")
    # The lean loop (one wait set, raw takes): rclpy's executor would cost this process ~0.1 ms of CPU per
    # message, taken from the real-time nodes on a small machine.
    loop = LeanLoop(node)
    flat = read_ros_parameter_file(config.preset)  # what rtds_analyze needs to compute the theory next to the data
    if config.delay is not None:
        flat[delay_key] = float(config.delay)
    if config.sample_period_s is not None:
        flat["sample_period_s"] = float(config.sample_period_s)
    flat.update({key: parameter_value(value) for key, value in (config.parameters or {}).items()})
    flat.update(_assignments(config.extra))  # --ros-param NAME:=VALUE: what the nodes run with

    def new_run(run_out: Path, index: int) -> _Run:
        """The recording of one run; its bag (rtds_analysis.bag, MCAP): every loop and sensor message and
        /diagnostics, raw (cut at the last field where a Fast CDR writer padded it: rtds_analysis.bag.BagWriter)."""
        run_out.mkdir(parents=True, exist_ok=True)
        writer = BagWriter(_new_bag_path(run_out)) if config.bag else None
        if writer is not None:
            writer.set_custom_data("rtds.parameters", json.dumps(flat))
            writer.set_custom_data("rtds.mode", config.mode)
            writer.set_custom_data("rtds.preset", config.preset.stem)  # what figure titles name
            writer.set_custom_data("rtds.beam_model", config.beam)
        return _Run(index, run_out, Recording(), writer)

    current: list[_Run] = []  # the run being recorded (what the hooks keep the loop messages for)
    recorder = Recorder(node, loop, config.monitor_rate_hz)

    analysis_ready: list[bool] = []  # analysis_node said "ready" (it is started first and waited for)
    _subscribe_recording(recorder, config, current, analysis_ready)
    processes: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    done: list[_Run] = []
    manager: Any = None
    names = [name for _, name in NODES]
    interrupted = False  # SIGINT/SIGTERM: stop the nodes (finally) and summarise what was recorded
    recording_scheduling = "other"  # the recorder's own scheduling policy while it records
    limit = config.timeout_s if config.timeout_s is not None else \
        60.0 + (3.0 * config.duration if config.mode == "realtime" else 600.0)
    find_within_s = None
    if config.attach:
        find_within_s = config.timeout_s if config.timeout_s is not None else ATTACH_FIND_TIMEOUT_S
        print(f"{PROGRAM}: attach: waiting up to {find_within_s:g} s for msd_node, transfer_node and beam_node on "
              f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
              f"(discovery range {os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')}), then recording "
              "until each has reported its final status", file=sys.stderr, flush=True)

    def graph_seen() -> bool:
        return any(node.count_publishers(topic) for topic in (INTERFACE_COMMAND, ACTUATOR_COMMAND, INTERFACE_FORCE))

    parameters_from = ["the preset"]

    def learn_parameters() -> None:
        """Attach: the preset's keys as the running nodes hold them (the bag records what ran)."""
        learned = running_parameters([name for _, name in NODES], list(flat))
        if learned:
            flat.update(learned)
            parameters_from[0] = "the running nodes"
            for run in current:
                if run.writer is not None:
                    run.writer.set_custom_data("rtds.parameters", json.dumps(flat))

    try:
        # recording from the first process on
        first_run = new_run(config.out if config.runs == 1 else config.out / "run_01", 1)
        current[:] = [first_run]
        recorder.begin(first_run.writer)
        done.append(first_run)
        # the online analysis first: the loop starts once it is ready (a stepped run can be over within a second)
        if not config.attach:
            _start_nodes(graph, root, domain, config.out, loop, analysis_ready, processes, logs)
        recording_scheduling = _recorder_scheduling(config)
        if config.managed:
            from rtds_bringup.lifecycle import LifecycleManager

            manager = LifecycleManager(names)
            missing = manager.wait_for_services(float(limit))
            if missing:
                raise UsageError(f"no lifecycle services from {', '.join(missing)} (see their logs in {config.out})")
            # their /diagnostics (a refused transition says why there) must reach this recorder from the start
            diagnostics = [sub for sub in node.subscriptions if sub.topic_name == DIAGNOSTICS]
            loop.spin_until(lambda: all(sub.get_publisher_count() >= len(names) for sub in diagnostics), 10.0)
        expected = len(NODES) + int(config.online_analysis)
        for index in range(1, config.runs + 1):
            run = first_run if index == 1 else new_run(config.out / f"run_{index:02d}", index)
            run.recording.scheduling = recording_scheduling
            current[:] = [run]
            if run is not first_run:
                done.append(run)
                recorder.begin(run.writer)
            if manager is not None and not _start_managed_run(manager, run, config.reset_between_runs, loop):
                break
            interrupted = _record_run(loop, recorder, run, processes, expected, limit, config.inject_kill,
                                      config.deactivate, config.restart_after, manager,
                                      graph_seen if find_within_s is not None else None, find_within_s,
                                      learn_parameters if config.attach else None)
            if manager is not None and not interrupted:  # after the run: nothing left to stop
                run.recording.notes["lifecycle_deactivate_refused"] = manager.change_all(
                    [name for name in names if manager.state(name) == "active"], "deactivate")
            seen_mode = run.recording.statuses.get("msd_node", {}).get("mode")
            if run.writer is not None and seen_mode is not None:  # attached: the mode the nodes ran in
                run.writer.set_custom_data("rtds.mode", seen_mode)
            if interrupted:
                break
        if manager is not None and not interrupted:
            for name in names:  # inactive (or unconfigured after a refusal) -> finalized: the process exits 0
                process = processes.get(name)
                manager.change(name, "shutdown", exited_cleanly=None if process is None else (
                    lambda p=process: p.poll() == 0))
        if not interrupted:  # the nodes exit by themselves after their final status (or shutdown)
            refused = any("refused_to_start" in run.recording.notes for run in done)
            loop.spin_until(lambda: all(p.poll() is not None for p in processes.values()), 0.0 if refused else 10.0,
                            poll_s=0.02)
    finally:
        if recording_scheduling != "other":
            enter_fifo_scheduling(0)  # back to normal scheduling (a sweep's next run starts its nodes from here)
        _stop_processes(processes)
        if manager is not None:
            manager.close()
        loop.close()
        node.destroy_node()
        for run in done:
            if run.writer is not None:
                run.writer.close()
        try_shutdown()
        _remove_new_fastdds_files(shm_before)
    nominal_delay = config.delay if config.delay is not None else float(flat.get(delay_key, (
        params.delay if equation_units else params.delay_s)))  # type: ignore[union-attr]
    context = {"domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0")) if config.attach else domain,
               "parameters_from": parameters_from[0],
               # the monitor stream's copies (rtds_common.monitor), counted since this recorder started
               "monitor": {"rate_hz": recorder.monitor.rate_hz, "published": dict(recorder.monitor.published)}}
    lifecycle = [list(entry) for entry in manager.log] if manager is not None else []
    planned = None if config.attach else run_sample_count(config.duration, flat["sample_period_s"])
    return _write_summaries(config, done, processes, logs, nominal_delay, equation_units, lifecycle, context, planned)


def _assignments(arguments: tuple[str, ...]) -> dict[str, Any]:
    """The ``-p NAME:=VALUE`` of ROS arguments as values (YAML, as a node reads them)."""
    import yaml

    values: dict[str, Any] = {}
    for flag, assignment in itertools.pairwise(arguments):
        if flag == "-p" and ":=" in assignment:
            name, text = assignment.split(":=", 1)
            values[name] = yaml.safe_load(text)
    return values


def _subscribe_recording(recorder: Recorder, config: RunConfig, current: list[_Run],
                         analysis_ready: list[bool]) -> None:
    """What rtds_experiment records: the loop topics (kept in the current run's Recording too), the sensors, the
    beam's profile, the numerical model's DOFs and the online analysis's spectrum (into the bag), and /diagnostics,
    whose final statuses go into the Recording (and analysis_node's "ready" into ``analysis_ready``)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from rtds_common.qos import DIAGNOSTICS_QOS, LOOP_QOS, SENSOR_QOS
    from rtds_common.topics import (
        ACTUATOR_COMMAND,
        BEAM_PROFILE,
        DIAGNOSTICS,
        ENCODER,
        INTERFACE_COMMAND,
        INTERFACE_FORCE,
        LOAD_CELL,
        NUMERICAL_STATE,
    )

    def kept(messages: str) -> Callable[[bytes], None]:
        """The hook that keeps a loop topic's messages in the current run's ``Recording.<messages>``."""
        def keep(data: bytes) -> None:
            getattr(current[0].recording, messages).append(data)
        return keep

    trajectory = "trajectory_msgs/msg/JointTrajectory"
    for topic, messages in ((INTERFACE_COMMAND, "commands"), (ACTUATOR_COMMAND, "actuator"),
                            (INTERFACE_FORCE, "forces")):
        recorder.subscribe(topic, trajectory, LOOP_QOS, end_marked=True, hook=kept(messages))  # the writer's QoS
    if config.bag:
        recorder.subscribe(LOAD_CELL, "geometry_msgs/msg/WrenchStamped", SENSOR_QOS)
        recorder.subscribe(ENCODER, "sensor_msgs/msg/JointState", SENSOR_QOS)
        recorder.subscribe(BEAM_PROFILE, "sensor_msgs/msg/JointState", SENSOR_QOS)
        recorder.subscribe(NUMERICAL_STATE, "sensor_msgs/msg/JointState", SENSOR_QOS)
    if config.bag and config.online_analysis:
        recorder.subscribe("tip_spectrum", "std_msgs/msg/Float64MultiArray", LOOP_QOS)

    def on_diagnostics(data: bytes) -> None:
        message = deserialize_message(data, DiagnosticArray)
        run = current[0]
        for status in message.status:
            name = status.name.rsplit("/", 1)[-1]
            level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
            if name == ANALYSIS_NODE[1] and status.message == "ready":
                analysis_ready.append(True)
            if status.message == "finished" or level >= 2 or status.message.startswith("deactivated"):
                values = {kv.key: kv.value for kv in status.values}
                run.recording.statuses[name] = {"level": str(level), "message": status.message, **values}
                if config.managed:  # every final status, in order (a node restarted within a run reports twice)
                    run.recording.notes.setdefault("statuses_seen", []).append([name, str(level), status.message])

    recorder.subscribe(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS, monitored=False,
                       hook=on_diagnostics)


def _start_nodes(graph: list[NodeDescription], root: Path, domain: int, out: Path, loop: Any,
                 analysis_ready: list[bool], processes: dict[str, Any], logs: dict[str, Path]) -> None:
    """Start the described nodes as processes (into ``processes``, each logging to ``out/<name>.log``); the
    online analysis first, and the loop once it said it is ready (a stepped run can be over within a second)."""
    for described in graph:
        name = described.name
        if name != ANALYSIS_NODE[1] and ANALYSIS_NODE[1] in processes and not analysis_ready:
            loop.spin_until(lambda: bool(analysis_ready) or processes[ANALYSIS_NODE[1]].poll() is not None,
                            ANALYSIS_READY_TIMEOUT_S)
        logs[name] = out / f"{name}.log"
        with logs[name].open("wb") as log:
            processes[name] = subprocess.Popen(
                described.command(root),
                env=dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                         **described.environment),
                stdout=log, stderr=subprocess.STDOUT,
                # the online analysis is an observer: it yields the CPU to the loop and the recording
                preexec_fn=functools.partial(os.nice, described.nice) if described.nice else None)


def _recorder_scheduling(config: RunConfig) -> str:
    """Real time: this recorder runs just below the loop nodes (entered after starting them: children inherit the
    policy), so that nothing else on this host takes the CPU it needs to keep up with the loop topics. The policy
    in effect ("fifo N" or "other")."""
    from rtds_common.runtime import enter_fifo_scheduling

    if config.mode != "realtime" or config.rt_priority <= 1:
        return "other"
    try:
        return enter_fifo_scheduling(config.rt_priority - 1)
    except OSError as error:
        print(f"{PROGRAM}: SCHED_FIFO {config.rt_priority - 1} refused for the recorder ({error})", file=sys.stderr)
        return "other"


def _start_managed_run(manager: Any, run: _Run, reset_between_runs: bool, loop: Any) -> bool:
    """Configure (first run) and activate the managed nodes, downstream first (a node's peers have rebuilt their
    run before it starts); a later run after the safety reset when asked. False when a transition was refused
    (noted in the run, and the nodes already active deactivated)."""
    names = [name for _, name in NODES]
    if run.index > 1 and reset_between_runs:
        run.recording.notes["safety_reset"] = manager.safety_reset()
    for transition in ["configure", "activate"] if run.index == 1 else ["activate"]:
        refused = manager.change_all(list(reversed(names)), transition)
        if refused:
            run.recording.notes["lifecycle_refused"] = {"transition": transition, "nodes": refused}
            # those already started end their run (a deactivate while waiting for their peers)
            manager.change_all([n for n in names if manager.state(n) == "active"], "deactivate")
            break
    run.recording.notes["lifecycle_states"] = {name: manager.state(name) for name in names}
    if "lifecycle_refused" in run.recording.notes:
        loop.spin_until(lambda: False, 0.5)  # the refusal's /diagnostics status
        return False
    return True


def _write_summaries(config: RunConfig, done: list[_Run], processes: dict[str, Any], logs: dict[str, Path],
                     nominal_delay: float, equation_units: bool, lifecycle: list[list[Any]], context: dict[str, Any],
                     planned: int | None) -> dict[str, Any]:
    """Each recorded run's summary.json (and with ``runs`` > 1 out/runs.json); returns the one summary or the
    manifest. ``context``: what every summary gets (domain_id, parameters_from, monitor); ``planned``: the
    samples a run was to have (None: attached, unknown)."""
    summaries = []
    for run in done:
        summary = _summarise(run.recording, processes, logs, run.out, config.mode, nominal_delay, equation_units)
        summary.update(run.recording.notes)
        if config.managed:
            summary["run"] = run.index
            summary["pids"] = {name: p.pid for name, p in processes.items()}
            summary["lifecycle"] = lifecycle
            summary["ok"] = summary["ok"] and "lifecycle_refused" not in run.recording.notes
        if run.writer is not None:
            summary["bag"] = str(run.writer.path)
            summary["bag_counts"] = dict(run.writer.counts)
        summary.update(context)
        outcome = run_outcome(summary, planned)
        summary.update(outcome.as_dict())  # ok, stop_reason, next_step, samples_done, samples_planned
        (run.out / "summary.json").write_text(json.dumps(summary, indent=1))
        summaries.append(summary)
    if config.runs == 1:
        return summaries[0]
    manifest = {"runs": summaries, "ok": len(summaries) == config.runs and all(s["ok"] for s in summaries),
                "same_processes": True, "pids": {name: p.pid for name, p in processes.items()},
                "out": str(config.out), "samples": sum(s["samples"] for s in summaries), "mode": config.mode,
                "delay": nominal_delay}
    (config.out / "runs.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def _stop_processes(processes: dict[str, Any]) -> None:
    """SIGINT to each node still running (it stops and reports), then wait for it: SIGKILL after 5 s."""
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes.values():
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _shm_files() -> set[str]:
    """The names in /dev/shm (none without one)."""
    return set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()


def _remove_new_fastdds_files(before: set[str]) -> None:
    """Delete the Fast DDS files that appeared in /dev/shm since ``before`` and that no other live process uses
    (what this run's participants left: a killed node cleans up nothing)."""
    in_use = _shm_files_in_use()
    for name in _shm_files() - before:
        if ("fastrtps" in name or "fastdds" in name) and name not in in_use:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join("/dev/shm", name))


@dataclass
class _Run:
    """One run's recording (a managed graph records several in the same processes)."""

    index: int
    out: Path
    recording: Recording
    writer: Any  # rtds_analysis.bag.BagWriter or None


def _record_run(loop: Any, recorder: Recorder, run: _Run, processes: dict[str, Any], expected: int, limit: float,
                inject_kill: tuple[str, float] | None, deactivate: tuple[str, float] | None,
                restart_after: float | None, manager: Any, graph_seen: Callable[[], bool] | None = None,
                find_within_s: float | None = None, on_found: Callable[[], None] | None = None) -> bool:
    """Record until every node's final status of this run (and the loop topics' end markers); a fault test kills
    a node, a managed one may deactivate a node (and activate it again). ``graph_seen`` (attach): gives up when
    no loop node has appeared within ``find_within_s`` (the note ``attach_found_nothing_s``), and calls
    ``on_found`` once one has. True when interrupted (SIGINT/SIGTERM)."""
    recording = run.recording
    started = time.monotonic()
    found = graph_seen is None
    loop_started: float | None = None
    timed = inject_kill is not None or deactivate is not None

    def restart_pending() -> bool:  # the restarted node has not reported the end of its new run yet
        if deactivate is None or restart_after is None or manager is None:
            return False
        if "restarted" not in recording.notes:
            return True
        seen = [entry for entry in recording.notes.get("statuses_seen", []) if entry[0] == deactivate[0]]
        return bool(recording.notes["restarted"]["accepted"]) and len(seen) < 2

    while (len(recording.statuses) < expected or restart_pending()) and time.monotonic() - started < limit:
        if not loop.spin_once(0.02 if timed else 0.05):
            return True
        if not found:
            found = bool(recording.statuses) or recorder.received > 0 or bool(graph_seen and graph_seen())
            if not found and find_within_s is not None and time.monotonic() - started >= find_within_s:
                recording.notes["attach_found_nothing_s"] = find_within_s
                return False
            if found and on_found is not None:
                on_found()
        if loop_started is None and timed and _has_sample(recording.commands):  # not the start probes
            loop_started = time.monotonic()
        if inject_kill is not None and inject_kill[0] in processes and "injected_kill" not in recording.notes \
                and loop_started is not None and time.monotonic() - loop_started >= inject_kill[1]:
            processes[inject_kill[0]].send_signal(signal.SIGKILL)
            recording.notes["injected_kill"] = {"node": inject_kill[0], "after_s": inject_kill[1],
                                                "commands_recorded": len(recording.commands)}
        if deactivate is not None and manager is not None and loop_started is not None:
            since = time.monotonic() - loop_started
            if "deactivated" not in recording.notes and since >= deactivate[1]:
                recording.notes["deactivated"] = {"node": deactivate[0], "after_s": deactivate[1],
                                                  "commands_recorded": len(recording.commands),
                                                  "accepted": manager.change(deactivate[0], "deactivate")}
            if restart_after is not None and "restarted" not in recording.notes \
                    and since >= deactivate[1] + restart_after:
                recording.notes["restarted"] = {"node": deactivate[0], "after_s": deactivate[1] + restart_after,
                                                "accepted": manager.change(deactivate[0], "activate")}
        if any(p.poll() not in (None, 0) for p in processes.values()):
            failed = [n for n, p in processes.items() if p.poll() not in (None, 0)]
            if all(processes[n].returncode == 2 for n in failed) and not any(
                    _has_sample([message]) for message in recording.commands):
                # refused its parameters at start (exit 2, the reason in its log): nothing can run, stop the others
                recording.notes["refused_to_start"] = failed
                break
            if all(n in recording.statuses for n in failed):
                continue
            # a node died without its final status (e.g. killed): the others detect it (watchdog, idle
            # timeout), stop safely, report and exit by themselves; record until they have
            end = time.monotonic() + FAULT_WAIT_S
            while time.monotonic() < end and loop.spin_once(0.05):
                if all(p.poll() is not None for p in processes.values()):
                    break
            break
    # A node's final status and its last loop messages travel on different topics (no order across
    # writers): keep recording until each loop topic's end marker is in, then until nothing arrives.
    finished = all(status.get("message") == "finished" or status.get("message", "").startswith("deactivated")
                   for status in recording.statuses.values())
    if finished and len(recording.statuses) >= expected and \
            not loop.spin_until(lambda: len(recorder.ended) == 3, END_WAIT_S) and not loop.context_ok():
        return True
    end = time.monotonic() + END_WAIT_S
    while time.monotonic() < end:
        before = recorder.received
        if not loop.spin_once(END_GRACE_S):
            return True
        if recorder.received == before:
            break
    return False


def clock_offsets(statuses: dict[str, dict[str, str]]) -> dict[str, dict[str, dict[str, float]]]:
    """Real time: per loop node and peer, the clock offset it measured (its clock minus the peer's) and the
    uncertainty, in s, from the final statuses (``clock_offset_s.<peer>``, ``clock_offset_uncertainty_s.<peer>``)."""
    prefix = "clock_offset_s."
    offsets: dict[str, dict[str, dict[str, float]]] = {}
    for node, status in statuses.items():
        for key, value in status.items():
            if key.startswith(prefix):
                peer = key[len(prefix):]
                uncertainty = float(status.get(f"clock_offset_uncertainty_s.{peer}", "nan"))
                offsets.setdefault(node, {})[peer] = {"offset_s": float(value), "uncertainty_s": uncertainty}
    return offsets


def _summarise(recording: Recording, processes: dict[str, Any], logs: dict[str, Path], out: Path, mode: str,
               delay: float, equation_units: bool) -> dict[str, Any]:
    commands = _decode_all(recording.commands)
    csv = out / "trajectory.csv"
    msd = recording.statuses.get("msd_node", {})
    mode = msd.get("mode", mode)  # the MSD's own word (an attached graph was started elsewhere)
    grid = _sample_grid(commands["time_ns"], msd)
    n = grid[2] if grid is not None else 0
    completeness: dict[str, int] = {}
    if grid is not None:
        t0, period, n = grid
        issued = _on_sample_grid(commands, t0, period, n, ("positions", "velocities", "accelerations"))
        actuator = _on_sample_grid(_decode_all(recording.actuator), t0, period, n,
                                   ("positions", "velocities", "accelerations"))
        measured = _on_sample_grid(_decode_all(recording.forces), t0, period, n, ("effort", "positions"))
        measured["effort"][0] = 0.0 if np.isnan(measured["effort"][0]) else measured["effort"][0]  # F_0 = 0
        # every sample k has a command, and for k >= 1 an actuator command and a force: count what the
        # recording lacks (lost to this recorder, or never sent)
        completeness = {"expected_samples": n - 1,
                        "missing_commands": int(np.count_nonzero(np.isnan(issued["positions"]))),
                        "missing_actuator_commands": int(np.count_nonzero(np.isnan(actuator["positions"][1:]))),
                        "missing_forces": int(np.count_nonzero(np.isnan(measured["effort"][1:])))}
        table = np.column_stack([
            np.arange(n), np.arange(n) * (period / 1e9), issued["positions"], issued["velocities"],
            issued["accelerations"], actuator["positions"], actuator["velocities"], actuator["accelerations"],
            measured["effort"], measured["positions"]])
        header = ("sample,time_s,displacement,velocity,acceleration,actuator_displacement,actuator_velocity,"
                  "actuator_acceleration,force,measured_displacement")
        np.savetxt(csv, table, delimiter=",", header=header, comments="", fmt="%.17g")
    beam = recording.statuses.get("beam_node", {})
    transfer = recording.statuses.get("transfer_node", {})
    # Effective loop delay: the injected delay plus how late the actuator executed its samples (p50).
    # In stepped mode the beam executes every sample exactly tau after its source: the injected delay.
    lag = float(beam.get("execution_lag_s.p50", "nan"))
    measured_delay = delay + lag if mode == "realtime" and np.isfinite(lag) else delay
    complete = bool(completeness) and all(v == 0 for k, v in completeness.items() if k.startswith("missing"))
    # every node of the loop, and analysis_node when this run started it, must have sent its final status
    required = [name for _, name in NODES] + [name for name in processes if name == ANALYSIS_NODE[1]]
    missing_statuses = [name for name in required if name not in recording.statuses]
    summary: dict[str, Any] = {
        "samples": max(n - 1, 0),
        "recording": {**completeness, "complete": complete, "scheduling": recording.scheduling},
        "mode": mode,
        "delay": delay,
        "delay_unit": "equation time unit" if equation_units else "s",
        "measured_loop_delay": measured_delay,
        "clock_offsets": clock_offsets(recording.statuses),
        "csv": str(csv),
        "out": str(out),
        "exit_codes": {name: p.returncode for name, p in processes.items()},
        "nodes": recording.statuses,
        "logs": {k: str(v) for k, v in logs.items()},
        "transfer": {k: transfer.get(k) for k in ("late", "missing", "out_of_order", "reordered", "resequenced",
                                                   "middleware_delay_s.p50",
                                                   "middleware_delay_s.p99") if k in transfer},
        "missing_statuses": missing_statuses,
        "ok": all(p.returncode == 0 for p in processes.values()) and not missing_statuses
        and all(s.get("message") == "finished" for s in recording.statuses.values()) and complete,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def frequency_parameter(params: AnyParameters, frequency: float) -> dict[str, float]:
    """The ROS parameter that sets the forcing to ``frequency`` cycles per time unit (Hz for SI presets;
    an equation preset's ``equation.omega`` is angular: 2 pi frequency)."""
    if isinstance(params, EquationParameters):
        return {"equation.omega": 2.0 * math.pi * frequency}
    return {"forcing.frequency_hz": frequency}


def run_sweep(config: RunConfig, kind: str, values: np.ndarray,
              echo: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the graph of ``config`` once per point of a frequency or delay sweep, each recorded in
    ``config.out/point_NN``; write ``config.out/sweep.json`` (the manifest rtds_analyze reads) and return it."""
    preset, out = config.preset, config.out
    params = load_experiment(preset)
    equation_units = isinstance(params, EquationParameters)
    base_delay = config.delay if config.delay is not None else (params.delay if isinstance(params, EquationParameters)
                                                    else params.delay_s)
    base_frequency = params.omega / (2.0 * math.pi) if isinstance(params, EquationParameters) \
        else params.forcing_frequency_hz
    manifest: dict[str, Any] = {
        "kind": kind, "preset": str(preset), "frequency_unit": "cycles per time unit" if equation_units else "Hz",
        "delay_unit": "equation time unit" if equation_units else "s", "points": []}
    out.mkdir(parents=True, exist_ok=True)
    for index, value in enumerate(values):
        frequency = float(value) if kind == "frequency" else base_frequency
        point_delay = float(value) if kind == "delay" else base_delay
        parameters = {**config.parameters, **frequency_parameter(params, frequency)}
        summary = run_graph(dataclasses.replace(config, delay=point_delay, out=out / f"point_{index:02d}",
                                                parameters=parameters))
        point = {"index": index, "frequency": frequency, "delay": point_delay, "out": summary["out"],
                 "bag": summary.get("bag"), "samples": summary["samples"], "ok": summary["ok"],
                 "stop_reason": summary["stop_reason"]}
        manifest["points"].append(point)
        if echo is not None:
            echo(f"[{index + 1}/{len(values)}] frequency {frequency:.6g}, delay {point_delay:.6g}: "
                 f"{summary['samples_done']} of {summary['samples_planned']} samples, "
                 + ("ok" if summary["ok"] else f"FAILED: {summary['stop_reason']}"))
    manifest["ok"] = all(p["ok"] for p in manifest["points"])
    from rtds_analysis.sweep import MANIFEST  # the file rtds_analyze looks for

    manifest["manifest"] = str(out / MANIFEST)
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return manifest
