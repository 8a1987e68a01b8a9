"""The monitor stream: decimated copies of the recorded topics, for people, plots and bridges.

A reader of a loop topic is one more delivery for the loop node that writes it and, for a typed rclpy
subscriber, thousands of decodes per second on a host the loop shares (docs/observing.md measures it). The
recorder already receives every sample, so it republishes at most ``rate_hz`` messages per second of each
topic it records on ``monitor/<topic>``: the same message type, the bytes as received. A plot, ``ros2 topic
echo`` or a websocket bridge on ``monitor/encoder`` is then a reader of the recorder, never of a loop node.

QoS (``monitor_qos``): reliable, so that both reliable and best-effort subscribers match; KEEP_LAST 10 and
volatile, so that a slow or stalled monitor reader only loses its own old copies and never holds the
recorder back.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

# rclpy is imported where it is used: rtds_experiment's command line imports this module for its defaults

#: namespace of the monitor topics, relative like every rtds topic (``monitor/encoder``)
MONITOR_PREFIX = "monitor"
#: the recorders' default rate per topic (Hz): a smooth plot, ~1/40 of a 1 kHz loop
DEFAULT_MONITOR_RATE_HZ = 25.0
NS = 1_000_000_000


def monitor_qos() -> Any:
    """The monitor topics' QoS (rclpy.qos.QoSProfile): reliable, KEEP_LAST 10, volatile (module doc)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def monitor_topic(topic: str) -> str:
    """``monitor/<topic>`` for a recorded topic name (relative or absolute: ``/encoder`` -> ``monitor/encoder``)."""
    return f"{MONITOR_PREFIX}/{topic.lstrip('/')}"


class Decimator:
    """Lets through at most one event per ``period_ns``: the first one, then each first event at least
    ``period_ns`` after the last one let through (arrival times, ns)."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = period_ns
        self._next_ns: int | None = None

    def passes(self, now_ns: int) -> bool:
        if self._next_ns is not None and now_ns < self._next_ns:
            return False
        self._next_ns = now_ns + self.period_ns
        return True


class MonitorRelay:
    """Republishes what a recorder receives on the monitor topics, decimated to ``rate_hz`` per topic
    (0: no monitor topics). ``forwarder(msg_type, topic)`` returns the call a recorder makes with every raw
    message of ``topic`` and its arrival time."""

    def __init__(self, node: Any, rate_hz: float) -> None:
        if not rate_hz >= 0.0:
            raise ValueError(f"monitor rate must be >= 0 Hz, got {rate_hz!r}")
        self._node = node
        self.rate_hz = float(rate_hz)
        self.published: dict[str, int] = {}  # resolved monitor topic -> messages republished

    def forwarder(self, msg_type: Any, topic: str) -> Callable[[bytes, int], None] | None:
        """None when the relay is off; else ``forward(data, now_ns)`` for the messages of ``topic``."""
        if self.rate_hz == 0.0:
            return None
        publisher = self._node.create_publisher(msg_type, monitor_topic(topic), monitor_qos())
        name = publisher.topic_name  # resolved in the node's namespace: /monitor/encoder
        decimator = Decimator(max(1, round(NS / self.rate_hz)))
        published = self.published
        published[name] = 0

        def forward(data: bytes, now_ns: int) -> None:
            if decimator.passes(now_ns):
                publisher.publish(data)  # rclpy publishes bytes as a serialized message, unchanged
                published[name] += 1
        return forward
