"""Per-sample sensor messages as raw CDR bytes: geometry_msgs/WrenchStamped and sensor_msgs/JointState.

beam_node publishes one of each per sample; building them through rosidl's Python classes would cost
more than the loop itself, so each encoder fills a byte template with struct.pack_into (about a
microsecond). Tests check that the bytes deserialize to the intended message with rclpy and are byte for
byte what rosbags serializes for it (so rosbags' strict reader takes them too).
"""

from __future__ import annotations

import struct

import numpy as np

from rtds_common.cdr import ENCAPSULATION_CDR_LE, NANOSECONDS_PER_SECOND, align, unpack_u32


def _header(frame_id: str) -> tuple[bytearray, int]:
    """CDR body of std_msgs/Header with a zero stamp; returns (body, offset after it)."""
    name = frame_id.encode() + b"\x00"
    body = bytearray(struct.pack("<iII", 0, 0, len(name)) + name)
    return body, len(body)


class WrenchStampedEncoder:
    """WrenchStamped with force (x, y, z) and zero torque; ``encode(stamp_ns, fx, fy, fz)``."""

    def __init__(self, frame_id: str) -> None:
        body, offset = _header(frame_id)
        self._force_offset = align(offset, 8)
        body += b"\x00" * (self._force_offset - offset + 48)
        self._template = bytearray(ENCAPSULATION_CDR_LE) + body

    def encode(self, stamp_ns: int, force_x: float, force_y: float, force_z: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
        struct.pack_into("<iI", self._template, 4, sec, nanosec)
        struct.pack_into("<3d", self._template, 4 + self._force_offset, force_x, force_y, force_z)
        return bytes(self._template)


def _joint_state_template(names: list[str], frame_id: str, counts: tuple[int, int, int]) -> tuple[bytearray, list[int]]:
    """CDR bytes of a sensor_msgs/JointState with zero stamp and values, and the message offset of its
    position, velocity and effort values (``counts`` values each).

    Nothing follows an empty sequence, not even the alignment to 8 that Fast CDR's buffer (rclpy's
    ``serialize_message``) has after an empty ``effort``: rosbags' reader refuses that ("CDR message size
    mismatch"); these are the bytes rosbags' ``serialize_cdr`` writes, and rclpy, mcap_ros2 and rosbags read
    them to the intended message (tested)."""
    body, _ = _header(frame_id)
    body += b"\x00" * (align(len(body), 4) - len(body)) + struct.pack("<I", len(names))
    for name in names:
        encoded = name.encode() + b"\x00"
        body += b"\x00" * (align(len(body), 4) - len(body)) + struct.pack("<I", len(encoded)) + encoded
    offsets: list[int] = []
    for count in counts:  # position, velocity, effort
        body += b"\x00" * (align(len(body), 4) - len(body)) + struct.pack("<I", count)
        if count:
            body += b"\x00" * (align(len(body), 8) - len(body))
        offsets.append(len(ENCAPSULATION_CDR_LE) + len(body))
        body += b"\x00" * (8 * count)
    return bytearray(ENCAPSULATION_CDR_LE) + body, offsets


class JointStateEncoder:
    """JointState of one joint with position and velocity (no effort); ``encode(stamp_ns, x, v)``."""

    def __init__(self, joint_name: str, frame_id: str = "") -> None:
        self._template, offsets = _joint_state_template([joint_name], frame_id, (1, 1, 0))
        self._value_offsets = offsets[:2]

    def encode(self, stamp_ns: int, position: float, velocity: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
        struct.pack_into("<iI", self._template, 4, sec, nanosec)
        struct.pack_into("<d", self._template, self._value_offsets[0], position)
        struct.pack_into("<d", self._template, self._value_offsets[1], velocity)
        return bytes(self._template)


class JointStateArrayEncoder:
    """sensor_msgs/JointState of fixed joints with position (and velocity) arrays as raw CDR bytes.

    ``encode(stamp_ns, positions, velocities)`` fills a byte template (``_joint_state_template``) through
    numpy views (no per-joint Python work); ``velocities`` is ignored (empty sequence) when built with
    ``with_velocity=False``."""

    def __init__(self, names: list[str], frame_id: str = "", with_velocity: bool = True) -> None:
        n = len(names)
        self.size = n
        self._template, offsets = _joint_state_template(names, frame_id, (n, n if with_velocity else 0, 0))
        self._positions = np.frombuffer(self._template, dtype="<f8", count=n, offset=offsets[0])
        self._velocities = (np.frombuffer(self._template, dtype="<f8", count=n, offset=offsets[1])
                            if with_velocity else None)

    def encode(self, stamp_ns: int, positions: np.ndarray, velocities: np.ndarray | None) -> bytes:
        """ValueError if an array has not the shape (size,)."""
        shapes = (np.shape(positions), None if velocities is None else np.shape(velocities))
        if shapes[0] != (self.size,) or (self._velocities is not None and shapes[1] not in (None, (self.size,))):
            raise ValueError(f"expected {self.size} positions and velocities, got shapes {shapes}")
        sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
        struct.pack_into("<iI", self._template, 4, sec, nanosec)
        self._positions[:] = positions
        if self._velocities is not None:
            self._velocities[:] = velocities if velocities is not None else np.nan
        return bytes(self._template)


def _joint_state_walk(data: bytes, sequences: int) -> tuple[int, list[tuple[int, int]], int]:
    """(header stamp in ns, (count, message offset of the values) of the first ``sequences`` of position,
    velocity and effort, message offset after the last of them) of a little-endian CDR sensor_msgs/JointState.

    Reads what rclpy serializes too (Fast CDR's buffer may end with bytes after the last field).
    ValueError if malformed or truncated before the end of those sequences."""
    try:
        if bytes(data[:2]) != ENCAPSULATION_CDR_LE[:2]:
            raise ValueError("not little-endian CDR")
        sec, nanosec, frame_length = struct.unpack_from("<iII", data, 4)
        # offsets are relative to the CDR body (after the 4-byte encapsulation)
        offset = align(12 + frame_length, 4)
        (name_count,) = unpack_u32(data, 4 + offset)
        offset += 4
        for _ in range(name_count):
            offset = align(offset, 4)
            (length,) = unpack_u32(data, 4 + offset)
            offset += 4 + length
        found: list[tuple[int, int]] = []
        for _ in range(sequences):
            offset = align(offset, 4)
            (count,) = unpack_u32(data, 4 + offset)
            offset += 4
            if count:
                offset = align(offset, 8)
            found.append((count, 4 + offset))
            offset += 8 * count
    except struct.error as error:
        raise ValueError(f"truncated JointState ({error})") from None
    if 4 + offset > len(data):
        raise ValueError(f"truncated JointState ({len(data)} bytes, {4 + offset} needed)")
    return sec * NANOSECONDS_PER_SECOND + nanosec, found, 4 + offset


def joint_state_length(data: bytes) -> int | None:
    """Length of the sensor_msgs/JointState message in ``data`` from its encapsulation header to its last
    field: less than ``len(data)`` when ``data`` carries Fast CDR's trailing buffer bytes (rclpy's
    ``serialize_message``: 4 after an empty effort), which rosbags' reader refuses beyond 3. None if
    malformed."""
    try:
        return _joint_state_walk(data, 3)[2]
    except ValueError:
        return None


def decode_joint_state_position(data: bytes) -> tuple[int, float]:
    """(header stamp in ns, position[0]) of a little-endian CDR sensor_msgs/JointState.

    Reads both layouts of an empty sequence, so also what rclpy publishes. ValueError if malformed or no
    position."""
    stamp_ns, ((count, offset),), _ = _joint_state_walk(data, 1)
    if count < 1:
        raise ValueError("JointState without a position")
    try:
        (position,) = struct.unpack_from("<d", data, offset)
    except struct.error as error:
        raise ValueError(f"truncated JointState ({error})") from None
    return stamp_ns, float(position)
