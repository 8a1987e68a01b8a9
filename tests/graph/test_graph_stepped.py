"""The node graph in stepped mode equals the reference loop of rtds_core, and shows the theory's dynamics.

Each run is the installed ``rtds_experiment --json`` (three node processes + the recorder) on the test's
ROS_DOMAIN_ID; its ``trajectory.csv`` is compared with an independent computation:

* ``rtds_core.closed_loop.run_closed_loop`` of ``build_loop(preset with that delay, h = 1e-3)`` (the same
  steppers in one process, no ROS): the graph must reproduce it sample for sample. The bound is 1e-9 of
  the running amplitude (max |reference| up to that sample), so that an early mismatch cannot hide under
  a later exponential growth; the runs are in fact bit-identical (the residuals are printed with -s).
* the linear theory (``rtds_core.response`` / ``rtds_core.stability``): steady amplitude at a stable delay,
  growth rate at unstable ones.

The runs go through the graph tests' harness (tests/graph/harness.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from harness import (
    CONFIG,
    PYTHON,
    SAMPLE_PERIOD,
    STEPPED_TIMEOUT_S,
    GraphRun,
    compare_with_reference,
    log_peak_growth_rate,
    preset_parameters,
    private_shm_available,
    run_experiment,
    run_isolated,
    single_mode_loop,
    summary_from,
)

from rtds_core.parameters import EquationParameters
from rtds_core.response import exact_steady_response, exact_steady_state
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

FloatArray = npt.NDArray[np.float64]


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
from rtds_bringup.graph_runner import run_graph
from rtds_bringup.run_config import RunConfig
a = json.loads(sys.argv[1])
name = "/dev/shm/fastrtps_port99999"  # a Fast DDS-looking file of another (live) process, made mid-run
holder = []
def make():
    holder.append(subprocess.Popen(["sh", "-c", f"exec 3>{name}; exec sleep 300"], stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
threading.Timer(1.0, make).start()
summary = run_graph(RunConfig(Path(a["preset"]), None, "stepped", 2.0, "single_mode", Path(a["out"]),
                              domain_id=a["domain_id"], timeout_s=90.0))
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
    summary = summary_from(result, tmp_path / "run")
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
