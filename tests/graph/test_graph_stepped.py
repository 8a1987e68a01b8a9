"""The node graph in stepped mode equals the reference loop of rtds_core, and shows the theory's dynamics.

Each run is the installed ``rtds_experiment --json`` (three node processes + the recorder) on the test's
ROS_DOMAIN_ID; its ``trajectory.csv`` is compared with an independent computation:

* ``rtds_core.closed_loop.run_closed_loop`` of ``build_loop(preset with that delay, h = 1e-3)`` (the same
  steppers in one process, no ROS): the graph must reproduce it sample for sample. The bound is 1e-9 of
  the running amplitude (max |reference| up to that sample), so that an early mismatch cannot hide under
  a later exponential growth; the runs are in fact bit-identical (the residuals are printed with -s).
* the linear theory (``rtds_core.response`` / ``rtds_core.stability``): steady amplitude at a stable delay,
  growth rate at unstable ones.

Helpers shared by the other graph tests (``run_experiment``, ``run_graph_subprocess``, ``GraphRuns``) are
defined here; they run every graph in its own session with a hard SIGKILL timeout, check that no process
of it survives, and, where possible (root + util-linux ``unshare``), give it a private, empty /dev/shm
(tmpfs in a private mount namespace). The private /dev/shm isolates the run from other Fast DDS users of
this machine: ``run_graph`` deletes every Fast DDS file that *appeared* in /dev/shm during its run, also
those of unrelated live processes, and concurrent runs elsewhere would delete ours the same way (a node
whose SHM port file vanished never receives another sample). Inside the private tmpfs the check "the
runner left no Fast DDS file behind" is exact.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from rtds_core.characteristic import SingleModeLoop
from rtds_core.closed_loop import LoopTrajectory, build_loop, run_closed_loop
from rtds_core.parameters import EquationParameters, ExperimentParameters, load_parameters
from rtds_core.response import exact_steady_response, exact_steady_state
from rtds_core.stability import rightmost_roots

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


def _summary_from(result: ProcessResult, out: Path) -> dict[str, Any]:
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
    return GraphRun(_summary_from(result, out), result, out)


_RUN_GRAPH_CODE = """
import json, sys
from pathlib import Path
from rtds_bringup.experiment import run_graph
a = json.loads(sys.argv[1])
summary = run_graph(Path(a["preset"]), a["delay"], a["mode"], a["duration"], a["beam"], Path(a["out"]),
                    domain_id=a["domain_id"], extra=a["extra"], timeout_s=a["timeout_s"])
print(json.dumps(summary))
"""


def run_graph_subprocess(out: Path, domain_id: int, preset: Path, delay: float | None, duration: float,
                         extra: Sequence[str] = (), mode: str = "stepped", beam: str = "single_mode",
                         env: dict[str, str] | None = None, timeout_s: float = STEPPED_TIMEOUT_S) -> GraphRun:
    """``rtds_bringup.experiment.run_graph(..., extra=[...])`` in a child process (same isolation)."""
    out.mkdir(parents=True, exist_ok=True)
    arguments = {"preset": str(preset), "delay": delay, "mode": mode, "duration": duration, "beam": beam,
                 "out": str(out), "domain_id": domain_id, "extra": list(extra), "timeout_s": timeout_s - 30.0}
    argv = [str(PYTHON), "-c", _RUN_GRAPH_CODE, json.dumps(arguments)]
    result = run_isolated(argv, timeout_s, env=env, listing=out / "shm_after.txt")
    return GraphRun(_summary_from(result, out), result, out)


class GraphRuns:
    """Runs shared by the tests of a module: each configuration is run once, by the first test needing it."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._runs: dict[tuple[str, float, float, str, bool], GraphRun] = {}

    def get(self, domain_id: int, preset: str, delay: float, duration: float, beam: str = "single_mode",
            safety: bool = True, ros_params: tuple[str, ...] = ()) -> GraphRun:
        key = (preset, delay, duration, beam, safety, ros_params)
        if key not in self._runs:
            out = self.root / (f"{preset}-{beam}-{delay!r}-{duration!r}{'' if safety else '-no-safety'}"
                               + "".join(f"-{p.replace(':=', '=')}" for p in ros_params))
            self._runs[key] = run_experiment(out, domain_id, preset, delay, duration, beam=beam, safety=safety,
                                             ros_params=ros_params)
        run = self._runs[key]
        run.check_completed()
        return run


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory: pytest.TempPathFactory) -> GraphRuns:
    return GraphRuns(tmp_path_factory.mktemp("stepped"))


# --- references ---------------------------------------------------------------------------------------


def preset_parameters(preset: str, delay: float) -> ExperimentParameters | EquationParameters:
    params = load_parameters(CONFIG / f"{preset}.yaml")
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


# --- equality with the reference loop ---------------------------------------------------------------


SECTION5_DURATIONS = {0.2: 40.0, 0.2005: 20.0, 0.9: 20.0, 1.2: 40.0}  # 0.2 and 1.2 also feed the theory tests
#: the delays at which section 5 grows (the theory tests below assert it): those runs study the instability
#: itself and run with --no-safety (the instability guard would stop them; tests/graph/test_safety_stop.py)
SECTION5_GROWING = (0.9, 1.2)


@pytest.mark.parametrize("delay", [0.2, 0.9, 1.2, 0.2005])
def test_stepped_graph_equals_reference_single_mode(graph_runs: GraphRuns, ros_domain_id: int, delay: float) -> None:
    """paper_section5 (equation units, h = 1e-3; 0.2005 = 200.5 samples, interpolated), >= 20000 samples."""
    run = graph_runs.get(ros_domain_id, "paper_section5", delay, SECTION5_DURATIONS[delay],
                         safety=delay not in SECTION5_GROWING)
    assert run.summary["samples"] >= 20000
    residuals = compare_with_reference(run, "paper_section5", delay, "single_mode")
    assert max(residuals.values()) <= 1e-9, residuals


@pytest.mark.parametrize("delay", [0.017, 0.0125])
def test_stepped_graph_equals_reference_experiment(graph_runs: GraphRuns, ros_domain_id: int, delay: float) -> None:
    """paper_experiment (SI; 0.0125 s = 12.5 samples, interpolated), 20 s = 20000 samples."""
    run = graph_runs.get(ros_domain_id, "paper_experiment", delay, 20.0)
    assert run.summary["samples"] == 20000
    residuals = compare_with_reference(run, "paper_experiment", delay, "single_mode")
    assert max(residuals.values()) <= 1e-9, residuals


@pytest.mark.parametrize(("preset", "delay"), [("paper_section5", 0.2005), ("paper_section5", 1.2),
                                               ("paper_experiment", 0.017), ("paper_experiment", 0.0125)])
def test_stepped_graph_equals_reference_fe_beam(graph_runs: GraphRuns, ros_domain_id: int, preset: str,
                                                delay: float) -> None:
    """``--beam fe`` (10 Hermite-cubic elements, undamped: these loops grow fast, hence the envelope bound)."""
    run = graph_runs.get(ros_domain_id, preset, delay, 20.0, beam="fe", safety=False)  # growing: --no-safety
    assert run.summary["samples"] == 20000
    assert run.summary["nodes"]["beam_node"]["beam_model"] == "fe"
    residuals = compare_with_reference(run, preset, delay, "fe")
    assert max(residuals.values()) <= 1e-9, residuals


@pytest.mark.parametrize("compiled", [True, False])
def test_stepped_graph_equals_reference_at_a_one_sample_delay(graph_runs: GraphRuns, ros_domain_id: int,
                                                              compiled: bool) -> None:
    """paper_section5 at tau = h = 1e-3: the lookahead is one sample, so every message is one point, and the
    steady state goes through the compiled hops of msd_node and beam_node (rtds_common.compiled_hop), or, with
    ``stepped.compiled_hop:=false``, through their Python path: both equal the reference."""
    run = graph_runs.get(ros_domain_id, "paper_section5", 0.001, 20.0,
                         ros_params=() if compiled else ("stepped.compiled_hop:=false",))
    samples = run.summary["samples"]
    assert samples == 20000
    msd, beam = run.summary["nodes"]["msd_node"], run.summary["nodes"]["beam_node"]
    transfer = run.summary["nodes"]["transfer_node"]
    # every force msd_node integrated and every command beam_node applied (one more: the lookahead's); in
    # transfer_node every command but command 0, the last sample of each instability-guard window (one
    # reference period, 1257 samples here: rtds_core.safety's EnvelopeGuard.add takes those) and the start probes
    # that arrive once its loop runs (a few)
    assert (int(msd["compiled_hops"]), int(beam["compiled_hops"])) == ((samples, int(beam["applied"])) if compiled
                                                                       else (0, 0)), (msd, beam)
    if compiled:
        assert samples - samples // 1257 - 1 - 5 <= int(transfer["compiled_hops"]) < samples, transfer
    else:
        assert int(transfer["compiled_hops"]) == 0, transfer
    # F_0 (the MSD's initial force) .. F_N each checked once, as the MSD's commands 0..N carry them (stepped: the
    # transfer node does not read interface_force itself unless safety.independent_force_check)
    assert int(transfer["safety.forces_checked"]) == samples + 1, transfer
    assert int(transfer["safety.load_cell_forces_checked"]) == 0, transfer
    residuals = compare_with_reference(run, "paper_section5", 0.001, "single_mode")
    assert max(residuals.values()) <= 1e-9, residuals


def test_runner_json_reports_samples_mode_delay_and_csv(graph_runs: GraphRuns, ros_domain_id: int) -> None:
    run = graph_runs.get(ros_domain_id, "paper_section5", 0.9, SECTION5_DURATIONS[0.9], safety=False)
    summary = run.summary
    assert summary["samples"] == 20000
    assert summary["mode"] == "stepped"
    assert summary["delay"] == 0.9
    assert summary["measured_loop_delay"] == 0.9  # stepped: every sample is executed exactly tau late
    csv = Path(summary["csv"])
    assert csv.is_file() and csv.parent == run.out
    assert run.table["sample"][-1] == 20000
    np.testing.assert_allclose(run.table["time_s"], np.arange(20001) * SAMPLE_PERIOD, rtol=0, atol=1e-12)
    for name in ("msd_node", "transfer_node", "beam_node"):
        assert summary["nodes"][name]["message"] == "finished"


_FOREIGN_SHM_CODE = """
import json, os, subprocess, sys, threading
from pathlib import Path
from rtds_bringup.experiment import run_graph
a = json.loads(sys.argv[1])
name = "/dev/shm/fastrtps_port99999"  # a Fast DDS-looking file of another (live) process, made mid-run
holder = []
def make():
    holder.append(subprocess.Popen(["sh", "-c", f"exec 3>{name}; exec sleep 300"], stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
threading.Timer(1.0, make).start()
summary = run_graph(Path(a["preset"]), None, "stepped", 2.0, "single_mode", Path(a["out"]),
                    domain_id=a["domain_id"], timeout_s=90.0)
alive = bool(holder) and holder[0].poll() is None
summary["foreign"] = {"holder_alive": alive, "exists": os.path.exists(name)}
for p in holder:
    p.kill()
print(json.dumps(summary))
"""


def test_runner_removes_only_its_own_shm_files(tmp_path: Path, ros_domain_id: int) -> None:
    """run_graph's /dev/shm clean-up must not delete Fast DDS files of other live processes. Run in a private
    /dev/shm (nothing else on the machine is touched): another process creates and holds a
    ``fastrtps_port*`` file one second into the run; it must still exist after the run."""
    if not private_shm_available():
        pytest.skip("needs a private /dev/shm (root and util-linux unshare) not to touch other processes' files")
    arguments = {"preset": str(CONFIG / "paper_section5.yaml"), "out": str(tmp_path / "run"),
                 "domain_id": ros_domain_id}
    result = run_isolated([str(PYTHON), "-c", _FOREIGN_SHM_CODE, json.dumps(arguments)], STEPPED_TIMEOUT_S,
                          listing=tmp_path / "shm_after.txt")
    summary = _summary_from(result, tmp_path / "run")
    assert summary["ok"] is True, summary
    assert summary["foreign"]["holder_alive"], "the holder process died: the check is void"
    assert summary["foreign"]["exists"], "run_graph deleted /dev/shm/fastrtps_port99999, held open by another process"


# --- the theory -------------------------------------------------------------------------------------------


def fit_sinusoid(t: FloatArray, x: FloatArray, omega: float) -> tuple[float, float]:
    """Least-squares x ~ a sin(omega t) + b cos(omega t) + c; returns (amplitude, rms residual)."""
    basis = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    coefficients, *_ = np.linalg.lstsq(basis, x, rcond=None)
    residual = x - basis @ coefficients
    return float(np.hypot(coefficients[0], coefficients[1])), float(np.sqrt(np.mean(residual**2)))


def test_section5_delay_0p2_amplitude_matches_exact_linear_response(graph_runs: GraphRuns,
                                                                    ros_domain_id: int) -> None:
    """Stable at tau = 0.2 (rightmost root ~ -0.43 + 4.81i): after 30 time units the transient is below
    e^-13 of its start, so the last 10 units (~8 forcing periods) are the periodic response, whose
    amplitude must be |alpha* / h(i omega)| (rtds_core.response) within 1%."""
    params = preset_parameters("paper_section5", 0.2)
    assert isinstance(params, EquationParameters)
    loop = single_mode_loop(params)
    rightmost = rightmost_roots(loop, 0.2).roots[0].real
    assert -0.5 < rightmost < -0.4
    run = graph_runs.get(ros_domain_id, "paper_section5", 0.2, SECTION5_DURATIONS[0.2])
    t, x = run.table["time_s"], run.table["displacement"]
    window = t >= 30.0
    assert np.exp(rightmost * 30.0) < 1e-5
    amplitude, rms = fit_sinusoid(t[window], x[window], params.omega)
    exact = float(exact_steady_response(loop, params.alpha_star, params.omega, 0.2).amplitude)
    error = abs(amplitude - exact) / exact
    print(f"tau 0.2: fitted amplitude {amplitude:.9g}, exact {exact:.9g}, relative error {error:.2e}, "
          f"fit rms {rms:.2e}")
    assert rms < 1e-3 * exact  # the window really is a sinusoid at the forcing frequency
    assert error < 0.01


def log_peak_growth_rate(t: FloatArray, y: FloatArray) -> tuple[float, int]:
    """Slope of log|y| through the local maxima of |y| (one per half period); (rate, number of peaks)."""
    a = np.abs(y)
    peaks = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    slope, _ = np.polyfit(t[peaks], np.log(a[peaks]), 1)
    return float(slope), int(peaks.size)


@pytest.mark.parametrize(("delay", "window"), [(0.9, (10.0, 20.0)), (1.2, (25.0, 40.0))])
def test_section5_delays_0p9_1p2_grow_at_rightmost_root_rate(graph_runs: GraphRuns, ros_domain_id: int,
                                                              delay: float, window: tuple[float, float]) -> None:
    """Unstable at 0.9 and 1.2. The recorded displacement minus the exact periodic part
    (``exact_steady_state``) is the free response, dominated by the rightmost root once the others have
    decayed: the windows start when the next root's share is < e^-8 (0.9) / e^-6 (1.2) of its start.
    The slope of log-peaks must equal Re s_1 (``rightmost_roots``) within 2%."""
    params = preset_parameters("paper_section5", delay)
    assert isinstance(params, EquationParameters)
    loop = single_mode_loop(params)
    roots = rightmost_roots(loop, delay, count=2).roots
    rate = float(roots[0].real)
    assert rate > 0.0
    assert (rate - roots[1].real) * window[0] >= 5.9
    run = graph_runs.get(ros_domain_id, "paper_section5", delay, SECTION5_DURATIONS[delay], safety=False)
    t, x = run.table["time_s"], run.table["displacement"]
    periodic, _, _ = exact_steady_state(loop, params.alpha_star, params.omega, delay, t)
    inside = (t >= window[0]) & (t <= window[1])
    measured, peaks = log_peak_growth_rate(t[inside], (x - periodic)[inside])
    error = abs(measured - rate) / rate
    print(f"tau {delay}: log-peak growth rate {measured:.6f} from {peaks} peaks, rightmost root {rate:.6f}, "
          f"relative error {error:.2e}")
    assert peaks >= 10
    assert error < 0.02
