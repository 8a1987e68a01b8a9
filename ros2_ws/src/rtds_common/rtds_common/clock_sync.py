"""Clock offsets between the loop nodes' hosts, measured in real time by two-way exchanges on ``clock_sync``.

Every loop node in real time writes and reads ``clock_sync`` (sensor_msgs/TimeReference; best effort, KEEP_LAST
10, volatile: a lost exchange is only one fewer, a retransmitted one would only be a wide one):
* request: header.frame_id ``rtds/clock_request``, source = the requester's node name, header.stamp = t1 (the
  requester's clock when it sent it), time_ref zero;
* reply, to every request of another node: header.frame_id ``rtds/clock_reply <requester> <t1 in ns>``, source =
  the responder's node name, time_ref = t2 (the responder's clock when its middleware received the request),
  header.stamp = t3 (its clock when it sent the reply).
The requester takes t4 (its clock when its middleware received the reply) and gives (t1, t2, t3, t4) to the
responder's ``rtds_core.clock_offset.ClockOffsetFilter``: the offset (this node's clock minus the peer's) within
a bound that holds whatever the paths' asymmetry. "Its clock" is ``LoopNode.wall_ns``; a received time is the
message info's received_timestamp (the host's clock) plus the node's injected error, so an injected clock error
is seen exactly as a host clock that is off. Reception times from the middleware leave out how long a message
then waited for the node to take it (a node in its deadline wait takes it at once, one that is busy later).
Requests go out every ``START_INTERVAL_S`` until a full filter window of exchanges with every peer is in and
the node's clock gate (``rtds_common.start_handshake``) no longer waits for a tighter offset (the start), then
every ``RUN_INTERVAL_S`` (the refresh during the run): one request and two replies per node and
interval, a few tens of microseconds each.
The loop's time base is the MSD's clock: ``offset_to_reference_ns`` is this node's clock minus msd_node's.
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import TimeReference

from rtds_common.topics import CLOCK_SYNC
from rtds_core.clock_offset import DEFAULT_WINDOW, ClockOffsetFilter, OffsetEstimate

NS = 1_000_000_000
REQUEST_FRAME_ID = "rtds/clock_request"
REPLY_FRAME_ID = "rtds/clock_reply"
REFERENCE_NODE = "msd_node"  # whose clock the loop's stamps are on
LOOP_NODES = ("msd_node", "transfer_node", "beam_node")
START_INTERVAL_S = 0.02
RUN_INTERVAL_S = 0.1
CLOCK_SYNC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)


def _set_time(stamp: Any, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(ns, NS)


def _time_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


class ClockSync:
    """One node's side of the exchanges (module doc): requests, replies, and an offset filter per peer."""

    def __init__(self, node: Any, loop: Any) -> None:
        self._node = node
        self.name = str(node.get_name())
        self._publisher = node.create_publisher(TimeReference, CLOCK_SYNC, CLOCK_SYNC_QOS)
        loop.subscribe_raw_with_info(TimeReference, CLOCK_SYNC, self._on_message, CLOCK_SYNC_QOS, pinned=False)
        self.peers = tuple(name for name in LOOP_NODES if name != self.name)
        self.filters: dict[str, ClockOffsetFilter] = {}
        self.offset_to_reference_ns = 0  # this node's clock minus msd_node's, once measured (0 on msd_node)
        self.requests = 0
        self._next_request_ns = 0
        self._starting = True
        #: set by the start handshake while its clock gate waits for the offset to settle: the start's rate
        self.gate_waiting = False

    def poll(self) -> None:
        """Send a request when one is due (cheap otherwise: the nodes call it once per tick or wake-up)."""
        now = time.monotonic_ns()
        if now < self._next_request_ns:
            return
        if self._starting and not self.gate_waiting and all(
                self.filters.get(p) is not None and self.filters[p].exchanges >= DEFAULT_WINDOW for p in self.peers):
            self._starting = False
        self._next_request_ns = now + round((START_INTERVAL_S if self._starting else RUN_INTERVAL_S) * NS)
        message = TimeReference(source=self.name)
        message.header.frame_id = REQUEST_FRAME_ID
        _set_time(message.header.stamp, self._node.wall_ns())
        self._publisher.publish(message)
        self.requests += 1

    def estimate(self, peer: str) -> OffsetEstimate | None:
        """This node's clock minus ``peer``'s, as measured so far."""
        found = self.filters.get(peer)
        return found.estimate if found is not None else None

    def _on_message(self, data: bytes, info: dict[str, Any]) -> None:
        received = int(info.get("received_timestamp") or 0)
        received = received + self._node.clock_error_ns if received else self._node.wall_ns()
        message = deserialize_message(data, TimeReference)
        frame_id = message.header.frame_id
        if frame_id == REQUEST_FRAME_ID:
            if message.source == self.name:
                return  # our own request
            reply = TimeReference(source=self.name)
            reply.header.frame_id = f"{REPLY_FRAME_ID} {message.source} {_time_ns(message.header.stamp)}"
            _set_time(reply.time_ref, received)
            _set_time(reply.header.stamp, self._node.wall_ns())
            self._publisher.publish(reply)
            return
        parts = frame_id.split(" ")
        if len(parts) != 3 or parts[0] != REPLY_FRAME_ID or parts[1] != self.name or not parts[2].lstrip("-").isdigit():
            return  # a reply to another node (or not ours to read)
        peer = message.source
        found = self.filters.get(peer)
        if found is None:
            found = self.filters[peer] = ClockOffsetFilter(DEFAULT_WINDOW)
        estimate = found.add(int(parts[2]), _time_ns(message.time_ref), _time_ns(message.header.stamp), received)
        if peer == REFERENCE_NODE and estimate is not None:
            self.offset_to_reference_ns = round(estimate.offset_ns)

    def report(self) -> dict[str, float]:
        """Final-status figures per peer: offset and uncertainty (s), exchanges, steps of the offset."""
        values: dict[str, float] = {}
        for peer in sorted(self.filters):
            found = self.filters[peer]
            estimate = found.estimate
            if estimate is None:
                continue
            values[f"clock_offset_s.{peer}"] = estimate.offset_ns / NS
            values[f"clock_offset_uncertainty_s.{peer}"] = estimate.uncertainty_ns / NS
            values[f"clock_exchanges.{peer}"] = float(found.exchanges)
            values[f"clock_steps.{peer}"] = float(found.steps)
        return values
