"""Per-sample sensor messages as raw CDR bytes: geometry_msgs/WrenchStamped and sensor_msgs/JointState.

beam_node publishes one of each per sample; building them through rosidl's Python classes would cost
more than the loop itself, so each encoder fills a byte template with struct.pack_into (about a
microsecond). A test checks the bytes deserialize to the intended message with rclpy.
"""

from __future__ import annotations

import struct

import numpy as np

from rtds_common.trajectory_codec import ENCAPSULATION_CDR_LE, NANOSECONDS_PER_SECOND


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def _header(frame_id: str) -> tuple[bytearray, int]:
    """CDR body of std_msgs/Header with a zero stamp; returns (body, offset after it)."""
    name = frame_id.encode() + b"\x00"
    body = bytearray(struct.pack("<iII", 0, 0, len(name)) + name)
    return body, len(body)


class WrenchStampedEncoder:
    """WrenchStamped with force (x, y, z) and zero torque; ``encode(stamp_ns, fx, fy, fz)``."""

    def __init__(self, frame_id: str) -> None:
        body, offset = _header(frame_id)
        self._force_offset = _align(offset, 8)
        body += b"\x00" * (self._force_offset - offset + 48)
        self._template = bytearray(ENCAPSULATION_CDR_LE) + body

    def encode(self, stamp_ns: int, force_x: float, force_y: float, force_z: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
        struct.pack_into("<iI", self._template, 4, sec, nanosec)
        struct.pack_into("<3d", self._template, 4 + self._force_offset, force_x, force_y, force_z)
        return bytes(self._template)


class JointStateEncoder:
    """JointState of one joint with position and velocity (no effort); ``encode(stamp_ns, x, v)``."""

    def __init__(self, joint_name: str, frame_id: str = "") -> None:
        body, offset = _header(frame_id)
        name = joint_name.encode() + b"\x00"
        pad = _align(offset, 4) - offset
        body += b"\x00" * pad + struct.pack("<II", 1, len(name)) + name
        offset = len(body)
        self._value_offsets: list[int] = []
        for count in (1, 1, 0):  # position, velocity, effort
            pad = _align(offset, 4) - offset
            body += b"\x00" * pad + struct.pack("<I", count)
            offset = len(body)
            aligned = _align(offset, 8)  # Fast CDR aligns to the element size even for an empty sequence
            body += b"\x00" * (aligned - offset)
            offset = aligned
            if count:
                self._value_offsets.append(offset)
                body += b"\x00" * 8
                offset += 8
        self._template = bytearray(ENCAPSULATION_CDR_LE) + body

    def encode(self, stamp_ns: int, position: float, velocity: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
        struct.pack_into("<iI", self._template, 4, sec, nanosec)
        struct.pack_into("<d", self._template, 4 + self._value_offsets[0], position)
        struct.pack_into("<d", self._template, 4 + self._value_offsets[1], velocity)
        return bytes(self._template)


class JointStateArrayEncoder:
    """sensor_msgs/JointState of fixed joints with position (and velocity) arrays as raw CDR bytes.

    ``encode(stamp_ns, positions, velocities)`` fills a byte template through numpy views (no per-joint
    Python work); ``velocities`` is ignored (empty sequence) when built with ``with_velocity=False``.
    Little-endian CDR as rclpy serializes it, except that an empty sequence (effort) is not followed by
    alignment padding, which Fast CDR adds and rosbags' reader refuses ("size mismatch"); rclpy and rosbags
    both deserialize these bytes to the intended message (tested)."""

    def __init__(self, names: list[str], frame_id: str = "", with_velocity: bool = True) -> None:
        body, _ = _header(frame_id)
        body += b"\x00" * (_align(len(body), 4) - len(body)) + struct.pack("<I", len(names))
        for name in names:
            encoded = name.encode() + b"\x00"
            body += b"\x00" * (_align(len(body), 4) - len(body)) + struct.pack("<I", len(encoded)) + encoded
        n = len(names)
        offsets: list[int] = []
        for count in (n, n if with_velocity else 0, 0):  # position, velocity, effort
            body += b"\x00" * (_align(len(body), 4) - len(body)) + struct.pack("<I", count)
            if count:  # no padding after an empty sequence: rclpy reads both, rosbags only this form
                body += b"\x00" * (_align(len(body), 8) - len(body))
            offsets.append(len(body))
            body += b"\x00" * (8 * count)
        self.size = n
        self._template = bytearray(ENCAPSULATION_CDR_LE) + body
        head = len(ENCAPSULATION_CDR_LE)
        self._positions = np.frombuffer(self._template, dtype="<f8", count=n, offset=head + offsets[0])
        self._velocities = (np.frombuffer(self._template, dtype="<f8", count=n, offset=head + offsets[1])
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


def decode_joint_state_position(data: bytes) -> tuple[int, float]:
    """(header stamp in ns, position[0]) of a little-endian CDR sensor_msgs/JointState.

    Tolerates both layouts of an empty sequence (Fast CDR pads it to the element size, rosbags does not),
    which stop rosbags' own decoder on messages published by rclpy. ValueError if malformed or no position.
    """
    try:
        if bytes(data[:2]) != ENCAPSULATION_CDR_LE[:2]:
            raise ValueError("not little-endian CDR")
        sec, nanosec, frame_length = struct.unpack_from("<iII", data, 4)
        offset = 12 + frame_length  # offsets are relative to the CDR body (after the 4-byte encapsulation)
        offset = _align(offset, 4)
        (name_count,) = struct.unpack_from("<I", data, 4 + offset)
        offset += 4
        for _ in range(name_count):
            offset = _align(offset, 4)
            (length,) = struct.unpack_from("<I", data, 4 + offset)
            offset += 4 + length
        offset = _align(offset, 4)
        (position_count,) = struct.unpack_from("<I", data, 4 + offset)
        if position_count < 1:
            raise ValueError("JointState without a position")
        (position,) = struct.unpack_from("<d", data, 4 + _align(offset + 4, 8))
    except struct.error as error:
        raise ValueError(f"truncated JointState ({error})") from None
    return sec * NANOSECONDS_PER_SECOND + nanosec, float(position)
