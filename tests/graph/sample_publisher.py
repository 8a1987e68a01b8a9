"""Publishes the rtds sample topics at a fixed rate for a recorder test, and counts what it published.

    sample_publisher.py --rate-hz 1000 --duration-s 60 [--min-subscribers 1]

Waits until every topic has ``--min-subscribers`` matched readers, then publishes, every 1/rate s (deadline
driven), one message on each of ``interface_command`` (trajectory_msgs/JointTrajectory, one point,
positions = [i]), ``load_cell`` (geometry_msgs/WrenchStamped, force.z = i) and ``encoder``
(sensor_msgs/JointState, position = i), then the rtds end-of-run marker on interface_command, waits until
every reader acknowledged everything, and prints one JSON line: ``{"published": {topic: count}, ...,
"cpu_s": CPU seconds of this process (all threads) while publishing}``. Just before the first tick it prints
``{"started": true}`` (a benchmark samples the recorder's CPU time there).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from peer_exit import close_peer, report
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from rtds_common.qos import LOOP_QOS
from rtds_common.sensor_codec import JointStateEncoder, WrenchStampedEncoder
from rtds_common.topics import ENCODER, INTERFACE_COMMAND, JOINT_NAME, LOAD_CELL
from rtds_common.trajectory_codec import encode_trajectory


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--duration-s", type=float, required=True)
    parser.add_argument("--min-subscribers", type=int, default=1)
    parser.add_argument("--timeout-s", type=float, default=60.0, help="for the matching")
    args = parser.parse_args()
    rclpy.init(args=[])
    node = rclpy.create_node("sample_publisher")
    publishers = {INTERFACE_COMMAND: node.create_publisher(JointTrajectory, INTERFACE_COMMAND, LOOP_QOS),
                  LOAD_CELL: node.create_publisher(WrenchStamped, LOAD_CELL, LOOP_QOS),
                  ENCODER: node.create_publisher(JointState, ENCODER, LOOP_QOS)}
    wrench, joint_state = WrenchStampedEncoder("load_cell"), JointStateEncoder(JOINT_NAME)
    counts = dict.fromkeys(publishers, 0)
    result: dict[str, object] = {}
    try:
        deadline = time.monotonic() + args.timeout_s
        while any(p.get_subscription_count() < args.min_subscribers for p in publishers.values()):
            if time.monotonic() > deadline:
                raise TimeoutError("recorder not matched")
            time.sleep(0.01)
        time.sleep(0.5)  # the recorder subscribes topic by topic: let it finish matching all of them
        period_ns = round(1e9 / args.rate_hz)
        total = round(args.duration_s * args.rate_hz)
        print(json.dumps({"started": True}), flush=True)
        usage = resource.getrusage(resource.RUSAGE_SELF)
        start = time.monotonic_ns()
        late = 0
        one = np.zeros(1, np.int64)
        for i in range(total):
            due = start + i * period_ns
            while (now := time.monotonic_ns()) < due:
                if due - now > 300_000:
                    time.sleep((due - now - 200_000) / 1e9)
            late += int(now - due > period_ns)
            stamp = time.time_ns()
            command = encode_trajectory(stamp, one, JOINT_NAME, positions=np.array([float(i)]))
            publishers[INTERFACE_COMMAND].publish(command)
            publishers[LOAD_CELL].publish(wrench.encode(stamp, 0.0, 0.0, float(i)))
            publishers[ENCODER].publish(joint_state.encode(stamp, float(i), 0.0))
            for topic in counts:
                counts[topic] += 1
        elapsed = (time.monotonic_ns() - start) / 1e9
        end = resource.getrusage(resource.RUSAGE_SELF)
        cpu_s = (end.ru_utime - usage.ru_utime) + (end.ru_stime - usage.ru_stime)
        publishers[INTERFACE_COMMAND].publish(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME))
        acked = all(p.wait_for_all_acked(Duration(seconds=10)) for p in publishers.values())
        result = {"published": counts, "elapsed_s": elapsed, "late_ticks": late, "all_acked": acked,
                  "cpu_s": cpu_s}
    except TimeoutError as error:
        result = {"error": str(error)}
    finally:
        close_peer(node)
    return report(result)


if __name__ == "__main__":
    sys.exit(main())
