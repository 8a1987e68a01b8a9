"""An observer next to a running rtds graph, as a user would start one (bench_graph.py, part "observers").

    observer_peer.py full|best_effort|full_udp|unread|monitor|parameters|cpu

* ``full``: a plain typed rclpy subscriber on the six recorded topics (what ``ros2 topic echo``, a plotting tool
  or a websocket bridge does), reliable, depth 10, spun by rclpy's SingleThreadedExecutor;
* ``best_effort``: the same with best-effort subscriptions;
* ``full_udp``: ``full`` in a participant without Fast DDS's shared-memory transport (FASTDDS_BUILTIN_TRANSPORTS=
  UDPv4): the loop nodes reach it over UDP loopback, and no memory or lock is shared with it;
* ``unread``: the reliable subscriptions of ``full``, never spun: DDS delivers every sample to this process and
  its history, and no Python code runs for it (the delivery's cost without the observer's CPU);
* ``cpu``: no ROS at all, a busy loop at normal priority (the observer's CPU without the delivery);
* ``monitor``: the same subscriber on the recorder's ``monitor/<topic>`` copies (rtds_common.monitor);
* ``parameters``: no subscription; asks each loop node's ``get_parameters`` service for ``sample_period_s``
  ten times a second (the parameter services answer during a run).

Runs until SIGINT, then prints one JSON line: messages per topic, answers, its own CPU seconds and wall time.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import sys
import time

import rclpy
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import GetParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

TOPICS = ((JointTrajectory, "interface_command"), (JointTrajectory, "actuator_command"),
          (JointTrajectory, "interface_force"), (WrenchStamped, "load_cell"), (JointState, "encoder"),
          (JointState, "beam_profile"))
LOOP_NODES = ("msd_node", "transfer_node", "beam_node")
QUERY_PERIOD_S = 0.1
KINDS = ("full", "best_effort", "full_udp", "unread", "monitor", "parameters", "cpu")


def report(kind: str, started: float, counts: dict[str, int] | None = None, answers: int = 0) -> int:
    """Print the one JSON line: what it received, its CPU seconds and wall time since ``started``."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({"kind": kind, "counts": counts or {}, "answers": answers, "wall_s": time.monotonic() - started,
                      "cpu_s": usage.ru_utime + usage.ru_stime}), flush=True)
    return 0


def main(kind: str) -> int:
    # SIGINT ends it even when its parent started it with SIGINT ignored (a background job of a shell script)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if kind not in KINDS:
        print(f"observer_peer: error: kind must be one of {', '.join(KINDS)}, got {kind!r}", file=sys.stderr)
        return 2
    if kind == "cpu":
        print("ready", flush=True)
        started = time.monotonic()
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                sum(range(1000))
        return report(kind, started)
    if kind == "full_udp":
        os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"  # read by Fast DDS when the participant is made
    rclpy.init()
    node = rclpy.create_node("observer")
    counts: dict[str, int] = {}
    answers = [0]

    def counter(topic: str):  # type: ignore[no-untyped-def]
        counts[topic] = 0

        def on_message(message: object) -> None:
            counts[topic] += 1
        return on_message

    if kind == "parameters":
        clients = [node.create_client(GetParameters, f"/{name}/get_parameters") for name in LOOP_NODES]

        def ask() -> None:
            for client in clients:
                if client.service_is_ready():
                    future = client.call_async(GetParameters.Request(names=["sample_period_s"]))
                    future.add_done_callback(lambda _: answers.__setitem__(0, answers[0] + 1))
        node.create_timer(QUERY_PERIOD_S, ask)
    else:
        reliability = ReliabilityPolicy.BEST_EFFORT if kind == "best_effort" else ReliabilityPolicy.RELIABLE
        for msg_type, topic in TOPICS:
            name = f"monitor/{topic}" if kind == "monitor" else topic
            node.create_subscription(msg_type, name, counter(name), QoSProfile(depth=10, reliability=reliability))
    print("ready", flush=True)
    started = time.monotonic()
    if kind == "unread":
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(1.0)
        return report(kind, started)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        executor.spin()
    return report(kind, started, counts, answers[0])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
