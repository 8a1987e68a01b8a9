"""Tiny rclpy ping/pong peer (std_msgs/Float64) used by the virtual-host harness test.

    ping_peer.py --role pong                 # echoes every /<prefix>/ping sample on /<prefix>/pong
    ping_peer.py --role ping --count 20      # one round: publish until 20 echoes came back

``ping`` waits until both of its endpoints are matched (discovery), then publishes sequence
numbers (as Float64 values) every ``--interval`` seconds until ``--count`` of *this round's*
numbers have been echoed, or ``--timeout`` expires.  It prints one JSON line per round::

    {"role": "ping", "round": 1, "sent": 21, "received": 20, "ok": true, "rtt_median_ms": 0.4, ...}

and exits 0 when every round succeeded, 1 otherwise (timeout), 2 when interrupted.
With ``--rounds-from-stdin`` it runs one round per line read from stdin (EOF ends it), so a
test can change the network between rounds.  ``pong`` prints ``{"role": "pong", ...}`` when it
stops (SIGINT/SIGTERM or ``--timeout``) and exits 0.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import statistics
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType

_early_signal = threading.Event()
# A SIGINT/SIGTERM that arrives while rclpy is still being imported must also end the peer cleanly.
signal.signal(signal.SIGINT, lambda _s, _f: _early_signal.set())
signal.signal(signal.SIGTERM, lambda _s, _f: _early_signal.set())

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from rclpy.utilities import try_shutdown  # noqa: E402
from std_msgs.msg import Float64  # type: ignore[import-untyped]  # noqa: E402

_stop = threading.Event()


def _on_signal(signum: int, frame: FrameType | None) -> None:
    _stop.set()


def _now() -> float:
    return time.monotonic()


class Pinger:
    def __init__(self, node: Node, prefix: str) -> None:
        self.node = node
        self.pub = node.create_publisher(Float64, f"/{prefix}/ping", 10)
        self.sub = node.create_subscription(Float64, f"/{prefix}/pong", self._on_echo, 10)
        self.sent_at: dict[int, float] = {}
        self.rtts: dict[int, float] = {}
        self.next_seq = 0

    def _on_echo(self, msg: Float64) -> None:
        seq = int(msg.data)
        t0 = self.sent_at.get(seq)
        if t0 is not None and seq not in self.rtts:
            self.rtts[seq] = _now() - t0

    def rtts_since(self, first: int) -> list[float]:
        """Sorted round-trip times (s) of the echoed sequence numbers >= first."""
        return sorted(rtt for seq, rtt in self.rtts.items() if seq >= first)

    def echoed_since(self, first: int) -> int:
        return sum(1 for seq in self.rtts if seq >= first)

    def matched(self) -> bool:
        return self.pub.get_subscription_count() > 0 and self.sub.get_publisher_count() > 0

    def send(self) -> None:
        seq = self.next_seq
        self.next_seq += 1
        self.sent_at[seq] = _now()
        self.pub.publish(Float64(data=float(seq)))


def _spin_until(executor: SingleThreadedExecutor, cond: Callable[[], bool], deadline: float) -> bool:
    while not _stop.is_set() and _now() < deadline:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.005)
    return bool(cond())


def run_ping(node: Node, executor: SingleThreadedExecutor, args: argparse.Namespace) -> int:
    p = Pinger(node, args.prefix)
    t_start = _now()
    discovered = _spin_until(executor, p.matched, t_start + args.discovery_timeout)
    discovery_s = _now() - t_start
    lines: queue.Queue[str | None] = queue.Queue()
    if args.rounds_from_stdin:

        def reader() -> None:
            for line in sys.stdin:
                lines.put(line)
            lines.put(None)

        threading.Thread(target=reader, daemon=True).start()
    else:
        lines.put("round\n")
        lines.put(None)
    all_ok = True
    rnd = 0
    while not _stop.is_set():
        try:
            line = lines.get(timeout=0.05)
        except queue.Empty:
            executor.spin_once(timeout_sec=0.0)
            continue
        if line is None:
            break
        rnd += 1
        first = p.next_seq
        t0 = _now()
        deadline = t0 + args.timeout
        next_send = t0
        while not _stop.is_set() and _now() < deadline and p.echoed_since(first) < args.count:
            if _now() >= next_send:
                p.send()
                next_send += args.interval
            executor.spin_once(timeout_sec=min(0.005, max(0.0, next_send - _now())))
        rtts = p.rtts_since(first)
        ok = len(rtts) >= args.count
        all_ok = all_ok and ok
        result = {
            "role": "ping",
            "round": rnd,
            "discovered": discovered,
            "discovery_s": round(discovery_s, 3),
            "sent": p.next_seq - first,
            "received": len(rtts),
            "ok": ok,
            "elapsed_s": round(_now() - t0, 3),
            "rtt_median_ms": round(statistics.median(rtts) * 1e3, 3) if rtts else None,
            "rtt_min_ms": round(rtts[0] * 1e3, 3) if rtts else None,
            "rtt_max_ms": round(rtts[-1] * 1e3, 3) if rtts else None,
        }
        print(json.dumps(result), flush=True)
    if _stop.is_set():
        return 2
    if rnd == 0:
        return 1
    return 0 if all_ok else 1


def run_pong(node: Node, executor: SingleThreadedExecutor, args: argparse.Namespace) -> int:
    pub = node.create_publisher(Float64, f"/{args.prefix}/pong", 10)
    echoed = 0

    def on_ping(msg: Float64) -> None:
        nonlocal echoed
        pub.publish(msg)
        echoed += 1

    node.create_subscription(Float64, f"/{args.prefix}/ping", on_ping, 10)
    deadline = _now() + args.timeout
    while not _stop.is_set() and _now() < deadline:
        executor.spin_once(timeout_sec=0.05)
    print(json.dumps({"role": "pong", "echoed": echoed}), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=("ping", "pong"), required=True)
    ap.add_argument("--count", type=int, default=20, help="echoes needed per round (ping)")
    ap.add_argument("--interval", type=float, default=0.02, help="seconds between pings")
    ap.add_argument("--timeout", type=float, default=None, help="s per round (ping, 10) / lifetime (pong, 120)")
    ap.add_argument("--discovery-timeout", type=float, default=15.0, help="ping: wait for matching, s")
    ap.add_argument("--rounds-from-stdin", action="store_true", help="ping: one round per stdin line")
    ap.add_argument("--prefix", default="rtds_ping", help="topic namespace")
    args = ap.parse_args(argv)
    if args.timeout is None:
        args.timeout = 10.0 if args.role == "ping" else 120.0

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if _early_signal.is_set():
        return 0
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node(f"ping_peer_{args.role}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if args.role == "ping":
            return run_ping(node, executor, args)
        return run_pong(node, executor, args)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()  # type: ignore[no-untyped-call]
        try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
