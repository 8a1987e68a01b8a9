"""rtds_bringup.outcome: every way a run can end gives ok or the cause, the next step, and samples done vs
planned, from the summary alone (the summaries below carry the statuses the nodes send in those cases)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from rtds_bringup.outcome import outcome_line, run_outcome

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

FINISHED = {"level": "0", "message": "finished"}
INSTABILITY = ("emergency stop at sample 4655: instability: the displacement envelope grew 3 windows in a row "
               "(x2.044 per window of 1164 samples) to 0.979293, above 0.730415")


def _summary(**changes: Any) -> dict[str, Any]:
    """A complete stepped run of 15000 samples; ``changes`` replace top-level keys."""
    summary: dict[str, Any] = {
        "samples": 15000, "ok": True, "samples_planned": 15000,
        "recording": {"expected_samples": 15000, "missing_commands": 0, "missing_actuator_commands": 0,
                      "missing_forces": 0, "complete": True},
        "exit_codes": {"msd_node": 0, "transfer_node": 0, "beam_node": 0},
        "nodes": {"msd_node": {**FINISHED, "samples": "15000", "samples_planned": "15000"},
                  "transfer_node": dict(FINISHED), "beam_node": dict(FINISHED)},
        "logs": {name: f"/tmp/run/{name}.log" for name in ("msd_node", "transfer_node", "beam_node")},
        "missing_statuses": [],
    }
    summary.update(changes)
    return summary


def test_a_complete_run_is_ok_with_every_planned_sample() -> None:
    outcome = run_outcome(_summary())
    assert outcome.ok and outcome.stop_reason is None and outcome.next_step is None
    assert (outcome.samples_done, outcome.samples_planned) == (15000, 15000)
    assert outcome_line("rtds_experiment", outcome) == "rtds_experiment: ok: 15000 of 15000 samples"


def test_an_instability_stop_names_the_sample_the_reason_and_no_safety() -> None:
    summary = _summary(ok=False, samples=5400, exit_codes={"msd_node": 1, "transfer_node": 1, "beam_node": 0})
    summary["nodes"]["transfer_node"] = {"level": "2", "message": INSTABILITY, "safety.stopped": "True",
                                         "safety.trip_sample": "4655"}
    summary["nodes"]["msd_node"] = {"level": "2", "samples": "5400", "samples_planned": "15000",
                                    "message": "stopped by the transfer node's emergency stop (its reason is on "
                                               "safety_status and /diagnostics)"}
    outcome = run_outcome(summary)
    assert not outcome.ok and (outcome.samples_done, outcome.samples_planned) == (4655, 15000)
    assert outcome.stop_reason == f"transfer_node's {INSTABILITY}"
    assert outcome.next_step is not None and "--no-safety" in outcome.next_step
    line = outcome_line("rtds_experiment", outcome)
    assert line.startswith("rtds_experiment: FAILED after 4655 of 15000 samples: transfer_node's emergency stop")
    assert line.endswith(outcome.next_step) and "\n" not in line


@pytest.mark.parametrize(("message", "hint"), [
    ("emergency stop at sample 812: watchdog: no message from msd_node (interface_command) for more than 0.01 s",
     "watchdog_timeout_s"),
    ("emergency stop at sample 90: displacement 0.0016 beyond the limit 0.0015", "safety.limit_factor"),
])
def test_other_emergency_stops_say_what_to_look_at(message: str, hint: str) -> None:
    summary = _summary(ok=False)
    summary["nodes"]["transfer_node"] = {"level": "2", "message": message, "safety.stopped": "True"}
    outcome = run_outcome(summary)
    assert outcome.stop_reason == f"transfer_node's {message}" and hint in (outcome.next_step or "")


def test_a_refused_parameter_quotes_the_nodes_own_line(tmp_path: Path) -> None:
    log = tmp_path / "msd_node.log"
    log.write_text("[INFO] starting\nmsd_node: error: parameter duration_s must be > 0, got 0\n")
    summary = _summary(ok=False, samples=0, refused_to_start=["msd_node"], logs={"msd_node": str(log)},
                       nodes={}, exit_codes={"msd_node": 2, "transfer_node": -2, "beam_node": -2})
    outcome = run_outcome(summary)
    assert outcome.stop_reason == "refused to start: msd_node: parameter duration_s must be > 0, got 0"
    assert not outcome.ok and outcome.samples_done == 0 and "parameter" in (outcome.next_step or "")


def test_a_lost_peer_says_where_to_look() -> None:
    summary = _summary(ok=False, samples=0, exit_codes={"msd_node": 1, "transfer_node": 1, "beam_node": 1})
    for name in ("msd_node", "transfer_node", "beam_node"):
        summary["nodes"][name] = {"level": "2", "message": "peers not matched within startup_timeout_s"}
    outcome = run_outcome(summary)
    assert outcome.stop_reason == "msd_node: peers not matched within startup_timeout_s"
    assert "ROS_DOMAIN_ID" in (outcome.next_step or "")


def test_a_node_without_its_final_status_is_named_with_its_exit_code() -> None:
    summary = _summary(ok=False, missing_statuses=["beam_node"],
                       exit_codes={"msd_node": 1, "transfer_node": 1, "beam_node": -9})
    del summary["nodes"]["beam_node"]
    outcome = run_outcome(summary)
    assert outcome.stop_reason is not None and outcome.stop_reason.startswith(
        "no final status from beam_node (beam_node exit -9")
    assert outcome.next_step == "its log: /tmp/run/beam_node.log"


FAULTHANDLER_LOG = """Fatal Python error: Segmentation fault

Thread 0x00007f (most recent call first):
  File "/opt/rtds/rtds_common/runtime.py", line 449 in run_node
"""
TRACEBACK_LOG = """[INFO] [analysis_node]: ready
Traceback (most recent call last):
  File "/opt/rtds/analysis_node", line 33, in <module>
    sys.exit(load_entry_point('rtds-analysis', 'console_scripts', 'analysis_node')())
  File "/opt/rtds/rtds_analysis/analysis_node.py", line 290, in analyse
    raise ValueError("zero-size array to reduction operation maximum which has no identity")
ValueError: zero-size array to reduction operation maximum which has no identity
"""


@pytest.mark.parametrize(("log", "said"), [
    (TRACEBACK_LOG, "ValueError: zero-size array to reduction operation maximum which has no identity"),
    (FAULTHANDLER_LOG, "Fatal Python error: Segmentation fault"),
    ("beam_node: error: the node was not freed after its shutdown\n", "the node was not freed after its shutdown"),
])
def test_a_node_that_died_without_its_final_status_is_quoted_from_its_log(tmp_path: Path, log: str,
                                                                         said: str) -> None:
    path = tmp_path / "beam_node.log"
    path.write_text(log)
    summary = _summary(ok=False, missing_statuses=["beam_node"], logs={"beam_node": str(path)},
                       exit_codes={"msd_node": 0, "transfer_node": 0, "beam_node": 1})
    del summary["nodes"]["beam_node"]
    outcome = run_outcome(summary)
    assert outcome.stop_reason == f"no final status from beam_node (beam_node exit 1: its log ends with {said})"
    assert outcome.next_step == f"its log: {path}"


def test_a_node_that_crashed_after_its_final_status_is_quoted_from_its_log(tmp_path: Path) -> None:
    path = tmp_path / "transfer_node.log"
    path.write_text(FAULTHANDLER_LOG)
    summary = _summary(ok=False, logs={"transfer_node": str(path)},
                       exit_codes={"msd_node": 0, "transfer_node": -11, "beam_node": 0})
    outcome = run_outcome(summary)
    assert outcome.stop_reason == "transfer_node exited with status -11 (Fatal Python error: Segmentation fault)"


def test_an_injected_kill_comes_before_the_consequences() -> None:
    summary = _summary(ok=False, missing_statuses=["msd_node"], injected_kill={"node": "msd_node", "after_s": 2.5},
                       samples=2700)
    summary["nodes"]["transfer_node"] = {
        "level": "2", "safety.stopped": "True", "safety.trip_sample": "2750",
        "message": "emergency stop at sample 2750: watchdog: no message from msd_node (interface_command)"}
    outcome = run_outcome(summary)
    assert outcome.stop_reason is not None and outcome.stop_reason.startswith(
        "msd_node killed 2.5 s into the loop (--inject-kill); transfer_node: emergency stop at sample 2750")
    assert outcome.samples_done == 2700


def test_an_incomplete_recording_counts_what_it_lacks() -> None:
    recording = {"expected_samples": 10000, "missing_commands": 381, "missing_actuator_commands": 0,
                 "missing_forces": 385, "complete": False}
    outcome = run_outcome(_summary(ok=False, recording=recording))
    assert outcome.stop_reason == ("recording incomplete: it lacks 381 commands, 385 forces of 10000 samples "
                                   "(the recorder could not keep up)")
    assert "--rt-priority" in (outcome.next_step or "")


def test_an_attach_that_found_no_graph_says_what_it_waited_for() -> None:
    summary = _summary(ok=False, samples=0, nodes={}, exit_codes={}, logs={}, samples_planned=None,
                       missing_statuses=["msd_node", "transfer_node", "beam_node"], attach_found_nothing_s=60.0,
                       domain_id=7, recording={"complete": False})
    outcome = run_outcome(summary)
    assert outcome.stop_reason == "no rtds loop node found within 60 s on ROS_DOMAIN_ID=7"
    assert outcome.samples_planned is None
    assert outcome_line("rtds_experiment", outcome).startswith("rtds_experiment: FAILED after 0 of ? samples: ")


def test_a_refused_lifecycle_transition_gives_the_nodes_reason() -> None:
    summary = _summary(ok=False, samples=0, lifecycle_refused={"transition": "activate", "nodes": ["transfer_node"]})
    summary["nodes"]["transfer_node"] = {"level": "2",
                                         "message": "activate refused: the emergency stop is latched"}
    outcome = run_outcome(summary)
    assert outcome.stop_reason == ("lifecycle activate refused by transfer_node (transfer_node: activate refused: "
                                   "the emergency stop is latched)")
    assert "safety_reset" in (outcome.next_step or "")


def test_a_failed_run_names_the_undeclared_observers() -> None:
    recording = {"expected_samples": 10000, "missing_commands": 381, "missing_actuator_commands": 0,
                 "missing_forces": 0, "complete": False}
    summary = _summary(ok=False, recording=recording)
    summary["nodes"]["transfer_node"]["extra_readers"] = "/actuator_command (2 observers for 1: /plotter, /x)"
    outcome = run_outcome(summary)
    assert outcome.stop_reason is not None and outcome.stop_reason.endswith(
        "(observers beyond the declared ones: transfer_node: /actuator_command (2 observers for 1: /plotter, /x))")
    assert run_outcome(_summary(nodes={**summary["nodes"]})).ok  # a complete run stays ok with them


def test_a_refused_clock_offset_is_the_cause_before_the_msds_failed_start() -> None:
    refusal = ("clock offset to msd_node uncertain by 0.224 ms after 100 exchanges, more than "
               "realtime.max_clock_uncertainty_fraction = 0.5 of the sample period (0.5 ms): synchronise the hosts' "
               "clocks or raise realtime.max_clock_uncertainty_fraction")
    summary = _summary(ok=False, samples=0, exit_codes={"msd_node": 1, "transfer_node": 1, "beam_node": 0})
    summary["nodes"] = {  # in the order the statuses arrived: the MSD's first
        "msd_node": {"level": "2", "samples_planned": "15000",
                     "message": "a peer ended the run before its start (its reason is on /diagnostics)"},
        "transfer_node": {"level": "2", "message": refusal}, "beam_node": dict(FINISHED)}
    outcome = run_outcome(summary)
    assert outcome.stop_reason == f"transfer_node: {refusal}"
    assert outcome.next_step is not None and "realtime.max_clock_uncertainty_fraction:=" in outcome.next_step
    assert outcome.samples_done == 0
