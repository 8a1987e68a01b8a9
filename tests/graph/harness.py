"""The harness of the graph tests: run the installed executables in their own session and read what they wrote.

* ``run_isolated``: a command in a new session (own process group) with a hard SIGKILL timeout, a private, empty
  /dev/shm where possible (root + util-linux ``unshare``: tmpfs in a private mount namespace), and a check that
  no process of it survives. The private /dev/shm isolates the run from other Fast DDS users of this machine:
  ``run_graph`` deletes every Fast DDS file that *appeared* in /dev/shm during its run, and concurrent runs
  elsewhere would delete ours the same way (a node whose SHM port file vanished never receives another sample).
  Inside the private tmpfs the check "the runner left no Fast DDS file behind" is exact.
* ``run_experiment`` (``rtds_experiment --json``) and ``run_graph_subprocess`` (``run_graph`` in a child
  process): a ``GraphRun`` with the summary, the process result and the output folder.
* references: the preset with a delay, ``run_closed_loop`` of it, the envelope residual, the comparison.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import shlex
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from conftest import skip_under_load

from rtds_core.characteristic import SingleModeLoop
from rtds_core.closed_loop import LoopTrajectory, build_loop, run_closed_loop
from rtds_core.guarded_transfer import SafeStopSettings
from rtds_core.parameters import AnyParameters, EquationParameters, load_experiment
from rtds_core.safety import SafetyLimits, reference_motion

FloatArray = npt.NDArray[np.float64]

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / "ros2_ws" / "install"
CONFIG = INSTALL / "rtds_bringup" / "share" / "rtds_bringup" / "config"
EXPERIMENT = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_experiment"
PYTHON = REPO / ".venv" / "bin" / "python"
SAMPLE_PERIOD = 1e-3
# Hard limit of one stepped run of <= 40000 samples (a healthy one takes 4-10 s, mostly start-up).
STEPPED_TIMEOUT_S = 150.0
SHM_PREFIXES = ("fastrtps_", "fastdds_", "sem.fastrtps_", "sem.fastdds_")

# --- running graphs ---------------------------------------------------------------------------------

_PRIVATE_SHM_SCRIPT = (
    'mount -t tmpfs -o size=1g,mode=1777 rtds-graph-test /dev/shm || exit 97\n'
    '"$@"\n'
    'rc=$?\n'
    'ls -A /dev/shm > "$RTDS_TEST_SHM_LISTING"\n'
    'exit $rc\n'
)
_PRIVATE_SHM = ["unshare", "--mount", "--propagation", "private", "--", "sh", "-c", _PRIVATE_SHM_SCRIPT,
                "rtds-private-shm"]


@functools.cache
def private_shm_available() -> bool:
    """Whether commands can be given a private /dev/shm here (needs CAP_SYS_ADMIN and unshare)."""
    try:
        probe = subprocess.run([*_PRIVATE_SHM, "true"], capture_output=True, timeout=20, check=False,
                               stdin=subprocess.DEVNULL, env=dict(os.environ, RTDS_TEST_SHM_LISTING="/dev/null"))
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def _group_members(pgid: int) -> list[int]:
    """Live (non-zombie) processes of process group pgid."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()  # state ppid pgrp ...
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(entry.name))
    return members


@dataclasses.dataclass
class ProcessResult:
    returncode: int
    stdout: str
    stderr: str
    leftovers: list[int]  # processes of the run's group that were still alive after it ended (killed)
    shm_left: list[str] | None  # Fast DDS files left in the private /dev/shm (None: no private /dev/shm)
    wall_s: float


def run_isolated(argv: Sequence[str], timeout_s: float, env: dict[str, str] | None = None,
                 listing: Path | None = None) -> ProcessResult:
    """Run argv in a new session (own process group), with a private /dev/shm when available.

    On timeout the whole group is SIGKILLed (a blocked rclpy process can ignore SIGINT/SIGTERM) and the
    test fails; after the run any surviving member of the group is reported in ``leftovers`` and killed.
    """
    full_env = dict(env if env is not None else os.environ)
    argv = list(argv)
    if listing is not None and private_shm_available():
        argv = [*_PRIVATE_SHM, *argv]
        full_env["RTDS_TEST_SHM_LISTING"] = str(listing)
    started = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=full_env,
                            start_new_session=True, stdin=subprocess.DEVNULL)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        pytest.fail(f"{' '.join(argv[-12:])} did not finish within {timeout_s} s (killed)\n"
                    f"stderr tail: {stderr[-2000:]}")
    wall = time.monotonic() - started
    leftovers = _group_members(proc.pid)
    if leftovers:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    shm_left = None
    if listing is not None and private_shm_available() and listing.exists():
        shm_left = [name for name in listing.read_text().split() if name.startswith(SHM_PREFIXES)]
    return ProcessResult(proc.returncode, stdout, stderr, leftovers, shm_left, wall)


@dataclasses.dataclass
class GraphRun:
    summary: dict[str, Any]
    process: ProcessResult
    out: Path

    @functools.cached_property
    def table(self) -> dict[str, FloatArray]:
        """trajectory.csv as columns (name -> array)."""
        path = Path(self.summary["csv"])
        header = path.read_text().split("\n", 1)[0].split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return {name: data[:, i] for i, name in enumerate(header)}

    def describe(self) -> str:
        logs = []
        for name, log in self.summary.get("logs", {}).items():
            with contextlib.suppress(OSError):
                logs.append(f"--- {name}:\n{Path(log).read_text()[-1500:]}")
        statuses = {name: status.get("message") for name, status in self.summary.get("nodes", {}).items()}
        return (f"exit {self.process.returncode}, node exit codes {self.summary.get('exit_codes')}, "
                f"final statuses {statuses}\nstderr: {self.process.stderr[-1500:]}\n" + "\n".join(logs))

    def check_completed(self) -> None:
        assert self.process.returncode == 0 and self.summary.get("ok") is True, self.describe()
        assert all(code == 0 for code in self.summary["exit_codes"].values()), self.describe()
        assert not self.process.leftovers, f"processes left behind: {self.process.leftovers}"
        if self.process.shm_left is not None:
            assert not self.process.shm_left, f"Fast DDS files left in /dev/shm: {self.process.shm_left}"


def summary_from(result: ProcessResult, out: Path) -> dict[str, Any]:
    lines = [line for line in result.stdout.splitlines() if line.lstrip().startswith("{")]
    if not lines:
        pytest.fail(f"no JSON summary (exit {result.returncode})\nstdout: {result.stdout[-1500:]}\n"
                    f"stderr: {result.stderr[-2000:]}")
    summary: dict[str, Any] = json.loads(lines[-1])
    return summary


def run_experiment(out: Path, domain_id: int, preset: str, delay: float, duration: float, mode: str = "stepped",
                   beam: str = "single_mode", timeout_s: float = STEPPED_TIMEOUT_S,
                   sample_period: float | None = None, safety: bool = True,
                   ros_params: Sequence[str] = ()) -> GraphRun:
    """The installed ``rtds_experiment ... --json`` on domain_id (it sets LOCALHOST discovery itself).
    ``safety=False``: ``--no-safety``, for the runs that study the instability itself (growing runs)."""
    out.mkdir(parents=True, exist_ok=True)
    argv = [str(EXPERIMENT), "--preset", preset, "--delay", repr(delay), "--duration", repr(duration),
            "--mode", mode, "--beam", beam, "--domain-id", str(domain_id), "--out", str(out), "--json",
            "--timeout", repr(timeout_s - 30.0), *([] if safety else ["--no-safety"])]
    for assignment in ros_params:
        argv += ["--ros-param", assignment]
    if sample_period is not None:
        argv += ["--sample-period", repr(sample_period)]
    result = run_isolated(argv, timeout_s, listing=out / "shm_after.txt")
    return GraphRun(summary_from(result, out), result, out)


_RUN_GRAPH_CODE = """
import json, sys
from pathlib import Path
from rtds_bringup.graph_runner import run_graph
from rtds_bringup.run_config import RunConfig
a = json.loads(sys.argv[1])
summary = run_graph(RunConfig(Path(a["preset"]), a["delay"], a["mode"], a["duration"], a["beam"], Path(a["out"]),
                              domain_id=a["domain_id"], extra=tuple(a["extra"]), timeout_s=a["timeout_s"]))
print(json.dumps(summary))
"""


def run_beside_observer(tmp_path: Path, domain_id: int, observer_code: str, experiment_args: Sequence[str],
                        linger_s: float = 0.0) -> tuple[dict[str, Any], list[str]]:
    """An observer (``observer_code``, run by the venv's Python, printing ``ready`` once it has subscribed) on
    ``domain_id``, then ``rtds_experiment --domain-id ... --out tmp_path/run --json`` with ``experiment_args``;
    the observer is stopped with SIGINT ``linger_s`` after the run. Returns the run's summary and the lines the
    observer printed (no process of either may survive)."""
    out, observed = tmp_path / "run", tmp_path / "observer.txt"
    experiment = [str(EXPERIMENT), "--domain-id", str(domain_id), "--out", str(out), "--json", *experiment_args]
    script = (f"export ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
              f"{shlex.join([str(PYTHON), '-c', observer_code])} > {shlex.quote(str(observed))} & observer=$!; "
              f"for i in $(seq 300); do grep -q ready {shlex.quote(str(observed))} && break; sleep 0.1; done; "
              f"{shlex.join(experiment)}; code=$?; sleep {linger_s!r}; kill -INT $observer; wait; exit $code")
    result = run_isolated(["bash", "-c", script], 150.0, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers, result.leftovers
    return json.loads((out / "summary.json").read_text()), observed.read_text().splitlines()


def run_graph_subprocess(out: Path, domain_id: int, preset: Path, delay: float | None, duration: float,
                         extra: Sequence[str] = (), mode: str = "stepped", beam: str = "single_mode",
                         env: dict[str, str] | None = None, timeout_s: float = STEPPED_TIMEOUT_S) -> GraphRun:
    """``rtds_bringup.graph_runner.run_graph(RunConfig(..., extra=(...)))`` in a child process (same isolation)."""
    out.mkdir(parents=True, exist_ok=True)
    arguments = {"preset": str(preset), "delay": delay, "mode": mode, "duration": duration, "beam": beam,
                 "out": str(out), "domain_id": domain_id, "extra": list(extra), "timeout_s": timeout_s - 30.0}
    argv = [str(PYTHON), "-c", _RUN_GRAPH_CODE, json.dumps(arguments)]
    result = run_isolated(argv, timeout_s, env=env, listing=out / "shm_after.txt")
    return GraphRun(summary_from(result, out), result, out)


# --- references ---------------------------------------------------------------------------------------


def preset_parameters(preset: str, delay: float) -> AnyParameters:
    """The preset's parameters at ``delay``: a name in the installed config, or the path of a file."""
    path = Path(preset) if preset.endswith(".yaml") else CONFIG / f"{preset}.yaml"
    params = load_experiment(path)
    if isinstance(params, EquationParameters):
        return dataclasses.replace(params, delay=delay)
    return dataclasses.replace(params, delay_s=delay)


def reference(preset: str, delay: float, samples: int, beam: str = "single_mode",
              sample_period: float = SAMPLE_PERIOD) -> LoopTrajectory:
    loop = build_loop(preset_parameters(preset, delay), sample_period, beam)  # type: ignore[arg-type]
    return run_closed_loop(loop.msd, loop.delay_line, loop.beam, samples)


def envelope_residual(recorded: FloatArray, expected: FloatArray) -> float:
    """max_k |recorded_k - expected_k| / max_{j <= k} |expected_j| (NaN anywhere counts as infinite)."""
    assert recorded.shape == expected.shape, (recorded.shape, expected.shape)
    if not np.all(np.isfinite(recorded)):
        return float("inf")
    envelope = np.maximum.accumulate(np.abs(expected))
    scale = np.where(envelope > 0.0, envelope, 1.0)
    return float(np.max(np.abs(recorded - expected) / scale))


def single_mode_loop(params: EquationParameters) -> SingleModeLoop:
    return SingleModeLoop(params.zeta, params.kappa, params.mu_star, params.v)


def compare_with_reference(run: GraphRun, preset: str, delay: float, beam: str) -> dict[str, float]:
    table = run.table
    samples = int(run.summary["samples"])
    assert table["displacement"].size == samples + 1
    ref = reference(preset, delay, samples, beam)
    residuals = {
        "displacement": envelope_residual(table["displacement"], ref.displacement_m),
        "force": envelope_residual(table["force"], ref.force_n),
        # sample 0 has no actuator command (the beam starts at rest)
        "actuator_displacement": envelope_residual(table["actuator_displacement"][1:], ref.delayed_displacement_m[1:]),
    }
    identical = all(np.array_equal(table[c], r) for c, r in (("displacement", ref.displacement_m),
                                                                ("force", ref.force_n)))
    print(f"{preset} {beam} delay {delay}: {samples} samples, residuals {residuals}, bit-identical {identical}")
    return residuals


def log_peak_growth_rate(t: FloatArray, y: FloatArray) -> tuple[float, int]:
    """Slope of log|y| through the local maxima of |y| (one per half period); (rate, number of peaks)."""
    a = np.abs(y)
    peaks = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    slope, _ = np.polyfit(t[peaks], np.log(a[peaks]), 1)
    return float(slope), int(peaks.size)


# --- real time and safety ----------------------------------------------------------------------------

#: a failed real-time run whose MSD deadline loop stalled longer than this (ms) says nothing about the graph
STARVED_MS = 200.0


def skip_if_starved(run: GraphRun) -> None:
    """A failed run whose nodes all reported, while the MSD's own deadline loop was stalled for more than
    STARVED_MS (hundreds of samples), says nothing about the graph: this machine could not run it in real
    time. Skip, with the figures. Crashes (a node without a final status) and completed runs are judged."""
    summary = run.summary
    nodes = summary.get("nodes", {})
    if summary.get("ok") or set(nodes) != {"msd_node", "transfer_node", "beam_node"}:
        return
    stall = float(nodes["msd_node"].get("lateness_ms.max", "nan"))
    if stall > STARVED_MS:
        skip_under_load(f"msd_node deadline loop stalled {stall:.0f} ms; "
                        f"failures: {[(n, s['message']) for n, s in nodes.items() if s.get('level') != '0']}")


def guarded_reference(preset: str, delay: float, samples: int, **limits: float) -> tuple[SafeStopSettings,
                                                                                        LoopTrajectory]:
    """The reference loop under the transfer node's default safety (limits derived from the preset, the given
    ones overriding; safe position 0; ramp 2 / omega_ref): rtds_core's run_closed_loop(..., safety=...)."""
    params = preset_parameters(preset, delay)
    motion = reference_motion(params)
    derived = SafetyLimits.derived(motion, SAMPLE_PERIOD, **limits)  # type: ignore[arg-type]
    settings = SafeStopSettings(derived, 0.0, 2.0 / motion.angular_frequency)
    loop = build_loop(params, SAMPLE_PERIOD)  # type: ignore[arg-type]
    return settings, run_closed_loop(loop.msd, loop.delay_line, loop.beam, samples, safety=settings)


def reference_trip(preset: str, delay: float, samples: int, **limits: float) -> tuple[SafetyLimits, int, str]:
    """(limits, the sample of the trip, its kind) of ``guarded_reference``."""
    settings, guarded = guarded_reference(preset, delay, samples, **limits)
    if guarded.stop is None:
        raise AssertionError("the reference never trips")
    return settings.limits, guarded.stop.trip.sample, guarded.stop.trip.kind
