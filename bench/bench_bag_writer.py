"""A/B of the recorder's bag writing: rtds_analysis.bag.BagWriter.write against rosbags' public Writer.write.

    .venv/bin/python bench/bench_bag_writer.py [--messages N] [--rounds R]

Both write the same N messages (the recorder benchmark's three topics in turn: interface_command and
interface_force as the codec writes them, encoder as JointState) into a new MCAP bag, each cut at its last
field as BagWriter does (bag.MESSAGE_LENGTH), timestamps 1 ms apart per sample; the two ways alternate for R
rounds in one process (this shared machine's speed drifts). Reported: the median time per message of each
way, messages/s, and the difference per message. The time is what the recorder's write costs on top of
taking the message from DDS; the whole recorder's figure is bench_analysis.py's recorder part.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

TOPICS = (("/interface_command", "trajectory_msgs/msg/JointTrajectory"),
          ("/interface_force", "trajectory_msgs/msg/JointTrajectory"), ("/encoder", "sensor_msgs/msg/JointState"))


def messages(count: int) -> list[tuple[str, int, bytes]]:
    from rtds_common.sensor_codec import JointStateEncoder
    from rtds_common.trajectory_codec import encode_one_point

    encoder = JointStateEncoder("interface")
    out: list[tuple[str, int, bytes]] = []
    for i in range(count // 3 + 1):
        stamp, x = i * 1_000_000, float(np.sin(i * 1e-3))
        out += [("/interface_command", stamp, encode_one_point(stamp, 0, "interface", x, x, x)),
                ("/interface_force", stamp, encode_one_point(stamp - 17_000_000, 17_000_000, "interface", x,
                                                             effort=x)),
                ("/encoder", stamp, encoder.encode(stamp, x, 0.0))]
    return out[:count]


def write_bag_writer(path: Path, batch: list[tuple[str, int, bytes]]) -> float:
    """Seconds BagWriter.write takes for ``batch`` (the bag is closed outside the timing)."""
    from rtds_analysis.bag import BagWriter

    bag = BagWriter(path)
    for topic, msgtype in TOPICS:
        bag.add_topic(topic, msgtype)
    started = time.perf_counter()
    for topic, stamp, data in batch:
        bag.write(topic, stamp, data)
    elapsed = time.perf_counter() - started
    bag.close()
    return elapsed


def write_rosbags(path: Path, batch: list[tuple[str, int, bytes]]) -> float:
    """Seconds rosbags' public Writer.write takes for ``batch``, with BagWriter's cut at the last field."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from rtds_analysis.bag import MESSAGE_LENGTH, typestore

    types = typestore()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections = {topic: writer.add_connection(topic, msgtype, typestore=types) for topic, msgtype in TOPICS}
    lengths = {topic: MESSAGE_LENGTH[msgtype] for topic, msgtype in TOPICS}
    started = time.perf_counter()
    for topic, stamp, data in batch:
        end = lengths[topic](data)
        if end is not None and end < len(data):
            data = data[:end]
        writer.write(connections[topic], stamp, data)
    elapsed = time.perf_counter() - started
    writer.close()
    return elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--messages", type=int, default=300_000)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args(argv)
    batch = messages(args.messages)
    ways: dict[str, Callable[[Path, list[tuple[str, int, bytes]]], float]] = {
        "BagWriter.write": write_bag_writer, "rosbags Writer.write": write_rosbags}
    times: dict[str, list[float]] = {name: [] for name in ways}
    with tempfile.TemporaryDirectory(prefix="rtds_bench_bag_writer_") as folder:
        for number in range(args.rounds):
            for name, way in ways.items():
                times[name].append(way(Path(folder) / f"{number}_{len(times[name])}_{name.split()[0]}", batch))
    medians = {name: statistics.median(values) / args.messages for name, values in times.items()}
    for name, per_message in medians.items():
        print(f"{name}: {per_message * 1e6:.2f} us per message (median of {args.rounds}), "
              f"{1.0 / per_message:.0f} msg/s", file=sys.stdout)
    fast, public = medians["BagWriter.write"], medians["rosbags Writer.write"]
    print(f"rosbags' public Writer.write costs {(public - fast) * 1e6:.2f} us more per message ({public / fast:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
