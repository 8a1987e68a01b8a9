"""recorder_node: records chosen topics into a rosbag2 bag (rtds_analysis.bag.BagWriter), raw CDR.

    ros2 run rtds_analysis recorder_node --ros-args -p bag_path:=run1 \
        -p topics:="['interface_command', 'actuator_command', 'interface_force', 'load_cell', 'encoder']"

* The recording itself is rtds_analysis.recorder.Recorder, the one rtds_experiment uses too.
* Raw subscriptions (``raw=True``): the bytes received are written as they are, no decode/encode (only
  the bytes a Fast CDR publisher sends after a JointTrajectory's or JointState's last field are dropped, so
  that rosbags reads them: rtds_analysis.bag); the message type of each topic is taken from the graph
  (like ``ros2 bag record``), waiting up to ``startup_timeout_s`` for every topic to have a publisher.
* QoS: the loop profile (RELIABLE, KEEP_LAST 1000, VOLATILE), so a reliable writer's samples are not lost
  when the recorder falls behind by less than the depth.
* Stops on SIGINT/SIGTERM (bag closed and complete), after ``duration_s`` (0 = until a signal), or when
  ``stop_on_end_marker`` and every recorded loop topic carried the rtds end-of-run marker. A killed
  recorder (SIGKILL) loses at most the last ``flush_period_s`` (see rtds_analysis.bag).
* The monitor stream (``monitor_rate_hz``, rtds_common.monitor): each recorded topic again on
  ``monitor/<topic>``, at most that many messages a second, for plots and ``ros2 topic echo``.
* An existing ``bag_path`` is refused (exit 2, one line): nothing is ever overwritten.
* Final counts per topic on /diagnostics ("finished", key ``count.<topic>``).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile

from rtds_analysis.bag import STORAGES, BagError, BagWriter
from rtds_analysis.recorder import Recorder
from rtds_common.monitor import DEFAULT_MONITOR_RATE_HZ
from rtds_common.qos import LOOP_QOS
from rtds_common.runtime import DiagnosticsPublisher, LeanLoop, ParameterSpec, declare_parameters, run_node
from rtds_common.topics import ACTUATOR_COMMAND, ENCODER, INTERFACE_COMMAND, INTERFACE_FORCE, LOAD_CELL
from rtds_core.validation import ParameterError

LOOP_TOPICS = (INTERFACE_COMMAND, ACTUATOR_COMMAND, INTERFACE_FORCE)
DEFAULT_TOPICS = [*LOOP_TOPICS, LOAD_CELL, ENCODER]
END_GRACE_S = 0.3  # after the stop condition: record until nothing arrived for this long
SPECS = (
    ParameterSpec("bag_path", "", "folder of the new bag (must not exist)"),
    ParameterSpec("storage", "mcap", "rosbag2 storage: 'mcap' (default) or 'sqlite3'"),
    ParameterSpec("flush_period_s", 1.0, "MCAP: write the pending chunk at least this often (s): the crash bound",
                  0.01, 60.0),
    ParameterSpec("duration_s", 0.0, "stop after this long (s); 0 = until SIGINT/SIGTERM or the end marker",
                  0.0, 1e7),
    ParameterSpec("stop_on_end_marker", True, "stop once every recorded loop topic carried the end-of-run marker"),
    ParameterSpec("startup_timeout_s", 30.0, "give up if a topic has no publisher within this time (s)", 0.1, 3600.0),
    ParameterSpec("monitor_rate_hz", DEFAULT_MONITOR_RATE_HZ,
                  "republish each recorded topic at most this often on monitor/<topic> (Hz; 0: off): what plots and "
                  "ros2 topic echo should read instead of the loop topics (rtds_common.monitor)", 0.0, 1e6),
    ParameterSpec("queue_depth", 10000,
                  "subscription history per topic (messages): absorbs the recorder's stalls (a chunk written, "
                  "the GC); the loop's own QoS is unchanged (reliable, volatile)", 1, 1000000),
)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder_node")
        self.options: dict[str, Any] = declare_parameters(self, SPECS)
        topics = self.declare_parameter("topics", DEFAULT_TOPICS).value
        if not topics or not all(isinstance(t, str) and t for t in topics):
            raise ParameterError(f"parameter topics must be a non-empty list of topic names, got {topics!r}")
        self.topics = [self.resolve_topic_name(t) for t in topics]
        if not self.options["bag_path"]:
            raise ParameterError("parameter bag_path is required (folder of the new bag)")
        if self.options["storage"] not in STORAGES:
            raise ParameterError(
                f"parameter storage must be one of {sorted(STORAGES)}, got {self.options['storage']!r}")
        try:  # refuse an existing path before anything else
            self.bag = BagWriter(self.options["bag_path"], self.options["storage"], self.options["flush_period_s"])
        except BagError as error:
            raise ParameterError(f"parameter bag_path: {error}") from None
        self.loop = LeanLoop(self)
        self.recorder = Recorder(self, self.loop, float(self.options["monitor_rate_hz"]))
        self.recorder.begin(self.bag)
        self.diagnostics = DiagnosticsPublisher(self, "recorder_node")
        self.loop_topics = {self.resolve_topic_name(t) for t in LOOP_TOPICS} & set(self.topics)
        self.failure: str | None = None

    def _types(self) -> dict[str, str]:
        return {name: types[0] for name, types in self.get_topic_names_and_types() if types}

    def run(self) -> int:
        deadline = time.monotonic() + float(self.options["startup_timeout_s"])
        types = self._types()
        while any(t not in types for t in self.topics) and time.monotonic() < deadline and self.context.ok():
            time.sleep(0.05)
            types = self._types()
        missing = [t for t in self.topics if t not in types]
        if missing:
            self.failure = f"no publisher for {missing[0]} within startup_timeout_s"
            self.get_logger().error(self.failure)
        else:
            for topic in self.topics:
                self._subscribe(topic, types[topic])
            self.get_logger().info(f"recording {len(self.topics)} topics into {self.bag.path}")
            self._record()
        self.bag.close()
        values: dict[str, Any] = {"bag": str(self.bag.path), "storage": self.bag.storage,
                                  **{f"count.{t}": n for t, n in self.bag.counts.items()}}
        self.diagnostics.publish(DiagnosticStatus.OK if self.failure is None else DiagnosticStatus.ERROR,
                                 "finished" if self.failure is None else self.failure, values)
        self.diagnostics.wait_for_all_acked(2.0)
        return 0 if self.failure is None else 1

    def _subscribe(self, topic: str, msgtype: str) -> None:
        qos = QoSProfile(reliability=LOOP_QOS.reliability, durability=LOOP_QOS.durability,
                         history=LOOP_QOS.history, depth=int(self.options["queue_depth"]))
        self.recorder.subscribe(topic, msgtype, qos, offered_depth=LOOP_QOS.depth,
                                end_marked=topic in self.loop_topics)

    def _record(self) -> None:
        duration = float(self.options["duration_s"])
        stop_at = time.monotonic() + duration if duration > 0 else float("inf")
        on_end = bool(self.options["stop_on_end_marker"]) and bool(self.loop_topics)
        while time.monotonic() < stop_at:
            if not self.loop.spin_once(0.05):
                return  # SIGINT/SIGTERM: close the bag
            self.bag.flush_if_due()
            if on_end and self.recorder.ended >= self.loop_topics:
                break
        # Drain: other topics' last messages may still be arriving (no order across topics).
        while True:
            before = self.recorder.received
            if not self.loop.spin_once(END_GRACE_S) or self.recorder.received == before:
                break

    def close(self) -> None:
        self.bag.close()
        self.loop.close()


def main(argv: list[str] | None = None) -> int:
    return run_node("recorder_node", RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())
