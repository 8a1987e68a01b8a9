"""The monitor stream (rtds_common.monitor): the recorder republishes each recorded topic, decimated, on
``monitor/<topic>``. A plotting tool that reads it is a reader of the recorder, not of a loop node: the run
counts no extra reader, loses no sample, and the tool gets every copy the recorder sent, typed, with a reliable
or a best-effort subscription."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, run_beside_observer

from rtds_common.monitor import Decimator, monitor_topic

DURATION_S = 3.0
RATE_HZ = 20.0
#: a plotting tool on three monitor topics (typed rclpy subscriptions, one of them best effort); it counts what
#: it gets until it is stopped, then prints the counts
OBSERVER = """
import json, signal, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
rclpy.init()
node = rclpy.create_node('plotter')
counts = {}
def counter(topic):
    counts[topic] = 0
    def on_message(message):
        counts[topic] += 1
    return on_message
for msg_type, topic, reliability in ((JointTrajectory, 'monitor/actuator_command', ReliabilityPolicy.RELIABLE),
                                     (JointState, 'monitor/encoder', ReliabilityPolicy.BEST_EFFORT),
                                     (WrenchStamped, 'monitor/load_cell', ReliabilityPolicy.RELIABLE)):
    node.create_subscription(msg_type, topic, counter('/' + topic), QoSProfile(depth=10, reliability=reliability))
print('ready', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
print(json.dumps(counts), flush=True)
"""


@pytest.mark.unit
def test_the_decimator_lets_through_one_event_per_period() -> None:
    decimator = Decimator(10)
    passed = [t for t in (0, 3, 9, 10, 11, 19, 25, 26, 40) if decimator.passes(t)]
    assert passed == [0, 10, 25, 40]  # each first event at least one period after the last one let through
    with pytest.raises(ValueError, match="period_ns"):
        Decimator(0)


@pytest.mark.unit
def test_monitor_topics_are_named_after_the_recorded_ones() -> None:
    assert monitor_topic("/encoder") == monitor_topic("encoder") == "monitor/encoder"


def test_a_plotting_tool_on_the_monitor_topics_costs_the_run_nothing(tmp_path: Path, ros_domain_id: int) -> None:
    summary, lines = run_beside_observer(
        tmp_path, ros_domain_id, OBSERVER,
        ["--preset", str(CONFIG / "paper_experiment.yaml"), "--mode", "realtime", "--duration", repr(DURATION_S),
         "--monitor-rate", repr(RATE_HZ), "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"],
        linger_s=0.5)
    assert summary["ok"], summary["stop_reason"]
    recording = summary["recording"]
    assert recording["missing_commands"] == recording["missing_actuator_commands"] == 0, recording
    assert recording["missing_forces"] == 0, recording
    for name, status in summary["nodes"].items():
        assert "extra_readers" not in status, (name, status["extra_readers"])
    published = summary["monitor"]["published"]
    assert lines[0] == "ready", lines
    received = json.loads(lines[1])
    for topic, count in received.items():
        # about RATE_HZ a second while the topic carries messages (the run, plus the start probes on the loop's)
        assert RATE_HZ * (DURATION_S - 0.5) <= published[topic] <= RATE_HZ * (DURATION_S + 2.0), (topic, published)
        assert count == published[topic], (topic, received, published)  # matched before the run: every copy
