"""The start and end of a test peer script (ring_peer.py, transfer_ends_peer.py, sample_publisher.py, intruder.py,
parameter_client.py): wait until a run is under way; stop what it started, print its one JSON line, and give its
exit status."""

from __future__ import annotations

import json
import subprocess
from typing import Any

import rclpy


def wait_for_samples(node: Any, topic: str, count: int, timeout_s: float) -> int:
    """Take ``topic`` (the loop QoS) until ``count`` samples came (the points of its messages: start probes and
    markers carry none): the run is under way. Returns how many came; TimeoutError otherwise."""
    from trajectory_msgs.msg import JointTrajectory

    from rtds_common.qos import LOOP_QOS
    from rtds_common.runtime import LeanLoop
    from rtds_common.trajectory_codec import decode_trajectory

    seen = [0]

    def on_message(data: bytes) -> None:
        seen[0] += decode_trajectory(data).size

    loop = LeanLoop(node)
    loop.subscribe_raw(JointTrajectory, topic, on_message, LOOP_QOS)
    try:
        if not loop.spin_until(lambda: seen[0] >= count, timeout_s):
            raise TimeoutError(f"saw {seen[0]} samples on {topic} within {timeout_s} s")
    finally:
        loop.close()
    return seen[0]


def close_peer(node: Any, loop: Any = None, child: subprocess.Popen[bytes] | None = None) -> None:
    """Kill the node under test if it is still running, then close the peer's ROS side."""
    if child is not None and child.poll() is None:
        child.kill()
        child.wait()
    if loop is not None:
        loop.close()
    node.destroy_node()
    rclpy.try_shutdown()


def report(result: dict[str, Any]) -> int:
    print(json.dumps(result), flush=True)
    return 0 if "error" not in result else 1
