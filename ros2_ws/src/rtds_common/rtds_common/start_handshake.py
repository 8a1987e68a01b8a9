"""The start handshake of the loop nodes: start probes through the ring, and the clock gate before forwarding them.

* An empty JointTrajectory with ``header.frame_id`` = ``rtds/start_probe`` on a loop topic is a probe (stamp = its
  number). The transfer and beam nodes forward probes at once; the MSD node sends one every ``PROBE_INTERVAL_S``
  until one comes back and only then publishes sample 0. A probe that made the whole round proves that every reader
  of the ring has matched its writer and is receiving (reliable from then on), which graph counts cannot prove: each
  DDS endpoint learns of its peer by its own discovery.
* Before a forwarding node forwards any probe, it publishes a priming probe (number 0) and waits until every reader
  matched to its output (ring and observers such as a recorder on another host) has acknowledged it; the MSD node
  does the same after its probe came back (``await_acknowledged``). So all that waiting is done before sample 0,
  while nothing can queue up behind it.
* Clock gate (real time, ``rtds_common.clock_sync``): before it forwards a start probe a forwarding node (transfer,
  beam) waits for its offset to the MSD's clock; when CLOCK_GATE_EXCHANGES exchanges leave it less certain than
  ``realtime.max_clock_uncertainty_fraction`` of a sample period, the node refuses the run
  (``realtime.clock_correction: false``: no wait, no refusal).

``StartHandshake`` is a part of ``rtds_common.loop_node.LoopNode``: it uses the run's ``options``, ``loop``,
``clock`` and ``failure`` that LoopNode builds.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode

from rtds_common.clock_sync import NS, REFERENCE_NODE, ClockSync
from rtds_common.runtime import LeanLoop
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

PROBE_FRAME_ID = "rtds/start_probe"
PROBE_INTERVAL_S = 0.02
CLOCK_GATE_EXCHANGES = 100  # with the MSD, before a forwarding node refuses an offset beyond the bound
PRIMING_PROBE = 0  # the probe number a forwarding node uses to prove its own output (the origin counts from 1)


class StartHandshake(LifecycleNode):
    """The start handshake's steps of a loop node (module doc): the origin's probes, the forwarding, the waits."""

    # built by LoopNode for each run
    options: dict[str, Any]
    loop: LeanLoop
    clock: ClockSync | None
    clock_correction: bool
    max_clock_uncertainty_ns: float
    failure: str | None
    stop_requested: str | None
    end_seen: bool

    def reset_start_handshake(self) -> None:
        """A new run's handshake state (before the node's ``build()``, which sets ``probe_forward``)."""
        self.probe_forward: Any = None  # publisher that start probes are forwarded to (transfer, beam)
        self.probes_returned: dict[int, int] = {}  # probe number -> arrival time (ns, monotonic)
        self.output_acknowledged = False  # forwarding nodes: every reader of probe_forward acknowledged

    def clock_settled(self) -> bool:
        """Real time, a forwarding node before it forwards a probe: True once its offset to the MSD's clock is
        known within the bound (module doc). False while it is not; after CLOCK_GATE_EXCHANGES exchanges (2 s at
        the start's 20 ms: a loaded host gets quiet moments) still beyond the bound the node refuses the run
        (``failure``)."""
        if not self.clock_correction or self.get_name() == REFERENCE_NODE:
            return True
        assert self.clock is not None
        estimate = self.clock.estimate(REFERENCE_NODE)
        settled = estimate is not None and estimate.uncertainty_ns <= self.max_clock_uncertainty_ns
        self.clock.gate_waiting = not settled and self.failure is None  # the start's exchange rate meanwhile
        if estimate is None:
            return False
        if settled:
            return True
        if self.clock.filters[REFERENCE_NODE].exchanges >= CLOCK_GATE_EXCHANGES and self.failure is None:
            fraction = float(self.options["realtime.max_clock_uncertainty_fraction"])
            bound_ms = self.max_clock_uncertainty_ns / 1e6
            self.failure = (f"clock offset to {REFERENCE_NODE} uncertain by {estimate.uncertainty_ns / 1e6:.3g} ms "
                            f"after {CLOCK_GATE_EXCHANGES} exchanges, more than "
                            f"realtime.max_clock_uncertainty_fraction = {fraction:g} of the sample period "
                            f"({bound_ms:.3g} ms): synchronise the hosts' clocks or raise "
                            "realtime.max_clock_uncertainty_fraction")
            self.get_logger().error(self.failure)
            self.clock.gate_waiting = False
        return False

    def publish_probe(self, publisher: Any, number: int) -> None:
        publisher.publish(encode_trajectory(number, np.zeros(0, np.int64), JOINT_NAME, frame_id=PROBE_FRAME_ID))

    def on_probe(self, number: int) -> None:
        """A start probe arrived: forward it (transfer, beam) and note it (the MSD node, its origin).

        A forwarding node first proves its own output: at the first probe it publishes a priming probe
        (number 0, which the origin never sent and ignores) and waits until every matched reader has
        acknowledged it, and only then forwards probes. So no probe returns to the origin, and no sample
        is sent, before every reader of every output of the ring has acknowledged; and the wait happens
        while no sample can queue up behind it (a wait once samples flow lets the samples that queue up
        meanwhile overflow this node's input queue)."""
        if self.probe_forward is not None:
            if not self.output_acknowledged:
                self.publish_probe(self.probe_forward, PRIMING_PROBE)
                self.output_acknowledged = self.await_acknowledged(self.probe_forward)
                return  # this probe is not forwarded: the origin sends another every PROBE_INTERVAL_S
            if not self.clock_settled():
                return  # (the same: the offset to the MSD's clock first)
            self.publish_probe(self.probe_forward, number)
        self.probes_returned.setdefault(number, time.monotonic_ns())

    def await_acknowledged(self, publisher: Any) -> bool:
        """Wait until every reader matched to ``publisher`` has acknowledged what it sent (the probes).

        A writer can match a reader (and so count it in min_subscribers) before that reader has matched
        the writer: what is sent meanwhile is lost to a volatile reader (e.g. a recorder on another host).
        A reliable reader acknowledges only once it has matched the writer, so after this every reader
        counted receives every sample that follows. Samples queue upstream while this waits."""
        timeout_s = float(self.options["startup_timeout_s"])
        if publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * NS))):
            return True
        self.failure = self.failure or (f"readers of {publisher.topic_name} did not acknowledge the start probes "
                                        "within startup_timeout_s")
        self.get_logger().error(self.failure)
        return False

    def start_handshake(self, publisher: Any) -> dict[str, float] | None:
        """Origin of the ring (MSD node): send probes on ``publisher`` until one comes back through the ring.

        Returns {probes sent, seconds from the first probe to the first one back}; None (and ``failure``
        set) if none came back within startup_timeout_s."""
        deadline = time.monotonic() + float(self.options["startup_timeout_s"])
        sent: dict[int, int] = {}
        while time.monotonic() < deadline and self.stop_requested is None and not self.end_seen:
            if self.clock is not None:
                self.clock.poll()
            number = len(sent) + 1
            sent[number] = time.monotonic_ns()
            self.publish_probe(publisher, number)
            if not self.loop.spin_until(lambda: any(n in sent for n in self.probes_returned), PROBE_INTERVAL_S):
                if not self.context.ok():
                    break
                continue
            first_back = min(self.probes_returned[n] for n in self.probes_returned if n in sent)
            self.get_logger().info(f"start probe came back through the ring after {len(sent)} sent")
            if not self.await_acknowledged(publisher):
                return None
            return {"startup_probes": float(len(sent)), "startup_handshake_s": (first_back - sent[1]) / NS}
        if self.stop_requested is not None:
            return None
        if self.end_seen:  # a forwarding node refused the run (e.g. its clock offset) and ended it
            self.failure = self.failure or "a peer ended the run before its start (its reason is on /diagnostics)"
            self.get_logger().error(self.failure)
            return None
        self.failure = self.failure or "start probe did not come back through the ring within startup_timeout_s"
        self.get_logger().error(self.failure)
        return None
