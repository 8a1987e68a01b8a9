"""The XCDR1 little-endian primitives that the message codecs share (trajectory_codec, sensor_codec).

A CDR message is a 4-byte encapsulation header, then the body; a primitive of size n sits at a body offset
that is a multiple of n (``align``). Kept in one place so that both codecs walk the layout the same way.
"""

from __future__ import annotations

import struct

#: the encapsulation header of a little-endian plain CDR message (rosbags' ``serialize_cdr``, Fast CDR)
ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
NANOSECONDS_PER_SECOND = 1_000_000_000
#: ``unpack_u32(data, offset)``: the little-endian uint32 at ``offset``, as a 1-tuple
unpack_u32 = struct.Struct("<I").unpack_from


def align(offset: int, size: int) -> int:
    """``offset`` rounded up to a multiple of ``size`` (a power of two: 1, 2, 4 or 8)."""
    return offset + size - 1 & -size
