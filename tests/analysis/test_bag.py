"""rtds_analysis.bag: raw CDR in, a standard rosbag2 bag out; read back by three independent readers.

* rosbags' Reader (the library the writer uses) and the ``mcap`` library with ``mcap-ros2-support``'s
  decoder (independent of rosbags: its own MCAP parser and its own CDR decoder working from the
  message definitions stored in the bag) must both give back every message, bytes and values.
  rosbags' CDR decoder reads the values too (the codec's bytes end with the last field).
* metadata.yaml has what ``ros2 bag info`` reads (version 9, storage, counts per topic, QoS).
* A killed writer (SIGKILL of a child process) loses at most ``flush_period_s`` of messages, and
  ``recover_bag`` turns what is left into a complete bag whose messages are an exact prefix of those written.
* ``rtds_analyze`` on a truncated bag (a complete bag's MCAP file cut in the middle) says so in its last line,
  with the exact ``rtds_bag_recover`` command, and that command recovers the bag.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from rtds_analysis.bag import BagError, BagWriter, iter_raw_mcap, open_reader, recover_bag, reliable_keep_last_qos
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import decode_trajectory, encode_trajectory

TYPES = get_typestore(Stores.ROS2_JAZZY)
TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
WRENCH = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"


def wrench_bytes(i: int) -> bytes:
    Wrench = TYPES.types[WRENCH]
    Header = TYPES.types["std_msgs/msg/Header"]
    Time = TYPES.types["builtin_interfaces/msg/Time"]
    Vector3 = TYPES.types["geometry_msgs/msg/Vector3"]
    WrenchBody = TYPES.types["geometry_msgs/msg/Wrench"]
    message = Wrench(header=Header(stamp=Time(sec=i, nanosec=7), frame_id="load_cell"),
                     wrench=WrenchBody(force=Vector3(x=0.0, y=0.0, z=0.5 * i), torque=Vector3(x=0.0, y=0.0, z=0.0)))
    return bytes(TYPES.serialize_cdr(message, WRENCH))


def command_bytes(i: int) -> bytes:
    return encode_trajectory(i * 1_000_000, np.zeros(1, np.int64), JOINT_NAME, positions=np.array([0.001 * i]),
                             velocities=np.array([0.1 * i]), accelerations=np.array([-1.0 * i]))


def write_bag(path: Path, n: int, storage: str = "mcap") -> dict[str, list[bytes]]:
    written: dict[str, list[bytes]] = {"/interface_command": [], "/load_cell": []}
    bag = BagWriter(path, storage, flush_period_s=0.05)
    bag.add_topic("/interface_command", TRAJECTORY, reliable_keep_last_qos(1000))
    bag.add_topic("/load_cell", WRENCH, reliable_keep_last_qos(1000))
    for i in range(n):
        for topic, data in (("/interface_command", command_bytes(i)), ("/load_cell", wrench_bytes(i))):
            bag.write(topic, 1_000_000_000 + i * 1_000_000, data)
            written[topic].append(data)
    bag.close()
    return written


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbags_reads_back_every_message_byte_for_byte(tmp_path: Path, storage: str) -> None:
    written = write_bag(tmp_path / "bag", 3000, storage)
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 6000
        read: dict[str, list[bytes]] = {t: [] for t in written}
        for connection, _, data in reader.messages():
            read[connection.topic].append(bytes(data))
        assert {c.topic: c.msgtype for c in reader.connections} == {"/interface_command": TRAJECTORY,
                                                                   "/load_cell": WRENCH}
    assert read == written
    assert TYPES.deserialize_cdr(read["/load_cell"][5], WRENCH).wrench.force.z == 2.5
    assert TYPES.deserialize_cdr(read["/interface_command"][5], TRAJECTORY).points[0].accelerations[0] == -5.0


def test_the_mcap_fast_path_writes_the_file_rosbags_writes(tmp_path: Path) -> None:
    """Byte for byte: BagWriter's own message records against rosbags' Writer.write for the same calls (three
    topics, stamps out of order, flushes and full 1 MiB chunks on the way)."""
    rng = np.random.default_rng(11)
    calls = [(("/interface_command", "/load_cell", "/big")[i % 3], 1_000_000_000 + int(rng.integers(-5, 5)) * 1000
              + i * 1_000_000, command_bytes(i) if i % 3 == 0 else wrench_bytes(i) if i % 3 == 1 else
              bytes(rng.integers(0, 256, int(rng.integers(1, 8000)), dtype=np.uint8))) for i in range(3000)]
    bags = []
    for name, fast in (("fast", True), ("rosbags", False)):
        (tmp_path / name).mkdir()
        bag = BagWriter(tmp_path / name / "bag")  # one bag name: the MCAP's metadata record holds it
        assert bag._mcap is not None
        if not fast:
            bag._mcap = None  # every message through rosbags' Writer.write
        for topic, msgtype in (("/interface_command", TRAJECTORY), ("/load_cell", WRENCH), ("/big", WRENCH)):
            bag.add_topic(topic, msgtype, reliable_keep_last_qos(1000))
        for i, (topic, stamp, data) in enumerate(calls):
            bag.write(topic, stamp, data)
            if i in (5, 6, 1500):
                bag.flush()
        bag.close()
        bags.append(tmp_path / name / "bag")
    fast_bag, reference = bags
    assert (fast_bag / "bag.mcap").read_bytes() == (reference / "bag.mcap").read_bytes()
    assert (fast_bag / "metadata.yaml").read_text() == (reference / "metadata.yaml").read_text()
    assert sum(len(data) for _, _, data in calls) > 3 * 2**20  # several chunks closed at the limit


def test_what_a_fast_cdr_publisher_sends_is_written_so_that_rosbags_reads_it(tmp_path: Path) -> None:
    """rclpy's serialize_message (Fast CDR's whole buffer, what any ROS 2 Jazzy publisher sends) of a
    multi-point JointTrajectory and of JointStates with an empty last sequence: rosbags, mcap_ros2 and rclpy
    read every message of the bag to the message published; rtds's own bytes are written unchanged."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    messages: list[tuple[str, str, Any]] = []
    for n in (1, 2, 17):
        trajectory = JointTrajectory(joint_names=[JOINT_NAME])
        trajectory.header.frame_id = "rtds"
        for i in range(n):
            point = JointTrajectoryPoint(positions=[0.5 * i], velocities=[-1.0 * i], accelerations=[2.0 + i])
            point.time_from_start.nanosec = 1_000_000 * i
            trajectory.points.append(point)
        messages.append(("/actuator_command", TRAJECTORY, trajectory))
    for names, efforts in ((["tip"], 0), (["a", "bc"], 0), (["x=0.1000m"], 1)):
        state = JointState(name=names, position=[0.25] * len(names), velocity=[-0.5] * len(names),
                           effort=[1.5] * efforts)
        state.header.stamp.sec = 3
        messages.append(("/encoder", JOINT_STATE, state))
    sent = [bytes(serialize_message(message)) for _, _, message in messages]
    own = command_bytes(7)
    refused = 0
    for data, (_, msgtype, _) in zip(sent, messages, strict=True):
        try:
            TYPES.deserialize_cdr(data, msgtype)
        except Exception:
            refused += 1
    assert refused >= 4  # what the bag would hold if written as received
    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/actuator_command", TRAJECTORY)
    bag.add_topic("/encoder", JOINT_STATE)
    bag.add_topic("/interface_command", TRAJECTORY)
    for i, (data, (topic, _, _)) in enumerate(zip(sent, messages, strict=True)):
        bag.write(topic, 1000 + i, data)
    bag.write("/interface_command", 2000, own)
    bag.close()
    reader = open_reader(tmp_path / "bag")
    stored = [(connection.topic, bytes(raw)) for connection, _, raw in reader.messages()]
    reader.close()
    assert stored[-1] == ("/interface_command", own)
    classes = {TRAJECTORY: JointTrajectory, JOINT_STATE: JointState}
    for (topic, data), (sent_topic, msgtype, message), original in zip(stored, messages, sent, strict=False):
        assert topic == sent_topic and original.startswith(data)  # the message, without what follows it
        assert deserialize_message(data, classes[msgtype]) == message
        decoded = TYPES.deserialize_cdr(data, msgtype)
        if msgtype == TRAJECTORY:
            assert [p.accelerations.tolist() for p in decoded.points] == [list(p.accelerations) for p in message.points]
        else:
            assert decoded.name == list(message.name) and decoded.effort.tolist() == list(message.effort)
    factory = DecoderFactory()
    with next((tmp_path / "bag").glob("*.mcap")).open("rb") as stream:
        for schema, channel, record in make_reader(stream).iter_messages():
            decoder = factory.decoder_for(channel.message_encoding, schema)
            assert decoder is not None
            decoder(bytes(record.data))


def test_mcap_library_and_its_ros2_decoder_read_the_bag(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    written = write_bag(tmp_path / "bag", 2000)
    mcap_files = list((tmp_path / "bag").glob("*.mcap"))
    assert len(mcap_files) == 1
    with mcap_files[0].open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 4000
        forces, positions = [], []
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            if channel.topic == "/load_cell":
                forces.append(decoded.wrench.force.z)
            else:
                positions.append(decoded.points[0].positions[0])
                assert bytes(message.data) == written["/interface_command"][len(positions) - 1]
    np.testing.assert_array_equal(forces, 0.5 * np.arange(2000))
    np.testing.assert_array_equal(positions, [decode_trajectory(d).positions[0] for d in written["/interface_command"]])


def test_metadata_yaml_has_what_ros2_bag_info_reads(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", 100)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 200
    assert len(info["relative_file_paths"]) == 1 and (tmp_path / "bag" / info["relative_file_paths"][0]).is_file()
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {"/interface_command": 100, "/load_cell": 100}
    command = topics["/interface_command"]["topic_metadata"]
    assert command["type"] == TRAJECTORY and command["serialization_format"] == "cdr"
    qos = command["offered_qos_profiles"]
    qos = yaml.safe_load(qos) if isinstance(qos, str) else qos
    assert (qos[0]["reliability"], qos[0]["history"], qos[0]["depth"]) == ("reliable", "keep_last", 1000)


def test_an_existing_path_is_never_overwritten(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "keep.txt").write_text("precious")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "bag")
    assert (tmp_path / "bag" / "keep.txt").read_text() == "precious"


def test_bad_bags_are_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such bag"):
        open_reader(tmp_path / "nothing")
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagError, match=r"metadata\.yaml missing"):
        open_reader(tmp_path / "folder")
    (tmp_path / "file.txt").write_text("not a bag")
    with pytest.raises(BagError):
        open_reader(tmp_path / "file.txt")


def test_rtds_analyze_on_a_truncated_bag_names_the_recover_command_in_its_last_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rtds_analysis.analyze import main as analyze_main
    from rtds_analysis.bag import recover_main

    written = write_bag(tmp_path / "run", 12000)  # about 2 MiB: two full chunks, then the rest
    source = next((tmp_path / "run").glob("*.mcap"))
    cut = tmp_path / "cut bag"  # a space: the command must be one a shell runs as printed
    cut.mkdir()
    (cut / "metadata.yaml").write_bytes((tmp_path / "run" / "metadata.yaml").read_bytes())
    data = source.read_bytes()
    (cut / source.name).write_bytes(data[:len(data) // 2])
    assert analyze_main([str(cut), "--out", str(tmp_path / "analysis")]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "truncated bag" in last, last
    found = re.search(r"run (rtds_bag_recover .+?) and analyse", last)
    assert found is not None, last
    command = shlex.split(found.group(1))
    assert command == ["rtds_bag_recover", str(cut)]
    assert recover_main(command[1:]) == 0
    recovered = tmp_path / "cut bag_recovered"
    assert str(recovered) in last
    reader = open_reader(recovered)
    read: dict[str, list[bytes]] = {t: [] for t in written}
    for connection, _, raw in reader.messages():
        read[connection.topic].append(bytes(raw))
    reader.close()
    assert 0 < len(read["/interface_command"]) < len(written["/interface_command"])
    for topic, messages in read.items():
        assert messages == written[topic][:len(messages)]


CHILD = textwrap.dedent("""
    import os, signal, sys, time
    import numpy as np
    from rtds_analysis.bag import BagWriter
    from rtds_common.topics import JOINT_NAME
    from rtds_common.trajectory_codec import encode_trajectory
    path, flush, kill_after = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    bag = BagWriter(path, "mcap", flush_period_s=flush)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    start = time.monotonic_ns()
    i = 0
    while True:
        now = time.monotonic_ns() - start
        data = encode_trajectory(i, np.zeros(1, np.int64), JOINT_NAME, positions=np.array([float(i)]))
        bag.write("/interface_command", now, data)  # timestamp = when it was written (ns since start)
        i += 1
        if now >= kill_after * 1e9:
            print(i, now, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(0.0002)
""")


@pytest.mark.graph  # starts a child process
def test_a_killed_writer_loses_at_most_the_flush_period(tmp_path: Path) -> None:
    flush, kill_after = 0.2, 1.5
    result = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "bag"), repr(flush), repr(kill_after)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == -signal.SIGKILL, result.stderr
    written, killed_at_ns = (int(v) for v in result.stdout.split())
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    with pytest.raises(BagError, match="rtds_bag_recover"):
        open_reader(tmp_path / "bag")
    survivors = list(iter_raw_mcap(next((tmp_path / "bag").glob("*.mcap"))))
    target, counts = recover_bag(tmp_path / "bag")
    assert counts == {"/interface_command": len(survivors)}
    with Reader(target) as reader:
        recovered = [(t, bytes(d)) for _, t, d in reader.messages()]
    # an exact prefix of what was written: message i carries i
    assert [decode_trajectory(d).stamp_ns for _, d in recovered] == list(range(len(recovered)))
    assert 0 < len(recovered) <= written
    last_time = recovered[-1][0]
    print(f"\nwritten {written} in {killed_at_ns / 1e9:.2f} s, recovered {len(recovered)}; lost the last "
          f"{(killed_at_ns - last_time) / 1e9:.3f} s (flush period {flush} s)")
    assert killed_at_ns - last_time <= flush * 1e9 + 0.05e9  # one period (+ the time to write one chunk)
    assert os.path.isdir(tmp_path / "bag")  # the original is left as it was


def test_a_bag_cut_at_any_byte_reads_as_a_prefix(tmp_path: Path) -> None:
    """Wherever a killed writer's file ends (inside a record's opcode, its length field, its body), the sequential
    reader that rtds_bag_recover uses stops at the last complete record: every byte of a short bag's tail, and a
    stride through the rest."""
    written = write_bag(tmp_path / "run", 300)
    data = next((tmp_path / "run").glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    for end in [*range(8, len(data) - 600, 97), *range(len(data) - 600, len(data))]:
        cut.write_bytes(data[:end])
        read = [message.data for message in iter_raw_mcap(cut) if message.topic == "/interface_command"]
        assert read == written["/interface_command"][:len(read)], end
