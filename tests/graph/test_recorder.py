"""rtds_analysis.recorder.Recorder, the recorder of recorder_node and rtds_experiment, without a ROS graph: each
message goes, as received, into the current bag, the monitor relay (decimated), the counts, the end markers of
the loop topics and the caller's hook; a new bag (``begin``) gets every topic and the counts start again."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from rtds_analysis.bag import BagWriter, open_reader
from rtds_analysis.recorder import Recorder
from rtds_common.qos import DIAGNOSTICS_QOS, LOOP_QOS
from rtds_common.run_markers import ABORT_MARKER, END_MARKER

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"


class FakePublisher:
    def __init__(self, topic: str) -> None:
        self.topic_name = "/" + topic
        self.sent: list[bytes] = []

    def publish(self, data: bytes) -> None:
        self.sent.append(data)


class FakeNode:
    """What Recorder uses of an rclpy node: topic names and the monitor relay's publishers."""

    def __init__(self) -> None:
        self.publishers: dict[str, FakePublisher] = {}

    def resolve_topic_name(self, topic: str) -> str:
        return "/" + topic.lstrip("/")

    def create_publisher(self, _msg_type: Any, topic: str, _qos: Any) -> FakePublisher:
        self.publishers[topic] = FakePublisher(topic)
        return self.publishers[topic]


class FakeLoop:
    """What Recorder uses of a LeanLoop: raw subscriptions, whose handlers the test calls."""

    def __init__(self) -> None:
        self.handlers: dict[str, Any] = {}
        self.qos: dict[str, Any] = {}

    def subscribe_raw(self, _msg_type: Any, topic: str, handler: Any, qos: Any) -> None:
        self.handlers[topic] = handler
        self.qos[topic] = qos


def test_messages_go_to_the_bag_the_monitor_the_counts_the_end_markers_and_the_hook(tmp_path: Path) -> None:
    node, loop = FakeNode(), FakeLoop()
    recorder = Recorder(node, loop, monitor_rate_hz=1e-3)  # one copy per topic in this test's time
    kept: list[bytes] = []
    assert recorder.subscribe("interface_command", TRAJECTORY, LOOP_QOS, end_marked=True,
                              hook=kept.append) == "/interface_command"
    recorder.subscribe("diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS, monitored=False)
    assert loop.qos == {"interface_command": LOOP_QOS, "diagnostics": DIAGNOSTICS_QOS}
    first = BagWriter(tmp_path / "first")
    recorder.begin(first)
    messages = [b"\x00\x01\x00\x00" + bytes(40), b"\x00\x01\x00\x00" + bytes(44)]
    for data in messages:
        loop.handlers["interface_command"](data)
    assert recorder.ended == set()
    loop.handlers["interface_command"](END_MARKER)
    loop.handlers["diagnostics"](b"\x00\x01\x00\x00" + bytes(12))
    assert recorder.received == 4 and recorder.ended == {"/interface_command"}
    assert kept == [*messages, END_MARKER]  # the hook sees the loop topic's messages, as received
    assert first.counts == {"/interface_command": 3, "/diagnostics": 1}
    assert list(node.publishers) == ["monitor/interface_command"]  # /diagnostics is not relayed
    assert node.publishers["monitor/interface_command"].sent == messages[:1]  # decimated: the first only
    assert recorder.monitor.published == {"/monitor/interface_command": 1}

    second = BagWriter(tmp_path / "second", storage="sqlite3")
    recorder.begin(second)  # the next run of a managed graph: a new bag, the counts start again
    assert recorder.received == 0 and recorder.ended == set()
    loop.handlers["interface_command"](ABORT_MARKER)
    assert recorder.ended == {"/interface_command"}
    assert second.counts == {"/interface_command": 1, "/diagnostics": 0} and first.counts["/interface_command"] == 3
    first.close()
    second.close()
    reader = open_reader(tmp_path / "second")
    try:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            "/interface_command": TRAJECTORY, "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
    finally:
        reader.close()


def test_without_a_bag_nothing_is_written_and_everything_else_still_happens() -> None:
    node, loop = FakeNode(), FakeLoop()
    recorder = Recorder(node, loop, monitor_rate_hz=0.0)  # no monitor topics
    recorder.begin(None)
    recorder.subscribe("interface_force", TRAJECTORY, LOOP_QOS, end_marked=True)
    loop.handlers["interface_force"](END_MARKER)
    assert recorder.received == 1 and recorder.ended == {"/interface_force"} and not node.publishers
