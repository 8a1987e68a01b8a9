"""The end of a real-time run: each deadline-driven node publishes its end marker before its end-of-run
bookkeeping (the tick statistics).

Why: a downstream node's real-time watchdog allows watchdog_timeout_s (default 10 sample periods) between
two messages, the end marker included. The statistics of a long run take longer than that (transfer_node:
17 ms for the 60 000 ticks of a 60 s run at 1 kHz, BENCHMARKS.md section 6), so a node that computed them
first made beam_node stop every such run with "watchdog: no message from transfer_node" after its last
sample. The graph tests cannot see this: their runs are short and their watchdog is generous
(conftest.TEST_WATCHDOG_TIMEOUT_S).

How: the installed node class runs in a subprocess (its own ROS context, the test's domain, a private
/dev/shm) with ``TickTimer.wait`` ending the deadline loop at its first tick, ``TickTimer.summary`` and
``publish_end`` recording when they are called; the node's own ``run()`` does the rest.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from harness import CONFIG, PYTHON, run_isolated

_ORDER_CODE = """
import json, sys, time
import rclpy
from rtds_common import tick_timer
a = json.loads(sys.argv[1])
events = []
tick_timer.TickTimer.wait = lambda self, k: None  # the deadline loop ends at its first tick
statistics = tick_timer.TickTimer.summary
def summary(self):
    events.append("statistics")
    return statistics(self)
tick_timer.TickTimer.summary = summary
if a["node"] == "transfer_node":
    from rtds_transfer.transfer_node import TransferNode as Node
else:
    from rtds_msd_model.msd_node import MsdNode as Node
rclpy.init(args=["node", "--ros-args", "--params-file", a["preset"], "-p", "mode:=realtime",
                 "-p", "realtime.sched_priority:=0"])
node = Node()
node.trigger_configure()
node.wait_for_peers = lambda *peers: True
node.start_handshake = lambda publisher: {}
node.publish_end = lambda publisher, aborted=False: events.append("end marker")
node.epoch_ns = time.time_ns()  # transfer_node: the first command has come
node.end_seen = True  # msd_node: the peers' end markers have come
node.run()
node.close()
node.destroy_node()
rclpy.try_shutdown()
print(json.dumps(events))
"""


@pytest.mark.parametrize("node", ["transfer_node", "msd_node"])
def test_the_end_marker_comes_before_the_statistics(node: str, tmp_path: Path, ros_domain_id: int) -> None:
    arguments = {"node": node, "preset": str(CONFIG / "paper_experiment.yaml")}
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = run_isolated([str(PYTHON), "-c", _ORDER_CODE, json.dumps(arguments)], 60.0, env=env,
                          listing=tmp_path / "shm.txt")
    lines = [line for line in result.stdout.splitlines() if line.startswith("[")]
    assert lines, f"{node}: no result\nstderr tail: {result.stderr[-2000:]}"
    assert json.loads(lines[-1]) == ["end marker", "statistics"], result.stderr[-2000:]
    assert not result.leftovers and not result.shm_left
