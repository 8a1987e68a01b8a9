"""Isolation: a publisher on another ROS_DOMAIN_ID cannot command the actuator.

A stepped run of the rig on the test's domain, while a process on another domain (same host, same discovery
range) publishes actuator and interface commands of 1 m (far beyond the limits) as fast as it can on the same
topic names. The run must be untouched (the reference, nothing rejected, every sample once) and the intruder
must never see a subscriber.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from harness import compare_with_reference, run_experiment

INTRUDER = """
import json, os, sys, time
import numpy as np
import rclpy
from trajectory_msgs.msg import JointTrajectory
from rtds_common.qos import LOOP_QOS
from rtds_common.topics import ACTUATOR_COMMAND, INTERFACE_COMMAND, JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

rclpy.init(args=[])
node = rclpy.create_node("intruder")
topics = (ACTUATOR_COMMAND, INTERFACE_COMMAND)
publishers = [node.create_publisher(JointTrajectory, topic, LOOP_QOS) for topic in topics]
sent, seen = 0, 0
end = time.monotonic() + 300.0
while time.monotonic() < end and not os.path.exists(sys.argv[1]):
    for k in range(1, 200):
        for publisher in publishers:
            publisher.publish(encode_trajectory(k * 1_000_000, np.zeros(1, np.int64), JOINT_NAME, positions=np.ones(1),
                                                velocities=np.zeros(1), accelerations=np.zeros(1)))
            sent += 1
    seen = max([seen] + [p.get_subscription_count() for p in publishers])
    time.sleep(0.01)
print(json.dumps({"sent": sent, "max_subscribers_seen": seen}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_publisher_on_another_domain_cannot_command_the_actuator(tmp_path: Path, ros_domain_id: int) -> None:
    other = ros_domain_id + 1 if ros_domain_id < 232 else ros_domain_id - 1
    env = dict(os.environ, ROS_DOMAIN_ID=str(other), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    stop = tmp_path / "stop"
    intruder = subprocess.Popen([sys.executable, "-c", INTRUDER, str(stop)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 5.0)
    finally:
        stop.touch()
        try:
            output, errors = intruder.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            intruder.kill()
            output, errors = intruder.communicate()
    run.check_completed()
    nodes = run.summary["nodes"]
    assert nodes["transfer_node"]["rejected"] == "0" and nodes["beam_node"]["rejected"] == "0"
    assert int(nodes["beam_node"]["applied"]) == 5000 + 17  # the transfer releases up to the last command + 17
    residuals = compare_with_reference(run, "paper_experiment", 0.017, "single_mode")
    assert max(residuals.values()) <= 1e-9, residuals
    lines = [line for line in output.splitlines() if line.startswith("{")]
    assert lines, errors[-2000:]
    report = json.loads(lines[-1])
    assert report["sent"] > 1000 and report["max_subscribers_seen"] == 0, report
