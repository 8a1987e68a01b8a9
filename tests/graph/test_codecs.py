"""The raw CDR codecs of rtds_common against rclpy's own (de)serialisation of the standard messages.

* ``encode_trajectory`` must write what any ROS subscriber reads as the intended
  ``trajectory_msgs/JointTrajectory`` (``rclpy.serialization.deserialize_message``), and byte for byte
  what rosbags' ``serialize_cdr`` writes for it (so that rosbags' strict reader takes it); and
  ``decode_trajectory`` must read what a standard publisher writes (``serialize_message``: Fast CDR's
  buffer, up to 8 bytes per point longer). Random batch sizes 0..300, every combination of present fields
  (positions / velocities / accelerations / effort, 0 or 1 value per point), several joint names and
  frame ids (all string lengths mod 4, so every alignment of the point records occurs), random stamps.
  Byte-for-byte equality with ``serialize_message`` is not testable: it leaves padding bytes uninitialised.
* ``decode_trajectory`` refuses malformed input with TrajectoryFormatError and nothing else: truncation
  at every length, wrong point counts, two joints, two values per point, points that disagree, other
  message types, non-CDR bytes, and a seeded random fuzz of 4000 byte mutations.
* ``rtds_common.cdr.align``, the one alignment both codecs walk their layouts with, rounds up to the next
  multiple (against integer ceiling division).
* the sensor encoders deserialize to the intended geometry_msgs/WrenchStamped and sensor_msgs/JointState
  (rclpy) and are byte for byte what rosbags serializes for them.
"""

from __future__ import annotations

import itertools
import struct
from collections import Counter
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rtds_common import trajectory_codec
from rtds_common.cdr import align
from rtds_common.sensor_codec import (
    JointStateEncoder,
    WrenchStampedEncoder,
    decode_joint_state_position,
    joint_state_length,
)
from rtds_common.trajectory_codec import (
    FIELDS,
    TrajectoryBatch,
    TrajectoryFormatError,
    decode_one_point,
    decode_trajectory,
    encode_one_point,
    encode_trajectory,
    message_length,
)

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

NS = 1_000_000_000
PRESENCE = list(itertools.product((False, True), repeat=4))
JOINT_NAMES = ("interface", "a", "ab", "abc", "abcd", "joint_7")
FRAME_IDS = ("", "x", "tip", "base", "load_cell")
ROSBAGS = get_typestore(Stores.ROS2_JAZZY)
TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"


def presence_id(present: tuple[bool, ...]) -> str:
    return "+".join(f[:3] for f, has in zip(FIELDS, present, strict=True) if has) or "none"


def make_case(rng: np.random.Generator, present: tuple[bool, ...], count: int) -> dict[str, Any]:
    stamp_ns = int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))
    offsets = np.sort(rng.integers(0, 5000 * NS, size=count)).astype(np.int64)
    values = [rng.normal(scale=10.0 ** rng.integers(-6, 6), size=count) if has else None for has in present]
    return {"stamp_ns": stamp_ns, "offsets_ns": offsets, "joint_name": str(rng.choice(JOINT_NAMES)),
            "frame_id": str(rng.choice(FRAME_IDS)), "values": values}


def to_message(case: dict[str, Any]) -> JointTrajectory:
    """The same batch built through rosidl's Python classes (the independent side)."""
    msg = JointTrajectory()
    msg.header.frame_id = case["frame_id"]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(case["stamp_ns"], NS)
    msg.joint_names = [case["joint_name"]]
    for i, offset in enumerate(case["offsets_ns"].tolist()):
        point = JointTrajectoryPoint()
        for field, value in zip(FIELDS, case["values"], strict=True):
            if value is not None:
                setattr(point, field, [float(value[i])])
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(offset, NS)
        msg.points.append(point)
    return msg


def to_rosbags_message(case: dict[str, Any]) -> Any:
    """The same batch built through rosbags' message classes (rosbags' own serializer is the reference)."""
    t = ROSBAGS.types
    empty = np.zeros(0, np.float64)
    points = []
    for i, offset in enumerate(case["offsets_ns"].tolist()):
        values = [empty if value is None else np.array([value[i]], np.float64) for value in case["values"]]
        sec, nanosec = divmod(offset, NS)
        points.append(t["trajectory_msgs/msg/JointTrajectoryPoint"](
            *values, time_from_start=t["builtin_interfaces/msg/Duration"](sec=sec, nanosec=nanosec)))
    sec, nanosec = divmod(case["stamp_ns"], NS)
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                      frame_id=case["frame_id"])
    return t[TRAJECTORY](header=header, joint_names=[case["joint_name"]], points=points)


def encode(case: dict[str, Any]) -> bytes:
    return encode_trajectory(case["stamp_ns"], case["offsets_ns"], case["joint_name"], *case["values"],
                             frame_id=case["frame_id"])


def cases(present: tuple[bool, ...], seed: int, random_count: int = 6) -> list[dict[str, Any]]:
    """Fixed small sizes (0, 1, 2: the one-point fast path and the general one) and random ones up to 300."""
    rng = np.random.default_rng(seed)
    sizes = [0, 1, 2, *rng.integers(3, 301, size=random_count).tolist()]
    return [make_case(rng, present, n) for n in sizes]


# --- encode -> rclpy ------------------------------------------------------------------------------


def test_align_rounds_up_to_the_next_multiple() -> None:
    for size in (1, 2, 4, 8):
        for offset in range(200):
            assert align(offset, size) == -(-offset // size) * size, (offset, size)


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_encoded_batch_deserializes_to_the_identical_joint_trajectory(present: tuple[bool, ...]) -> None:
    failures = []
    for case in cases(present, seed=sum(1 << i for i, p in enumerate(present) if p)):
        data = encode(case)
        expected = to_message(case)
        try:
            same = deserialize_message(data, JointTrajectory) == expected
        except Exception as error:  # what a standard subscriber would hit
            failures.append((len(case["offsets_ns"]), case["joint_name"], case["frame_id"], type(error).__name__))
            continue
        if not same:
            failures.append((len(case["offsets_ns"]), case["joint_name"], case["frame_id"], "different message"))
    assert not failures, f"rclpy does not read the intended JointTrajectory (points, joint, frame, what): {failures}"


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_encoded_batch_is_what_rosbags_serializes_and_its_strict_reader_takes(present: tuple[bool, ...]) -> None:
    """No byte after the last field (rosbags' deserialize_cdr refuses more than 3), the same bytes as rosbags'
    serializer, and rosbags reads the values back; one-point batches through both encoders."""
    for index, case in enumerate(cases(present, seed=3000 + sum(1 << i for i, p in enumerate(present) if p))):
        data = encode(case)
        assert data == bytes(ROSBAGS.serialize_cdr(to_rosbags_message(case), TRAJECTORY)), (
            index, len(case["offsets_ns"]), len(data))
        if len(case["offsets_ns"]) == 1:
            assert encode_one_point(case["stamp_ns"], int(case["offsets_ns"][0]), case["joint_name"],
                                    *[None if v is None else float(v[0]) for v in case["values"]],
                                    frame_id=case["frame_id"]) == data
        message = ROSBAGS.deserialize_cdr(data, TRAJECTORY)
        assert [p.time_from_start.sec * NS + p.time_from_start.nanosec for p in message.points] == \
            case["offsets_ns"].tolist()
        for field, value in zip(FIELDS, case["values"], strict=True):
            got = [getattr(p, field).tolist() for p in message.points]
            assert got == ([[] for _ in got] if value is None else [[v] for v in value.tolist()]), field


def test_encoder_accepts_python_sequences_like_arrays() -> None:
    """Lists and float32/int32 arrays give the same bytes as float64/int64 arrays (fast and general path)."""
    for count in (1, 3):
        offsets = np.arange(count, dtype=np.int64) * 1_000_000
        xs = np.linspace(-1.0, 1.0, count)
        reference = encode_trajectory(7 * NS + 5, offsets, "interface", positions=xs, effort=xs * 2)
        assert encode_trajectory(7 * NS + 5, offsets.tolist(), "interface", positions=xs.tolist(),
                                 effort=(xs * 2).tolist()) == reference
        assert encode_trajectory(7 * NS + 5, offsets.astype(np.int32), "interface", positions=xs,
                                 effort=xs * 2) == reference


def test_encoder_refuses_arrays_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match="positions"):
        encode_trajectory(0, np.arange(3), "interface", positions=np.zeros(2))


# --- rclpy -> decode -----------------------------------------------------------------------------


def assert_batch_equals(batch: TrajectoryBatch, case: dict[str, Any]) -> None:
    assert batch.stamp_ns == case["stamp_ns"]
    np.testing.assert_array_equal(batch.offsets_ns, case["offsets_ns"])
    assert batch.joint_name == case["joint_name"]
    assert batch.frame_id == case["frame_id"]
    for field, value in zip(FIELDS, case["values"], strict=True):
        got = getattr(batch, field)
        if value is None or len(case["offsets_ns"]) == 0:
            assert got is None, field
        else:
            np.testing.assert_array_equal(got, value, err_msg=field)


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_decode_reads_what_rclpy_serializes(present: tuple[bool, ...]) -> None:
    failures = []
    for case in cases(present, seed=1000 + sum(1 << i for i, p in enumerate(present) if p)):
        try:
            assert_batch_equals(decode_trajectory(serialize_message(to_message(case))), case)
        except (TrajectoryFormatError, AssertionError) as error:
            lines = [line.strip() for line in str(error).splitlines() if line.strip()]
            failures.append((len(case["offsets_ns"]), case["joint_name"], case["frame_id"],
                             lines[0][:80] if lines else type(error).__name__))
    assert not failures, f"serialize_message output not decoded (points, joint, frame, error): {failures}"


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_message_length_is_the_encoders_length_also_of_what_rclpy_serializes(present: tuple[bool, ...]) -> None:
    """rclpy's bytes cut at message_length are the encoder's length (Fast CDR's extra buffer bytes dropped);
    the encoder's own bytes are complete; not a JointTrajectory of this layout: None."""
    for case in cases(present, seed=4000 + sum(1 << i for i, p in enumerate(present) if p)):
        data = encode(case)
        assert message_length(data) == len(data)
        assert message_length(bytes(serialize_message(to_message(case)))) == len(data)
    assert message_length(b"\x00\x01\x00\x00" + b"\x00" * 4) is None
    assert message_length(encode(cases(present, seed=1)[3])[:-1]) is None


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_decode_inverts_encode(present: tuple[bool, ...]) -> None:
    for case in cases(present, seed=2000 + sum(1 << i for i, p in enumerate(present) if p)):
        data = encode(case)
        assert_batch_equals(decode_trajectory(data), case)
        assert_batch_equals(decode_trajectory(data), case)  # second time: the one-point template path


@pytest.mark.parametrize("present", PRESENCE, ids=presence_id)
def test_one_point_with_plain_numbers_is_the_array_codec(present: tuple[bool, ...]) -> None:
    """encode_one_point writes encode_trajectory's bytes; decode_one_point reads decode_trajectory's values,
    but only for a layout decode_trajectory has seen, and only for one-point messages of that frame id."""
    rng = np.random.default_rng(3000 + sum(1 << i for i, p in enumerate(present) if p))
    for _ in range(20):
        case = make_case(rng, present, 1)
        case["offsets_ns"] = case["offsets_ns"] - int(rng.integers(0, 2)) * 7000 * NS  # negative offsets too
        scalars = [None if v is None else float(v[0]) for v in case["values"]]
        data = encode_one_point(case["stamp_ns"], int(case["offsets_ns"][0]), case["joint_name"], *scalars,
                                frame_id=case["frame_id"])
        assert data == encode(case)
        trajectory_codec._DECODE_TEMPLATES.clear()  # room for this layout (a few are kept per length)
        assert decode_one_point(data, case["frame_id"]) is None  # a layout not seen yet
        decode_trajectory(data)  # now it is (the first decode of a layout takes the general path)
        point = decode_one_point(data, case["frame_id"])
        assert point is not None
        assert (point.stamp_ns, point.offset_ns) == (case["stamp_ns"], int(case["offsets_ns"][0]))
        assert [point.position, point.velocity, point.acceleration, point.effort] == scalars
        assert decode_one_point(data, case["frame_id"] + "_other") is None
        garbled = bytearray(data)
        garbled[5 + 8 + len(case["frame_id"])] ^= 0x01  # inside the joint name's length field or padding
        assert decode_one_point(bytes(garbled), case["frame_id"]) is None
        two = make_case(rng, present, 2)
        assert decode_one_point(encode(two), two["frame_id"]) is None


def test_one_point_encoder_refuses_times_beyond_int32_seconds_like_the_array_encoder() -> None:
    for stamp in (2**31 * NS, -(2**31 + 1) * NS):
        with pytest.raises(struct.error) as from_arrays:
            encode_trajectory(stamp, np.zeros(1, np.int64), "interface", positions=np.ones(1))
        with pytest.raises(struct.error) as from_numbers:
            encode_one_point(stamp, 0, "interface", position=1.0)
        assert str(from_numbers.value) == str(from_arrays.value)


# --- malformed input ------------------------------------------------------------------------------


def assert_refused(data: bytes, what: str) -> None:
    try:
        decode_trajectory(data)
    except TrajectoryFormatError:
        return
    except Exception as error:
        pytest.fail(f"{what}: {type(error).__name__} instead of TrajectoryFormatError: {error}")
    pytest.fail(f"{what}: accepted")


def valid_messages() -> list[bytes]:
    rng = np.random.default_rng(7)
    out = []
    for present, count in ((PRESENCE[-1], 3), ((True, True, True, False), 1), ((True, False, False, True), 4),
                           ((False, False, False, False), 0), ((True, False, False, False), 2)):
        out.append(encode(make_case(rng, present, count)))
    return out


def test_truncated_messages_are_refused_at_every_length() -> None:
    """Cutting into the content is refused; cutting only the trailing bytes (Fast CDR's size bound, which
    the encoder pads to like rclpy does) leaves the same batch."""
    for data in valid_messages():
        full = decode_trajectory(data)
        for length in range(len(data)):
            try:
                batch = decode_trajectory(data[:length])
            except TrajectoryFormatError:
                continue
            assert batch.size == full.size and np.array_equal(batch.offsets_ns, full.offsets_ns), length
            for name in ("positions", "velocities", "accelerations", "effort"):
                a, b = getattr(batch, name), getattr(full, name)
                assert (a is None) == (b is None) and (a is None or np.array_equal(a, b)), (length, name)
            # only padding may be cut: the content ends at most one size-bound slack before the end
            assert len(data) - length <= 8 * 4 * max(full.size, 1) + 8, f"{len(data)} truncated to {length}"


def test_wrong_point_counts_are_refused() -> None:
    data = encode_trajectory(NS, np.arange(3) * 1000, "interface", positions=np.ones(3), effort=np.ones(3))
    # body: stamp (8), frame_id "" (4 + 1 -> 8 at 13, aligned 16), 1 name (4), "interface\0" (4 + 10) -> 34,
    # aligned 36: point count at body offset 36, i.e. message offset 40
    (count,) = struct.unpack_from("<I", data, 40)
    assert count == 3
    for wrong in (0, 2, 4, 1000, 2**32 - 1):
        if wrong == 0:
            continue  # zero points is the (valid) end marker; trailing bytes are not checked
        assert_refused(data[:40] + struct.pack("<I", wrong) + data[44:], f"point count {wrong} for 3 points")


def test_two_joint_names_are_refused() -> None:
    msg = JointTrajectory()
    msg.joint_names = ["a", "b"]
    point = JointTrajectoryPoint()
    point.positions = [1.0, 2.0]
    msg.points = [point]
    assert_refused(serialize_message(msg), "two joints")
    data = encode_trajectory(NS, np.arange(2), "interface", positions=np.ones(2))
    (names,) = struct.unpack_from("<I", data, 4 + 16)
    assert names == 1
    assert_refused(data[:20] + struct.pack("<I", 2) + data[24:], "name count 2")


def test_two_values_per_point_and_disagreeing_points_are_refused() -> None:
    msg = JointTrajectory()
    msg.joint_names = ["interface"]
    for values in ([1.0, 2.0], [3.0, 4.0]):
        point = JointTrajectoryPoint()
        point.positions = values
        msg.points.append(point)
    assert_refused(serialize_message(msg), "2 positions per point")
    mixed = JointTrajectory()
    mixed.joint_names = ["interface"]
    first, second = JointTrajectoryPoint(), JointTrajectoryPoint()
    first.positions, first.effort = [1.0], [2.0]
    second.positions = [3.0]
    mixed.points = [first, second]
    assert_refused(serialize_message(mixed), "points disagree on effort")
    one_then_two = JointTrajectory()
    one_then_two.joint_names = ["interface"]
    a, b = JointTrajectoryPoint(), JointTrajectoryPoint()
    a.positions, b.positions = [1.0], [2.0, 3.0]
    one_then_two.points = [a, b]
    assert_refused(serialize_message(one_then_two), "second point has 2 positions")


def test_non_cdr_and_other_messages_are_refused() -> None:
    good = encode_trajectory(NS, np.arange(2), "interface", positions=np.ones(2))
    assert_refused(b"", "empty")
    assert_refused(good[:4], "header only")
    assert_refused(b"\x00\x00\x00\x00" + good[4:], "big-endian encapsulation")
    assert_refused(b"\x00\x03\x00\x00" + good[4:], "XCDR2 encapsulation")
    assert_refused(b"{\"positions\": [1.0]}", "JSON")
    assert_refused(bytes(range(256)), "counting bytes")
    wrench = WrenchStamped()
    wrench.header.frame_id = "load_cell"
    assert_refused(serialize_message(wrench), "a WrenchStamped")
    state = JointState()
    state.name = ["interface"]
    state.position = [1.0]
    assert_refused(serialize_message(state), "a JointState")


def test_random_byte_mutations_never_raise_anything_but_trajectory_format_error() -> None:
    """4000 seeded mutations of valid batches: flipped/overwritten bytes and 32-bit fields, truncation,
    extension, insertion and deletion. A mutation may still be a valid batch; decoding it must then return
    a TrajectoryBatch, and anything else must be TrajectoryFormatError."""
    rng = np.random.default_rng(20240611)
    bases = valid_messages()
    outcomes: Counter[str] = Counter()
    unexpected: dict[str, tuple[str, bytes]] = {}
    for trial in range(4000):
        data = bytearray(bases[trial % len(bases)])
        kind = trial % 6
        if kind == 0:  # flip 1-4 random bytes
            for position in rng.integers(0, len(data), size=int(rng.integers(1, 5))):
                data[position] ^= int(rng.integers(1, 256))
        elif kind == 1:  # overwrite a 4-aligned 32-bit field (counts, lengths, stamps) with a random value
            position = 4 * int(rng.integers(0, len(data) // 4))
            data[position:position + 4] = struct.pack("<I", int(rng.choice([0, 1, 2, 3, 255, 2**31, 2**32 - 1,
                                                                            int(rng.integers(0, 2**32))])))
        elif kind == 2:  # truncate
            del data[int(rng.integers(0, len(data))):]
        elif kind == 3:  # extend
            data += rng.integers(0, 256, size=int(rng.integers(1, 24))).astype(np.uint8).tobytes()
        elif kind == 4:  # insert bytes
            position = int(rng.integers(0, len(data) + 1))
            data[position:position] = rng.integers(0, 256, size=int(rng.integers(1, 9))).astype(np.uint8).tobytes()
        else:  # delete bytes
            position = int(rng.integers(0, len(data)))
            del data[position:position + int(rng.integers(1, 9))]
        try:
            batch = decode_trajectory(bytes(data))
        except TrajectoryFormatError:
            outcomes["refused"] += 1
            continue
        except Exception as error:
            name = type(error).__name__
            outcomes[name] += 1
            unexpected.setdefault(f"{name}: {error}", (f"trial {trial} kind {kind}", bytes(data)))
            continue
        assert isinstance(batch, TrajectoryBatch)
        outcomes["decoded"] += 1
    print(dict(outcomes))
    assert not unexpected, "exceptions other than TrajectoryFormatError:\n" + "\n".join(
        f"{message} ({where}, {len(data)} bytes: {data.hex()})" for message, (where, data) in unexpected.items())
    assert outcomes["refused"] >= 1000  # the fuzz really exercised the refusal paths


# --- sensor messages ------------------------------------------------------------------------------


WRENCH = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"


@pytest.mark.parametrize("frame_id", ["load_cell", "", "abc", "abcd", "frame_5"])
def test_wrench_stamped_encoder_deserializes_to_the_intended_message(frame_id: str) -> None:
    encoder = WrenchStampedEncoder(frame_id)
    rng = np.random.default_rng(len(frame_id))
    for _ in range(20):
        stamp = int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))
        fx, fy, fz = (float(v) for v in rng.normal(scale=100.0, size=3))
        data = encoder.encode(stamp, fx, fy, fz)
        expected = WrenchStamped()
        expected.header.frame_id = frame_id
        expected.header.stamp.sec, expected.header.stamp.nanosec = divmod(stamp, NS)
        expected.wrench.force.x, expected.wrench.force.y, expected.wrench.force.z = fx, fy, fz
        assert deserialize_message(data, WrenchStamped) == expected
        assert len(data) == len(serialize_message(expected))
        assert data == bytes(ROSBAGS.serialize_cdr(ROSBAGS.deserialize_cdr(data, WRENCH), WRENCH))


@pytest.mark.parametrize(("joint_name", "frame_id"), [("interface", ""), ("a", "x"), ("ab", "frame1"),
                                                      ("abc", "tip"), ("joint_7", "encoder")])
def test_joint_state_encoder_deserializes_to_the_intended_message(joint_name: str, frame_id: str) -> None:
    encoder = JointStateEncoder(joint_name, frame_id)
    rng = np.random.default_rng(len(joint_name) + 7 * len(frame_id))
    for _ in range(20):
        stamp = int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))
        position, velocity = (float(v) for v in rng.normal(scale=1e-3, size=2))
        data = encoder.encode(stamp, position, velocity)
        expected = JointState()
        expected.header.frame_id = frame_id
        expected.header.stamp.sec, expected.header.stamp.nanosec = divmod(stamp, NS)
        expected.name = [joint_name]
        expected.position = [position]
        expected.velocity = [velocity]
        got = deserialize_message(data, JointState)
        assert got == expected
        assert list(got.effort) == []
        assert data == rosbags_joint_state(stamp, joint_name, frame_id, position, velocity)
        assert ROSBAGS.deserialize_cdr(data, JOINT_STATE).velocity.tolist() == [velocity]


def rosbags_joint_state(stamp_ns: int, joint_name: str, frame_id: str, position: float, velocity: float) -> bytes:
    """rosbags' serialisation of the one-joint JointState (the reference bytes)."""
    t = ROSBAGS.types
    sec, nanosec = divmod(stamp_ns, NS)
    message = t[JOINT_STATE](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                        frame_id=frame_id),
        name=[joint_name], position=np.array([position]), velocity=np.array([velocity]), effort=np.zeros(0))
    return bytes(ROSBAGS.serialize_cdr(message, JOINT_STATE))


@pytest.mark.parametrize(("names", "frame_id", "velocities", "efforts"), [
    (["interface"], "", 1, 0), (["a", "bc", "def"], "encoder", 0, 0), (["x=0.1000m"], "tip", 3, 3), ([], "f", 0, 2)])
def test_joint_state_position_decoder_reads_what_rclpy_serializes(names: list[str], frame_id: str, velocities: int,
                                                                  efforts: int) -> None:
    rng = np.random.default_rng(len(names) + 5 * velocities)
    state = JointState()
    state.header.frame_id = frame_id
    state.header.stamp.sec, state.header.stamp.nanosec = 12345, 678901234
    state.name = names
    state.position = [float(v) for v in rng.normal(size=max(1, len(names)))]
    state.velocity = [float(v) for v in rng.normal(size=velocities)]
    state.effort = [float(v) for v in rng.normal(size=efforts)]
    stamp, position = decode_joint_state_position(serialize_message(state))
    assert stamp == 12345 * NS + 678901234 and position == state.position[0]
    # the message up to its last field: rosbags' length (rclpy's buffer may be longer)
    reference = ROSBAGS.serialize_cdr(ROSBAGS.deserialize_cdr(
        bytes(serialize_message(state))[:joint_state_length(serialize_message(state))], JOINT_STATE), JOINT_STATE)
    assert joint_state_length(serialize_message(state)) == len(reference)
    assert joint_state_length(bytes(reference)) == len(reference)
    assert joint_state_length(bytes(reference)[:-1]) is None
    assert decode_joint_state_position(JointStateEncoder("interface", "e").encode(7 * NS + 3, 0.25, -1.0)) == (
        7 * NS + 3, 0.25)
    empty = JointState()
    empty.name = ["interface"]
    with pytest.raises(ValueError, match="without a position"):
        decode_joint_state_position(serialize_message(empty))
    data = serialize_message(state)
    end = data.find(struct.pack("<d", state.position[0])) + 8
    assert end > 8
    for cut in range(end):  # every truncation before the end of position[0] is refused
        with pytest.raises(ValueError):
            decode_joint_state_position(data[:cut])
