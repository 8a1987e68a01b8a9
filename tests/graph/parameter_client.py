"""Asks running nodes for a parameter and their lifecycle state over the standard services, as ``ros2 param get``
and ``ros2 lifecycle get`` do.

    parameter_client.py --after-samples 1000 --name transfer.delay_s /msd_node /transfer_node /beam_node

Waits until it has seen ``--after-samples`` samples on ``interface_command`` (the run is under way), then
calls ``rcl_interfaces/srv/GetParameters`` and ``lifecycle_msgs/srv/GetState`` on each node in turn and prints
one JSON line: ``{"answers": {node: {"value": double value or null, "seconds": time to the parameter's answer or
null, "state": the lifecycle state's label or null}}}``.
"""

from __future__ import annotations

import argparse
import time

import rclpy
from lifecycle_msgs.srv import GetState
from peer_exit import close_peer, report, wait_for_samples
from rcl_interfaces.srv import GetParameters

from rtds_common.topics import INTERFACE_COMMAND


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("nodes", nargs="+")
    parser.add_argument("--name", required=True)
    parser.add_argument("--after-samples", type=int, default=1000)
    parser.add_argument("--answer-timeout-s", type=float, default=4.0)
    parser.add_argument("--timeout-s", type=float, default=90.0)
    args = parser.parse_args()
    rclpy.init(args=[])
    node = rclpy.create_node("parameter_client")
    answers: dict[str, dict[str, float | None]] = {}
    try:
        seen = wait_for_samples(node, INTERFACE_COMMAND, args.after_samples, args.timeout_s)
        for name in args.nodes:
            client = node.create_client(GetParameters, f"{name}/get_parameters")
            started = time.monotonic()
            value: float | None = None
            seconds: float | None = None
            if client.wait_for_service(timeout_sec=args.answer_timeout_s):
                future = client.call_async(GetParameters.Request(names=[args.name]))
                rclpy.spin_until_future_complete(node, future, timeout_sec=args.answer_timeout_s)
                if future.done() and future.result() is not None and future.result().values:
                    value, seconds = future.result().values[0].double_value, time.monotonic() - started
            node.destroy_client(client)
            states = node.create_client(GetState, f"{name}/get_state")
            state: str | None = None
            if states.wait_for_service(timeout_sec=args.answer_timeout_s):
                future = states.call_async(GetState.Request())
                rclpy.spin_until_future_complete(node, future, timeout_sec=args.answer_timeout_s)
                if future.done() and future.result() is not None:
                    state = future.result().current_state.label
            node.destroy_client(states)
            answers[name] = {"value": value, "seconds": seconds, "state": state}
        report({"answers": answers, "seen": seen})
    finally:
        close_peer(node)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
