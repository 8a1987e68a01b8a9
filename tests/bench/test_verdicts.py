"""The MISS rule of the benchmark verdicts (bench/verdicts.py) and its use in bench_graph's real-time rows: a figure
from a run that did not finish cleanly is never a PASS, and the summary row names why."""

from __future__ import annotations

from typing import Any

import pytest

pytestmark = pytest.mark.unit

import bench_graph  # noqa: E402  (bench/, on the path: tests/bench/conftest.py)
import verdicts  # noqa: E402  (bench/, on the path: tests/bench/conftest.py)

WATCHDOG_STOP = ("emergency stop at sample 1897: watchdog: no message from beam_node (interface_force) for more "
                 "than 0.01 s")


def test_complete_run_has_no_reason() -> None:
    assert verdicts.incomplete_reason({"ok": True, "exit_codes": {"msd_node": 0}}) is None


@pytest.mark.parametrize("run, named", [
    ({"ok": False, "stop_reason": WATCHDOG_STOP}, "watchdog"),
    ({"ok": False, "exit_codes": {"transfer_node": 1, "msd_node": 0}}, "transfer_node exit 1"),
    ({"ok": False, "recording": {"complete": False, "missing_forces": 3}}, "missing_forces 3"),
    ({"ok": False, "missing_statuses": ["beam_node"]}, "beam_node"),
    ({"ok": False}, "did not finish cleanly"),
    ({}, "did not finish cleanly"),  # no word that it finished is not a complete run
    ({"ok": True, "error": "ring timed out"}, "ring timed out"),
])
def test_incomplete_run_is_named(run: dict[str, Any], named: str) -> None:
    reason = verdicts.incomplete_reason(run)
    assert reason is not None and named in reason


def test_pass_needs_goal_and_every_run_complete() -> None:
    complete, stopped = {"ok": True}, {"ok": False, "stop_reason": WATCHDOG_STOP}
    assert verdicts.status(True, [complete, complete]) == verdicts.PASS
    assert verdicts.status(True, [complete, stopped]) == verdicts.MISS
    assert verdicts.status(False, [complete]) == verdicts.MISS
    assert verdicts.status(float("nan") >= 0.999, [complete]) == verdicts.MISS


def test_reasons_are_counted_in_the_summary() -> None:
    stopped = {"ok": False, "stop_reason": WATCHDOG_STOP}
    text = verdicts.with_reasons("99.9 %", [{"ok": True}, stopped, stopped])
    assert text.startswith("99.9 %; MISS: 2 of 3 runs")
    assert WATCHDOG_STOP in text and "(x2)" in text
    assert verdicts.with_reasons("99.9 %", [{"ok": True}]) == "99.9 %"


def test_completion_by_watchdog_in_the_order_tried() -> None:
    runs = [{"ok": False, "watchdog_s": 0.01}, {"ok": False, "watchdog_s": 0.01}, {"ok": True, "watchdog_s": 0.25}]
    assert verdicts.completion_by_watchdog(runs) == "watchdog 10 ms: 0 of 2 complete, 250 ms: 1 of 1 complete"
    assert "the nodes' default: 1 of 1" in verdicts.completion_by_watchdog([{"ok": True}])


def _node_figures(on_time: float) -> dict[str, Any]:
    return {"msd_node": {"on_time_fraction": on_time}, "transfer_node": {"on_time_fraction": on_time},
            "beam_node": {"execution_lag_s.p50": 1e-4, "execution_lag_s.p99": 4e-4}}


def _realtime(runner_runs: list[dict[str, Any]], on_time: float) -> dict[str, Any]:
    last = runner_runs[-1]
    setup = {**_node_figures(on_time), "ok": last["ok"], "error": last.get("error"), "runs": runner_runs}
    complete = {**_node_figures(on_time), "ok": True, "runs": [{"ok": True, "watchdog_s": 0.01}]}
    return {"realtime": {"duration_s": 60.0, "default_watchdog_s": 0.01, "long_watchdog_s": 0.25,
                         "runner": setup, "runner_normal": complete, "nodes": complete, "floor": {}}}


def _rows(result: dict[str, Any]) -> dict[str, tuple[str, str, str, str, str]]:
    rows, _ = bench_graph.render(result)
    return {row[0]: row for row in rows}


def test_realtime_row_is_miss_when_a_run_was_stopped_early() -> None:
    # the figures meet the goal, but the runs at the default watchdog were stopped: never a PASS
    runs = [{"ok": False, "error": WATCHDOG_STOP, "watchdog_s": 0.01},
            {"ok": False, "error": WATCHDOG_STOP, "watchdog_s": 0.01}, {"ok": True, "watchdog_s": 0.25}]
    rows = _rows(_realtime(runs, on_time=1.0))
    assert rows["6d"][4] == "MISS" and rows["6f"][4] == "MISS"
    assert "runner watchdog 10 ms: 0 of 2 complete, 250 ms: 1 of 1 complete" in rows["6d"][2]
    assert WATCHDOG_STOP in rows["6d"][2] and WATCHDOG_STOP in rows["6e"][2]


def test_realtime_row_passes_with_every_run_complete() -> None:
    rows = _rows(_realtime([{"ok": True, "watchdog_s": 0.01}], on_time=1.0))
    assert rows["6d"][4] == "PASS" and rows["6f"][4] == "PASS"
    assert "MISS" not in rows["6d"][2]


def _observer_run(ok: bool, on_time: float = 1.0) -> dict[str, Any]:
    run: dict[str, Any] = {**_node_figures(on_time), "ok": ok, "lost": 0}
    if not ok:
        run.update(error=WATCHDOG_STOP, stop_reason=WATCHDOG_STOP)
    return run


def test_observer_goal_row_needs_every_goal_run_complete() -> None:
    setups = {key: [_observer_run(True)] * 2 for key in bench_graph.OBSERVER_SETUPS}
    observers = {"duration_s": 10.0, "rounds": 2, "watchdog_s": 0.25, "setups": setups}
    assert _rows({"observers": observers})["6o"][4] == "PASS"
    setups["full"] = [_observer_run(True), _observer_run(False)]  # not a goal set-up: the for-scale row names it
    rows = _rows({"observers": observers})
    assert rows["6o"][4] == "PASS" and rows["6q"][4] == "-" and "watchdog" in rows["6q"][2]
    setups["monitor"] = [_observer_run(True), _observer_run(False)]
    row = _rows({"observers": observers})["6o"]
    assert row[4] == "MISS" and "monitor: " in row[2] and "1 of 6 runs" in row[2]


def _ratio(graph_ok: list[bool]) -> dict[str, Any]:
    rings = [{"mean_round_trip_us": 400.0, "rtt_us": {"p50": 380.0}} for _ in graph_ok]
    graphs = [{"ok": ok, "exit_codes": {"msd_node": 0 if ok else 1}} for ok in graph_ok]
    return {"ratio": {"ring_mean_round_trip_us": [400.0] * len(graph_ok), "ring_rtt_p50_us": [380.0] * len(graph_ok),
                      "round_trips": 2000, "samples": 2000, "ring_runs": rings, "graph_runs": {"sensors_off": graphs},
                      "graph_sensors_off_period_us": [440.0] * len(graph_ok), "graph_sensors_off_ok": graph_ok}}


def test_ratio_row_counts_only_complete_graph_runs() -> None:
    assert _rows(_ratio([True, True]))["6"][4] == "PASS"
    row = _rows(_ratio([True, False]))["6"]
    assert row[4] == "MISS" and "msd_node exit 1" in row[2]


def test_throughput_row_needs_every_goal_run() -> None:
    def result(value: float) -> dict[str, Any]:
        cells = {str(d): [30000.0, value] for d in bench_graph.DELAYS}
        return {"throughput": {"samples_per_s": {"nodes_sensors_off": cells, "nodes_sensors_on": cells,
                                                 "runner": cells},
                               "samples": {str(d): 1000 for d in bench_graph.DELAYS},
                               "failures": [] if value == value else ["nodes_sensors_off d=100 repeat 1: timed out"]}}

    assert _rows(result(30000.0))["6b"][4] == "PASS"
    row = _rows(result(float("nan")))["6b"]
    assert row[4] == "MISS" and "timed out" in row[2]
