"""Managed (lifecycle) loop nodes driven by ``rtds_experiment --managed``: armed and disarmed without restarts.

Each test is one installed ``rtds_experiment --managed`` (the nodes start with ``autostart:=false`` and wait for
lifecycle_msgs transitions; rtds_bringup.lifecycle drives configure, activate, deactivate and shutdown) on the
test's domain. What is checked:

* two runs in the same three processes (the same PIDs), each re-activated from rest: both equal the rtds_core
  reference loop sample for sample, as a run of freshly started processes does;
* a latched emergency stop refuses the next activate until safety_reset is accepted; after the reset the next
  run (same parameters, stepped) trips again at the very sample rtds_core picks: a new run from rest;
* a deactivate of the transfer node during a real-time run ramps the actuator to the safe position (frame
  ``rtds/disarm``), ends the run without a latch, and the next activate starts a new run;
* a beam node stopped (deactivated) and started again mid-run: the loop does not resume by itself (the
  transfer node's emergency stop is latched, the restarted beam gets no command), the next run needs a reset;
* a bad parameter refuses configure with a reason naming it; the process stays up and shuts down cleanly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import (
    CONFIG,
    EXPERIMENT,
    GraphRun,
    compare_with_reference,
    envelope_residual,
    reference,
    reference_trip,
    run_isolated,
    summary_from,
)

from rtds_analysis.bag import recorded_samples

NODES = ("msd_node", "transfer_node", "beam_node")
H_NS = 1_000_000


def _managed(tmp_path: Path, domain: int, preset: str, *options: str, timeout_s: float = 240.0) -> GraphRun:
    out = tmp_path / "run"
    argv = [str(EXPERIMENT), "--preset", preset, "--domain-id", str(domain), "--out", str(out), "--json", "--managed",
            "--timeout", "120", *options]
    result = run_isolated(argv, timeout_s, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers, result.leftovers
    if result.shm_left is not None:
        assert not result.shm_left, result.shm_left
    return GraphRun(summary_from(result, out), result, out)


def _runs(run: GraphRun) -> list[dict[str, Any]]:
    runs: list[dict[str, Any]] = run.summary["runs"]
    for summary in runs:  # the same processes served every run, and each ended with exit status 0 at shutdown
        assert summary["pids"] == run.summary["pids"]
        assert summary["exit_codes"] == {name: 0 for name in NODES}, (summary["exit_codes"], run.describe())
    # every node finalized by its shutdown transition, as rtds_experiment saw it (an answer lost at the node's
    # exit made it wait CALL_TIMEOUT_S and report the shutdown refused)
    shutdowns = [entry for entry in runs[-1]["lifecycle"] if entry[1] == "shutdown"]
    assert shutdowns == [[name, "shutdown", True] for name in NODES], shutdowns
    return runs


def test_two_runs_in_the_same_processes_each_equal_the_reference(tmp_path: Path, ros_domain_id: int) -> None:
    run = _managed(tmp_path, ros_domain_id, "paper_section5", "--delay", "0.2", "--duration", "10", "--runs", "2")
    assert run.process.returncode == 0 and run.summary["ok"] is True, run.describe()
    first, second = _runs(run)
    for summary in (first, second):
        assert summary["samples"] == 10_000 and summary["lifecycle_states"] == {n: "active" for n in NODES}
        residuals = compare_with_reference(GraphRun(summary, run.process, run.out), "paper_section5", 0.2,
                                           "single_mode")
        assert max(residuals.values()) <= 1e-9, residuals
        assert {summary["nodes"][n]["run"] for n in NODES} == {str(summary["run"])}
    # configure once, then per run: activate (downstream first), deactivate; shutdown at the end; all accepted
    log = [tuple(entry) for entry in second["lifecycle"]]
    downstream_first = ["beam_node", "transfer_node", "msd_node"]
    expected = [(n, "configure", True) for n in downstream_first]
    for _ in range(2):
        expected += [(n, "activate", True) for n in downstream_first] + [(n, "deactivate", True) for n in NODES]
    expected += [(n, "shutdown", True) for n in NODES]
    assert log == expected


def test_a_latched_stop_refuses_the_next_run_until_a_reset(tmp_path: Path, ros_domain_id: int) -> None:
    limits, trip, kind = reference_trip("paper_experiment", 0.017, 2_000, displacement=0.0015)
    assert kind == "displacement"
    limit = ["--ros-param", "safety.displacement_limit:=0.0015"]
    common = ("--delay", "0.017", "--duration", "2", "--runs", "2", *limit)
    refused = _managed(tmp_path / "no_reset", ros_domain_id, "paper_experiment", *common)
    assert refused.process.returncode == 1
    first, second = _runs(refused)
    assert first["nodes"]["transfer_node"]["message"].startswith(f"emergency stop at sample {trip}: "), first["nodes"]
    assert second["lifecycle_refused"] == {"transition": "activate", "nodes": ["transfer_node"]}
    message = second["nodes"]["transfer_node"]["message"]
    assert message.startswith("activate refused: the emergency stop is latched (emergency stop at sample "), message
    assert message.endswith("call safety_reset first"), message
    assert second["samples"] == 0

    reset = _managed(tmp_path / "reset", ros_domain_id, "paper_experiment", *common, "--reset-between-runs")
    first, second = _runs(reset)
    accepted, answer = second["safety_reset"]
    assert accepted is True and answer.startswith(f"reset accepted (was: emergency stop at sample {trip}: "), answer
    for summary in (first, second):  # each run from rest: the same trip at the same sample, the reference before
        transfer = summary["nodes"]["transfer_node"]
        assert transfer["level"] == "2" and transfer["message"].startswith(f"emergency stop at sample {trip}: ")
        commands = recorded_samples(summary["bag"], H_NS)["/interface_command"]
        np.testing.assert_array_equal(commands.index, np.arange(commands.index[-1] + 1))
        ref = reference("paper_experiment", 0.017, commands.index[-1])
        assert envelope_residual(np.asarray(commands.value), ref.displacement_m) <= 1e-9
        assert float(transfer["safety.displacement_limit"]) == limits.displacement


def _actuator_ends_at_rest(summary: dict[str, Any], frame: str) -> int:
    """The actuator stream: forwarded samples, then the ramp (``frame``) right after them, at rest at 0 at the
    end, nothing lost; returns how many samples were forwarded before the ramp."""
    actuator = recorded_samples(summary["bag"], H_NS)["/actuator_command"]
    assert actuator.contiguous()
    first = actuator.frame.index(frame)
    assert set(actuator.frame[:first]) == {""} and set(actuator.frame[first:]) == {frame}
    assert actuator.value[-1] == 0.0
    return first


def test_deactivating_the_transfer_node_ramps_the_actuator_to_rest_and_the_next_run_starts(
        tmp_path: Path, ros_domain_id: int) -> None:
    run = _managed(tmp_path, ros_domain_id, "paper_experiment", "--mode", "realtime", "--duration", "4", "--runs",
                   "2", "--deactivate", "transfer_node:1.0", "--ros-param",
                   f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}")
    for summary in _runs(run):
        assert summary["deactivated"]["accepted"] is True, summary.get("deactivated")
        transfer, msd, beam = (summary["nodes"][n] for n in ("transfer_node", "msd_node", "beam_node"))
        assert (transfer["level"], transfer["message"]) == ("1", "deactivated"), transfer
        assert transfer["safety.stopped"] == "True" and transfer["safety.trips"] == "0"  # not an emergency stop
        assert msd["level"] == "1" and msd["message"].startswith("deactivated: stopped by the transfer"), msd
        assert beam["level"] == "0" and beam["safe_stop_seen"] == "True", beam
        forwarded = _actuator_ends_at_rest(summary, "rtds/disarm")
        assert 500 <= forwarded <= 3000  # 1 s into a 4 s run (the host may stall)
        samples = recorded_samples(summary["bag"], H_NS)
        assert samples["/interface_command"].contiguous() and samples["/interface_force"].contiguous()
        assert summary["samples"] < 4000  # the MSD stopped at the first disarm force


def test_a_stopped_and_restarted_beam_does_not_resume_the_loop(tmp_path: Path, ros_domain_id: int) -> None:
    run = _managed(tmp_path, ros_domain_id, "paper_experiment", "--mode", "realtime", "--duration", "6",
                   "--deactivate", "beam_node:1.5", "--restart-after", "1.0", "--runs", "2", "--ros-param",
                   f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}", "--ros-param", "startup_timeout_s:=8.0")
    first, second = _runs(run)
    assert first["deactivated"]["accepted"] is True and first["restarted"]["accepted"] is True, first
    transfer = first["nodes"]["transfer_node"]
    assert transfer["level"] == "2" and "watchdog: no message from beam_node (interface_force)" in \
        transfer["message"], transfer
    assert first["nodes"]["msd_node"]["level"] == "2", first["nodes"]["msd_node"]
    beam_statuses = [entry for entry in first["statuses_seen"] if entry[0] == "beam_node"]
    # its stopped run, then its restarted run: no probe or command ever came (nothing resumed)
    assert beam_statuses[0][1:] == ["1", "deactivated"], beam_statuses
    assert beam_statuses[-1][1:] == ["2", "no input within startup_timeout_s (the loop never started)"], beam_statuses
    assert first["nodes"]["beam_node"]["applied"] == "0", first["nodes"]["beam_node"]
    _actuator_ends_at_rest(first, "rtds/safe_stop")
    # the next run needs the reset that was not given
    assert second["lifecycle_refused"] == {"transition": "activate", "nodes": ["transfer_node"]}


def test_a_bad_parameter_refuses_configure_and_the_process_stays_up(tmp_path: Path, ros_domain_id: int) -> None:
    run = _managed(tmp_path, ros_domain_id, str(CONFIG / "paper_experiment.yaml"), "--duration", "1",
                   "--ros-param", "safety.limit_factor:=-3.0")
    assert run.process.returncode == 1
    summary = run.summary
    # only the transfer node has the safety parameters: the others configured
    assert summary["lifecycle_refused"] == {"transition": "configure", "nodes": ["transfer_node"]}
    assert summary["lifecycle_states"] == {"msd_node": "inactive", "transfer_node": "unconfigured",
                                           "beam_node": "inactive"}
    message = summary["nodes"]["transfer_node"]["message"]
    assert message.startswith("configure refused: parameter safety.limit_factor"), message
    assert summary["exit_codes"] == {name: 0 for name in NODES}  # refused, stayed up, shut down on request
