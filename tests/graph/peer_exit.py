"""The end of a test peer script (ring_peer.py, transfer_ends_peer.py, sample_publisher.py): stop what it
started, print its one JSON line, and give its exit status."""

from __future__ import annotations

import json
import subprocess
from typing import Any

import rclpy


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
