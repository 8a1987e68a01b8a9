"""read_run (rtds_analysis.run_data) on synthetic bags whose content is known exactly: the run on its sample
grid, the encoder fallback, and the run read from the MCAP file's chunks equal to the run read from rosbags'
reader's messages (multi-point batches, probes and markers, odd values, decreasing log times, sqlite3,
other chunk compressions, truncated and corrupt bags, the progress bar).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from synthetic import DELAY_SAMPLES, FORCING_HZ, H_NS, diagnostics_bytes, synthetic_bag

from rtds_analysis.bag import BagWriter
from rtds_analysis.run_data import read_run
from rtds_common.sensor_codec import JointStateEncoder
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import decode_trajectory, encode_trajectory


def test_measured_displacement_falls_back_to_the_encoder(tmp_path: Path) -> None:
    """A bag without interface_force (e.g. ``ros2 bag record`` of the sensors): the tip displacement is read
    from the encoder's JointState, in the padded layout rclpy publishes (which rosbags cannot decode)."""
    n = 3000
    t = np.arange(n) * 1e-3
    u = 1e-3 * np.sin(2 * np.pi * FORCING_HZ * t)
    y = np.roll(u, DELAY_SAMPLES)
    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/encoder", "sensor_msgs/msg/JointState")
    encoder = JointStateEncoder(JOINT_NAME, "encoder")
    one = np.zeros(1, np.int64)
    for k in range(n):
        bag.write("/interface_command", k, encode_trajectory(k * H_NS, one, JOINT_NAME, positions=u[k:k + 1],
                                                             velocities=u[k:k + 1], accelerations=u[k:k + 1]))
        bag.write("/encoder", k, encoder.encode(k * H_NS, float(y[k]), 0.0))
    bag.close()
    data = read_run(tmp_path / "bag", progress=False)
    np.testing.assert_array_equal(data.commanded, u)
    np.testing.assert_array_equal(data.measured, y)


# --- read_run on the MCAP file's chunks (numpy) against read_run on rosbags' reader's messages (fast=False) ---

def read_both(path: Path, monkeypatch: pytest.MonkeyPatch, expect_fast: bool = True) -> None:
    """read_run with and without the fast path: bit-identical arrays, same statuses, counts and topic order;
    ``expect_fast``: whether the fast path handled the bag itself (else it handed over to rosbags)."""
    from rtds_analysis import run_data

    calls = []
    original = run_data.iter_reader_batches

    def spy(*args: object) -> object:
        calls.append(1)
        return original(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(run_data, "iter_reader_batches", spy)
    fast = read_run(path, progress=False)
    assert len(calls) == (0 if expect_fast else 1)
    slow = read_run(path, progress=False, fast=False)
    for name in ("time", "commanded", "measured"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert fast.sample_period == slow.sample_period and fast.statuses == slow.statuses
    assert fast.custom == slow.custom and fast.messages == slow.messages
    assert list(fast.messages_by_topic.items()) == list(slow.messages_by_topic.items())


def test_fast_path_equals_rosbags_on_the_synthetic_bags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    synthetic_bag(tmp_path / "a", seconds=30.0)
    read_both(tmp_path / "a", monkeypatch)
    synthetic_bag(tmp_path / "b", seconds=12.0, with_diagnostics=False)
    read_both(tmp_path / "b", monkeypatch)


def write_loop_bag(path: Path, command: list[tuple[int, bytes]], measured: list[tuple[int, bytes]],
                   measured_topic: str = "/interface_force", storage: str = "mcap") -> None:
    bag = BagWriter(path, storage=storage)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    kind = "sensor_msgs/msg/JointState" if measured_topic == "/encoder" else "trajectory_msgs/msg/JointTrajectory"
    bag.add_topic(measured_topic, kind)
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    for k, ((t1, m1), (t2, m2)) in enumerate(zip(command, measured, strict=False)):
        bag.write("/interface_command", t1, m1)
        bag.write(measured_topic, t2, m2)
        if k % 997 == 0:
            bag.write("/diagnostics", t1, diagnostics_bytes({"beam_node": {"k": str(k)}, "msd_node": {"k": str(-k)}}))
    bag.close()


def one_point(k: int, value: float, effort: bool = False) -> bytes:
    x = np.array([value])
    one = np.zeros(1, np.int64)
    if effort:
        return encode_trajectory(k * H_NS - 17 * H_NS, one + 17 * H_NS, JOINT_NAME, positions=x, effort=x)
    return encode_trajectory(k * H_NS, one, JOINT_NAME, positions=x, velocities=x, accelerations=x)


def test_one_point_layout_is_the_codecs_and_only_for_its_bytes() -> None:
    """The batched decoding learns the codec's one-point layout: it reads the fields where decode_trajectory
    does, and a message whose constant bytes differ (another publisher's padding) is left to the reference."""
    from rtds_analysis import run_data

    message = encode_trajectory(12 * H_NS, np.array([3 * H_NS]), JOINT_NAME, positions=np.array([0.625]),
                                effort=np.array([2.0]), frame_id="f")
    layout = run_data._one_point_layout(message)
    assert layout is not None
    record = np.frombuffer(message, layout.dtype)[0]
    assert (int(record["sec"]) * 10**9 + int(record["nanosec"]), float(record["position"])) == (12 * H_NS, 0.625)
    assert int(record["point_sec"]) * 10**9 + int(record["point_nanosec"]) == 3 * H_NS
    padded = bytearray(message)
    padded[4 + 8 + 4 + 2] = 0x55  # the padding after frame id "f" + NUL
    assert float(decode_trajectory(bytes(padded)).positions[0]) == 0.625  # type: ignore[index]
    assert run_data._one_point_layout(bytes(padded)) is None
    two = encode_trajectory(0, np.array([0, H_NS]), JOINT_NAME, positions=np.ones(2))
    assert run_data._one_point_layout(two) is None


def test_fast_path_multi_point_batches_probes_markers_and_odd_values(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(4)
    n = 6000
    u = rng.standard_normal(n)
    u[[5, 50]] = [np.nan, -0.0]
    empty = encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME)  # start probe / end marker
    command: list[tuple[int, bytes]] = [(0, empty)]
    k = 0
    while k < n:  # stepped mode: batches of 1..7 points, some with another frame id or no positions
        size = min(int(rng.integers(1, 8)), n - k)
        offsets = np.arange(size, dtype=np.int64) * H_NS
        chunk = u[k:k + size]
        frame = "other" if k % 1000 == 3 else ""
        if k % 1500 == 7:
            command.append((k, encode_trajectory(k * H_NS, offsets, JOINT_NAME, effort=chunk)))  # no positions
        command.append((k, encode_trajectory(k * H_NS, offsets, JOINT_NAME, positions=chunk, velocities=chunk,
                                             accelerations=chunk, frame_id=frame)))
        k += size
    command.append((n, empty))
    measured = [(0, empty)] + [(j, one_point(j, float(u[j]) * 0.5, effort=True)) for j in range(n)]
    measured[100] = (99, one_point(99, 7.0, effort=True))  # a duplicate sample: the later message wins
    measured.append((n, empty))
    write_loop_bag(tmp_path / "bag", command, measured)
    read_both(tmp_path / "bag", monkeypatch)
    data = read_run(tmp_path / "bag", progress=False)
    assert data.statuses["beam_node"]["k"] == str(997 * ((min(len(command), len(measured)) - 1) // 997))


def test_fast_path_encoder_and_decreasing_log_times(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    encoder = JointStateEncoder(JOINT_NAME, "encoder")
    n = 3000
    command = [(k, one_point(k, np.sin(k * 1e-2))) for k in range(n)]
    measured = [(k, encoder.encode(k * H_NS, float(np.cos(k * 1e-2)), 0.0)) for k in range(n)]
    write_loop_bag(tmp_path / "encoder", command, measured, measured_topic="/encoder")
    read_both(tmp_path / "encoder", monkeypatch)
    # log times that go back (a duplicate sample written earlier than the one it replaces): rosbags' order
    measured = [(k, one_point(k, float(np.cos(k * 1e-2)), effort=True)) for k in range(n)]
    measured[2000] = (1500, one_point(1500, 9.0, effort=True))
    write_loop_bag(tmp_path / "back", command, measured)
    read_both(tmp_path / "back", monkeypatch, expect_fast=False)


def test_fast_path_other_storages_and_chunk_compressions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    command = [(k, one_point(k, np.sin(k * 1e-2))) for k in range(3000)]
    measured = [(k, one_point(k, float(np.cos(k * 1e-2)), effort=True)) for k in range(3000)]
    write_loop_bag(tmp_path / "sqlite", command, measured, storage="sqlite3")
    read_both(tmp_path / "sqlite", monkeypatch, expect_fast=False)
    write_loop_bag(tmp_path / "plain", command, measured)
    source = next((tmp_path / "plain").glob("*.mcap"))
    for compression in (CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE):
        # the same bag rewritten by the mcap library: small chunks, CRCs, zstd / lz4 / no compression
        target = tmp_path / compression.name.lower()
        target.mkdir()
        (target / "metadata.yaml").write_text((tmp_path / "plain" / "metadata.yaml").read_text())
        with source.open("rb") as infile, (target / source.name).open("wb") as outfile:
            reader = make_reader(infile)
            writer = Writer(outfile, chunk_size=20000, compression=compression)
            writer.start(profile="ros2", library="test")
            summary = reader.get_summary()
            assert summary is not None
            schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
            channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
                        for cid, c in summary.channels.items()}
            for _, channel, message in reader.iter_messages():
                writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
            writer.finish()
        read_both(target, monkeypatch)


def test_fast_path_truncated_and_corrupt_bags(tmp_path: Path) -> None:
    from rtds_analysis.bag import BagError

    synthetic_bag(tmp_path / "cut", seconds=5.0)
    mcap = next((tmp_path / "cut").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    errors = []
    for fast in (True, False):  # a cut file has no end: refused as truncated before either path reads
        with pytest.raises(BagError, match=r"truncated bag .*: run rtds_bag_recover ") as error:
            read_run(tmp_path / "cut", progress=False, fast=fast)
        errors.append(str(error.value))
    assert errors[0] == errors[1]
    synthetic_bag(tmp_path / "bad", seconds=5.0)
    mcap = next((tmp_path / "bad").glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    middle = data.index(b"\x05", len(data) // 3)  # a message record inside the (uncompressed) first chunk
    data[middle + 1:middle + 9] = (10**9).to_bytes(8, "little")
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match="cannot read the chunk") as error:
        read_run(tmp_path / "bad", progress=False)
    assert "\n" not in str(error.value)


def test_fast_path_progress_bar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                capsys: pytest.CaptureFixture[str]) -> None:
    from rtds_analysis import run_data

    synthetic_bag(tmp_path / "bag", seconds=3.0)
    monkeypatch.setattr(run_data, "PROGRESS_MIN_MESSAGES", 100)
    read_run(tmp_path / "bag")
    err = capsys.readouterr().err
    assert "reading bag" in err and "6001/6001" in err
