"""One peer of the bare three-process ping ring that bench/bench_graph.py runs next to the node graph.

    ring_peer.py --role relay  --input ring_b --output ring_c
    ring_peer.py --role origin --input ring_c --output ring_a --count 5000 --warmup 200

The ring uses what the loop nodes use and nothing else: an rclpy node, the same executor
(``rtds_common.runtime.LeanLoop``: one rcl wait set, drain every ready raw subscription), the same QoS
(``rtds_common.qos.LOOP_QOS``) and the same kind of message: a one-sample ``trajectory_msgs/JointTrajectory``
as raw CDR bytes (``rtds_common.trajectory_codec``, positions + velocities + accelerations + effort: the layout
and size of an ``interface_command`` sample). A relay re-publishes the bytes it takes, unchanged; the origin
publishes one message, waits for it to come back around the ring, publishes the next. No decoding, no model:
what is left is the middleware + executor round trip, the floor of the stepped graph at a one-sample delay.

``--codec`` makes every hop decode the message and encode a new one (trajectory_codec), for scale.

``--executor`` picks what waits for the messages: ``lean`` (the default, the loop nodes' ``LeanLoop`` over rclpy's
private wait-set binding), or one of rclpy's public executors, ``single`` (``SingleThreadedExecutor``) or
``events`` (``rclpy.experimental.EventsExecutor``), each with the same raw (``raw=True``) subscription and
callback: the A/B that decides whether the private path is worth keeping (bench_graph.py, part ``executors``).

The origin prints one JSON line: ``round_trips``, ``elapsed_s``, ``mean_round_trip_us`` (elapsed / round
trips: the like-for-like figure of the graph's samples/s), ``rtt_us.{p50, p99, max}`` of the single round
trips, and ``round_trips_per_s``. Every peer waits for its endpoints to match (``--min-subscribers`` on its
output), exits after forwarding the empty end-of-run trajectory, and gives up after ``--timeout`` s.
Exit status: 0 done, 1 timeout or not matched.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

#: the --executor choices: the lean loop, and rclpy's public executors
EXECUTORS = ("lean", "single", "events")


class PublicLoop:
    """The LeanLoop calls the ring uses (subscribe_raw, spin_once, spin_until, close) on one of rclpy's public
    executors, with a raw subscription whose callback gets the CDR bytes: the same messages, taken the public
    way."""

    def __init__(self, node: Any, kind: str) -> None:
        import rclpy.executors

        self._node = node
        if kind == "events":
            from rclpy.experimental import EventsExecutor

            self._executor: Any = EventsExecutor(context=node.context)
        else:
            self._executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
        self._executor.add_node(node)

    def subscribe_raw(self, msg_type: Any, topic: str, handler: Callable[[bytes], None]) -> None:
        from rtds_common.qos import LOOP_QOS

        self._node.create_subscription(msg_type, topic, handler, LOOP_QOS, raw=True)

    def subscribe_raw_with_info(self, msg_type: Any, topic: str, handler: Callable[[bytes, Any], None]) -> None:
        """The callback takes the message info too (rclpy passes it to a two-argument callback)."""
        from rtds_common.qos import LOOP_QOS

        def with_info(data: bytes, info: Any) -> None:
            handler(data, info)

        self._node.create_subscription(msg_type, topic, with_info, LOOP_QOS, raw=True)

    def spin_once(self, timeout_s: float) -> bool:
        if not self._node.context.ok():
            return False
        self._executor.spin_once(timeout_sec=timeout_s)
        return bool(self._node.context.ok())

    def spin_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or not self.spin_once(min(0.05, remaining)):
                return done()
        return True

    def close(self) -> None:
        self._executor.remove_node(self._node)
        self._executor.shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--role", choices=("origin", "relay"), required=True)
    parser.add_argument("--input", required=True, help="topic to take from")
    parser.add_argument("--output", required=True, help="topic to publish on")
    parser.add_argument("--count", type=int, default=5000, help="origin: timed round trips")
    parser.add_argument("--warmup", type=int, default=200, help="origin: untimed round trips first")
    parser.add_argument("--min-subscribers", type=int, default=1, help="subscribers to wait for on --output")
    parser.add_argument("--codec", action="store_true", help="decode + re-encode at every hop")
    parser.add_argument("--work-us", type=float, default=0.0,
                        help="experiment: busy-wait this long at every hop (how per-hop CPU work shows in the RTT)")
    parser.add_argument("--executor", choices=EXECUTORS, default="lean",
                        help="lean: rtds_common.runtime.LeanLoop (private wait set); single / events: rclpy's "
                             "SingleThreadedExecutor / experimental EventsExecutor on a raw subscription")
    parser.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds")
    args = parser.parse_args(argv)

    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from rtds_common.qos import LOOP_QOS
    from rtds_common.runtime import LeanLoop
    from rtds_common.topics import JOINT_NAME
    from rtds_common.trajectory_codec import decode_trajectory, encode_trajectory

    deadline = time.monotonic() + args.timeout
    rclpy.init(args=[])
    node = rclpy.create_node(f"ring_{args.role}_{args.output}")
    loop: Any = LeanLoop(node) if args.executor == "lean" else PublicLoop(node, args.executor)
    publisher = node.create_publisher(JointTrajectory, args.output, LOOP_QOS)
    end_marker = encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME)
    state = {"received": 0, "end": False}

    def reencode(data: bytes) -> bytes:
        batch = decode_trajectory(data)
        if batch.size == 0:
            return data
        return encode_trajectory(batch.stamp_ns, batch.offsets_ns, JOINT_NAME, positions=batch.positions,
                                 velocities=batch.velocities, accelerations=batch.accelerations, effort=batch.effort)

    def on_message(data: bytes) -> None:
        if len(data) == len(end_marker) and data == end_marker:
            state["end"] = True
            if args.role == "relay":
                publisher.publish(data)
            return
        state["received"] += 1
        if args.work_us > 0.0:
            until = time.perf_counter() + args.work_us * 1e-6
            while time.perf_counter() < until:
                pass
        if args.role == "relay":
            publisher.publish(reencode(data) if args.codec else data)

    loop.subscribe_raw(JointTrajectory, args.input, on_message)
    status = 1
    try:
        while time.monotonic() < deadline and not (
                publisher.get_subscription_count() >= args.min_subscribers and node.count_publishers(args.input) >= 1):
            time.sleep(0.01)
        if time.monotonic() >= deadline:
            print(json.dumps({"role": args.role, "error": "not matched"}), flush=True)
            return 1
        time.sleep(0.2)  # as LoopNode.wait_for_peers: let the other side finish matching
        if args.role == "relay":
            while not state["end"] and time.monotonic() < deadline:
                if not loop.spin_once(0.1):
                    break
            status = 0 if state["end"] else 1
            time.sleep(0.5)  # a message published right before the process exits can be lost: linger
            return status
        message = encode_trajectory(0, np.zeros(1, np.int64), JOINT_NAME, positions=np.array([0.1]),
                                    velocities=np.array([0.2]), accelerations=np.array([0.3]), effort=np.array([0.4]))
        # Prime: a message published before every hop has matched both ways is lost (VOLATILE); resend the
        # first one until it comes back, then drain possible duplicates before counting.
        for _ in range(20):
            publisher.publish(message)
            loop.spin_until(lambda: state["received"] > 0, 1.0)
            if state["received"] or time.monotonic() >= deadline:
                break
        if not state["received"]:
            print(json.dumps({"role": "origin", "error": "no message came back around the ring"}), flush=True)
            return 1
        loop.spin_until(lambda: False, 0.3)
        state["received"] = 0
        total = args.warmup + args.count
        rtts = np.empty(args.count)
        started = 0.0
        for i in range(total):
            if i == args.warmup:
                started = time.perf_counter()
            sent = time.perf_counter()
            publisher.publish(reencode(message) if args.codec else message)
            while state["received"] <= i:
                if not loop.spin_once(0.1) or time.monotonic() >= deadline:
                    print(json.dumps({"role": "origin", "error": f"timeout after {i} round trips"}), flush=True)
                    return 1
            if i >= args.warmup:
                rtts[i - args.warmup] = time.perf_counter() - sent
        elapsed = time.perf_counter() - started
        publisher.publish(end_marker)
        loop.spin_until(lambda: state["end"], 2.0)
        print(json.dumps({
            "role": "origin", "round_trips": args.count, "elapsed_s": elapsed,
            "mean_round_trip_us": elapsed / args.count * 1e6, "round_trips_per_s": args.count / elapsed,
            "rtt_us": {"p50": float(np.percentile(rtts, 50) * 1e6), "p99": float(np.percentile(rtts, 99) * 1e6),
                       "max": float(rtts.max() * 1e6)},
            "codec": args.codec, "min_subscribers": args.min_subscribers, "executor": args.executor,
        }), flush=True)
        status = 0
        return status
    finally:
        loop.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
