"""The recorder of recorder_node and rtds_experiment: raw subscriptions written, as received, into a bag.

``Recorder`` subscribes with ``raw=True`` through a ``LeanLoop`` (one wait set, raw takes: rclpy's executor
would cost ~0.1 ms of CPU per message, taken from the real-time nodes on a small machine). Each message is
written with its arrival time (``time.time_ns``, what rosbag2 records) into the current bag
(rtds_analysis.bag.BagWriter; none: not written), republished on ``monitor/<topic>`` by the monitor relay
(rtds_common.monitor), counted, checked for the rtds end-of-run marker on the loop topics, and handed to the
caller's own hook where it has one (rtds_experiment keeps the loop messages for its table). A recorder that
records several runs in the same subscriptions (rtds_experiment --managed --runs N) starts a new bag for each
(``begin``): every topic is registered in it, and the counts and end markers start again.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rtds_analysis.bag import BagWriter, reliable_keep_last_qos
from rtds_common.monitor import MonitorRelay
from rtds_common.run_markers import ABORT_MARKER, END_MARKER

_MARKER_LENGTHS = (len(END_MARKER), len(ABORT_MARKER))


def message_class(msgtype: str) -> Any:
    """The rclpy message class of a type name like "trajectory_msgs/msg/JointTrajectory"."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


@dataclass(frozen=True)
class RecordedTopic:
    """A recorded topic as its bags register it: resolved name, type name, the depth of its offered QoS."""

    name: str
    msgtype: str
    offered_depth: int


class Recorder:
    """Raw subscriptions of ``node`` (taken by ``loop``, a rtds_common.runtime.LeanLoop) recorded into the bag of
    ``begin``; ``monitor_rate_hz``: the monitor relay's rate per topic (0: no monitor topics)."""

    def __init__(self, node: Any, loop: Any, monitor_rate_hz: float) -> None:
        self._node = node
        self._loop = loop
        self.monitor = MonitorRelay(node, monitor_rate_hz)
        self.topics: list[RecordedTopic] = []
        self.bag: BagWriter | None = None
        self.received = 0  # messages of any topic since ``begin``
        self.ended: set[str] = set()  # end-marked topics whose end-of-run (or abort) marker arrived since ``begin``

    def begin(self, bag: BagWriter | None) -> None:
        """Record from now on into ``bag`` (None: into no bag), every topic registered in it; counts start again."""
        if bag is not None:
            for topic in self.topics:
                bag.add_topic(topic.name, topic.msgtype, reliable_keep_last_qos(topic.offered_depth))
        self.bag = bag
        self.received = 0
        self.ended = set()

    def subscribe(self, topic: str, msgtype: str, qos: Any, *, offered_depth: int | None = None,
                  end_marked: bool = False, monitored: bool = True,
                  hook: Callable[[bytes], None] | None = None) -> str:
        """Record ``topic`` of type ``msgtype`` with subscription QoS ``qos``; returns its resolved name.

        ``offered_depth``: the depth of the QoS the bag records as offered (default: the subscription's).
        ``end_marked``: a loop topic, whose end-of-run marker lands its name in ``ended``. ``monitored``: also
        on the monitor relay. ``hook``: called with each message's bytes after it is recorded. A topic
        subscribed after ``begin`` is registered in the current bag too."""
        msg_type = message_class(msgtype)
        name = str(self._node.resolve_topic_name(topic))
        recorded = RecordedTopic(name, msgtype, int(qos.depth if offered_depth is None else offered_depth))
        self.topics.append(recorded)
        if self.bag is not None:
            self.bag.add_topic(name, msgtype, reliable_keep_last_qos(recorded.offered_depth))
        forward = self.monitor.forwarder(msg_type, topic) if monitored else None

        def on_message(data: bytes) -> None:
            now_ns = time.time_ns()
            self.received += 1
            if self.bag is not None:
                self.bag.write(name, now_ns, data)
            if end_marked and len(data) in _MARKER_LENGTHS and data in (END_MARKER, ABORT_MARKER):
                self.ended.add(name)
            if forward is not None:
                forward(data, now_ns)
            if hook is not None:
                hook(data)

        self._loop.subscribe_raw(msg_type, topic, on_message, qos)
        return name
