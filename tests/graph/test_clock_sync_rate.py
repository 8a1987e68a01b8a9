"""rtds_common.clock_sync.ClockSync's request rate: the start's rate (START_INTERVAL_S) until a full filter window
with every peer is in and the clock gate no longer waits, then the run's (RUN_INTERVAL_S). A gate that waits at the
run's rate would need its CLOCK_GATE_EXCHANGES five times as long before it refuses an uncertain offset."""

from __future__ import annotations

import time
from typing import Any

import pytest

from rtds_common.clock_sync import NS, RUN_INTERVAL_S, START_INTERVAL_S, ClockSync
from rtds_core.clock_offset import DEFAULT_WINDOW

pytestmark = pytest.mark.unit  # no node, participant or process: stand-ins for the node and its loop


class _Publisher:
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def publish(self, message: Any) -> None:
        self.sent.append(message)


class _Node:
    def __init__(self) -> None:
        self.publisher = _Publisher()
        self.clock_error_ns = 0

    def get_name(self) -> str:
        return "transfer_node"

    def create_publisher(self, *_args: Any) -> _Publisher:
        return self.publisher

    def wall_ns(self) -> int:
        return 0


class _Loop:
    def subscribe_raw_with_info(self, *_args: Any, **_kwargs: Any) -> None:
        pass


class _Filter:
    exchanges = DEFAULT_WINDOW


def _interval_s(sync: ClockSync) -> float:
    """The wait until the next request, right after one was sent (s)."""
    sync._next_request_ns = 0  # due now
    before = sync.requests
    now = time.monotonic_ns()
    sync.poll()
    assert sync.requests == before + 1
    return (sync._next_request_ns - now) / NS


def test_the_start_rate_lasts_until_every_peer_has_a_full_window() -> None:
    sync = ClockSync(_Node(), _Loop())
    assert _interval_s(sync) == pytest.approx(START_INTERVAL_S, abs=0.005)
    sync.filters = {peer: _Filter() for peer in sync.peers}  # type: ignore[misc]
    assert _interval_s(sync) == pytest.approx(RUN_INTERVAL_S, abs=0.005)


def test_a_waiting_clock_gate_keeps_the_start_rate_after_a_full_window() -> None:
    sync = ClockSync(_Node(), _Loop())
    sync.filters = {peer: _Filter() for peer in sync.peers}  # type: ignore[misc]
    sync.gate_waiting = True
    for _ in range(3):
        assert _interval_s(sync) == pytest.approx(START_INTERVAL_S, abs=0.005)
    sync.gate_waiting = False  # settled (or refused): the run's rate
    assert _interval_s(sync) == pytest.approx(RUN_INTERVAL_S, abs=0.005)
