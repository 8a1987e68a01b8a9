"""rtds_common.runtime.LeanLoop: a subscription made with ``wake=False`` does not wake the loop, and its messages
are taken at every wake-up, before the messages of the subscriptions that woke it.

transfer_node's stepped force check relies on both: it must not cost a wake-up per sample, and a force must be
checked before the next command moves the actuator. Run in a subprocess (its own ROS context on the test's
domain, a private /dev/shm): one node publishes std_msgs/String on two topics, a LeanLoop of another node
subscribes to one of them with wake=False.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from harness import PYTHON, run_isolated

_LOOP_CODE = """
import json, time
import rclpy
from std_msgs.msg import String
from rclpy.serialization import deserialize_message
from rtds_common.runtime import LeanLoop
rclpy.init(args=[])
sender = rclpy.create_node("sender")
receiver = rclpy.create_node("receiver")
loop = LeanLoop(receiver)
events = []
loop.subscribe_raw(String, "woken", lambda data: events.append(("woken", deserialize_message(data, String).data)))
loop.subscribe_raw(String, "polled", lambda data: events.append(("polled", deserialize_message(data, String).data)),
                   wake=False)
woken, polled = sender.create_publisher(String, "woken", 10), sender.create_publisher(String, "polled", 10)
deadline = time.monotonic() + 20.0
while not (loop.inputs_matched() and woken.get_subscription_count() and polled.get_subscription_count()):
    assert time.monotonic() < deadline, "not matched"
    time.sleep(0.01)
time.sleep(0.5)
result = {}
polled.publish(String(data="f1"))
time.sleep(0.2)  # delivered, waiting in the reader
started = time.monotonic()
loop.spin_once(0.5)  # only the polled topic has a message: the wait runs to its timeout, then takes it
result["alone_waited_s"] = time.monotonic() - started
result["alone"] = list(events)
events.clear()
polled.publish(String(data="f2"))
woken.publish(String(data="c2"))
time.sleep(0.2)
started = time.monotonic()
loop.spin_once(5.0)  # the woken topic wakes it at once; the polled message is handled first
result["both_waited_s"] = time.monotonic() - started
result["both"] = list(events)
loop.close()
receiver.destroy_node()
sender.destroy_node()
rclpy.try_shutdown()
print(json.dumps(result))
"""


def test_a_polled_subscription_does_not_wake_the_loop_and_is_taken_first(tmp_path: Path, ros_domain_id: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    run = run_isolated([str(PYTHON), "-c", _LOOP_CODE], 60.0, env=env, listing=tmp_path / "shm.txt")
    lines = [line for line in run.stdout.splitlines() if line.startswith("{")]
    assert run.returncode == 0 and lines, run.stderr[-3000:]
    result = json.loads(lines[-1])
    assert result["alone_waited_s"] >= 0.45, result  # not woken by the polled message
    assert result["alone"] == [["polled", "f1"]], result  # ... but taken at the timeout
    assert result["both_waited_s"] < 2.0, result  # woken by the other one
    assert result["both"] == [["polled", "f2"], ["woken", "c2"]], result  # polled first
    assert not run.leftovers and not run.shm_left
