"""QoS profiles of the rtds topics, chosen on purpose (documented in docs/architecture.md).

Loop topics (interface_command, actuator_command, interface_force): RELIABLE (a lost sample would be
integrated as if nothing happened), KEEP_LAST with a deep history (the stepped loop has at most a few
batches in flight; the depth only matters for a slow recorder or a late reader), VOLATILE (a late joiner
gets no stale samples). The depth also bounds how late a reader may finish matching: the writer keeps only
the newest ``depth`` samples, so a reader whose match completes more than ``depth`` samples after the first
one (1 s at 1 kHz; with Fast DDS discovery one node of the ring can complete its matching ~2 s after
another) loses the oldest ones. This is why the loop nodes start with a handshake through the ring
(``rtds_common.start_handshake``: start probes), and sample 0 is published only after a probe made the whole round.
Sensor topics (load_cell, encoder, beam_profile): the same, 10x deeper (``SENSOR_QOS``). A stepped run goes as
fast as the ring allows and its beam publishes two sensor messages per sample (about 28 000 msg/s at 14 000
samples/s), more than a recorder on a 2-core host takes: it falls more than the loop's depth of 1000 samples
behind, and the writer would drop what it has not yet delivered (docs/architecture.md); the deeper history holds
that backlog (a few MB) until the recorder has it.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10 * LOOP_QOS.depth,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: /diagnostics: reliable, shallow (status every second).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: safety_status: the latest state only, kept for late joiners (latched: a monitor started after the trip sees it).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
