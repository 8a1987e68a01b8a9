"""rtds_common.runtime.run_node ends a node process only once its node object is freed: a node the collector
cannot reach keeps its rcl node, and Fast DDS then deletes the participant in its static destructors at exit
while rmw_fastrtps's graph thread still waits on it (a SIGSEGV after a good run). run_node says so and fails
instead, so that every graph run of the suite checks it (a real-time run whose warm-up froze the node, and that
did not unfreeze it at its end, fails every time)."""

from __future__ import annotations

from typing import Any

import pytest

from rtds_common.runtime import run_node

pytestmark = pytest.mark.unit  # rclpy.init and shutdown only: no node, participant or process

KEPT: list[Any] = []  # a reference outside the collector's reach, as gc.freeze makes one


class FakeNode:
    """What run_node needs of a plain (non-lifecycle) node."""

    def run(self) -> int:
        return 0

    def close(self) -> None:
        pass

    def destroy_node(self) -> None:
        pass


def test_a_node_freed_after_its_run_ends_the_process_with_its_status() -> None:
    assert run_node("fake_node", FakeNode, ["fake_node"]) == 0


def test_a_node_still_referenced_after_its_shutdown_fails_the_process_in_one_line(
        capfd: pytest.CaptureFixture[str]) -> None:
    def kept() -> FakeNode:
        KEPT.append(FakeNode())
        return KEPT[-1]

    try:
        assert run_node("fake_node", kept, ["fake_node"]) == 1
    finally:
        KEPT.clear()
    last = capfd.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("fake_node: error: the node was not freed after its shutdown"), last
