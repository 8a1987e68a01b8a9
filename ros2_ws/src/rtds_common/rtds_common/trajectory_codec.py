"""Fast CDR encoding of the loop's trajectory_msgs/JointTrajectory batches (raw bytes, no rosidl objects).

The loop topics carry batches of samples of one joint as a standard ``trajectory_msgs/JointTrajectory``:
``header.stamp`` is the sample time of the first point, ``points[i].time_from_start`` the offset of point i,
and each point has 0 or 1 value in ``positions``, ``velocities``, ``accelerations`` and ``effort``.
Building and (de)serialising such a message through rosidl's Python classes costs ~2 ms per 100 points;
this codec writes and reads the CDR bytes with numpy in microseconds, and the nodes publish and take them
with rclpy's serialized-message path (``publish(bytes)``, ``raw=True`` subscriptions).

Layout (XCDR1, little endian): 4-byte encapsulation header, then the body; a primitive of size n is aligned
to n relative to the body start. After the first point the alignment of a point's start is periodic, so
all points but the first share one fixed numpy record layout.

The encoder writes the message and nothing after its last field: byte for byte what rosbags'
``serialize_cdr`` writes, which rclpy's ``deserialize_message`` (Fast CDR), mcap_ros2 and rosbags all read
back to the same message (tested). ``rclpy.serialization.serialize_message`` writes the same fields but
sends Fast CDR's whole buffer, whose size is computed as if every double sequence were aligned to 8: up to
8 bytes per point after the last field, which rosbags' ``deserialize_cdr`` refuses ("CDR message size
mismatch": it accepts at most 3). The decoder reads both.

One-point batches (every message of the real-time loop, and of the stepped loop at a one-sample delay) take
a fast path: one precompiled ``struct.Struct`` per layout (joint name, frame id, fields present) packs or
unpacks the whole message in one call, the constant bytes (encapsulation, strings, counts, padding) coming
from a template that the general path produced. Encoding: the template is the general encoder's own output
for that layout, so the bytes are the same by construction. Decoding: a message is decoded by a template
only if all its constant bytes equal those of a message the general decoder parsed before (same length
too), so it has the same layout and the general decoder would return the same batch; anything else goes
through the general decoder. Each layout's pack and match are written out as straight-line code and compiled
once (``_one_point_functions``, as ``collections.namedtuple`` does): about 1 us per call instead of 15-50 us.

``encode_one_point`` / ``decode_one_point`` are that fast path with plain floats and ints instead of numpy
arrays (``OnePoint``): in the running graph, where each node wakes once per message with cold caches, the
arrays and the batch object cost several times their hot-loop time (measured: bench/hop_timing.py). The
bytes are those of ``encode_trajectory``; ``decode_one_point`` returns None for anything that is not a
one-point message of a layout already seen (the caller then uses ``decode_trajectory``).
"""

from __future__ import annotations

import functools
import re
import struct
import typing
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from rtds_common.cdr import ENCAPSULATION_CDR_LE, NANOSECONDS_PER_SECOND, align, unpack_u32

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
FIELDS = ("positions", "velocities", "accelerations", "effort")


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


class OnePoint(NamedTuple):
    """The single point of a one-point batch as plain numbers; an absent field is None."""

    stamp_ns: int  # header stamp
    offset_ns: int  # the point's time_from_start
    position: float | None
    velocity: float | None
    acceleration: float | None
    effort: float | None


@functools.lru_cache(maxsize=128)
def _point_layout(
    present: tuple[bool, bool, bool, bool], start_mod8: int, size_bound: bool = False
) -> tuple[np.dtype[np.void], int]:
    """Record dtype of one point starting at body offset = start_mod8 (mod 8), and its end mod 8.

    Fast CDR aligns a sequence's doubles to 8 only when the sequence is not empty. Its *buffer size*,
    however, is computed as if it aligned every double sequence (``size_bound=True``), and rclpy sends the
    whole buffer, so a message from rclpy may carry up to that many trailing bytes after the last field.
    """
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    position = start_mod8
    for field, has in zip(FIELDS, present, strict=True):
        position = align(position, 4)
        names.append(f"{field}_count")
        formats.append("<u4")
        offsets.append(position - start_mod8)
        position += 4
        if has or size_bound:
            position = align(position, 8)
        if has:
            names.append(field)
            formats.append("<f8")
            offsets.append(position - start_mod8)
            position += 8
    position = align(position, 4)
    names += ["sec", "nanosec"]
    formats += ["<i4", "<u4"]
    offsets += [position - start_mod8, position + 4 - start_mod8]
    position += 8
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": position - start_mod8})
    return dtype, position % 8


def _size_bound(present: tuple[bool, bool, bool, bool], points_offset: int, count: int) -> int:
    """Body length rclpy (Fast CDR) gives a message whose points start at ``points_offset``."""
    position = points_offset
    for _ in range(count):
        dtype, _ = _point_layout(present, position % 8, True)
        position += dtype.itemsize
    return position


def _string(text: str, offset: int) -> tuple[bytes, int]:
    """CDR string at body offset (aligned to 4): length including NUL, bytes, NUL."""
    data = text.encode("utf-8") + b"\x00"
    padding = align(offset, 4) - offset
    return b"\x00" * padding + struct.pack("<I", len(data)) + data, offset + padding + 4 + len(data)


_F8 = np.dtype(np.float64)
_I8 = np.dtype(np.int64)
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class _OnePointTemplate:
    """Whole-message struct of a one-point batch: constant byte chunks interleaved with the variable fields.

    Variable fields, in message order: stamp sec (i4), stamp nanosec (u4), one f8 per present field
    (FIELDS order), point sec (i4), point nanosec (u4). ``args`` is the packing argument list with the
    constant chunks in place (variables None); ``variables`` / ``constants`` are their indices in it.
    """

    struct: struct.Struct
    args: tuple[object, ...]
    variables: tuple[int, ...]
    constants: tuple[bytes, ...]
    constant_indices: tuple[int, ...]
    present: tuple[bool, bool, bool, bool]
    joint_name: str
    frame_id: str
    #: ``pack(stamp_ns, offset_ns, position, velocity, acceleration, effort)``: the message (the absent fields'
    #: arguments are ignored), None when a time does not fit int32 seconds
    pack: typing.Callable[[int, int, float | None, float | None, float | None, float | None], bytes | None]
    #: ``match(data)``: the point if data (of the template's length) has all the constant bytes, else None
    match: typing.Callable[[bytes], OnePoint | None]


def _one_point_template(message: bytes, point_offset: int, present: tuple[bool, bool, bool, bool],
                        joint_name: str, frame_id: str) -> _OnePointTemplate:
    """Template of the one-point ``message`` whose point starts at body offset ``point_offset``."""
    dtype, _ = _point_layout(present, point_offset % 8)
    fields = dtype.fields
    assert fields is not None
    start = 4 + point_offset  # message offset of the point
    slots = [(4, "i"), (8, "I")]
    slots += [(start + fields[field][1], "d") for field, has in zip(FIELDS, present, strict=True) if has]
    slots += [(start + fields["sec"][1], "i"), (start + fields["nanosec"][1], "I")]
    fmt = ["<"]
    args: list[object] = []
    variables: list[int] = []
    constant_indices: list[int] = []
    position = 0
    for offset, code in slots:
        if offset > position:
            fmt.append(f"{offset - position}s")
            constant_indices.append(len(args))
            args.append(bytes(message[position:offset]))
        fmt.append(code)
        variables.append(len(args))
        args.append(None)
        position = offset + (8 if code == "d" else 4)
    if len(message) > position:
        fmt.append(f"{len(message) - position}s")
        constant_indices.append(len(args))
        args.append(bytes(message[position:]))
    packer = struct.Struct("".join(fmt))
    if packer.size != len(message):  # layout and message disagree: never for messages of this schema
        raise AssertionError("one-point template does not cover the message")
    constants = tuple(typing.cast(bytes, args[i]) for i in constant_indices)
    pack, match = _one_point_functions(packer, len(args), variables, constant_indices, constants, present)
    return _OnePointTemplate(packer, tuple(args), tuple(variables), constants, tuple(constant_indices), present,
                             joint_name, frame_id, pack, match)


def _one_point_functions(packer: struct.Struct, count: int, variables: list[int], constant_indices: list[int],
                         constants: tuple[bytes, ...], present: tuple[bool, bool, bool, bool]) -> tuple[
        typing.Callable[[int, int, float | None, float | None, float | None, float | None], bytes | None],
        typing.Callable[[bytes], OnePoint | None]]:
    """The template's pack and match as straight-line code for its layout, written out and compiled once (as
    ``collections.namedtuple`` does): the message is one ``struct`` call plus a few assignments, with no loop
    over the fields and no lists (in the running graph each node wakes with cold caches, where every
    bytecode counts; bench/hop_timing.py). The same bytes and values as the loops they replace."""
    names = [f"_{i}" for i in range(count)]
    fields = ("position", "velocity", "acceleration", "effort")
    slot_of = {}
    for number, (field, has) in enumerate(zip(fields, present, strict=True)):
        if has:
            slot_of[field] = names[variables[2 + sum(present[:number])]]
    last = 2 + sum(present)
    stamp = f"{names[variables[0]]} * NS + {names[variables[1]]}"
    offset = f"{names[variables[last]]} * NS + {names[variables[last + 1]]}"
    pack_args = list(names)
    for i, constant in enumerate(constant_indices):
        pack_args[constant] = f"C[{i}]"
    pack_args[variables[0]], pack_args[variables[1]] = "sec", "nanosec"
    for field in slot_of:
        pack_args[names.index(slot_of[field])] = field
    pack_args[variables[last]], pack_args[variables[last + 1]] = "point_sec", "point_nanosec"
    unpacked = ", ".join(names) + ("," if count == 1 else "")
    kept = ", ".join(names[i] for i in constant_indices) + ("," if len(constant_indices) == 1 else "")
    source = f"""
def pack(stamp_ns, offset_ns, position, velocity, acceleration, effort):
    sec, nanosec = divmod(stamp_ns, NS)
    point_sec, point_nanosec = divmod(offset_ns, NS)
    if not (LOW <= point_sec <= HIGH and LOW <= sec <= HIGH):
        return None
    return PACK({", ".join(pack_args)})

def match(data):
    {unpacked} = UNPACK(data)
    if ({kept}) != C:
        return None
    return POINT({stamp}, {offset}, {", ".join(slot_of.get(field, "None") for field in fields)})
"""
    namespace: dict[str, typing.Any] = {"NS": NANOSECONDS_PER_SECOND, "LOW": _INT32_MIN, "HIGH": _INT32_MAX,
                                        "PACK": packer.pack, "UNPACK": packer.unpack, "C": constants,
                                        "POINT": OnePoint}
    exec(compile(source, f"<one-point template {packer.format}>", "exec"), namespace)
    return namespace["pack"], namespace["match"]


_ENCODE_TEMPLATES: dict[tuple[tuple[bool, bool, bool, bool], str, str], _OnePointTemplate] = {}
_DECODE_TEMPLATES: dict[int, list[_OnePointTemplate]] = {}
_MAX_TEMPLATES = 64
_MAX_TEMPLATES_PER_LENGTH = 4


def _encode_template(present: tuple[bool, bool, bool, bool], joint_name: str, frame_id: str) -> _OnePointTemplate:
    key = (present, joint_name, frame_id)
    template = _ENCODE_TEMPLATES.get(key)
    if template is None:
        one = np.zeros(1)
        f = [one if has else None for has in present]
        message = _encode_general(0, np.zeros(1, np.int64), joint_name, f[0], f[1], f[2], f[3], frame_id=frame_id)
        template = _one_point_template(message, _points_offset(message), present, joint_name, frame_id)
        if len(_ENCODE_TEMPLATES) >= _MAX_TEMPLATES:
            _ENCODE_TEMPLATES.clear()
        _ENCODE_TEMPLATES[key] = template
    return template


def one_point_layout(present: tuple[bool, bool, bool, bool], joint_name: str,
                     frame_id: str = "") -> tuple[bytes, dict[str, int]]:
    """The bytes ``encode_one_point`` gives a one-point message of this layout (fields ``present`` in FIELDS
    order) with every variable 0, and the message offset of each variable: ``sec`` (int32), ``nanosec``
    (uint32) of the header stamp, each present field of FIELDS (float64, little endian), ``point_sec``
    (int32), ``point_nanosec`` (uint32) of the point's time_from_start. All other bytes are the same in every
    message of the layout (``rtds_common.compiled_hop`` builds its messages on this)."""
    template = _encode_template(present, joint_name, frame_id)
    message = template.pack(0, 0, 0.0, 0.0, 0.0, 0.0)
    assert message is not None
    offsets: list[int] = []
    position = 0
    for count, code in re.findall(r"(\d*)([siId])", template.struct.format.lstrip("<")):
        if code == "s":
            position += int(count)
            continue
        offsets.append(position)
        position += 8 if code == "d" else 4
    names = ["sec", "nanosec", *[f for f, has in zip(FIELDS, present, strict=True) if has], "point_sec",
             "point_nanosec"]
    return message, dict(zip(names, offsets, strict=True))


def _points_offset(message: bytes) -> int:
    """Body offset of the first point of a message written by the general encoder."""
    body = memoryview(message)[4:]
    _, offset = _read_string(body, 8)
    offset = align(offset, 4) + 4
    _, offset = _read_string(body, offset)
    return align(offset, 4) + 4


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
    if type(offsets_ns) is np.ndarray and offsets_ns.shape == (1,) and offsets_ns.dtype is _I8:
        # One point, float64/int64 arrays: one struct call (the general path below gives the same bytes).
        values = (positions, velocities, accelerations, effort)
        for value in values:
            if value is not None and not (type(value) is np.ndarray and value.shape == (1,) and value.dtype is _F8):
                break
        else:
            scalars = [None if value is None else float(typing.cast(FloatArray, value)[0]) for value in values]
            packed = _pack_one_point(int(stamp_ns), int(offsets_ns[0]), joint_name, scalars, frame_id)
            if packed is not None:
                return packed
    return _encode_general(stamp_ns, offsets_ns, joint_name, positions, velocities, accelerations, effort,
                           frame_id=frame_id)


def encode_one_point(stamp_ns: int, offset_ns: int, joint_name: str, position: float | None = None,
                     velocity: float | None = None, acceleration: float | None = None,
                     effort: float | None = None, frame_id: str = "") -> bytes:
    """``encode_trajectory`` of one point from plain numbers (the same bytes, without numpy)."""
    template = _encode_template((position is not None, velocity is not None, acceleration is not None,
                                 effort is not None), joint_name, frame_id)
    packed = template.pack(stamp_ns, offset_ns, position, velocity, acceleration, effort)
    if packed is not None:
        return packed
    one = np.array([offset_ns], dtype=np.int64)
    arrays = [None if v is None else np.array([v], dtype=np.float64)
              for v in (position, velocity, acceleration, effort)]
    return _encode_general(stamp_ns, one, joint_name, arrays[0], arrays[1], arrays[2], arrays[3], frame_id=frame_id)


def _pack_one_point(stamp_ns: int, offset_ns: int, joint_name: str, values: list[float | None],
                    frame_id: str) -> bytes | None:
    """The one-point template packed with these values (FIELDS order, None = absent); None when a time
    does not fit the message's int32 seconds (the general path then raises the error)."""
    template = _encode_template((values[0] is not None, values[1] is not None, values[2] is not None,
                                 values[3] is not None), joint_name, frame_id)
    return template.pack(stamp_ns, offset_ns, values[0], values[1], values[2], values[3])


def _encode_general(
    stamp_ns: int,
    offsets_ns: npt.ArrayLike,
    joint_name: str,
    positions: npt.ArrayLike | None = None,
    velocities: npt.ArrayLike | None = None,
    accelerations: npt.ArrayLike | None = None,
    effort: npt.ArrayLike | None = None,
    frame_id: str = "",
) -> bytes:
    """General path of ``encode_trajectory`` (any number of points)."""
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
    padding = align(offset, 4) - offset
    head += b"\x00" * padding + struct.pack("<I", 1)
    offset += padding + 4
    piece, offset = _string(joint_name, offset)
    head += piece
    padding = align(offset, 4) - offset
    head += b"\x00" * padding + struct.pack("<I", count)
    offset += padding + 4
    if count == 0:
        return ENCAPSULATION_CDR_LE + bytes(head)
    first_dtype, next_mod = _point_layout(present, offset % 8)
    rest_dtype, steady_mod = _point_layout(present, next_mod)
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
    offset = align(offset, 4)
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
    matched = _match_one_point(data)
    if matched is not None:
        template, point = matched
        arrays = [None if value is None else np.array([value], dtype=np.float64) for value in point[2:]]
        return TrajectoryBatch(point.stamp_ns, np.array([point.offset_ns], dtype=np.int64),
                               arrays[0], arrays[1], arrays[2], arrays[3], template.joint_name, template.frame_id)
    try:
        return _decode_general(data, remember=True)
    except (struct.error, ValueError, IndexError, TypeError) as error:  # truncated or garbled beyond the checks
        if isinstance(error, TrajectoryFormatError):
            raise
        raise TrajectoryFormatError(f"malformed JointTrajectory: {error}") from None


def decode_one_point(data: bytes, frame_id: str = "", joint_name: str | None = None) -> OnePoint | None:
    """The point of a one-point message of a layout already seen by ``decode_trajectory`` with this
    ``frame_id`` (and this ``joint_name`` unless None) (plain numbers, no numpy); None for anything else:
    then call ``decode_trajectory``, which parses it (and learns its layout) or raises."""
    matched = _match_one_point(data)
    if matched is None or matched[0].frame_id != frame_id or (joint_name is not None
                                                              and matched[0].joint_name != joint_name):
        return None
    return matched[1]


def _match_one_point(data: bytes) -> tuple[_OnePointTemplate, OnePoint] | None:
    """(template, the point) if a remembered one-point layout has all of data's constant bytes; None
    otherwise."""
    templates = _DECODE_TEMPLATES.get(len(data))
    if templates is None:
        return None
    for template in templates:
        point = template.match(data)
        if point is not None:
            return template, point
    return None


def _remember_decode_template(data: bytes, point_offset: int, present: tuple[bool, bool, bool, bool],
                              joint_name: str, frame_id: str) -> None:
    """Make the fast path decode messages with exactly the constant bytes of ``data`` (one point)."""
    if len(_DECODE_TEMPLATES.get(len(data), ())) >= _MAX_TEMPLATES_PER_LENGTH:
        return  # e.g. a publisher whose padding bytes vary (rclpy leaves them uninitialised): general path only
    if sum(len(t) for t in _DECODE_TEMPLATES.values()) >= _MAX_TEMPLATES:
        _DECODE_TEMPLATES.clear()
    template = _one_point_template(bytes(data), point_offset, present, joint_name, frame_id)
    _DECODE_TEMPLATES.setdefault(len(data), []).append(template)


def _layout(data: bytes) -> tuple[int, int, int, int, int, int, int, tuple[bool, bool, bool, bool]]:
    """Where the parts of ``data`` are, as message offsets: (frame_id start, its end, joint name start, its
    end, points, first point, end of the last field, fields present (FIELDS order; all False without
    points)). Checks what decode_trajectory checks short of the values (one joint, 0 or 1 value per field,
    a length the points need, up to what Fast CDR's buffer adds: ``_size_bound``); TrajectoryFormatError
    (or struct.error) otherwise. Straight-line offset arithmetic: the recorder runs it on every message
    (``message_length``)."""
    size = len(data)
    if size < 16 or data[:4] != ENCAPSULATION_CDR_LE:
        raise TrajectoryFormatError("not a little-endian CDR message")
    (length,) = unpack_u32(data, 12)  # frame_id: length with NUL, at body offset 8
    frame_start, frame_end = 16, 16 + length - 1
    offset = align(frame_end + 1 - 4, 4) + 4  # body offsets aligned, message offsets = body + 4
    if length < 1 or offset + 8 > size:
        raise TrajectoryFormatError("bad string length")
    (name_count,) = unpack_u32(data, offset)
    if name_count != 1:
        raise TrajectoryFormatError(f"expected exactly one joint name, got {name_count}")
    (length,) = unpack_u32(data, offset + 4)
    joint_start, joint_end = offset + 8, offset + 8 + length - 1
    offset = align(joint_end + 1 - 4, 4) + 4
    if length < 1 or offset + 4 > size:
        raise TrajectoryFormatError("truncated point count")
    (count,) = unpack_u32(data, offset)
    offset += 4
    if count == 0:
        return frame_start, frame_end, joint_start, joint_end, 0, offset, offset, (False, False, False, False)
    probe = offset - 4  # body offset
    flags = []
    for _ in range(4):
        probe = align(probe, 4)
        if probe + 8 > size:
            raise TrajectoryFormatError("truncated point")
        (n,) = unpack_u32(data, probe + 4)
        if n > 1:
            raise TrajectoryFormatError(f"expected 0 or 1 value per field and point, got {n}")
        probe += 4
        if n:
            probe = align(probe, 8) + 8
        flags.append(n == 1)
    present = (flags[0], flags[1], flags[2], flags[3])
    body_offset = offset - 4
    first_dtype, next_mod = _point_layout(present, body_offset % 8)
    rest_dtype, _ = _point_layout(present, next_mod)
    end = offset + first_dtype.itemsize + (count - 1) * rest_dtype.itemsize
    if end > size or (end < size and size - 4 > max(end - 4, _size_bound(present, body_offset, count)) + 8):
        raise TrajectoryFormatError(f"length {size - 4} does not match {count} points of the expected layout")
    return frame_start, frame_end, joint_start, joint_end, count, offset, end, present


def message_length(data: bytes) -> int | None:
    """Length of the JointTrajectory message in ``data`` from its encapsulation header to its last field: less
    than ``len(data)`` when ``data`` carries Fast CDR's trailing buffer bytes (rclpy's ``serialize_message``),
    which rosbags' reader refuses beyond 3. None if ``data`` is not a message ``decode_trajectory`` reads."""
    try:
        return _layout(data)[6]
    except (TrajectoryFormatError, struct.error):
        return None


def _decode_general(data: bytes, remember: bool = False) -> TrajectoryBatch:
    """General path of ``decode_trajectory``; ``remember``: make a one-point layout a fast-path template."""
    frame_start, frame_end, joint_start, joint_end, count, start, _, key = _layout(data)
    frame_id = bytes(data[frame_start:frame_end]).decode("utf-8", errors="replace")
    joint_name = bytes(data[joint_start:joint_end]).decode("utf-8", errors="replace")
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    stamp_ns = int(sec) * NANOSECONDS_PER_SECOND + int(nanosec)
    if count == 0:
        return TrajectoryBatch(stamp_ns, np.zeros(0, np.int64), None, None, None, None, joint_name, frame_id)
    body = memoryview(data)[4:]
    offset = start - 4
    first_dtype, next_mod = _point_layout(key, offset % 8)
    rest_dtype, _ = _point_layout(key, next_mod)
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
    if remember and count == 1:  # any accepted length: trailing bytes are constants of the template too
        _remember_decode_template(data, offset, key, joint_name, frame_id)
    return TrajectoryBatch(stamp_ns, offsets_ns, arrays["positions"], arrays["velocities"],
                           arrays["accelerations"], arrays["effort"], joint_name, frame_id)
