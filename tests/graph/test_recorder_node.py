"""recorder_node: nothing lost of 60 000 messages on each of three topics, a clean bag on SIGINT, no overwriting.

``sample_publisher.py`` publishes interface_command, load_cell and encoder (one message each per tick,
value i in message i), counts what it published and prints it; recorder_node (the installed executable
``ros2 run`` starts) records them into an MCAP bag. The bag is read with rosbags and, independently, with
the ``mcap`` library: per topic, the count must equal the count published and the values must be 0..N-1
in order. Both processes run in one session with a hard timeout and (where possible) a private /dev/shm.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from harness import INSTALL, PYTHON, run_isolated
from rosbags.rosbag2 import Reader

from rtds_common.trajectory_codec import decode_trajectory

HERE = Path(__file__).resolve().parent
RECORDER = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "recorder_node"
TOPICS = ("/interface_command", "/load_cell", "/encoder")

DRIVER = r"""
import json, signal, subprocess, sys, time
recorder, publisher, bag, duration, rate = sys.argv[1:6]
interrupt_after = float(sys.argv[6])
rec = subprocess.Popen([recorder, "--ros-args", "-p", f"bag_path:={bag}",
                        "-p", "topics:=['interface_command', 'load_cell', 'encoder']"],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
pub = subprocess.Popen([sys.executable, publisher, "--duration-s", duration, "--rate-hz", rate], stdout=subprocess.PIPE)
if interrupt_after > 0:
    time.sleep(interrupt_after)
    rec.send_signal(signal.SIGINT)
pub_out, _ = pub.communicate(timeout=600)
rec_out, _ = rec.communicate(timeout=60)
print(json.dumps({"publisher": json.loads(pub_out.decode().strip().splitlines()[-1]), "recorder_exit": rec.returncode,
                  "recorder_log": rec_out.decode(errors="replace")[-3000:]}))
"""


def record(tmp_path: Path, domain_id: int, duration_s: float, interrupt_after_s: float = 0.0,
           rate_hz: float = 1000.0) -> dict[str, object]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [str(PYTHON), "-c", DRIVER, str(RECORDER), str(HERE / "sample_publisher.py"), str(tmp_path / "bag"),
            repr(duration_s), repr(rate_hz), repr(interrupt_after_s)]
    result = run_isolated(argv, 120.0 + 2 * duration_s, env=env, listing=tmp_path / "shm_after.txt")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert not result.leftovers and not result.shm_left, (result.leftovers, result.shm_left)
    report: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


def read_values(bag: Path) -> dict[str, list[float]]:
    """Per topic, the value carried by each message, in bag order: read with rosbags (counts, order, our
    codec for the trajectories) and decoded again independently with mcap_ros2; both must agree."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    values: dict[str, list[float]] = {t: [] for t in TOPICS}
    with Reader(bag) as reader:
        for connection, _, data in reader.messages():
            if connection.topic == "/interface_command":
                batch = decode_trajectory(bytes(data))
                if batch.size:
                    assert batch.positions is not None
                    values[connection.topic].append(float(batch.positions[0]))
    independent: dict[str, list[float]] = {t: [] for t in TOPICS}
    with next(bag.glob("*.mcap")).open("rb") as stream:
        for _, channel, _, decoded in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/interface_command":
                if decoded.points:
                    independent[channel.topic].append(decoded.points[0].positions[0])
            elif channel.topic == "/load_cell":
                independent[channel.topic].append(decoded.wrench.force.z)
            else:
                independent[channel.topic].append(decoded.position[0])
    assert independent["/interface_command"] == values["/interface_command"]
    values["/load_cell"], values["/encoder"] = independent["/load_cell"], independent["/encoder"]
    return values


def test_recorder_loses_nothing_of_60000_messages_on_three_topics_at_3khz(tmp_path: Path, ros_domain_id: int) -> None:
    """The messages of a 60 s run at 1 kHz, published three times as fast (9000 msg/s in all, 20 s): the volume
    of that run at three times its rate. The recorder's highest loss-free rate is benchmarked (BENCHMARKS.md
    row 7)."""
    from mcap.reader import make_reader

    report = record(tmp_path, ros_domain_id, 20.0, rate_hz=3000.0)
    published = report["publisher"]
    assert isinstance(published, dict) and "error" not in published, report
    assert report["recorder_exit"] == 0, report["recorder_log"]
    counts = published["published"]
    assert counts == dict.fromkeys(("interface_command", "load_cell", "encoder"), 60000)
    print(f"\npublished 3 x 60000 in {published['elapsed_s']:.1f} s ({published['late_ticks']} ticks late)")
    values = read_values(tmp_path / "bag")
    for topic in TOPICS:
        np.testing.assert_array_equal(values[topic], np.arange(60000.0), err_msg=topic)
    # the independent reader: its own MCAP parser, counts per channel from the bag's statistics
    mcap_file = next((tmp_path / "bag").glob("*.mcap"))
    with mcap_file.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    by_topic = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert by_topic == {"/interface_command": 60001, "/load_cell": 60000, "/encoder": 60000}  # + the end marker


def test_sigint_closes_a_complete_bag(tmp_path: Path, ros_domain_id: int) -> None:
    report = record(tmp_path, ros_domain_id, 8.0, interrupt_after_s=5.0)
    assert report["recorder_exit"] == 0, report["recorder_log"]
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    listed = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    values = read_values(tmp_path / "bag")
    for topic in TOPICS:
        n = len(values[topic])
        assert 0 < n < 8000 and listed[topic] == n, (topic, n, listed)
        np.testing.assert_array_equal(values[topic], np.arange(float(n)), err_msg=topic)  # a gap-free prefix


@pytest.mark.parametrize("existing", ["folder", "file"])
def test_an_existing_bag_path_is_refused(tmp_path: Path, ros_domain_id: int, existing: str) -> None:
    path = tmp_path / "bag"
    if existing == "folder":
        path.mkdir()
        (path / "keep.txt").write_text("precious")
    else:
        path.write_text("precious")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = run_isolated([str(RECORDER), "--ros-args", "-p", f"bag_path:={path}"], 60.0, env=env)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "exists already" in lines[0] and lines[0].startswith("recorder_node: error:"), lines
    assert (path / "keep.txt" if existing == "folder" else path).read_text() == "precious"
