"""The private rosbags paths rtds uses, in one place, for the rosbags version they were tested with.

rosbags' public ``Writer`` keeps an MCAP bag's open chunk in memory and has no call that appends a message
cheaply or writes the open chunk out. ``rtds_analysis.bag.BagWriter`` needs both:

* ``append_message``: the recorder's MCAP fast path. It appends the message record to rosbags' open chunk
  itself and keeps the counts, time range, chunk index and the 1 MiB chunk limit the way rosbags'
  ``Writer.write`` and ``McapWriter.write`` do; the file is byte for byte rosbags' own (tested). The public
  ``Writer.write`` costs more per message than the recorder can spare at 30 000 msg/s (it looks the
  connection up in a list of dataclasses: bench/bench_bag_writer.py, docs/performance.md).
* ``flush_open_chunk``: writes the open chunk out and flushes the file, the way rosbags' own ``close`` does,
  so that a killed recorder loses at most one flush period (the crash bound).

Importing this module checks the installed rosbags against ``TESTED_ROSBAGS`` and raises ImportError with one
line naming both on any other: a rosbags upgrade must be tested here before it writes bags.
"""

from __future__ import annotations

import struct
from importlib import metadata
from typing import Any

#: the rosbags versions these paths were tested with (requirements/python.txt pins it)
TESTED_ROSBAGS = ("0.11.9",)

_INSTALLED = metadata.version("rosbags")
if _INSTALLED not in TESTED_ROSBAGS:
    raise ImportError(f"rtds_analysis.rosbags_private: rosbags {_INSTALLED} is installed, but the private rosbags "
                      f"paths of rtds were tested with {', '.join(TESTED_ROSBAGS)} only: test them with it and add "
                      "it to TESTED_ROSBAGS")

from rosbags.rosbag2 import Writer  # noqa: E402
from rosbags.rosbag2.storage_mcap import McapWriter  # noqa: E402

# MCAP message record: opcode 0x05, record length, channel id, sequence, log time, publish time (then data)
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_RECORD.size - 9  # the record length counts what follows opcode and length
_CHUNK_LIMIT = 2**20  # rosbags closes the open chunk once it is larger than this (McapWriter.write)


def mcap_storage(writer: Writer) -> Any | None:
    """The open MCAP storage of an opened rosbags ``Writer`` (what ``append_message`` writes into); None for
    any other storage (sqlite3)."""
    storage = writer.storage
    return storage if isinstance(storage, McapWriter) else None


def append_message(writer: Writer, mcap: Any, connection_id: int, timestamp: int, data: bytes) -> None:
    """What ``writer.write(connection, timestamp, data)`` does for the connection of id ``connection_id``,
    into its MCAP storage ``mcap`` (``mcap_storage``): the record in one pack."""
    stamp, chunk = timestamp, mcap.chunk
    if stamp < writer.min_timestamp:
        writer.min_timestamp = stamp
    if stamp > writer.max_timestamp:
        writer.max_timestamp = stamp
    if stamp < mcap.message_start_time:
        mcap.message_start_time = stamp
    if stamp > mcap.message_end_time:
        mcap.message_end_time = stamp
    if stamp < chunk.message_start_time:
        chunk.message_start_time = stamp
    if stamp > chunk.message_end_time:
        chunk.message_end_time = stamp
    bio = chunk.bio
    chunk.msgs[connection_id].append((stamp, bio.tell()))
    bio.write(_MESSAGE_RECORD.pack(0x05, _MESSAGE_FIELDS + len(data), connection_id, 0, stamp, stamp))
    bio.write(data)
    # counted right after the record is written, as rosbags does: a KeyboardInterrupt (SIGINT in
    # recorder_node) between the two would leave metadata.yaml counting a message the file lacks
    mcap.channel_stats[connection_id] += 1
    writer.counts[connection_id] += 1
    if bio.tell() > _CHUNK_LIMIT:
        mcap.close_chunk()


def flush_open_chunk(writer: Writer) -> None:
    """MCAP: write the open chunk (if it holds anything) and flush the file; nothing for other storages."""
    mcap = mcap_storage(writer)
    if mcap is None:
        return
    if mcap.chunk.bio.tell():
        mcap.close_chunk()
    mcap.bio.flush()
