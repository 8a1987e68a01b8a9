"""QoS profiles of the rtds topics, chosen on purpose (documented in the README).

Loop topics (interface_command, actuator_command, interface_force): RELIABLE (a lost sample would be
integrated as if nothing happened), KEEP_LAST with a deep history (the stepped loop has at most a few
batches in flight; the depth only matters for a slow recorder), VOLATILE (a late joiner must not get old
samples). Sensor topics (load_cell, encoder) use the same profile so a recorder loses nothing.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: /diagnostics: reliable, shallow (status every second).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
