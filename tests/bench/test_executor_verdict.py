"""bench_graph's executors verdict (row 6p): the lean loop's private wait set stays only if every public executor
that can replace it, i.e. that delivers the message info with raw messages, is measurably slower."""

from __future__ import annotations

from typing import Any

import bench_graph  # bench/, on the path: tests/bench/conftest.py
import pytest

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

ROUNDS = 3


def _executors(mean_us: dict[str, float], message_info: dict[str, bool] | None) -> dict[str, Any]:
    """An executors part of ROUNDS complete rounds with these mean round trips (p50 = 0.95 x mean)."""
    runs = {key: [{"mean_round_trip_us": mean, "rtt_us": {"p50": 0.95 * mean}, "round_trips": 5000}
                  for _ in range(ROUNDS)] for key, mean in mean_us.items()}
    part: dict[str, Any] = {"round_trips": 5000, "rounds": ROUNDS, "runs": runs, "margin": 1.10,
                            "orders": [list(mean_us)] * ROUNDS}
    if message_info is not None:
        part["message_info"] = {key: {"executor": key, "message_info": ok, "detail": "dict" if ok else
                                      "SystemError: null argument to internal routine"}
                                for key, ok in message_info.items()}
    return part


def _verdict(part: dict[str, Any]) -> tuple[str, str]:
    rows, lines = bench_graph._render_executors(part, "6")
    return rows[0][4], next(line for line in lines if line.startswith("Verdict"))


TIMES = {"lean": 267.0, "single": 720.0, "events": 281.0}


def test_a_public_executor_as_fast_that_delivers_the_message_info_refutes_the_private_path() -> None:
    status, verdict = _verdict(_executors(TIMES, {"lean": True, "single": True, "events": True}))
    assert status == "MISS" and "not justified" in verdict and "events" in verdict


def test_a_fast_public_executor_without_the_message_info_cannot_replace_the_lean_loop() -> None:
    status, verdict = _verdict(_executors(TIMES, {"lean": True, "single": True, "events": False}))
    assert status == "PASS", verdict
    assert "events cannot replace it" in verdict and "that does (single) takes 2.70x" in verdict


def test_without_the_probe_every_public_executor_counts() -> None:
    status, _ = _verdict(_executors(TIMES, None))
    assert status == "MISS"


def test_when_no_public_executor_delivers_the_message_info_the_private_path_stays() -> None:
    status, verdict = _verdict(_executors(TIMES, {"lean": True, "single": False, "events": False}))
    assert status == "PASS" and "No public executor tried here delivers it" in verdict
