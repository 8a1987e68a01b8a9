"""Fast CDR encoding of the loop's trajectory_msgs/JointTrajectory batches (raw bytes, no rosidl objects).

The loop topics carry batches of samples of one joint as a standard ``trajectory_msgs/JointTrajectory``:
``header.stamp`` is the sample time of the first point, ``points[i].time_from_start`` the offset of point i,
and each point has 0 or 1 value in ``positions``, ``velocities``, ``accelerations`` and ``effort``.
Building and (de)serialising such a message through rosidl's Python classes costs ~2 ms per 100 points;
this codec writes and reads the identical CDR bytes with numpy in microseconds, and the nodes publish and
take them with rclpy's serialized-message path (``publish(bytes)``, ``raw=True`` subscriptions).
A test compares every byte with ``rclpy.serialization.serialize_message`` of the same message.

Layout (XCDR1, little endian): 4-byte encapsulation header, then the body; a primitive of size n is aligned
to n relative to the body start. After the first point the alignment of a point's start is periodic, so
all points but the first share one fixed numpy record layout.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
FIELDS = ("positions", "velocities", "accelerations", "effort")
NANOSECONDS_PER_SECOND = 1_000_000_000


class TrajectoryFormatError(ValueError):
    """Bytes that are not a JointTrajectory batch of the expected layout."""


@dataclass(frozen=True)
class TrajectoryBatch:
    """Samples of one joint: arrays of shape (n,); a field absent from the message is None.

    ``stamp_ns`` is the header stamp (first sample time, ns); ``offsets_ns`` the time_from_start values.
    """

    stamp_ns: int
    offsets_ns: IntArray
    positions: FloatArray | None
    velocities: FloatArray | None
    accelerations: FloatArray | None
    effort: FloatArray | None
    joint_name: str
    frame_id: str = ""

    @property
    def size(self) -> int:
        return int(self.offsets_ns.size)

    def sample_times_ns(self) -> IntArray:
        return np.asarray(self.stamp_ns + self.offsets_ns, dtype=np.int64)


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


@functools.lru_cache(maxsize=64)
def _point_layout(present: tuple[bool, bool, bool, bool], start_mod8: int) -> tuple[np.dtype[np.void], int]:
    """Record dtype of one point starting at body offset = start_mod8 (mod 8), and its end mod 8."""
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    position = start_mod8
    for field, has in zip(FIELDS, present, strict=True):
        position = _align(position, 4)
        names.append(f"{field}_count")
        formats.append("<u4")
        offsets.append(position - start_mod8)
        position += 4
        # Fast CDR aligns to the element size after a sequence length even when the sequence is empty.
        position = _align(position, 8)
        if has:
            names.append(field)
            formats.append("<f8")
            offsets.append(position - start_mod8)
            position += 8
    position = _align(position, 4)
    names += ["sec", "nanosec"]
    formats += ["<i4", "<u4"]
    offsets += [position - start_mod8, position + 4 - start_mod8]
    position += 8
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": position - start_mod8})
    return dtype, position % 8


def _string(text: str, offset: int) -> tuple[bytes, int]:
    """CDR string at body offset (aligned to 4): length including NUL, bytes, NUL."""
    data = text.encode("utf-8") + b"\x00"
    padding = _align(offset, 4) - offset
    return b"\x00" * padding + struct.pack("<I", len(data)) + data, offset + padding + 4 + len(data)


def encode_trajectory(
    stamp_ns: int,
    offsets_ns: npt.ArrayLike,
    joint_name: str,
    positions: npt.ArrayLike | None = None,
    velocities: npt.ArrayLike | None = None,
    accelerations: npt.ArrayLike | None = None,
    effort: npt.ArrayLike | None = None,
    frame_id: str = "",
) -> bytes:
    """Serialized JointTrajectory (CDR bytes) of n samples; given arrays have shape (n,)."""
    offsets = np.asarray(offsets_ns, dtype=np.int64)
    values = (positions, velocities, accelerations, effort)
    present = tuple(v is not None for v in values)
    count = int(offsets.size)
    for field, value in zip(FIELDS, values, strict=True):
        if value is not None and np.shape(value) != (count,):
            raise ValueError(f"{field} must have shape ({count},), got {np.shape(value)}")
    sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
    head = bytearray(struct.pack("<iI", sec, nanosec))
    piece, offset = _string(frame_id, 8)
    head += piece
    padding = _align(offset, 4) - offset
    head += b"\x00" * padding + struct.pack("<I", 1)
    offset += padding + 4
    piece, offset = _string(joint_name, offset)
    head += piece
    padding = _align(offset, 4) - offset
    head += b"\x00" * padding + struct.pack("<I", count)
    offset += padding + 4
    if count == 0:
        return ENCAPSULATION_CDR_LE + bytes(head)
    first_dtype, next_mod = _point_layout(present, offset % 8)  # type: ignore[arg-type]
    rest_dtype, steady_mod = _point_layout(present, next_mod)  # type: ignore[arg-type]
    if steady_mod != next_mod:  # never happens for this schema (periodic after one point); guard anyway
        raise AssertionError("non-periodic JointTrajectory point layout")
    first = np.zeros(1, dtype=first_dtype)
    rest = np.zeros(count - 1, dtype=rest_dtype)
    point_sec, point_nanosec = np.divmod(offsets, NANOSECONDS_PER_SECOND)
    for records, sl in ((first, slice(0, 1)), (rest, slice(1, None))):
        records["sec"] = point_sec[sl]
        records["nanosec"] = point_nanosec[sl]
        for field, value in zip(FIELDS, values, strict=True):
            if value is not None:
                records[f"{field}_count"] = 1
                records[field] = np.asarray(value, dtype=np.float64)[sl]
    return ENCAPSULATION_CDR_LE + bytes(head) + first.tobytes() + rest.tobytes()


def _read_string(body: memoryview, offset: int) -> tuple[str, int]:
    offset = _align(offset, 4)
    if offset + 4 > len(body):
        raise TrajectoryFormatError("truncated string length")
    (length,) = struct.unpack_from("<I", body, offset)
    end = offset + 4 + length
    if length < 1 or end > len(body):
        raise TrajectoryFormatError("bad string length")
    return bytes(body[offset + 4 : end - 1]).decode("utf-8", errors="replace"), end


def decode_trajectory(data: bytes) -> TrajectoryBatch:
    """Parse a JointTrajectory batch written by ``encode_trajectory`` (or any publisher using the same
    one-joint, 0-or-1-values-per-field layout). Raises TrajectoryFormatError for anything else."""
    if len(data) < 12 or data[:4] != ENCAPSULATION_CDR_LE:
        raise TrajectoryFormatError("not a little-endian CDR message")
    body = memoryview(data)[4:]
    sec, nanosec = struct.unpack_from("<iI", body, 0)
    frame_id, offset = _read_string(body, 8)
    offset = _align(offset, 4)
    (name_count,) = struct.unpack_from("<I", body, offset)
    offset += 4
    if name_count != 1:
        raise TrajectoryFormatError(f"expected exactly one joint name, got {name_count}")
    joint_name, offset = _read_string(body, offset)
    offset = _align(offset, 4)
    if offset + 4 > len(body):
        raise TrajectoryFormatError("truncated point count")
    (count,) = struct.unpack_from("<I", body, offset)
    offset += 4
    stamp_ns = int(sec) * NANOSECONDS_PER_SECOND + int(nanosec)
    if count == 0:
        return TrajectoryBatch(stamp_ns, np.zeros(0, np.int64), None, None, None, None, joint_name, frame_id)
    # Presence of each field from the first point's counts (each 0 or 1).
    present: list[bool] = []
    probe = offset
    for _ in FIELDS:
        probe = _align(probe, 4)
        if probe + 4 > len(body):
            raise TrajectoryFormatError("truncated point")
        (n,) = struct.unpack_from("<I", body, probe)
        if n > 1:
            raise TrajectoryFormatError(f"expected 0 or 1 value per field and point, got {n}")
        probe = _align(probe + 4, 8) + 8 * n
        present.append(bool(n))
    key = (present[0], present[1], present[2], present[3])
    first_dtype, next_mod = _point_layout(key, offset % 8)
    rest_dtype, _ = _point_layout(key, next_mod)
    needed = offset + first_dtype.itemsize + (count - 1) * rest_dtype.itemsize
    if not needed <= len(body) < needed + 8:  # serializers may pad the end to a multiple of 8
        raise TrajectoryFormatError(f"length {len(body)} does not match {count} points of the expected layout")
    first = np.frombuffer(body, dtype=first_dtype, count=1, offset=offset)
    rest = np.frombuffer(body, dtype=rest_dtype, count=count - 1, offset=offset + first_dtype.itemsize)
    arrays: dict[str, FloatArray | None] = {}
    for field, has in zip(FIELDS, key, strict=True):
        expected = int(has)
        if not (np.all(first[f"{field}_count"] == expected) and np.all(rest[f"{field}_count"] == expected)):
            raise TrajectoryFormatError(f"points disagree on the number of {field}")
        arrays[field] = np.concatenate([first[field], rest[field]]).astype(np.float64) if has else None
    offsets_ns = (np.concatenate([first["sec"], rest["sec"]]).astype(np.int64) * NANOSECONDS_PER_SECOND
                  + np.concatenate([first["nanosec"], rest["nanosec"]]).astype(np.int64))
    return TrajectoryBatch(stamp_ns, offsets_ns, arrays["positions"], arrays["velocities"],
                           arrays["accelerations"], arrays["effort"], joint_name, frame_id)
