"""Per-sample sensor messages as raw CDR bytes: geometry_msgs/WrenchStamped and sensor_msgs/JointState.

beam_node publishes one of each per sample; building them through rosidl's Python classes would cost
more than the loop itself, so each encoder fills a byte template with struct.pack_into (about a
microsecond). A test checks the bytes deserialize to the intended message with rclpy.
"""

from __future__ import annotations

import struct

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
