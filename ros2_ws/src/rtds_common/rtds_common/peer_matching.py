"""Peer matching of the loop nodes: who is on the other side of each loop topic, before and during the run.

* Before the run (``wait_for_peers``): every output has its readers (the loop's own, plus the observers it was told
  to wait for) and every input a writer, polled from the graph without taking messages.
* Readers: a reader of an output beyond the loop's and the declared observers is named in the final status
  (``extra_readers``): a full-rate observer takes CPU and DDS delivery from the test.
* Writers: from its first take on, each input obeys its one writer (``LeanLoop.pin_writers``); another writer that
  matches during the run is an intruder: its messages are refused and the run fails (``on_new_writer``).

``PeerMatching`` is a part of ``rtds_common.loop_node.LoopNode``: it uses the run's ``options``, ``loop`` and
``failure`` that LoopNode builds.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.lifecycle import LifecycleNode

from rtds_common.runtime import DiagnosticsPublisher, LeanLoop

#: the loop's own nodes (their readers are the loop's, whatever their parameters)
LOOP_NODE_NAMES = frozenset({"msd_node", "transfer_node", "beam_node"})


class PeerMatching(LifecycleNode):
    """The peer checks of a loop node (module doc)."""

    # built by RunLifecycle (diagnostics, service_loop) and by LoopNode for each run (the others)
    diagnostics: DiagnosticsPublisher
    service_loop: LeanLoop
    options: dict[str, Any]
    loop: LeanLoop
    failure: str | None
    stop_requested: str | None

    def reset_peer_matching(self) -> None:
        """A new run's reader bookkeeping (``wait_for_peers`` fills it)."""
        self.extra_readers = ""  # outputs with readers beyond the loop's and the observers (wait_for_peers)
        self.reader_allowances: list[tuple[Any, int]] = []  # (output, observers it waits for), set by wait_for_peers

    def wait_for_peers(self, outputs: Sequence[tuple[Any, int]], input_topics: list[str],
                       sensors: Sequence[Any] = (), sensor_observers: int = 0) -> bool:
        """Spin until every output publisher has its subscribers and every input topic has a publisher.

        ``outputs``: (publisher, its readers in the loop itself); each waits for max(min_subscribers, loop readers
        + observers) subscribers; each of ``sensors`` (publishers no loop node reads) for ``sensor_observers``.
        With an observer expected (observers >= 1, or min_subscribers >= 2: a recorder) /diagnostics waits for
        one too."""
        minimum, observers = int(self.options["min_subscribers"]), int(self.options["observers"])
        needs = [(publisher, max(minimum, loop_readers + observers)) for publisher, loop_readers in outputs]
        needs += [(sensor, sensor_observers) for sensor in sensors]
        observed = observers >= 1 or minimum >= 2

        def matched() -> bool:
            return all(p.get_subscription_count() >= need for p, need in needs) and all(
                self.count_publishers(t) >= 1 for t in input_topics) and self.loop.inputs_matched() and (
                not observed or self.diagnostics.subscription_count() >= 1)

        # Poll the graph without taking messages: an input that arrives now must wait until our own
        # outputs are matched, or what we publish in answer would be lost (volatile topics).
        deadline = time.monotonic() + float(self.options["startup_timeout_s"])
        while not matched() and time.monotonic() < deadline and self.context.ok() and self.stop_requested is None:
            self.service_loop.spin_once(0.01)  # parameter services; managed: a deactivate ends the run before it starts
        if self.stop_requested is not None:
            return False
        ok = matched()
        if not ok:
            self.failure = "peers not matched within startup_timeout_s"
            self.get_logger().error(self.failure)
        else:
            self.get_logger().info("peers matched")
            self.reader_allowances = [(publisher, max(minimum, loop_readers + observers) - loop_readers)
                                      for publisher, loop_readers in outputs]
            self.reader_allowances += [(sensor, sensor_observers) for sensor in sensors]
            self._note_extra_readers("before the run")
            self.loop.pin_writers(self.on_new_writer)  # from its first take on, each input obeys its writer only
            if observed:  # the observer's reader must have matched ours too, or a stop's reason would be lost
                self.diagnostics.publish(DiagnosticStatus.OK, "starting", {})
                if not self.diagnostics.wait_for_all_acked(float(self.options["startup_timeout_s"])):
                    ok = False
                    self.failure = "the observer did not acknowledge /diagnostics within startup_timeout_s"
                    self.get_logger().error(self.failure)
        # The other ends may still be matching: the start handshake (probes, see module doc) settles it.
        return ok

    def _note_extra_readers(self, when: str) -> None:
        """Keep (``extra_readers``, for the final status) the undeclared readers of the outputs: before the run,
        and again at its end (one may have joined, and the graph names late-announced nodes by then); logged the
        first time they are found."""
        if not self.reader_allowances:
            return
        found = self._extra_readers(self.reader_allowances)
        if not found:
            return
        first, self.extra_readers = not self.extra_readers, found
        if first:
            self.get_logger().warning(
                f"more readers than the loop and its observers on {self.extra_readers} ({when}): a full-rate observer "
                "of a loop topic takes CPU and DDS delivery from the test; read the recorder's monitor/<topic> "
                "instead (docs/observing.md), or count it in -p observers:=N")

    def _extra_readers(self, allowances: Sequence[tuple[Any, int]]) -> str:
        """The outputs read by more processes besides the loop nodes than the observers they wait for, with those
        readers' nodes: "" when there are none. (Which loop nodes read an output can depend on a peer's own
        parameters, e.g. the transfer node's force check, so loop nodes are told apart by name.)"""
        extra = []
        for publisher, allowance in allowances:
            # a reader whose node has not announced itself yet is neither: it is not counted
            others = sorted(f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                            for info in self.get_subscriptions_info_by_topic(publisher.topic_name)
                            if info.node_name not in LOOP_NODE_NAMES and not info.node_name.startswith("_NODE_NAME_"))
            if len(others) > allowance:
                extra.append(f"{publisher.topic_name} ({len(others)} observers for {allowance}: {', '.join(others)})")
        return "; ".join(extra)

    def on_new_writer(self, topic: str, who: str) -> None:
        """Another writer matched a loop input during the run (LeanLoop.pin_writers): the input's messages are
        refused from now on and the run fails, naming it (the transfer node stops the test safely)."""
        self.failure = self.failure or f"intruder: another writer on {topic} during the run: {who}"
        self.get_logger().error(f"{self.failure}; its messages are refused")
