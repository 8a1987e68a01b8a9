"""Node-graph benchmarks (issue 3): the three rtds nodes as processes on this host, next to a bare ring.

Usage (from the repository root; the workspace must be built, ``scripts/setup.sh``)::

    .venv/bin/python bench/bench_graph.py [--quick] [--json FILE] [--markdown FILE]
                                          [--parts ratio,executors,throughput,reference,realtime,observers]

Figures:

* **ratio** (stepped, one-sample delay, paper_section5 with ``equation.delay = 0.001``, h = 1e-3): the graph's
  sample period (1 / msd_node ``samples_per_s``) against the round trip of a bare three-process ring
  (``bench/ring_peer.py``: same executor ``LeanLoop``, same ``LOOP_QOS``, the same one-sample JointTrajectory
  raw bytes forwarded unchanged). Ring and graph runs alternate, the graph variants (``RATIO_VARIANTS``) in an
  order rotated each round; goal: median graph period <= 1.25 x median ring round trip.
* **executors**: the bare ring alone with each executor in its three processes (``ring_peer.py --executor``): the
  lean loop's private wait set (``rtds_common.rclpy_private``) against rclpy's public
  SingleThreadedExecutor and experimental EventsExecutor on the same raw subscriptions, in an order rotated each
  round; the private path stays only if the fastest public executor is ``EXECUTOR_MARGIN`` slower or more.
* **throughput** (stepped): samples/s (msd_node's own figure) against the delay d in samples, goal
  >= 20000 samples/s for d >= 100. Three set-ups, each labelled: the three nodes alone (min_subscribers 1,
  publish_sensor_topics false / true) and the runner (``rtds_experiment``: a 4th process records the loop and
  sensor topics into its bag, each node waits for it: observers 1, beam_node's sensor.observers 1).
* **reference**: one runner recording compared sample for sample with ``rtds_core.closed_loop.run_closed_loop``.
* **realtime** (paper_experiment, 17 ms, 1 kHz, 60 s; through the runner with its default SCHED_FIFO 20, then
  the same with normal scheduling, then the nodes alone): on-time fraction (goal >= 99.9 %),
  period jitter p50/p99, lateness, the added loop delay over the injected one (beam execution lag, goal
  p50 <= 1 ms) and the MSD's information age, with the machine load during the run; then the machine's own
  floor: ``bench/cyclic_floor.c`` (a cyclictest-like C loop, no ROS, no Python, no work, same SCHED_FIFO 20,
  memory locked) for as long, on the same definition of on time. What it misses no node can catch. Each set-up
  is tried at the nodes' default watchdog up to twice, then once at the long one (``--observer-watchdog``) if
  neither finished cleanly; every run's outcome is kept, and a row is a PASS only if all finished
  (bench/verdicts.py).
* **observers** (paper_experiment, 17 ms, 1 kHz, 10 s, watchdog 0.25 s unless ``--observer-watchdog``): runner
  runs with an observer beside them (``bench/observer_peer.py``: a full-rate typed subscriber on the six recorded
  topics, reliable, best effort, without shared memory, subscribed but never read, a busy loop with no ROS, the
  same subscriber on the recorder's ``monitor/<topic>`` copies, parameter queries at 10 Hz) against runs without
  one, the set-ups rotated each round: runs complete, samples lost, on time, what the observer got and cost.

Every process gets a hard timeout (SIGKILL) and its own ROS_DOMAIN_ID from DOMAINS (Fast DDS refuses ids
above 232), discovery limited to this host; the three nodes started here run in a private namespace and the
ring uses private topic names, so another graph on the same domain cannot cross-talk. Fast DDS shared-memory
files that appeared during a run and that no live process uses any more are removed after it.
The result is JSON (``--json``); ``render`` turns it into the summary rows and the Markdown section that
bench/run_benchmarks.py puts into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import secrets
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import verdicts

REPO = Path(__file__).resolve().parent.parent
INSTALL = REPO / "ros2_ws" / "install"
PYTHON = sys.executable
RING_PEER = Path(__file__).resolve().parent / "ring_peer.py"
MESSAGE_INFO_PROBE = Path(__file__).resolve().parent / "message_info_probe.py"
FASTDDS_PROFILE = INSTALL / "rtds_bringup" / "share" / "rtds_bringup" / "config" / "fastdds_profile.xml"
# Fast DDS refuses ids above 232 ("Calculated port number is too high"), so 230-250 leaves only 230-232, where
# other graphs on this machine were seen (cross-talk); the runner's default is 120-220, tests use 150-200.
DOMAINS = (225, 226, 227, 228, 229)
NODES = (("rtds_msd_model", "msd_node"), ("rtds_transfer", "transfer_node"), ("rtds_beam_emulator", "beam_node"))
SHM_DIR = Path("/dev/shm")
SHM_PREFIXES = ("fastrtps_", "fastdds_", "sem.fastrtps_", "sem.fastdds_")
SAMPLE_PERIOD = 1e-3
DELAYS = (1, 10, 100, 200, 1000)
RATIO_GOAL = 1.25
THROUGHPUT_GOAL = 20_000.0
ON_TIME_GOAL = 0.999
ADDED_DELAY_GOAL_S = 1e-3


@dataclass(frozen=True)
class Settings:
    quick: bool
    ratio_pairs: int
    ring_round_trips: int
    ratio_samples: int
    throughput_repeats: int
    throughput_samples: dict[int, int]
    realtime_s: float
    observer_rounds: int
    observer_s: float
    #: the observers part's watchdog (s): long enough that a run ends early only for a stall the observer caused or
    #: worsened beyond a quarter second, so that lost and late samples can be compared (``--observer-watchdog``)
    observer_watchdog_s: float = 0.25
    #: the executors part: rounds of the bare ring with each executor (order rotated), round trips per ring run
    executor_rounds: int = 9
    executor_round_trips: int = 5000

    @classmethod
    def make(cls, quick: bool) -> Settings:
        if quick:
            return cls(True, 2, 2000, 2000, 1, {1: 2000, 10: 5000, 100: 20000, 200: 20000, 1000: 40000}, 10.0, 1, 5.0,
                       executor_rounds=3, executor_round_trips=2000)
        # 9 ratio pairs: single pairs scatter widely on this shared machine (1.14-1.42 in one 5-pair run)
        return cls(False, 9, 5000, 5000, 3, {1: 5000, 10: 20000, 100: 60000, 200: 60000, 1000: 100000}, 60.0,
                   3, 10.0)


# --- processes, domains, shared memory ---------------------------------------------------------------

_domain_cycle = 0


def next_domain() -> int:
    global _domain_cycle
    domain = DOMAINS[_domain_cycle % len(DOMAINS)]
    _domain_cycle += 1
    return domain


def ros_env(domain: int) -> dict[str, str]:
    """The environment of every benchmarked process (graph and bare ring alike): this domain, host-only discovery,
    the rtds Fast DDS profile (as rtds_experiment gives it to its nodes)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
    return env


def with_additions(env: dict[str, str], pythonpath: Path | None, extra_env: dict[str, str] | None) -> dict[str, str]:
    """``env`` with ``pythonpath`` first on PYTHONPATH (e.g. a copy of rtds_common with another codec, or a
    sitecustomize, imported before the installed packages) and ``extra_env`` set."""
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(pythonpath), env.get("PYTHONPATH", "")]))
    env.update(extra_env or {})
    return env


def shm_files() -> set[str]:
    try:
        return {name for name in os.listdir(SHM_DIR) if name.startswith(SHM_PREFIXES)}
    except OSError:
        return set()


def shm_in_use() -> set[str]:
    """Names of /dev/shm files that a live process has open or mapped."""
    used: set[str] = set()
    prefix = str(SHM_DIR) + "/"
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        with contextlib.suppress(OSError), open(proc / "maps", encoding="utf-8", errors="replace") as maps:
            for line in maps:
                index = line.find(prefix)
                if index >= 0:
                    used.add(line[index + len(prefix):].strip().removesuffix(" (deleted)"))
        with contextlib.suppress(OSError):
            for fd in (proc / "fd").iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith(prefix):
                        used.add(target[len(prefix):])
    return used


@contextlib.contextmanager
def shm_cleanup() -> Iterator[None]:
    """Remove the Fast DDS /dev/shm files that appeared inside the block and that nobody uses any more."""
    before = shm_files()
    try:
        yield
    finally:
        new = shm_files() - before
        if new:
            used = shm_in_use()
            for name in new - used:
                with contextlib.suppress(OSError):
                    os.unlink(SHM_DIR / name)


class Processes:
    """Processes of one run: each in its own session, all stopped (SIGINT, then SIGKILL) on exit."""

    def __init__(self) -> None:
        self.items: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(self, name: str, argv: list[str], env: dict[str, str], log: Path | None = None,
              stdout_pipe: bool = False) -> subprocess.Popen[bytes]:
        out: Any = subprocess.PIPE if stdout_pipe else (log.open("wb") if log is not None else subprocess.DEVNULL)
        err: Any = subprocess.DEVNULL
        if log is not None:
            err = subprocess.STDOUT if not stdout_pipe else log.open("wb")
        process = subprocess.Popen(argv, env=env, stdout=out, stderr=err, start_new_session=True)
        for handle in (out, err):
            if hasattr(handle, "close"):
                handle.close()
        self.items.append((name, process))
        return process

    def wait_all(self, deadline: float) -> None:
        for _, process in self.items:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=max(0.0, deadline - time.monotonic()))

    def stop(self) -> None:
        for _, process in self.items:
            if process.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGINT)
        end = time.monotonic() + 3.0
        for _, process in self.items:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=max(0.0, end - time.monotonic()))
        for _, process in self.items:
            if process.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGKILL)
                process.wait()

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Load:
    """Machine load over an interval: load average, busy fraction of all CPUs (/proc/stat), our CPU time."""

    def __init__(self) -> None:
        self.load_start = os.getloadavg()
        self.cpu_start = self._cpu()
        self.wall_start = time.monotonic()
        self.children_start = self._children()

    @staticmethod
    def _cpu() -> tuple[float, float]:
        fields = [float(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        idle = fields[3] + fields[4]
        return sum(fields) - idle, sum(fields)

    @staticmethod
    def _children() -> float:
        usage = os.times()
        return usage.children_user + usage.children_system

    def finish(self) -> dict[str, float]:
        busy0, total0 = self.cpu_start
        busy1, total1 = self._cpu()
        wall = time.monotonic() - self.wall_start
        cpus = os.cpu_count() or 1
        ours = (self._children() - self.children_start) / wall / cpus if wall > 0 else math.nan
        return {"loadavg_start": self.load_start[0], "loadavg_end": os.getloadavg()[0],
                "cpu_busy_fraction": (busy1 - busy0) / (total1 - total0) if total1 > total0 else math.nan,
                "our_cpu_fraction": ours, "cpus": float(cpus), "wall_s": wall}


# --- the ring -----------------------------------------------------------------------------------------


def run_ring(round_trips: int, warmup: int = 200, codec: bool = False, timeout_s: float = 90.0,
             work_us: float = 0.0, pythonpath: Path | None = None,
             extra_env: dict[str, str] | None = None, executor: str = "lean") -> dict[str, Any]:
    """One bare-ring run (bench/ring_peer.py, ``executor`` its --executor); the origin's JSON figures."""
    domain = next_domain()
    env = with_additions(ros_env(domain), pythonpath, extra_env)
    token = secrets.token_hex(3)
    topics = [f"rtds_bench_ring_{token}_{k}" for k in "abc"]
    extra = (["--codec"] if codec else []) + (["--work-us", repr(work_us)] if work_us else [])
    extra += ["--executor", executor] if executor != "lean" else []  # a before tree's ring_peer has no --executor
    deadline = time.monotonic() + timeout_s
    with shm_cleanup(), Processes() as procs:
        for k in (0, 1):
            procs.start(f"relay{k}", [PYTHON, str(RING_PEER), "--role", "relay", "--input", topics[k], "--output",
                                      topics[k + 1], "--timeout", str(timeout_s), *extra], env)
        origin = procs.start("origin", [PYTHON, str(RING_PEER), "--role", "origin", "--input", topics[2], "--output",
                                        topics[0], "--count", str(round_trips), "--warmup", str(warmup),
                                        "--timeout", str(timeout_s), *extra], env, stdout_pipe=True)
        try:
            out, _ = origin.communicate(timeout=max(1.0, deadline - time.monotonic() + 5.0))
        except subprocess.TimeoutExpired:
            return {"error": "ring timed out", "domain": domain}
        procs.wait_all(time.monotonic() + 3.0)
    lines = [line for line in out.decode(errors="replace").splitlines() if line.startswith("{")]
    if not lines:
        return {"error": "ring origin printed nothing", "domain": domain}
    result: dict[str, Any] = json.loads(lines[-1])
    result["domain"] = domain
    return result


# --- the three nodes alone (no recorder) ----------------------------------------------------------------

_LISTENER = r"""
import json, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rtds_common.qos import DIAGNOSTICS_QOS
namespace, timeout = sys.argv[1], float(sys.argv[2])
rclpy.init(args=[])
node = rclpy.create_node("rtds_bench_diagnostics_listener")
def on_status(message):
    for status in message.status:
        if not status.name.startswith(namespace + "/"):
            continue
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        if status.message == "finished" or level >= 2:
            print(json.dumps({"node": status.name.rsplit("/", 1)[-1], "status": {
                "level": str(level), "message": status.message, **{kv.key: kv.value for kv in status.values}}}),
                flush=True)
node.create_subscription(DiagnosticArray, "/diagnostics", on_status, DIAGNOSTICS_QOS)
executor = rclpy.executors.SingleThreadedExecutor()
executor.add_node(node)
print("ready", flush=True)
end = time.monotonic() + timeout
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.05)
"""


def node_executable(package: str, name: str) -> Path:
    return INSTALL / package / "lib" / package / name


def preset_path(name: str) -> Path:
    return INSTALL / "rtds_bringup" / "share" / "rtds_bringup" / "config" / f"{name}.yaml"


def _read_statuses(path: Path) -> dict[str, Any]:
    statuses: dict[str, Any] = {}
    with contextlib.suppress(OSError):
        for line in path.read_text(errors="replace").splitlines():
            if line.startswith("{"):
                with contextlib.suppress(ValueError, KeyError):
                    record = json.loads(line)
                    statuses[record["node"]] = record["status"]
    return statuses


def run_nodes(preset: str, overrides: list[str], timeout_s: float, logdir: Path,
              pythonpath: Path | None = None, extra_env: dict[str, str] | None = None) -> dict[str, Any]:
    """Start the three nodes (private namespace) and a /diagnostics listener; return their final statuses.

    A node's last messages (end-of-run marker, final status) were lost at times when it exited right after
    publishing them (the nodes now wait for their acknowledgement); as a guard, nodes still running 2 s after
    msd_node (the one whose figures are used) has exited are stopped, and a run without msd_node's status is
    repeated (``nodes_stepped``; counted in the result's ``lost_messages``).
    """
    domain = next_domain()
    env = with_additions(ros_env(domain), pythonpath, extra_env)
    namespace = f"/rtds_bench_{secrets.token_hex(3)}"
    logdir.mkdir(parents=True, exist_ok=True)
    listener_out = logdir / "diagnostics.jsonl"
    load = Load()
    deadline = time.monotonic() + timeout_s
    with shm_cleanup(), Processes() as procs:
        listener = procs.start("listener", [PYTHON, "-c", _LISTENER, namespace, str(timeout_s + 10.0)], env,
                               log=listener_out)
        while "ready" not in listener_out.read_text(errors="replace") and time.monotonic() < deadline:
            if listener.poll() is not None:
                return {"error": "diagnostics listener did not start", "domain": domain}
            time.sleep(0.02)
        nodes = {name: procs.start(name, [str(node_executable(package, name)), "--ros-args", "-r",
                                          f"__ns:={namespace}", "--params-file", str(preset_path(preset)),
                                          *overrides], env, log=logdir / f"{name}.log")
                 for package, name in NODES}
        msd_exit: float | None = None
        while time.monotonic() < deadline:
            if all(p.poll() is not None for p in nodes.values()):
                break
            if msd_exit is None and nodes["msd_node"].poll() is not None:
                msd_exit = time.monotonic()
            if msd_exit is not None and time.monotonic() - msd_exit > 2.0:
                break
            time.sleep(0.05)
        time.sleep(0.5)  # statuses in flight
        codes = {name: process.poll() for name, process in nodes.items()}
    statuses = _read_statuses(listener_out)
    missing = [name for _, name in NODES if name not in statuses]
    msd = statuses.get("msd_node", {})
    ok = codes.get("msd_node") == 0 and msd.get("message") == "finished" and all(
        s.get("message") == "finished" for s in statuses.values())
    return {"nodes": statuses, "exit_codes": codes, "ok": ok, "missing_statuses": missing,
            "hung": [name for name, code in codes.items() if code is None], "domain": domain, "load": load.finish()}


#: the largest delay of the throughput runs (section 5, equation units): the loop is stable up to it (tau = 0.2
#: is the issue's periodic case); tau = 1.0 (d = 1000 at h = 1e-3) grows, and transfer_node's instability guard
#: stops such a run within 5 000 samples (as it should), so it would not measure a whole run
MAX_STABLE_DELAY = 0.2


def throughput_step(delay_samples: int) -> tuple[float, float]:
    """(sample period h, delay tau = d h) of a stepped run with d samples in flight: h = 1e-3 while tau <= 0.2,
    else the h that makes tau = 0.2 (d = 1000: h = 2e-4). Both as exact decimals."""
    if delay_samples * SAMPLE_PERIOD <= MAX_STABLE_DELAY:
        return SAMPLE_PERIOD, delay_samples / 1000.0  # d / 1000 is the exact decimal of d h
    return MAX_STABLE_DELAY / delay_samples, MAX_STABLE_DELAY


def stepped_overrides(delay_samples: int, samples: int, sensors: bool) -> list[str]:
    sample_period, delay = throughput_step(delay_samples)
    duration = samples * sample_period
    return ["-p", "mode:=stepped", "-p", f"duration_s:={duration!r}", "-p", "min_subscribers:=1",
            "-p", "units:=equation", "-p", f"equation.delay:={delay!r}", "-p", "beam_model:=single_mode",
            "-p", f"sample_period_s:={sample_period!r}", "-p", f"publish_sensor_topics:={str(sensors).lower()}"]


LOST: dict[str, int] = {"runs": 0, "msd_status_lost": 0, "other_status_lost": 0, "hung_after_end": 0}


def nodes_stepped(delay_samples: int, samples: int, sensors: bool, logdir: Path, attempts: int = 3,
                  pythonpath: Path | None = None, extra_env: dict[str, str] | None = None,
                  extra_overrides: Sequence[str] = ()) -> dict[str, Any]:
    """One stepped run of the nodes alone; repeated (up to ``attempts``) when msd_node's final status was lost."""
    result: dict[str, Any] = {}
    for attempt in range(attempts):
        overrides = stepped_overrides(delay_samples, samples, sensors) + list(extra_overrides)
        result = run_nodes("paper_section5", overrides,
                           timeout_s=60.0 + samples / 200.0, logdir=logdir / f"attempt{attempt}",
                           pythonpath=pythonpath, extra_env=extra_env)
        result["samples_per_s"] = _samples_per_s(result)
        result["attempts"] = attempt + 1
        LOST["runs"] += 1
        missing = result.get("missing_statuses", [])
        LOST["msd_status_lost"] += int("msd_node" in missing)
        LOST["other_status_lost"] += len([m for m in missing if m != "msd_node"])
        LOST["hung_after_end"] += int(bool(result.get("hung")))
        if result.get("ok") and math.isfinite(result["samples_per_s"]):
            break
    return result


# --- through the runner (recorder = 4th process) ----------------------------------------------------------


def run_runner(preset: str, delay: float, mode: str, duration: float, out: Path, timeout_s: float,
               extra: Sequence[str] = (), profile: Path | None = None,
               companion: Sequence[str] = ()) -> dict[str, Any]:
    """One rtds_experiment run (``profile``: this Fast DDS profile file instead of the rtds one); its summary, with
    ``wall_s`` (the whole command) added. ``companion``: a program started first on the same domain (an observer),
    stopped with SIGINT after the run; the last JSON line it printed is the summary's ``companion``."""
    domain = next_domain()
    env = ros_env(domain)
    if profile is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    started = time.perf_counter()
    runner = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_experiment"
    argv = [str(runner), "--preset", preset, "--delay", repr(delay), "--mode", mode, "--duration", repr(duration),
            "--domain-id", str(domain), "--out", str(out), "--timeout", str(timeout_s), "--json", *extra]
    load = Load()
    companion_log = out.parent / f"{out.name}_companion.txt"
    with shm_cleanup(), Processes() as procs:
        if companion:
            out.parent.mkdir(parents=True, exist_ok=True)
            procs.start("companion", list(companion), env, log=companion_log)
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and "ready" not in companion_log.read_text(errors="replace"):
                time.sleep(0.05)
        process = procs.start("runner", argv, env, stdout_pipe=True)
        try:
            stdout, _ = process.communicate(timeout=timeout_s + 30.0)
        except subprocess.TimeoutExpired:
            return {"error": "runner timed out", "domain": domain}
    lines = [line for line in stdout.decode(errors="replace").splitlines() if line.startswith("{")]
    if not lines:
        return {"error": f"runner printed no summary (exit {process.returncode})", "domain": domain}
    summary: dict[str, Any] = json.loads(lines[-1])
    if companion:
        reports = [line for line in companion_log.read_text(errors="replace").splitlines() if line.startswith("{")]
        summary["companion"] = json.loads(reports[-1]) if reports else {"error": "printed no report"}
    summary["domain"] = domain
    summary["wall_s"] = time.perf_counter() - started
    summary["load"] = load.finish()
    summary["samples_per_s"] = _samples_per_s(summary)
    return summary


def runner_stepped(delay_samples: int, samples: int, out: Path, attempts: int = 3) -> dict[str, Any]:
    """One stepped runner run; repeated on the next domain (up to ``attempts``) when it did not finish cleanly
    (the runner's graph has no namespace, so another graph on the same domain would disturb it)."""
    result: dict[str, Any] = {}
    sample_period, delay = throughput_step(delay_samples)
    extra = [] if sample_period == SAMPLE_PERIOD else ["--sample-period", repr(sample_period)]
    for attempt in range(attempts):
        result = run_runner("paper_section5", delay, "stepped", samples * sample_period,
                            out / f"attempt{attempt}", timeout_s=60.0 + samples / 200.0, extra=extra)
        result["attempts"] = attempt + 1
        if result.get("ok") and math.isfinite(result["samples_per_s"]):
            break
    return result


def _failure(result: dict[str, Any]) -> str:
    """Why a run was not clean: its error, else the first node status that is not "finished"."""
    if "error" in result:
        return str(result["error"])
    for name, status in (result.get("nodes") or {}).items():
        if status.get("message") != "finished":
            return f"{name}: {status.get('message')}"
    reasons = [f"{name} exit {code}" for name, code in (result.get("exit_codes") or {}).items() if code]
    reasons += [f"{name}'s final status not received" for name in result.get("missing_statuses", [])]
    reasons += [f"{name} still running" for name in result.get("hung", [])]
    return ", ".join(reasons) or "not ok"


def _samples_per_s(result: dict[str, Any]) -> float:
    try:
        return float(result["nodes"]["msd_node"]["samples_per_s"])
    except (KeyError, TypeError, ValueError):
        return math.nan


def median(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return statistics.median(finite) if finite else math.nan


# --- parts ----------------------------------------------------------------------------------------------


#: per-hop busy wait of the "ring with work" experiment: about the graph nodes' own per-hop handler time
#: measured in a hot loop in one process (decode, stepper, encode: 15-23 us per node)
RING_WORK_US = 18.0


#: the graph variants of the ratio part: key -> (label, sensor topics, extra overrides)
RATIO_VARIANTS: dict[str, tuple[str, bool, list[str]]] = {
    "sensors_off": ("sensors off", False, []),
    "sensors_on": ("sensors on", True, []),
    "load_cell_force": ("load-cell force check", False, ["-p", "safety.independent_force_check:=true"]),
    "python_hops": ("Python hops", False, ["-p", "stepped.compiled_hop:=false"]),
}


def part_ratio(settings: Settings, work: Path) -> dict[str, Any]:
    """Ring and graph (d = 1), alternating: in each pair the ring, the ring with work, then the graph variants
    (RATIO_VARIANTS, and the --baseline one) in an order rotated by one each pair (no variant always runs
    right after the ring)."""
    rings: list[dict[str, Any]] = []
    variants: list[tuple[str, bool, Path | None, list[str]]] = [
        (key, sensors, None, overrides) for key, (_, sensors, overrides) in RATIO_VARIANTS.items()]
    if BASELINE is not None:
        variants.append(("baseline_sensors_off", False, BASELINE, []))
    graphs: dict[str, list[dict[str, Any]]] = {key: [] for key, _, _, _ in variants}
    orders: list[list[str]] = []
    worked: list[dict[str, Any]] = []
    for pair in range(settings.ratio_pairs):
        rings.append(run_ring(settings.ring_round_trips))
        worked.append(run_ring(settings.ring_round_trips, work_us=RING_WORK_US))
        shift = pair % len(variants)
        order = variants[shift:] + variants[:shift]
        orders.append([key for key, _, _, _ in order])
        for key, sensors, path, overrides in order:
            graphs[key].append(nodes_stepped(1, settings.ratio_samples, sensors, work / f"ratio_{key}_{pair}",
                                             pythonpath=path, extra_overrides=overrides))
        print(f"[bench_graph] ratio pair {pair + 1}: ring {rings[-1].get('mean_round_trip_us', math.nan):.0f} us, "
              + ", ".join(f"{key} {1e6 / graphs[key][-1]['samples_per_s']:.0f} us" for key in graphs),
              file=sys.stderr, flush=True)
    ring_mean = [float(r.get("mean_round_trip_us", math.nan)) for r in rings]
    ring_p50 = [float(r.get("rtt_us", {}).get("p50", math.nan)) for r in rings]
    worked_mean = [float(r.get("mean_round_trip_us", math.nan)) for r in worked]
    result: dict[str, Any] = {"ring_mean_round_trip_us": ring_mean, "ring_rtt_p50_us": ring_p50,
                              "ring_work_us": RING_WORK_US, "ring_with_work_mean_round_trip_us": worked_mean,
                              "ring_runs": rings, "graph_runs": graphs, "round_trips": settings.ring_round_trips,
                              "samples": settings.ratio_samples, "variants": list(graphs), "orders": orders}
    for key, runs in graphs.items():
        periods = [1e6 / r["samples_per_s"] if r["samples_per_s"] > 0 else math.nan for r in runs]
        result[f"graph_{key}_period_us"] = periods
        result[f"graph_{key}_ok"] = [bool(r.get("ok")) for r in runs]
        result[f"ratio_{key}"] = median(periods) / median(ring_mean)
        result[f"pair_ratios_{key}"] = [p / r for p, r in zip(periods, ring_mean, strict=True)]
    return result


#: the executors part: ring_peer.py --executor key -> label; "lean" is the private wait set the loop nodes use
RING_EXECUTORS: dict[str, str] = {
    "lean": "LeanLoop (rclpy's private WaitSet binding)",
    "single": "rclpy SingleThreadedExecutor, raw subscription",
    "events": "rclpy.experimental EventsExecutor, raw subscription",
}
#: how much slower (median round trip) the fastest public executor must be for the private path to stay
EXECUTOR_MARGIN = 1.10


def part_executors(settings: Settings, work: Path) -> dict[str, Any]:
    """The bare three-process ring (one-sample message, raw bytes, LOOP_QOS, the d = 1 round trip) with the lean
    loop's private wait set and with rclpy's public executors, in an order rotated each round (A B C, B C A, ...):
    the A/B that justifies or refutes ``rtds_common.rclpy_private``."""
    keys = list(RING_EXECUTORS)
    runs: dict[str, list[dict[str, Any]]] = {key: [] for key in keys}
    orders: list[list[str]] = []
    for round_index in range(settings.executor_rounds):
        order = keys[round_index % len(keys):] + keys[:round_index % len(keys)]
        orders.append(order)
        for key in order:
            runs[key].append(run_ring(settings.executor_round_trips, executor=key))
        print(f"[bench_graph] executors round {round_index + 1}: "
              + ", ".join(f"{key} {runs[key][-1].get('mean_round_trip_us', math.nan):.0f} us" for key in keys),
              file=sys.stderr, flush=True)
    return {"round_trips": settings.executor_round_trips, "rounds": settings.executor_rounds, "orders": orders,
            "runs": runs, "margin": EXECUTOR_MARGIN, "message_info": {key: message_info(key) for key in keys}}


def message_info(executor: str) -> dict[str, Any]:
    """bench/message_info_probe.py: whether ``executor`` delivers the message info with raw messages (what the
    lean loop's ``subscribe_raw_with_info`` gives the clock offset exchanges)."""
    env = ros_env(next_domain())
    try:
        done = subprocess.run([PYTHON, str(MESSAGE_INFO_PROBE), "--executor", executor], capture_output=True,
                              text=True, env=env, timeout=60, check=False)
    except subprocess.TimeoutExpired:
        return {"executor": executor, "message_info": False, "detail": "the probe timed out"}
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if not lines:
        return {"executor": executor, "message_info": False,
                "detail": f"the probe printed nothing (exit {done.returncode}): {done.stderr.strip()[-200:]}"}
    result: dict[str, Any] = json.loads(lines[-1])
    return result


#: transfer_node's chain in the compensation part: first-order prediction over the delay + lag from points
#: 100 samples apart (1 at d = 1) and a lag of 0.3 (equation units): the design that is stable at both delays
COMPENSATION_OVERRIDES = {1: ["-p", "compensation.order:=1", "-p", "compensation.point_spacing_samples:=1",
                              "-p", "actuator.time_constant_s:=0.3"],
                          100: ["-p", "compensation.order:=1", "-p", "compensation.point_spacing_samples:=100",
                                "-p", "actuator.time_constant_s:=0.3"]}
COMPENSATION_COST_GOAL = 1.10


def part_compensation(settings: Settings, work: Path) -> dict[str, Any]:
    """Stepped sample period with transfer_node's predictor and actuator lag on and off, alternating (nodes alone,
    sensor topics off), at d = 1 and d = 100."""
    periods: dict[str, dict[str, list[float]]] = {}
    for d in (1, 100):
        samples = settings.ratio_samples if d == 1 else settings.throughput_samples[100]
        periods[str(d)] = {"off": [], "on": []}
        for pair in range(settings.ratio_pairs):
            for key, extra in (("off", []), ("on", COMPENSATION_OVERRIDES[d])):
                run = nodes_stepped(d, samples, False, work / f"compensation_d{d}_{key}_{pair}", extra_overrides=extra)
                rate = run.get("samples_per_s", math.nan)
                periods[str(d)][key].append(1e6 / rate if rate and math.isfinite(rate) else math.nan)
            print(f"[bench_graph] compensation d={d} pair {pair + 1}: off {periods[str(d)]['off'][-1]:.1f} us, on "
                  f"{periods[str(d)]['on'][-1]:.1f} us", file=sys.stderr, flush=True)
    ratios = {d: median(v["on"]) / median(v["off"]) for d, v in periods.items()}
    return {"period_us": periods, "ratio": ratios, "overrides": {str(k): v for k, v in COMPENSATION_OVERRIDES.items()}}


#: a Fast DDS profile file without any profile: Fast DDS's own defaults (a 3 s reliable heartbeat)
EMPTY_PROFILE = '<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'


def part_startup(settings: Settings, work: Path) -> dict[str, Any]:
    """Wall time of a short stepped runner run (2000 samples, section 5) with the rtds Fast DDS profile and with
    Fast DDS's defaults, alternating; and the MSD's start-up figures (probes sent, handshake time)."""
    work.mkdir(parents=True, exist_ok=True)
    empty = work / "fastdds_defaults.xml"
    empty.write_text(EMPTY_PROFILE)
    runs: dict[str, list[dict[str, float]]] = {"rtds profile": [], "Fast DDS defaults": []}
    for pair in range(settings.ratio_pairs):
        for key, profile in (("rtds profile", FASTDDS_PROFILE), ("Fast DDS defaults", empty)):
            result = run_runner("paper_section5", 0.2, "stepped", 2.0, work / f"startup_{pair}_{key[:4]}", 120.0,
                                profile=profile)
            msd = result.get("nodes", {}).get("msd_node", {})
            runs[key].append({"wall_s": float(result.get("wall_s", math.nan)) if result.get("ok") else math.nan,
                              "probes": float(msd.get("startup_probes", math.nan)),
                              "handshake_s": float(msd.get("startup_handshake_s", math.nan))})
            print(f"[bench_graph] startup pair {pair + 1} {key}: {runs[key][-1]}", file=sys.stderr, flush=True)
    return {"runs": runs, "samples": 2000}


def part_throughput(settings: Settings, work: Path) -> dict[str, Any]:
    table: dict[str, dict[str, list[float]]] = {"nodes_sensors_off": {}, "nodes_sensors_on": {}, "runner": {}}
    failures: list[str] = []
    for repeat in range(settings.throughput_repeats):
        for d in DELAYS:
            n = settings.throughput_samples[d]
            for key in table:
                if key == "runner":
                    result = runner_stepped(d, n, work / f"throughput_runner_d{d}_{repeat}")
                else:
                    result = nodes_stepped(d, n, key.endswith("on"), work / f"throughput_{key}_d{d}_{repeat}")
                if not result.get("ok"):  # its samples/s is not a whole run's: not counted (n/a)
                    failures.append(f"{key} d={d} repeat {repeat}: {_failure(result)}")
                table[key].setdefault(str(d), []).append(result["samples_per_s"] if result.get("ok") else math.nan)
            print(f"[bench_graph] throughput d={d} repeat {repeat + 1}: "
                  + ", ".join(f"{k} {table[k][str(d)][-1]:.0f}/s" for k in table), file=sys.stderr, flush=True)
    return {"samples_per_s": table, "samples": {str(d): n for d, n in settings.throughput_samples.items()},
            "failures": failures}


def part_reference(settings: Settings, work: Path, delay_samples: int = 100) -> dict[str, Any]:
    """A runner recording at d samples, compared with rtds_core.closed_loop.run_closed_loop."""
    import numpy as np

    sys.path.insert(0, str(REPO / "ros2_ws" / "src" / "rtds_core"))
    from rtds_core.closed_loop import loop_from_equation, run_closed_loop
    from rtds_core.parameters import EquationParameters, load_parameters

    samples = settings.throughput_samples[delay_samples]
    out = work / f"reference_d{delay_samples}"
    summary = runner_stepped(delay_samples, samples, out)
    out = out / f"attempt{summary.get('attempts', 1) - 1}"
    params = load_parameters(preset_path("paper_section5"))
    assert isinstance(params, EquationParameters)
    fields = {name: getattr(params, name) for name in ("zeta", "kappa", "mu_star", "alpha_star", "omega")}
    parts = loop_from_equation(EquationParameters(**fields, delay=delay_samples / 1000.0), SAMPLE_PERIOD)
    reference = run_closed_loop(parts.msd, parts.delay_line, parts.beam, samples)
    try:
        table = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as error:
        return {"error": f"no trajectory: {error}", "summary_ok": summary.get("ok")}
    n = min(table.shape[0], samples + 1)
    columns = {"displacement": (2, reference.displacement_m), "velocity": (3, reference.velocity_m_per_s),
               "acceleration": (4, reference.acceleration_m_per_s2), "force": (8, reference.force_n),
               "actuator_displacement": (5, reference.delayed_displacement_m)}
    diffs: dict[str, float] = {}
    for name, (column, values) in columns.items():
        graph = table[:n, column]
        ref = values[:n]
        keep = np.isfinite(graph)
        diffs[name] = float(np.max(np.abs(graph[keep] - ref[keep]))) if keep.any() else math.nan
    return {"delay_samples": delay_samples, "recorded_rows": int(table.shape[0]), "expected_rows": samples + 1,
            "max_abs_diff": diffs,
            "bit_identical": table.shape[0] == samples + 1 and all(v == 0.0 for v in diffs.values()),
            "summary_ok": bool(summary.get("ok")), "samples_per_s": summary.get("samples_per_s")}


REALTIME_KEYS = {
    "msd_node": ("on_time_fraction", "overruns", "period_jitter_ms.p50", "period_jitter_ms.p99", "period_jitter_ms.max",
                 "lateness_ms.p50", "lateness_ms.p99", "stale_forces", "information_age_s.p50",
                 "information_age_s.p99", "ticks"),
    "transfer_node": ("on_time_fraction", "overruns", "period_jitter_ms.p50", "period_jitter_ms.p99",
                      "lateness_ms.p50", "lateness_ms.p99", "late", "middleware_delay_s.p50",
                      "middleware_delay_s.p99", "ticks"),
    "beam_node": ("execution_lag_s.p50", "execution_lag_s.p99", "execution_lag_s.max", "applied"),
}


def default_watchdog_s(preset: str) -> float | None:
    """The nodes' own real-time watchdog for ``preset`` (``watchdog_timeout_s`` 0: ``WATCHDOG_SAMPLES`` sample
    periods, rtds_common.loop_node), None when the installed tree does not say."""
    try:
        import yaml

        from rtds_common.loop_node import WATCHDOG_SAMPLES

        data = yaml.safe_load(preset_path(preset).read_text())
        return float(WATCHDOG_SAMPLES) * float(next(iter(data.values()))["ros__parameters"]["sample_period_s"])
    except (ImportError, OSError, KeyError, StopIteration, TypeError, ValueError, AttributeError):
        return None


#: real-time runs per set-up at the nodes' default watchdog before one at the long one (Settings.observer_watchdog_s)
REALTIME_DEFAULT_ATTEMPTS = 2


def _realtime_runs(start: Any, long_watchdog_s: float, default_s: float | None) -> tuple[dict[str, Any],
                                                                                          list[dict[str, Any]]]:
    """Run ``start(watchdog_s or None)`` at the nodes' default watchdog up to REALTIME_DEFAULT_ATTEMPTS times (the
    next domain each time), then, if none finished cleanly, once at ``long_watchdog_s``; (the last run's figures,
    every run's outcome: ok, why not, watchdog, on time) so the row can say how many finished at each setting."""
    outcomes: list[dict[str, Any]] = []
    figures: dict[str, Any] = {}
    for watchdog in [None] * REALTIME_DEFAULT_ATTEMPTS + [long_watchdog_s]:
        figures = _realtime_figures(start(watchdog))
        figures["watchdog_s"] = watchdog if watchdog is not None else default_s
        outcomes.append({"ok": figures["ok"], "error": figures.get("error"), "watchdog_s": figures["watchdog_s"],
                         "on_time_fraction": _on_time(figures)})
        if figures["ok"]:
            break
    return figures, outcomes


def part_realtime(settings: Settings, work: Path) -> dict[str, Any]:
    """Real-time runs (paper_experiment, 17 ms, 1 kHz): the runner at SCHED_FIFO 20 and at normal scheduling, the
    nodes alone, each through ``_realtime_runs`` (every run's outcome kept: the MISS rule, bench/verdicts.py), then
    the machine's own floor."""
    duration = settings.realtime_s
    default_s = default_watchdog_s("paper_experiment")
    results: dict[str, Any] = {"duration_s": duration, "default_watchdog_s": default_s,
                               "long_watchdog_s": settings.observer_watchdog_s}
    counter = {"n": 0}
    # rtds_experiment's default (SCHED_FIFO 20), then the same with normal scheduling, one after the other
    for setup, extra in (("runner", ()), ("runner_normal", ("--rt-priority", "0"))):

        def start_runner(watchdog: float | None, setup: str = setup, extra: Sequence[str] = extra) -> dict[str, Any]:
            counter["n"] += 1
            more = ["--ros-param", f"watchdog_timeout_s:={watchdog!r}"] if watchdog is not None else []
            return run_runner("paper_experiment", 0.017, "realtime", duration,
                              work / f"realtime_{setup}{counter['n']}", timeout_s=90.0 + 2.0 * duration,
                              extra=[*extra, *more])

        figures, outcomes = _realtime_runs(start_runner, settings.observer_watchdog_s, default_s)
        results[setup] = {**figures, "attempts": len(outcomes), "runs": outcomes}
    overrides = ["-p", "mode:=realtime", "-p", f"duration_s:={duration!r}", "-p", "min_subscribers:=1",
                 "-p", "transfer.delay_s:=0.017", "-p", "realtime.sched_priority:=20"]

    def start_nodes(watchdog: float | None) -> dict[str, Any]:
        counter["n"] += 1
        more = ["-p", f"watchdog_timeout_s:={watchdog!r}"] if watchdog is not None else []
        return run_nodes("paper_experiment", overrides + more, timeout_s=60.0 + 2.0 * duration,
                         logdir=work / f"realtime_nodes{counter['n']}")

    figures, outcomes = _realtime_runs(start_nodes, settings.observer_watchdog_s, default_s)
    results["nodes"] = {**figures, "attempts": len(outcomes), "runs": outcomes}
    results["floor"] = machine_floor(duration, work)
    return results


#: the n-DOF part's model: a shear frame of this many floors (rtds_core.linear_model.shear_frame), the beam on its roof
N_DOF_FLOORS = 20


def part_n_dof(settings: Settings, work: Path) -> dict[str, Any]:
    """An n-DOF numerical substructure (``N_DOF_FLOORS``-storey frame, the three_storey_frame preset's beam and
    forcing) through the runner: stepped at d = 100 (h = 1e-3; msd_node's samples/s; unstable at 0.1 s, so
    ``--no-safety``), and real time at 1 kHz and 17 ms as the MSD's row 6d (``_realtime_runs``)."""
    from rtds_core.linear_model import shear_frame
    from rtds_core.parameters import write_preset_with_model

    work.mkdir(parents=True, exist_ok=True)
    preset = write_preset_with_model(preset_path("three_storey_frame"), shear_frame(N_DOF_FLOORS),
                                     work / "n_dof_frame.yaml")
    samples = settings.throughput_samples[100]
    stepped: list[dict[str, Any]] = []
    for repeat in range(settings.throughput_repeats):
        result = run_runner(str(preset), 0.1, "stepped", samples * SAMPLE_PERIOD, work / f"n_dof_stepped{repeat}",
                            timeout_s=60.0 + samples / 200.0, extra=["--no-safety"])
        stepped.append({"ok": bool(result.get("ok")), "error": None if result.get("ok") else _failure(result),
                        "samples_per_s": result.get("samples_per_s", math.nan) if result.get("ok") else math.nan})
        print(f"[bench_graph] n-DOF stepped repeat {repeat + 1}: {stepped[-1]['samples_per_s']:.0f}/s",
              file=sys.stderr, flush=True)
    counter = {"n": 0}

    def start_runner(watchdog: float | None) -> dict[str, Any]:
        counter["n"] += 1
        more = ["--ros-param", f"watchdog_timeout_s:={watchdog!r}"] if watchdog is not None else []
        return run_runner(str(preset), 0.017, "realtime", settings.realtime_s, work / f"n_dof_realtime{counter['n']}",
                          timeout_s=90.0 + 2.0 * settings.realtime_s, extra=more)

    default_s = default_watchdog_s("paper_experiment")  # the same sample period (1 ms)
    figures, outcomes = _realtime_runs(start_runner, settings.observer_watchdog_s, default_s)
    return {"floors": N_DOF_FLOORS, "samples": samples, "stepped": stepped, "realtime_s": settings.realtime_s,
            "realtime": {**figures, "runs": outcomes}}


def _render_n_dof(n_dof: dict[str, Any], number: str) -> tuple[list[tuple[str, str, str, str, str]], list[str]]:
    """Summary row and detail lines of the n-DOF part."""
    rates = [run["samples_per_s"] for run in n_dof["stepped"]]
    runs = n_dof["realtime"]["runs"]
    done = [run for run in runs if verdicts.incomplete_reason(run) is None]
    on_time = done[-1]["on_time_fraction"] if done else math.nan
    lines = [f"**An n-DOF numerical substructure** (a {n_dof['floors']}-storey shear frame, "
             "`rtds_core.linear_model.shear_frame`, with the three_storey_frame preset's beam and forcing; msd_node "
             "integrates it with `LinearModelStepper`, the Python path). Stepped: `rtds_experiment` at d = 100 "
             f"(0.1 s at h = 1 ms, `--no-safety`: the frame is unstable there), {n_dof['samples']} samples, "
             f"msd_node's samples/s: {', '.join(_f(r, '.0f') for r in rates)}. Real time: 1 kHz, 17 ms, "
             f"{n_dof['realtime_s']:g} s, SCHED_FIFO 20: {verdicts.completion_by_watchdog(runs)}; samples on time "
             f"(worst of msd, transfer) of the complete run: {_f(on_time * 100, '.3f')} %.", ""]
    stepped_ok = median(rates) >= 20000.0
    measured = (f"{_f(median(rates), '.0f')} samples/s; real time {_f(on_time * 100, '.3f')} % on time "
                f"({verdicts.completion_by_watchdog(runs)})")
    rows = [(number + "n", f"n-DOF numerical substructure ({n_dof['floors']} DOFs): stepped samples/s at d = 100 "
             "(runner, median); real time 1 kHz, samples on time", verdicts.with_reasons(measured, n_dof["stepped"]),
             ">= 20000 samples/s; a complete real-time run",
             verdicts.status(stepped_ok and bool(done), n_dof["stepped"]))]
    return rows, lines


OBSERVER_PEER = Path(__file__).resolve().parent / "observer_peer.py"
#: the observer part's set-ups: key -> (label, observer_peer.py kind or None)
OBSERVER_SETUPS: dict[str, tuple[str, str | None]] = {
    "none": ("no observer", None),
    "full": ("typed subscriber on the 6 recorded topics, reliable", "full"),
    "best_effort": ("the same, best effort", "best_effort"),
    "full_udp": ("the reliable one without shared memory (UDP loopback)", "full_udp"),
    "unread": ("the reliable subscriptions, never read (DDS delivery only)", "unread"),
    "cpu": ("a busy loop at normal priority, no ROS (CPU only)", "cpu"),
    "monitor": ("the reliable typed subscriber on monitor/<topic> (25 Hz)", "monitor"),
    "parameters": ("get_parameters of each loop node at 10 Hz", "parameters"),
}


def part_observers(settings: Settings, work: Path) -> dict[str, Any]:
    """Real-time runner runs (paper_experiment, 17 ms, 1 kHz) with an observer beside them (bench/observer_peer.py)
    and without, the set-ups in an order rotated each round: does watching cost the run its margin or the bag a
    sample, and what does the observer itself cost."""
    duration = settings.observer_s
    results: dict[str, Any] = {"duration_s": duration, "rounds": settings.observer_rounds,
                               "watchdog_s": settings.observer_watchdog_s,
                               "setups": {key: [] for key in OBSERVER_SETUPS}}
    keys = list(OBSERVER_SETUPS)
    for round_index in range(settings.observer_rounds):
        order = keys[round_index % len(keys):] + keys[:round_index % len(keys)]
        for key in order:
            kind = OBSERVER_SETUPS[key][1]
            companion = [PYTHON, str(OBSERVER_PEER), kind] if kind else []
            runner = run_runner("paper_experiment", 0.017, "realtime", duration,
                                work / f"observers_{key}_{round_index}", timeout_s=90.0 + 2.0 * duration,
                                extra=["--ros-param", f"watchdog_timeout_s:={settings.observer_watchdog_s!r}"],
                                companion=companion)
            figures = _realtime_figures(runner)
            recording = runner.get("recording", {})
            figures["lost"] = sum(int(recording.get(k, 0)) for k in
                                  ("missing_commands", "missing_actuator_commands", "missing_forces"))
            figures["stop_reason"] = runner.get("stop_reason")
            figures["extra_readers"] = sorted({status["extra_readers"] for status in
                                               (runner.get("nodes") or {}).values() if status.get("extra_readers")})
            if kind:
                figures["observer"] = runner.get("companion", {})
            results["setups"][key].append(figures)
    return results


FLOOR_SOURCE = Path(__file__).with_name("cyclic_floor.c")


def machine_floor(duration_s: float, work: Path, priority: int = 20) -> dict[str, Any]:
    """Compile and run ``bench/cyclic_floor.c`` (1 kHz sleep-to-deadline loop, nothing else) for duration_s at
    SCHED_FIFO ``priority``; its JSON figures and the machine load meanwhile ({"error": ...} without a compiler)."""
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return {"error": "no C compiler (gcc/cc) on PATH"}
    executable = work / "cyclic_floor"
    work.mkdir(parents=True, exist_ok=True)
    subprocess.run([compiler, "-O2", "-o", str(executable), str(FLOOR_SOURCE)], check=True)
    load = Load()
    done = subprocess.run([str(executable), str(priority), repr(duration_s)], capture_output=True, text=True,
                          timeout=duration_s + 30.0, check=True)
    figures: dict[str, Any] = json.loads(done.stdout)
    figures["load"] = load.finish()
    return figures


def _realtime_figures(result: dict[str, Any]) -> dict[str, Any]:
    figures: dict[str, Any] = {"ok": bool(result.get("ok")), "load": result.get("load", {})}
    if not figures["ok"]:  # the runner's own one-line reason first (a watchdog, the safety monitor), else ours
        figures["error"] = str(result.get("stop_reason") or _failure(result))
        for key in ("exit_codes", "recording", "missing_statuses"):  # what the MISS rule also names
            if result.get(key):
                figures[key] = result[key]
    nodes = result.get("nodes", {}) or {}
    for node, keys in REALTIME_KEYS.items():
        values = nodes.get(node, {})
        figures[node] = {k: float(values[k]) for k in keys if k in values}
    return figures


def part_codec(settings: Settings, work: Path) -> dict[str, Any]:
    """One-point JointTrajectory encode/decode (rtds_common.trajectory_codec, as installed): the struct fast
    path against the general numpy path, same process, interleaved; median of repeats; bytes compared."""
    import timeit

    import numpy as np

    from rtds_common import trajectory_codec as codec

    general = hasattr(codec, "_encode_general")
    offsets = np.zeros(1, np.int64)
    one = np.array([0.25])
    kinds = {"interface_command (positions, velocities, accelerations, effort)": dict(
                 positions=one, velocities=one, accelerations=one, effort=one),
             "interface_force (positions, effort)": dict(positions=one, effort=one)}
    repeats, number = (5, 2000) if settings.quick else (15, 5000)
    rows: dict[str, Any] = {}
    for label, fields in kinds.items():
        data = codec.encode_trajectory(1_234_000_000, offsets, "interface", **fields)  # type: ignore[arg-type]
        codec.decode_trajectory(data)
        calls = {"encode": lambda f=fields: codec.encode_trajectory(1_234_000_000, offsets, "interface", **f),
                 "decode": lambda d=data: codec.decode_trajectory(d)}
        if general:
            calls["encode_general"] = lambda f=fields: codec._encode_general(1_234_000_000, offsets, "interface",
                                                                              **f)
            calls["decode_general"] = lambda d=data: codec._decode_general(d)
        times: dict[str, list[float]] = {name: [] for name in calls}
        for _ in range(repeats):
            for name, call in calls.items():
                times[name].append(timeit.timeit(call, number=number) / number)
        row = {name: statistics.median(values) * 1e6 for name, values in times.items()}
        if general:
            row["same_bytes"] = data == codec._encode_general(1_234_000_000, offsets, "interface", **fields)
        rows[label] = row
    return {"per_call_us": rows, "has_general_path": general}


PARTS = ("codec", "startup", "ratio", "executors", "throughput", "reference", "compensation", "realtime", "observers",
         "n_dof")
#: --baseline: a folder put first on the nodes' PYTHONPATH for an extra graph variant in the ratio part
BASELINE: Path | None = None


def run(settings: Settings, parts: Sequence[str], work: Path) -> dict[str, Any]:
    started = time.perf_counter()
    result: dict[str, Any] = {"quick": settings.quick, "domains": list(DOMAINS), "loadavg_start": os.getloadavg()[0]}
    for part in parts:
        print(f"[bench_graph] {part} ...", file=sys.stderr, flush=True)
        function = {"codec": part_codec, "startup": part_startup, "ratio": part_ratio,
                    "executors": part_executors, "throughput": part_throughput,
                    "reference": part_reference, "compensation": part_compensation,
                    "realtime": part_realtime, "observers": part_observers, "n_dof": part_n_dof}[part]
        result[part] = function(settings, work)
    result["elapsed_s"] = time.perf_counter() - started
    result["lost_messages"] = dict(LOST)
    return result


# --- rendering ------------------------------------------------------------------------------------------


def _status(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def _f(value: Any, digits: str = ".3g") -> str:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return format(number, digits) if math.isfinite(number) else "n/a"


def _ms(value_s: Any) -> str:
    try:
        return f"{float(value_s) * 1e3:.3g} ms"
    except (TypeError, ValueError):
        return "n/a"


def render(result: dict[str, Any], number: str = "6") -> tuple[list[tuple[str, str, str, str, str]], str]:
    """(summary rows (number, figure, measured, goal, status), Markdown detail section) of a run."""
    rows: list[tuple[str, str, str, str, str]] = []
    lines = [f"### {number}. Node graph: three processes on this host (stepped and real time)", ""]
    lines.append(
        "`bench/bench_graph.py` (run by this script in a subprocess). Stepped mode: paper_section5 (h = 1e-3), the "
        "three node executables started as processes with `--ros-args --params-file`, each run on its own "
        f"ROS_DOMAIN_ID (from {', '.join(map(str, result.get('domains', DOMAINS)))}: Fast DDS refuses ids above 232) "
        "with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`. Samples/s is msd_node's own final figure (samples / "
        "wall time of its stepped loop, start-up excluded). Set-ups: **nodes alone** = the three nodes with "
        "`min_subscribers:=1` (plus a process listening to /diagnostics only, no loop topic), "
        "`publish_sensor_topics` false or true; **runner** = `rtds_experiment` (a 4th process records the loop "
        "and sensor topics into its bag; each node waits for it: `observers:=1`, beam_node's `sensor.observers:=1`).")
    lines.append("")
    codec = result.get("codec")
    if codec and codec.get("has_general_path"):
        lines += ["**One-point codec** (`rtds_common.trajectory_codec`; every message of the d = 1 and real-time "
                  "loops is one point): the struct fast path against the general numpy path (the code before "
                  "this optimisation), per call, hot loop in one process, median of interleaved repeats; the fast "
                  "path writes the general path's bytes (checked here for these messages).",
                  "", "| message | encode fast | encode general | decode fast | decode general | same bytes |",
                  "|---|---|---|---|---|---|"]
        for label, row in codec["per_call_us"].items():
            lines.append(f"| {label} | {row['encode']:.1f} us | {row['encode_general']:.1f} us | "
                         f"{row['decode']:.1f} us | {row['decode_general']:.1f} us | "
                         f"{'yes' if row['same_bytes'] else 'NO'} |")
        lines.append("")
        worst = max(codec["per_call_us"].values(), key=lambda r: r["encode"] + r["decode"])
        rows.append((number + "g", "one-point JointTrajectory codec, encode + decode per call (fast path; general "
                     "path)",
                     f"{worst['encode']:.1f} + {worst['decode']:.1f} us ({worst['encode_general']:.0f} + "
                     f"{worst['decode_general']:.0f} us)", "(for scale)", "-"))
    startup = result.get("startup")
    if startup:
        keys = ("rtds profile", "Fast DDS defaults")
        wall = {key: median([r["wall_s"] for r in startup["runs"][key]]) for key in keys}
        lines += ["**Start-up: the Fast DDS profile** (`rtds_bringup/config/fastdds_profile.xml`: a 100 ms reliable "
                  "heartbeat; without it Fast DDS's default, 3 s). The whole `rtds_experiment` command of a "
                  f"{startup['samples']}-sample stepped section-5 run, with the profile and with an empty profile "
                  "file (Fast DDS's defaults), alternating; the MSD node's start handshake.", "",
                  "| profile | wall time per run | median | start probes sent | handshake |", "|---|---|---|---|---|"]
        for key in keys:
            runs_ = startup["runs"][key]
            lines.append(f"| {key} | " + ", ".join(f"{r['wall_s']:.1f}" for r in runs_) + f" s | {wall[key]:.1f} s | "
                         + ", ".join(f"{r['probes']:.0f}" for r in runs_) + " | "
                         + f"{median([r['handshake_s'] for r in runs_]):.2f} s (median) |")
        lines.append("")
        rows.append((number + "s", "graph start-up: a 2000-sample stepped run, whole command, rtds Fast DDS profile / "
                     "Fast DDS defaults (median)", f"{wall['rtds profile']:.1f} s / {wall['Fast DDS defaults']:.1f} s",
                     "(reported)", "-"))
    ratio = result.get("ratio")
    if ratio:
        ring = median(ratio["ring_mean_round_trip_us"])
        ring_p50 = median(ratio["ring_rtt_p50_us"])
        keys = [k for k in RATIO_VARIANTS if f"graph_{k}_period_us" in ratio]
        labels = {k: RATIO_VARIANTS[k][0] for k in keys}
        # the MISS rule: a graph run that did not finish cleanly is not counted (n/a), and the row is no PASS
        oks = {k: ratio.get(f"graph_{k}_ok", [True] * len(ratio[f"graph_{k}_period_us"])) for k in keys}
        periods = {k: [p if ok else math.nan for p, ok in zip(ratio[f"graph_{k}_period_us"], oks[k], strict=True)]
                   for k in keys}
        ratios = {k: median(periods[k]) / ring for k in keys}
        off, r_off = median(periods["sensors_off"]), ratios["sensors_off"]
        states = [_ring_run_state(r) for r in ratio.get("ring_runs", [])] + [
            {"ok": bool(r.get("ok")), "error": None if r.get("ok") else f"graph: {_failure(r)}"}
            for r in ratio.get("graph_runs", {}).get("sensors_off", [])]
        lines += [
            "**One-sample delay against a bare ring** (`equation.delay = 0.001`, d = 1: every sample is one full "
            "round trip msd -> transfer -> beam -> msd). The ring (`bench/ring_peer.py`) is three processes with "
            "the same executor (`LeanLoop`), QoS (`LOOP_QOS`) and message (a one-sample JointTrajectory with the "
            "interface_command's fields, raw CDR, forwarded unchanged); its figure is its wall time / round trips "
            f"(like the graph's samples/s), {ratio['round_trips']} round trips after 200 warm-up ones; graph runs of "
            f"{ratio['samples']} samples. Each of the {len(ratio['ring_runs'])} rounds runs the ring, the ring with "
            "work (below), then the graph variants in an order rotated by one each round; ratio = median graph "
            "period / median ring round trip. Variants: the default graph (safety on: the transfer node checks the "
            "force each MSD command carries) with sensor topics off and on; with "
            "`safety.independent_force_check:=true` (the transfer node also reads interface_force itself: a second "
            "reader of the beam's force and a second take per sample); and, for scale, with "
            "`stepped.compiled_hop:=false` (every message through the nodes' Python path). A graph run that did "
            "not finish cleanly is not counted (n/a), and makes the summary row a MISS when it is a ring run or one "
            "of the sensors-off graph runs.",
            "",
            "| round | ring round trip (mean) | ring round trip (p50 of single trips) | "
            + " | ".join(f"graph period, {labels[k]} | ratio" for k in keys) + " |",
            "|---|---|---|" + "---|---|" * len(keys),
        ]
        for i, (mean, p50) in enumerate(zip(ratio["ring_mean_round_trip_us"], ratio["ring_rtt_p50_us"], strict=True)):
            lines.append(f"| {i + 1} | {_f(mean, '.0f')} us | {_f(p50, '.0f')} us | "
                         + " | ".join(f"{_f(periods[k][i], '.0f')} us | {_f(periods[k][i] / mean, '.2f')}"
                                      for k in keys) + " |")
        lines += [f"| median | {_f(ring, '.0f')} us | {_f(ring_p50, '.0f')} us | "
                  + " | ".join(f"{_f(median(periods[k]), '.0f')} us | {_f(ratios[k], '.2f')}" for k in keys)
                  + " |", ""]
        if ratio.get("ring_with_work_mean_round_trip_us"):
            worked = median(ratio["ring_with_work_mean_round_trip_us"])
            added = worked - ring
            lines += [
                f"How per-hop work shows: the same ring with a busy wait of {ratio['ring_work_us']:g} us at every hop "
                "(about the nodes' Python work per hop, decode + stepper + encode, measured in a hot loop) has a "
                f"round trip of {_f(worked, '.0f')} us (median; runs: "
                + ", ".join(f"{v:.0f}" for v in ratio["ring_with_work_mean_round_trip_us"])
                + f" us): {_f(added, '.0f')} us more for {3 * ratio['ring_work_us']:g} us of work per round trip. "
                "On this 2-CPU machine per-hop CPU work in the three processes shows up in the round trip at "
                "least 1:1: what the compiled hops cut (21-38 us of Python work per hop with cold caches, 8 us "
                "compiled: bench/hop_timing.py) is what the Python-hops column shows.", ""]
        rows.append((number, "stepped graph, d = 1 sample: sample period / bare-ring round trip (nodes alone, "
                     "sensor topics off; the other variants)",
                     verdicts.with_reasons(f"{_f(off, '.0f')} us / {_f(ring, '.0f')} us = {_f(r_off, '.2f')}; "
                                           + "; ".join(f"{labels[k]} {_f(ratios[k], '.2f')}" for k in keys
                                                       if k != "sensors_off"), states),
                     f"<= {RATIO_GOAL}", verdicts.status(r_off <= RATIO_GOAL, states)))
    executors = result.get("executors")
    if executors:
        rows_p, lines_p = _render_executors(executors, number)
        rows += rows_p
        lines += lines_p
    throughput = result.get("throughput")
    if throughput:
        table = throughput["samples_per_s"]
        labels = {"nodes_sensors_off": "nodes alone, sensors off", "nodes_sensors_on": "nodes alone, sensors on",
                  "runner": "runner (recorder, observers 1)"}
        lines += [
            "**Samples/s against the delay d (samples)**, median of "
            f"{len(next(iter(table['nodes_sensors_off'].values())))} runs per cell (runs of "
            + ", ".join(f"{n} samples at d = {d}" for d, n in throughput["samples"].items())
            + "; h = 1e-3 and tau = d h up to d = 200, "
            + ", ".join(f"h = {throughput_step(d)[0]:g} at d = {d}" for d in DELAYS
                        if throughput_step(d)[0] != SAMPLE_PERIOD)
            + f" so that tau = {MAX_STABLE_DELAY:g}: with tau = 1.0 the section-5 loop grows and the safety monitor "
            "stops it). A run that did not finish cleanly is not counted (n/a). Goal: >= 20000 samples/s for d >= 100.",
            "",
            "| d | " + " | ".join(labels.values()) + " |",
            "|---|" + "---|" * len(labels),
        ]
        worst: dict[str, float] = {}
        for d in DELAYS:
            cells = []
            for key in labels:
                values = table[key].get(str(d), [])
                med = median(values)
                if d >= 100:
                    worst[key] = min(worst.get(key, math.inf), med if math.isfinite(med) else -math.inf)
                cells.append(f"{_f(med, '.0f')} ({', '.join(_f(v, '.0f') for v in values)})")
            lines.append(f"| {d} | " + " | ".join(cells) + " |")
        lines.append("")
        if throughput.get("failures"):
            lines += ["Runs that did not finish cleanly: " + "; ".join(throughput["failures"]) + ".", ""]
        w = worst.get("nodes_sensors_off", math.nan)
        # the MISS rule: every run behind the goal's figure (nodes alone, sensors off, d >= 100) must be complete
        failures = throughput.get("failures", [])
        states = [{"ok": math.isfinite(value), "error": None if math.isfinite(value) else next(
                   (f for f in failures if f.startswith(f"nodes_sensors_off d={d} repeat {repeat}:")), "no figure")}
                  for d in DELAYS if d >= 100
                  for repeat, value in enumerate(table["nodes_sensors_off"].get(str(d), []))]
        rows.append((number + "b", "stepped graph samples/s, d >= 100 (worst of d = 100, 200, 1000; nodes alone, "
                     "sensors off | sensors on | runner)",
                     verdicts.with_reasons(" / ".join(_f(worst.get(k), '.0f') for k in labels) + " samples/s", states),
                     ">= 20000 samples/s", verdicts.status(w >= THROUGHPUT_GOAL, states)))
    reference = result.get("reference")
    if reference:
        if "error" in reference:
            lines += [f"**Reference check**: {reference['error']}.", ""]
            rows.append((number + "c", "stepped graph == run_closed_loop", reference["error"], "bit for bit", "MISS"))
        else:
            diffs = reference["max_abs_diff"]
            lines += [
                f"**Equal to the reference** (d = {reference['delay_samples']}, runner recording, "
                f"{reference['recorded_rows']} of {reference['expected_rows']} samples recorded): max |graph - "
                "run_closed_loop| = " + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items()) + ".",
                "",
            ]
            rows.append((number + "c", f"stepped graph vs `run_closed_loop` (d = {reference['delay_samples']})",
                         "bit for bit" if reference["bit_identical"] else
                         "max diff " + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items()),
                         "equal", _status(bool(reference["bit_identical"]))))
    compensation = result.get("compensation")
    if compensation:
        lines += ["**Compensation cost** (issue 5): stepped sample period with transfer_node's forward prediction "
                  "(order 1, over the delay + lag) and first-order actuator lag (0.3) on and off, runs alternating, "
                  "nodes alone, sensor topics off; medians of the pairs.", "",
                  "| d | period off (us) | period on (us) | on / off |", "|---|---|---|---|"]
        for d, values in compensation["period_us"].items():
            off, on = values["off"], values["on"]
            lines.append(f"| {d} | {_f(median(off), '.1f')} ({', '.join(_f(v, '.1f') for v in off)}) "
                         f"| {_f(median(on), '.1f')} ({', '.join(_f(v, '.1f') for v in on)}) | "
                         f"{_f(compensation['ratio'][d], '.3f')} |")
        lines.append("")
        worst = max(compensation["ratio"].values())
        ratio = compensation["ratio"]
        by_delay = f"d = 1: {_f(ratio.get('1'), '.3f')}; d = 100: {_f(ratio.get('100'), '.3f')}"
        rows.append((number + "h", "compensator + actuator lag in transfer_node: stepped sample period on / off "
                     "(worst of d = 1, 100)", f"{_f(worst, '.3f')} ({by_delay})", "<= 1.10",
                     _status(worst <= COMPENSATION_COST_GOAL)))
    realtime = result.get("realtime")
    if realtime:
        lines += [
            f"**Real time at 1 kHz**, paper_experiment (17 ms injected delay), {realtime['duration_s']:g} s. "
            "On time = tick started <= one period after its deadline (lateness <= h); jitter = |period - h| between "
            "consecutive ticks; added loop delay = beam execution lag (when the actuator executed a sample minus its "
            "nominal time stamp + time_from_start, i.e. over the injected delay); information age = MSD compute time "
            "minus the source time of the force it used (includes the 17 ms). Machine load: 1-min load average at "
            "start/end, busy fraction of all CPUs (/proc/stat) during the run, and the share of it used by the "
            "processes of the run. Each set-up runs at the nodes' default watchdog "
            f"({verdicts.watchdog_label(realtime.get('default_watchdog_s'))}) up to {REALTIME_DEFAULT_ATTEMPTS} times, "
            f"then once at {verdicts.watchdog_label(realtime.get('long_watchdog_s'))} if none finished cleanly; its "
            "figures are its last run's, and every run it tried is listed under them. The summary row is a PASS only "
            "if every run finished cleanly (bench/verdicts.py).",
            "",
            "| set-up | node | on time | overruns | jitter p50 / p99 | lateness p50 / p99 | other |",
            "|---|---|---|---|---|---|---|",
        ]
        for setup, label in (("runner", "runner (recorder), SCHED_FIFO 20"),
                             ("runner_normal", "runner (recorder), normal scheduling"),
                             ("nodes", "nodes alone, SCHED_FIFO 20")):
            fig = realtime.get(setup, {})
            msd, transfer, beam = fig.get("msd_node", {}), fig.get("transfer_node", {}), fig.get("beam_node", {})
            lines.append(
                f"| {label} | msd_node | {_f(msd.get('on_time_fraction', math.nan) * 100, '.3f')} % | "
                f"{_f(msd.get('overruns'), '.0f')} | {_f(msd.get('period_jitter_ms.p50'))} / "
                f"{_f(msd.get('period_jitter_ms.p99'))} ms | {_f(msd.get('lateness_ms.p50'))} / "
                f"{_f(msd.get('lateness_ms.p99'))} ms | stale forces {_f(msd.get('stale_forces'), '.0f')}; information "
                f"age p50 {_ms(msd.get('information_age_s.p50'))}, p99 {_ms(msd.get('information_age_s.p99'))} |")
            lines.append(
                f"| {label} | transfer_node | {_f(transfer.get('on_time_fraction', math.nan) * 100, '.3f')} % | "
                f"{_f(transfer.get('overruns'), '.0f')} | {_f(transfer.get('period_jitter_ms.p50'))} / "
                f"{_f(transfer.get('period_jitter_ms.p99'))} ms | {_f(transfer.get('lateness_ms.p50'))} / "
                f"{_f(transfer.get('lateness_ms.p99'))} ms | late {_f(transfer.get('late'), '.0f')}; middleware "
                f"delay p50 {_ms(transfer.get('middleware_delay_s.p50'))}, p99 "
                f"{_ms(transfer.get('middleware_delay_s.p99'))} |")
            lines.append(
                f"| {label} | beam_node | | | | | added loop delay (execution lag) p50 "
                f"{_ms(beam.get('execution_lag_s.p50'))}, p99 {_ms(beam.get('execution_lag_s.p99'))}, max "
                f"{_ms(beam.get('execution_lag_s.max'))} |")
            load = fig.get("load", {})
            if load:
                lines.append(
                    f"| {label} | (machine) | | | | | load average {_f(load.get('loadavg_start'), '.2f')} -> "
                    f"{_f(load.get('loadavg_end'), '.2f')}; CPUs busy "
                    f"{_f(load.get('cpu_busy_fraction', math.nan) * 100, '.0f')} %, of which this run "
                    f"{_f(load.get('our_cpu_fraction', math.nan) * 100, '.0f')} % "
                    f"(of {_f(load.get('cpus'), '.0f')} CPUs) |")
            runs = _setup_runs(fig)
            for index, run in enumerate(runs):
                reason = verdicts.incomplete_reason(run)
                state = "complete" if reason is None else f"did not finish cleanly: {reason}"
                if reason is not None or len(runs) > 1:
                    lines.append(f"| {label} | (run {index + 1} of {len(runs)}, watchdog "
                                 f"{verdicts.watchdog_label(run.get('watchdog_s'))}) | | | | | {state} |")
        floor = realtime.get("floor", {})
        if "on_time_fraction" in floor:
            load = floor.get("load", {})
            lines.append(
                f"| machine floor: `bench/cyclic_floor.c`, {floor.get('scheduling')} | (C loop, no ROS) | "
                f"{_f(floor['on_time_fraction'] * 100, '.3f')} % | {_f(floor.get('late_ticks'), '.0f')} | | "
                f"{_f(floor.get('lateness_ms.p50'))} / {_f(floor.get('lateness_ms.p99'))} ms | p99.9 "
                f"{_f(floor.get('lateness_ms.p999'))} ms, max {_f(floor.get('lateness_ms.max'))} ms; late in "
                f"{_f(floor.get('late_episodes'), '.0f')} episodes; CPUs busy "
                f"{_f(load.get('cpu_busy_fraction', math.nan) * 100, '.0f')} % |")
        elif floor:
            lines.append(f"| machine floor | | | | | | not measured: {floor.get('error')} |")
        lines.append("")
        if "on_time_fraction" in floor:
            lines += [
                "The machine floor is a loop that only sleeps to each 1 ms deadline (C, SCHED_FIFO, memory "
                "locked, nothing else to do). It still wakes up more than a period late, in bursts (its row above). "
                "So the host, not the nodes, sets how many ticks can be on time. Where it is below 99.9 %, the "
                "goal cannot be reached on this machine by any program. Compare the nodes with the floor, "
                "not with 100 %.",
                "",
            ]
        fig = realtime.get("runner", {})
        msd, transfer, beam = fig.get("msd_node", {}), fig.get("transfer_node", {}), fig.get("beam_node", {})
        on_time = min(msd.get("on_time_fraction", math.nan), transfer.get("on_time_fraction", math.nan))
        lag50 = beam.get("execution_lag_s.p50", math.nan)
        lag99 = beam.get("execution_lag_s.p99", math.nan)
        jit50 = max(msd.get("period_jitter_ms.p50", math.nan), transfer.get("period_jitter_ms.p50", math.nan))
        jit99 = max(msd.get("period_jitter_ms.p99", math.nan), transfer.get("period_jitter_ms.p99", math.nan))
        alone = realtime.get("nodes", {})
        alone_on_time = min(alone.get("msd_node", {}).get("on_time_fraction", math.nan),
                            alone.get("transfer_node", {}).get("on_time_fraction", math.nan))
        normal = realtime.get("runner_normal", {})
        normal_on_time = min(normal.get("msd_node", {}).get("on_time_fraction", math.nan),
                             normal.get("transfer_node", {}).get("on_time_fraction", math.nan))
        # the MISS rule (bench/verdicts.py): every run of every set-up the row describes must have finished cleanly
        setup_runs = {setup: _setup_runs(realtime.get(setup, {})) for setup in ("runner", "runner_normal", "nodes")}
        every_run = [run for runs in setup_runs.values() for run in runs]
        completion = "; ".join(f"{name} {verdicts.completion_by_watchdog(setup_runs[setup])}"
                               for setup, name in (("runner", "runner"), ("runner_normal", "normal"),
                                                   ("nodes", "nodes alone")) if setup_runs[setup])
        def shown(value: float, figures: dict[str, Any]) -> str:  # a stopped run's on time is of part of a run
            return f"{_f(value * 100, '.3f')} %" if figures.get("ok") else "n/a (stopped)"

        measured = (f"{shown(on_time, fig)}; normal {shown(normal_on_time, normal)}; nodes alone "
                    f"{shown(alone_on_time, alone)}; machine floor (C loop, no ROS) "
                    f"{_f(realtime.get('floor', {}).get('on_time_fraction', math.nan) * 100, '.3f')} %; runs: "
                    f"{completion}")
        rows.append((number + "d", f"real time 1 kHz, {realtime['duration_s']:g} s (runner, SCHED_FIFO 20): samples "
                     "on time (worst of msd, transfer); normal scheduling; nodes alone; the machine's own floor "
                     "(a PASS needs every run complete)", verdicts.with_reasons(measured, every_run),
                     ">= 99.9 %, every run complete", verdicts.status(on_time >= ON_TIME_GOAL, every_run)))
        runner_runs = setup_runs["runner"]
        rows.append((number + "e", "real time: period jitter p50 / p99 (worst node, runner)",
                     verdicts.with_reasons(f"{_f(jit50)} / {_f(jit99)} ms", runner_runs), "(reported)", "-"))
        rows.append((number + "f", "real time: added loop delay over the injected 17 ms (beam execution lag) "
                     "p50 / p99 (runner)", verdicts.with_reasons(f"{_ms(lag50)} / {_ms(lag99)}", runner_runs),
                     "p50 <= 1 ms, every run complete", verdicts.status(lag50 <= ADDED_DELAY_GOAL_S, runner_runs)))
    observers = result.get("observers")
    if observers:
        rows_o, lines_o = _render_observers(observers, number)
        rows += rows_o
        lines += lines_o
    n_dof = result.get("n_dof")
    if n_dof:
        rows_n, lines_n = _render_n_dof(n_dof, number)
        rows += rows_n
        lines += lines_n
    lost = result.get("lost_messages", {})
    if lost.get("runs"):
        lines.append(f"Runs of the nodes alone: {lost['runs']}; repeated because msd_node's final status did not "
                     f"arrive: {lost['msd_status_lost']}; other final statuses missing: {lost['other_status_lost']}; "
                     f"runs with a node still waiting for the end marker 2 s after msd_node exited: "
                     f"{lost['hung_after_end']}. Runner runs are repeated on the next domain when not clean "
                     "(`attempts` in the JSON).")
    lines.append(f"Graph benchmark wall time: {result.get('elapsed_s', math.nan):.0f} s.")
    lines.append("")
    return rows, "\n".join(lines)


def _setup_runs(figures: dict[str, Any]) -> list[dict[str, Any]]:
    """Every run a real-time set-up tried (its ``runs``: ok, error, watchdog_s); a result from before they were
    kept: its last run alone, watchdog unknown."""
    if "runs" in figures:
        return list(figures["runs"])
    return [{"ok": figures.get("ok"), "error": figures.get("error")}] if figures else []


#: on-time fraction a harmless observer may cost against the runs without one (medians; the machine is noisy)
OBSERVER_ON_TIME_MARGIN = 0.001


def _on_time(figures: dict[str, Any]) -> float:
    return min(figures.get("msd_node", {}).get("on_time_fraction", math.nan),
               figures.get("transfer_node", {}).get("on_time_fraction", math.nan))


#: the observer set-ups of row 6o's goal: the baseline and the two ways of watching that observing.md recommends
OBSERVER_GOAL_SETUPS = ("none", "monitor", "parameters")


def _render_observers(observers: dict[str, Any], number: str) -> tuple[list[tuple[str, str, str, str, str]], list[str]]:
    """Summary row and detail table of the observers part."""
    duration = observers["duration_s"]
    lines = [f"**Watching a run** ({observers['rounds']} rounds of {duration:g} s real-time runner runs, "
             f"paper_experiment at 1 kHz, watchdog {observers.get('watchdog_s', math.nan) * 1e3:g} ms, the set-ups in "
             "an order rotated each round; the observer is "
             "`bench/observer_peer.py`, started on the run's domain before it and stopped after it). A run "
             "counts as complete when it finished cleanly; lost samples are the commands, actuator commands and "
             "forces missing from the recording; on time is the worst of msd_node and transfer_node (median "
             "over the runs that finished cleanly: a stopped run's figure is of part of a run). The summary's goal "
             "row covers no observer, monitor/<topic> and get_parameters (a PASS needs every one of their runs "
             "complete); the other set-ups are a second row, for scale.", "",
             "| set-up | runs complete | samples lost | on time (median) | observer: messages/s | observer CPU "
             "(% of one core) | undeclared readers named | failures |", "|---|---|---|---|---|---|---|---|"]
    summary: dict[str, tuple[int, int, int, float]] = {}
    stops: dict[str, str] = {}  # set-up -> why its incomplete runs stopped
    for key, runs in observers["setups"].items():
        label = OBSERVER_SETUPS[key][0]
        complete = sum(1 for run in runs if run.get("ok"))
        lost = sum(int(run.get("lost", 0)) for run in runs)
        on_time = median([_on_time(run) for run in runs if run.get("ok")])
        summary[key] = (complete, len(runs), lost, on_time)
        observed = [run.get("observer", {}) for run in runs if run.get("observer")]
        rates = [(sum(o.get("counts", {}).values()) + o.get("answers", 0)) / o["wall_s"]
                 for o in observed if o.get("wall_s")]
        cpu = [o["cpu_s"] / o["wall_s"] * 100 for o in observed if o.get("wall_s")]
        named = sum(1 for run in runs if run.get("extra_readers"))
        # the reason up to the observers it quotes (the next column counts those)
        failures = "; ".join(sorted({str(run.get("stop_reason")).split(" (observers beyond")[0]
                                     for run in runs if not run.get("ok")})) or "-"
        if failures != "-":
            stops[key] = failures
        rate, share = (_f(median(rates), ".0f"), _f(median(cpu), ".0f")) if observed else ("-", "-")
        lines.append(f"| {label} | {complete} of {len(runs)} | {lost} | {_f(on_time * 100, '.3f')} % | {rate} | "
                     f"{share} | {named} of {len(runs)} | {failures} |")
    lines.append("")
    baseline = summary["none"][3]
    harmless = all(summary[key][2] == 0 and summary[key][3] >= baseline - OBSERVER_ON_TIME_MARGIN
                   for key in ("monitor", "parameters"))

    def measured(keys: Sequence[str]) -> str:
        return "; ".join(f"{key} {c}/{n}, {lost} lost, {_f(on_time * 100, '.2f')} %"
                         for key, (c, n, lost, on_time) in summary.items() if key in keys)

    def states(keys: Sequence[str]) -> list[dict[str, Any]]:  # the runs as the MISS rule reads them, reasons short
        runs = [(key, run, verdicts.incomplete_reason(run)) for key in keys for run in observers["setups"].get(key, [])]
        return [{"ok": reason is None, "error": None if reason is None else
                 f"{key}: " + reason.split(" (observers beyond")[0]} for key, run, reason in runs]

    goal_keys = [key for key in OBSERVER_GOAL_SETUPS if key in summary]
    other_keys = [key for key in summary if key not in OBSERVER_GOAL_SETUPS]
    watchdog = f"watchdog {observers.get('watchdog_s', math.nan) * 1e3:g} ms"
    rows = [(number + "o", f"real time with an observer beside the run ({duration:g} s, runner, {watchdog}): runs "
             "complete, samples lost, on time; none / monitor/<topic> / get_parameters at 10 Hz",
             verdicts.with_reasons(measured(goal_keys), states(goal_keys)),
             "monitor and get_parameters: every run (and none's) complete, 0 lost, on time within "
             f"{OBSERVER_ON_TIME_MARGIN * 100:g} % of none", verdicts.status(harmless, states(goal_keys)))]
    if other_keys:
        rows.append((number + "q", f"the same with the other observers ({duration:g} s, runner, {watchdog}): full-rate "
                     "typed (reliable, best effort, UDP), never read, CPU only", measured(other_keys)
                     + "".join(f"; {key} stopped: {failures}" for key, failures in stops.items() if key in other_keys),
                     "(for scale)", "-"))
    return rows, lines


def _ring_run_state(run: dict[str, Any]) -> dict[str, Any]:
    """A bare-ring run as the MISS rule reads runs (bench/verdicts.py): complete when the origin printed its
    figures and no error."""
    return {"ok": "error" not in run and "mean_round_trip_us" in run, "error": run.get("error")}


def _render_executors(executors: dict[str, Any], number: str) -> tuple[list[tuple[str, str, str, str, str]],
                                                                      list[str]]:
    """Summary row and detail table of the executors part (lean loop against rclpy's public executors)."""
    runs = executors["runs"]
    keys = [key for key in RING_EXECUTORS if key in runs]
    means = {key: [float(r.get("mean_round_trip_us", math.nan)) for r in runs[key]] for key in keys}
    p50s = {key: [float(r.get("rtt_us", {}).get("p50", math.nan)) for r in runs[key]] for key in keys}
    lean = median(means["lean"])
    ratios = {key: median(means[key]) / lean for key in keys if key != "lean"}
    p50_ratios = {key: median(p50s[key]) / median(p50s["lean"]) for key in ratios}
    round_ratios = {key: median([m / base for m, base in zip(means[key], means["lean"], strict=True)])
                    for key in ratios}
    # how much slower each public executor is, by the weaker of the two ratios (of the medians; of each round's)
    slower = {key: min(ratios[key], round_ratios[key]) for key in ratios}
    # a candidate must also deliver the message info with raw messages (no probe in the results: every one is)
    probes: dict[str, dict[str, Any]] = executors.get("message_info", {})
    unable = {key: probes[key].get("detail", "?") for key in slower
              if key in probes and not probes[key].get("message_info", False)}
    candidates = {key: value for key, value in slower.items() if key not in unable} or slower
    fastest = min(candidates, key=lambda key: candidates[key] if math.isfinite(candidates[key]) else math.inf)
    margin = float(executors.get("margin", EXECUTOR_MARGIN))
    states = [_ring_run_state(r) for key in keys for r in runs[key]]
    stays = slower[fastest] >= margin or len(unable) == len(slower)
    lines = [f"**The lean loop against rclpy's public executors** (the A/B of `rtds_common.rclpy_private`): "
             f"the bare three-process ring of row {number} (one-sample JointTrajectory, raw CDR bytes, `LOOP_QOS`, the "
             "d = 1 round trip) with each executor in every process: " + "; ".join(
                 f"`{key}` = {RING_EXECUTORS[key]}" for key in keys)
             + f". {executors['rounds']} rounds, the executors in an order rotated each round, "
             f"{executors['round_trips']} round trips per run after 200 warm-up ones; round trip = wall time / "
             "round trips (mean) and the p50 of single trips.", "",
             "| round | " + " | ".join(f"{key}: mean / p50" for key in keys) + " |", "|---|" + "---|" * len(keys)]
    for index in range(executors["rounds"]):
        lines.append(f"| {index + 1} | " + " | ".join(
            f"{_f(means[key][index], '.0f')} / {_f(p50s[key][index], '.0f')} us" for key in keys) + " |")
    lines.append("| median | " + " | ".join(f"{_f(median(means[key]), '.0f')} / {_f(median(p50s[key]), '.0f')} us"
                                           for key in keys) + " |")
    lines.append("")
    compared = ", ".join(f"{key} {_f(ratio, '.2f')}x" for key, ratio in ratios.items())
    lines += ["Against the lean loop: " + "; ".join(
        f"{key}: median round trip {_f(ratios[key], '.2f')}x, median of the rounds' own ratios "
        f"{_f(round_ratios[key], '.2f')}x, p50 of single trips {_f(p50_ratios[key], '.2f')}x" for key in ratios)
        + ". The verdict uses the weaker of the first two (the round trip is the like-for-like figure of the "
        f"graph's sample period, as row {number}); the p50 shows the typical trip without the stalls.", ""]
    if probes:
        lines += ["Message info with raw messages (bench/message_info_probe.py; the lean loop's "
                  "`subscribe_raw_with_info`, which the clock offset exchanges need): " + "; ".join(
                      f"{key}: {'yes' if probe.get('message_info') else 'no'} ({probe.get('detail', '?')})"
                      for key, probe in probes.items()) + ".", ""]
    cannot = "".join(f" {key} cannot replace it: it does not deliver the message info ({detail})."
                     for key, detail in unable.items())
    if not all(state["ok"] for state in states):
        sentence = ("Verdict: not decided, some ring runs did not finish cleanly (the summary row names them); "
                    f"median round trip against the lean loop: {compared}.")
    elif len(unable) == len(slower):
        sentence = f"Verdict: the private wait set stays.{cannot} No public executor tried here delivers it."
    elif stays:
        which = "The fastest public executor that does" if unable else "The fastest public executor"
        sentence = (f"Verdict: the private wait set stays.{cannot} {which} ({fastest}) takes "
                    f"{_f(slower[fastest], '.2f')}x the lean loop's round trip (the weaker ratio; medians "
                    f"{_f(median(means[fastest]), '.0f')} us against {_f(lean, '.0f')} us; all: {compared}), "
                    f"above the {margin:g}x that makes it measurably faster on this noisy machine.")
    else:
        sentence = (f"Verdict: the private wait set is not justified by this run. The fastest public executor "
                    f"({fastest}) takes {_f(slower[fastest], '.2f')}x the lean loop's round trip (the weaker ratio; "
                    f"medians {_f(median(means[fastest]), '.0f')} us against {_f(lean, '.0f')} us; all: {compared}), "
                    f"below the {margin:g}x that would make the private path measurably faster: the lean loop "
                    f"could wait with {fastest} instead (a change in ros2_ws/src, not made by this benchmark).")
    lines += [sentence, ""]
    measured = (f"lean {_f(lean, '.0f')} us; " + "; ".join(
        f"{key} {_f(median(means[key]), '.0f')} us ({_f(ratio, '.2f')}x; rounds' own {_f(round_ratios[key], '.2f')}x"
        + ("; no message info" if key in unable else "") + ")" for key, ratio in ratios.items()))
    rows = [(number + "p", "bare ring at d = 1, round trip: rclpy's public executors (raw subscriptions) against the "
             "lean loop's private wait set (medians; the private path stays only if measurably faster than every "
             "public executor that delivers the message info)",
             verdicts.with_reasons(measured, states),
             f"fastest public with message info >= {margin:g}x lean (both ratios)",
             verdicts.status(stays, states))]
    return rows, lines


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="short runs (indicative only)")
    parser.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated subset of {','.join(PARTS)}")
    parser.add_argument("--json", type=Path, help="write the result as JSON")
    parser.add_argument("--markdown", type=Path, help="write the rendered section as Markdown")
    parser.add_argument("--work", type=Path, help="folder for logs and recordings (default: a temporary one)")
    parser.add_argument("--observer-watchdog", type=float, metavar="S",
                        help="observers part: the nodes' watchdog_timeout_s (default 0.25; the nodes' own default "
                             "is 10 sample periods); realtime part: the one retried at when no run at the nodes' "
                             "default finished")
    parser.add_argument("--baseline", type=Path, help="ratio part: also run the graph with this folder first on "
                        "PYTHONPATH (e.g. a copy of rtds_common with the previous codec), interleaved")
    args = parser.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        parser.error(f"unknown parts {unknown}")
    if not (INSTALL / "rtds_bringup").is_dir():
        print("bench_graph: error: ros2_ws/install missing; run scripts/setup.sh", file=sys.stderr)
        return 2
    settings = Settings.make(args.quick)
    if args.observer_watchdog is not None:
        settings = dataclasses.replace(settings, observer_watchdog_s=args.observer_watchdog)
    global BASELINE
    BASELINE = args.baseline
    with contextlib.ExitStack() as stack:
        work = args.work or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="rtds_bench_graph_")))
        result = run(settings, parts, work)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    rows, text = render(result)
    if args.markdown:
        args.markdown.write_text(text)
    print(text)
    for row in rows:
        print(" | ".join(row), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
