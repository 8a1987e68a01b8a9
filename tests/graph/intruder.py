"""Another process on the test's domain that publishes well-formed commands on a loop topic mid-run, as any
process on a shared lab network can (no DDS security in these wheels).

    intruder.py --topic interface_command --after-samples 1000 --position-m 0.0015 --duration-s 3

Waits until it has seen ``--after-samples`` samples on the topic (the run is under way), then publishes a
one-point JointTrajectory (joint ``interface``, the loop QoS, stamped now) every millisecond for
``--duration-s`` with a typed rclpy publisher, and prints one JSON line: ``{"published": N}``.
"""

from __future__ import annotations

import argparse
import time

import rclpy
from builtin_interfaces.msg import Duration as DurationMsg
from peer_exit import close_peer, report, wait_for_samples
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rtds_common.qos import LOOP_QOS
from rtds_common.topics import JOINT_NAME


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--topic", required=True)
    parser.add_argument("--after-samples", type=int, default=1000)
    parser.add_argument("--position-m", type=float, default=0.0015)
    parser.add_argument("--duration-s", type=float, default=3.0)
    parser.add_argument("--timeout-s", type=float, default=90.0)
    args = parser.parse_args()
    rclpy.init(args=[])
    node = rclpy.create_node("intruder")
    published = 0
    try:
        try:
            seen = wait_for_samples(node, args.topic, args.after_samples, args.timeout_s)
        except TimeoutError as error:  # the run did not get that far: say so (the test names it)
            return report({"error": str(error), "published": 0})
        publisher = node.create_publisher(JointTrajectory, args.topic, LOOP_QOS)
        end = time.monotonic() + args.duration_s
        while time.monotonic() < end:
            message = JointTrajectory(joint_names=[JOINT_NAME])
            message.header.stamp = node.get_clock().now().to_msg()
            message.points = [JointTrajectoryPoint(positions=[args.position_m], velocities=[0.0],
                                                   accelerations=[0.0], effort=[0.0],
                                                   time_from_start=DurationMsg())]
            publisher.publish(message)
            published += 1
            time.sleep(0.001)
        report({"published": published, "seen": seen})
    finally:
        close_peer(node)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
