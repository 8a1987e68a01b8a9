"""rosbag2 bags of raw CDR messages (rosbags, pure Python; no ROS import): write, recover, read.

Reading: one MCAP reader, ``iter_mcap_batches``: the file's records walked in order, each chunk's messages
split with numpy into a ``MessageBatch``; rtds_analyze reads a one-file MCAP bag with it, and
``recover_bag`` a killed recorder's file (``iter_raw_mcap``: up to the last complete record). Other bags
(sqlite3, split or compressed files) are read through rosbags' public reader (``iter_reader_batches``), in
the same batches. rosbags' ``Reader.messages`` alone takes longer than the analysis may for a 1-hour bag
(docs/performance.md).

``BagWriter`` writes the serialized bytes it is given (no decode/encode) into a rosbag2 bag, MCAP storage by
default (sqlite3 optional), with the message definitions of ROS 2 Jazzy's standard messages (rosbags'
typestore) so that ``ros2 bag info/play`` and the ``mcap`` tools can read it. The bag folder must not
exist: nothing is ever overwritten.

One change to the bytes: a JointTrajectory or JointState message is written up to its last field
(``trajectory_codec.message_length``, ``sensor_codec.joint_state_length``). A Fast CDR publisher (rclpy's
``serialize_message``, any ROS 2 Jazzy node) sends its whole buffer, sized as if every double sequence were
aligned to 8, and rosbags' reader refuses a message with more than 3 bytes after its last field ("CDR
message size mismatch"); rtds's own codecs write no such bytes, so their messages are written unchanged.

Crash bound (MCAP): rosbags buffers messages in a chunk in memory; ``BagWriter`` closes the chunk and
flushes the file at least every ``flush_period_s`` (and at 1 MiB), so a killed process (SIGKILL) loses at
most the messages of the last ``flush_period_s``. A killed bag has no ``metadata.yaml`` and no MCAP summary:
``recover_bag`` (``rtds_bag_recover BAG``) reads every complete chunk of it sequentially and writes a new,
complete bag next to it. On a clean close (also SIGINT/SIGTERM in recorder_node) the bag is complete.
sqlite3 storage commits at close only (rosbags): prefer MCAP where a crash is possible.

Speed (MCAP): ``BagWriter.write`` appends the message record to rosbags' open chunk itself
(``rosbags_private.append_message``, which also writes the chunk out for the crash bound), in less time
than rosbags' public ``Writer.write`` (bench/bench_bag_writer.py); the file is byte for byte the one rosbags
writes (tested). Chunks, summary and metadata.yaml stay rosbags' own.
"""

from __future__ import annotations

import argparse
import shlex
import struct
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from rtds_analysis.rosbags_private import append_message, flush_open_chunk, mcap_storage
from rtds_common.sensor_codec import joint_state_length
from rtds_common.trajectory_codec import message_length

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MCAP_FILE = "{name}_0.mcap"
MCAP_MAGIC = b"\x89MCAP0\r\n"  # an MCAP file starts and ends with it
#: message type -> length of a message up to its last field (None: not of that type's layout, kept as it is)
MESSAGE_LENGTH: dict[str, Callable[[bytes], int | None]] = {
    "trajectory_msgs/msg/JointTrajectory": message_length, "sensor_msgs/msg/JointState": joint_state_length}


class BagError(Exception):
    """A bag that cannot be written or read, with a one-line reason."""


def typestore() -> Any:
    """The message definitions of ROS 2 Jazzy (standard messages: common_interfaces)."""
    return get_typestore(Stores.ROS2_JAZZY)


def reliable_keep_last_qos(depth: int, transient_local: bool = False) -> Qos:
    """The offered QoS profile as rosbag2 stores it (for ``ros2 bag play`` to re-offer)."""
    infinite = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(history=QosHistory.KEEP_LAST, depth=depth, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               deadline=infinite, lifespan=infinite, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=infinite, avoid_ros_namespace_conventions=False)


class BagWriter:
    """Writes raw CDR messages of known topics into a new rosbag2 bag.

    ``path``: the bag folder (must not exist). ``storage``: "mcap" (default) or "sqlite3".
    ``flush_period_s``: MCAP only, how often the pending chunk is written out (the crash bound).
    Timestamps are ns (rosbag2 records the receive time).
    """

    def __init__(self, path: Path | str, storage: str = "mcap", flush_period_s: float = 1.0) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {sorted(STORAGES)}, got {storage!r}")
        if not flush_period_s > 0.0:
            raise BagError(f"flush_period_s must be > 0, got {flush_period_s!r}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: a bag is never overwritten")
        self.storage = storage
        self.flush_period_ns = round(flush_period_s * 1e9)
        self._types = typestore()
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
            self._writer.open()
        except (WriterError, OSError) as error:
            raise BagError(f"cannot create bag {self.path}: {error}") from None
        self._connections: dict[str, Any] = {}
        self._lengths: dict[str, Callable[[bytes], int | None] | None] = {}
        self._mcap = mcap_storage(self._writer)  # the fast path's target; None: sqlite3, rosbags' Writer.write
        self.counts: dict[str, int] = {}
        self._last_flush_ns = time.monotonic_ns()
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos: Qos | None = None) -> None:
        """Register a topic; ``msgtype`` like "trajectory_msgs/msg/JointTrajectory"."""
        if msgtype not in self._types.fielddefs:
            raise BagError(f"unknown message type {msgtype!r} for {topic} (not a ROS 2 Jazzy standard message)")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self._types, offered_qos_profiles=[qos] if qos is not None else [])
        self._lengths[topic] = MESSAGE_LENGTH.get(msgtype)
        self.counts[topic] = 0

    def set_custom_data(self, key: str, value: str) -> None:
        """A string in metadata.yaml's custom_data (rosbag2 bag format >= 6), e.g. the run's parameters."""
        self._writer.set_custom_data(key, value)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Write one message (bytes after its last field dropped, see the module docstring)."""
        connection = self._connections[topic]
        stamp = int(timestamp_ns)
        length = self._lengths[topic]
        if length is not None:
            end = length(data)
            if end is not None and end < len(data):
                data = data[:end]
        if self._mcap is None:
            self._writer.write(connection, stamp, data)
        else:
            append_message(self._writer, self._mcap, connection.id, stamp, data)
        self.counts[topic] += 1
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Flush when the last flush is flush_period_s old (call it also while no message arrives)."""
        if time.monotonic_ns() - self._last_flush_ns >= self.flush_period_ns:
            self.flush()

    def flush(self) -> None:
        """MCAP: write the pending chunk and flush the file (everything written so far survives a kill)."""
        self._last_flush_ns = time.monotonic_ns()
        flush_open_chunk(self._writer)

    def close(self) -> None:
        """Write everything, the MCAP summary and metadata.yaml."""
        if not self.closed:
            self.closed = True
            self._writer.close()


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def _mcap_file(path: Path) -> Path:
    files = sorted(path.glob("*.mcap")) if path.is_dir() else []
    if len(files) != 1:
        raise BagError(f"{path}: expected one .mcap file in the bag folder, found {len(files)}")
    return files[0]


def iter_raw_mcap(mcap_path: Path) -> Iterator[BagMessage]:
    """Messages of an MCAP file read sequentially, stopping at a truncated end (a killed writer)."""
    for batch in iter_mcap_batches(mcap_path, complete=False):
        for channel, log_time, start, length in zip(batch.channels.tolist(), batch.log_times.tolist(),
                                                    batch.starts.tolist(), batch.lengths.tolist(), strict=True):
            topic, msgtype = batch.topics[channel]
            yield BagMessage(topic, msgtype, log_time, batch.raw[start:start + length])


LOOP_TOPICS = ("/interface_command", "/actuator_command", "/interface_force")


@dataclass
class RecordedSamples:
    """The samples of one topic in recording order: sample index (execution time / sample period), the
    message's header.frame_id (loop topics; "rtds/safe_stop" for the safe ramp) and the value (loop topics:
    position, or effort when there is none; /load_cell: NaN)."""

    index: list[int]
    frame: list[str]
    value: list[float]

    def contiguous(self) -> bool:
        """Every sample from the first to the last, once, in order (nothing lost)."""
        return bool(self.index) and all(b - a == 1 for a, b in zip(self.index, self.index[1:], strict=False))


def recorded_samples(path: Path | str, sample_period_ns: int) -> dict[str, RecordedSamples]:
    """Per loop topic and /load_cell, every sample recorded in a bag (a killed writer's bag too)."""
    from rtds_common.trajectory_codec import decode_trajectory

    out = {topic: RecordedSamples([], [], []) for topic in (*LOOP_TOPICS, "/load_cell")}
    for message in iter_raw_mcap(_mcap_file(Path(path))):
        if message.topic in LOOP_TOPICS:
            batch = decode_trajectory(message.data)
            if batch.size == 0:
                continue  # start probes and end markers
            samples = out[message.topic]
            samples.index.extend(round(int(t) / sample_period_ns) for t in batch.sample_times_ns())
            samples.frame.extend([batch.frame_id] * batch.size)
            values = batch.positions if batch.positions is not None else batch.effort
            samples.value.extend(values.tolist() if values is not None else [float("nan")] * batch.size)
        elif message.topic == "/load_cell":
            sec, nanosec = struct.unpack_from("<iI", message.data, 4)  # the header stamp: the sample's time
            out["/load_cell"].index.append(round((sec * 1_000_000_000 + nanosec) / sample_period_ns))
            out["/load_cell"].frame.append("")
            out["/load_cell"].value.append(float("nan"))  # (the force is in the loop's interface_force)
    return out


def recover_bag(path: Path | str, out: Path | str | None = None) -> tuple[Path, dict[str, int]]:
    """Rewrite the complete records of a killed MCAP bag (no metadata.yaml) into a new complete bag.

    Returns (new bag path, messages per topic). The original is left untouched."""
    path = Path(path)
    target = Path(out) if out is not None else recovered_path(path)
    source = _mcap_file(path)
    writer = BagWriter(target)
    try:
        for message in iter_raw_mcap(source):
            if message.topic not in writer.counts:
                writer.add_topic(message.topic, message.msgtype)
            writer.write(message.topic, message.timestamp_ns, message.data)
    finally:
        writer.close()
    return target, dict(writer.counts)


def recovered_path(path: Path | str) -> Path:
    """Where ``recover_bag`` writes the complete bag of ``path`` by default: BAG_recovered next to it."""
    path = Path(path)
    if not path.name:  # ".", "/"
        path = path.resolve()
    return path.with_name(path.name + "_recovered")


def recover_command(path: Path | str) -> str:
    """The shell command that turns the truncated bag folder ``path`` into a complete bag."""
    return f"rtds_bag_recover {shlex.quote(str(path))}"


def truncation(path: Path) -> str | None:
    """Why the bag folder ``path`` is a truncated one (a killed recorder's, or a copy cut short), or None.

    Truncated: an MCAP file that does not end with the MCAP magic (its summary and footer never written,
    or cut off), or MCAP files without metadata.yaml. ``recover_bag`` reads what such a bag holds."""
    if not path.is_dir():
        return None
    for mcap_path in sorted(path.glob("*.mcap")):
        try:
            with mcap_path.open("rb") as stream:
                size = stream.seek(0, 2)
                stream.seek(max(size - len(MCAP_MAGIC), 0))
                end = stream.read()
        except OSError:
            continue
        if end != MCAP_MAGIC:
            return f"{mcap_path.name} ends after {size} bytes without the MCAP end magic"
    if any(path.glob("*.mcap")) and not (path / "metadata.yaml").exists():
        return "metadata.yaml missing"
    return None


def open_reader(path: Path | str) -> Reader:
    """A rosbags Reader of a complete bag (folder with metadata.yaml), or BagError with the reason (a truncated
    bag: the exact ``rtds_bag_recover`` command)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    reason = truncation(path)
    if reason is not None:
        raise BagError(f"{path}: truncated bag ({reason}; a killed recorder leaves it so): run "
                       f"{recover_command(path)} and analyse the complete bag it writes "
                       f"({recovered_path(path)})")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise BagError(f"{path}: not a rosbag2 bag, metadata.yaml missing")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, ValueError, KeyError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise BagError(f"{path}: cannot read bag: {reason}") from None
    return reader


def custom_data(path: Path | str) -> dict[str, str]:
    """metadata.yaml's custom_data of a bag folder ({} if none)."""
    import yaml

    try:
        info = yaml.safe_load((Path(path) / "metadata.yaml").read_text(encoding="utf-8"))
        data = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return {}
    return {str(k): str(v) for k, v in data.items()}


def recover_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rtds_bag_recover", description=recover_bag.__doc__)
    parser.add_argument("bag", type=Path)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    try:
        target, counts = recover_bag(args.bag, args.out)
    except BagError as error:
        print(f"rtds_bag_recover: error: {error}", file=sys.stderr)
        return 2
    print(f"recovered {sum(counts.values())} messages ({', '.join(f'{t}: {n}' for t, n in counts.items())}) "
          f"into {target}")
    return 0


@dataclass(frozen=True)
class MessageBatch:
    """Messages in read order as arrays over one buffer ``raw``: per message ``channels`` (channel id),
    ``log_times`` (ns) and the data bytes ``raw[starts[i]:starts[i] + lengths[i]]``; ``topics``: channel id
    -> (topic, message type) of every channel known so far (the batch's among them)."""

    raw: bytes
    channels: Any  # npt.NDArray[np.uint16]
    log_times: Any  # npt.NDArray[np.int64]
    starts: Any  # npt.NDArray[np.int64]
    lengths: Any  # npt.NDArray[np.int64]
    topics: dict[int, tuple[str, str]]


#: how many messages ``iter_reader_batches`` puts into one batch
READER_BATCH = 8192


def iter_reader_batches(reader: Reader, connections: list[Any], path: Path) -> Iterator[MessageBatch]:
    """The messages of ``connections`` through rosbags' reader (any storage), in its order (log time), as
    MessageBatch (channel ids: the connections' ids); BagError if the storage is truncated or corrupt."""
    import numpy as np

    topics = {c.id: (c.topic, c.msgtype) for c in connections}
    raw = bytearray()
    channels: list[int] = []
    log_times: list[int] = []
    starts: list[int] = []
    lengths: list[int] = []

    def batch() -> MessageBatch:
        return MessageBatch(bytes(raw), np.array(channels, np.uint16), np.array(log_times, np.int64),
                            np.array(starts, np.int64), np.array(lengths, np.int64), topics)

    try:
        for connection, log_time, data in reader.messages(connections=connections):
            channels.append(connection.id)
            log_times.append(log_time)
            starts.append(len(raw))
            lengths.append(len(data))
            raw += data
            if len(channels) == READER_BATCH:
                yield batch()
                raw = bytearray()
                for column in (channels, log_times, starts, lengths):
                    column.clear()
    except (ValueError, KeyError, OSError) as error:  # truncated / corrupt storage
        raise BagError(f"{path}: cannot read messages: {str(error).splitlines()[0]}") from None
    if channels:
        yield batch()


def single_mcap_file(path: Path, reader: Reader) -> Path | None:
    """The MCAP file of a bag folder that is one uncompressed MCAP file (what ``iter_mcap_batches`` reads);
    None otherwise (sqlite3, split or compressed-file bags: rosbags' reader reads them)."""
    if reader.compression_format or any(path.glob("*.db3")):
        return None
    try:
        return _mcap_file(path)
    except BagError:  # none or several
        return None


def iter_mcap_batches(mcap_path: Path, complete: bool = True) -> Iterator[MessageBatch]:
    """The messages of an MCAP file read sequentially, one batch per chunk (one chunk in memory at a time).

    The top-level records are walked by their length fields; a chunk is read with the mcap library,
    decompressed (zstd, lz4 or none), checked (size, CRC when set) and split into records with numpy; schema
    and channel records (in chunks or not) name the channels. Only messages whose log time is inside their
    chunk's [message_start_time, message_end_time] (what rosbags' reader yields). ``complete``: a complete
    file, BagError at anything truncated or corrupt; False: a killed writer's file, the batches up to the
    last complete record (``iter_raw_mcap``, recovery)."""
    import io

    import numpy as np
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message, Schema

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[int, str]] = {}  # id -> (schema id, topic)
    topics: dict[int, tuple[str, str]] = {}

    def learn(opcode: int, body: bytes) -> None:
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(ReadDataStream(io.BytesIO(body)))
            schemas[schema.id] = schema.name
        else:
            channel = Channel.read(ReadDataStream(io.BytesIO(body)))
            channels[channel.id] = (channel.schema_id, channel.topic)
        for cid, (schema_id, topic) in channels.items():
            topics[cid] = (topic, schemas.get(schema_id, ""))

    with mcap_path.open("rb") as stream:
        size = stream.seek(0, 2)
        stream.seek(0)
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            if complete:
                raise BagError(f"{mcap_path}: not an MCAP file")
            return
        while True:
            offset = stream.tell()
            head = stream.read(9)
            if len(head) < 9 or offset + 9 + struct.unpack_from("<Q", head, 1)[0] > size:
                if complete:
                    raise BagError(f"{mcap_path}: truncated record at offset {offset}")
                return
            opcode, length = struct.unpack("<BQ", head)
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                return
            if opcode not in (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                stream.seek(length, 1)
                continue
            where = f"{mcap_path}: cannot read the {'chunk' if opcode == Opcode.CHUNK else 'record'} at offset {offset}"
            try:
                if opcode == Opcode.CHUNK:  # read from the file itself: the chunk's data is copied once
                    chunk = Chunk.read(ReadDataStream(stream))
                    stream.seek(offset + 9 + length)
                    batch = _chunk_batch(chunk, learn, topics, where)
                else:
                    body = stream.read(length)
                    if opcode == Opcode.MESSAGE:
                        message = Message.read(ReadDataStream(io.BytesIO(body)), length)
                        if message.channel_id in topics:
                            yield MessageBatch(message.data, np.array([message.channel_id], np.uint16),
                                               np.array([message.log_time], np.int64), np.zeros(1, np.int64),
                                               np.array([len(message.data)], np.int64), topics)
                    else:
                        learn(opcode, body)
                    continue
            except (McapError, EOFError, ValueError, OSError, MemoryError, struct.error, BagError) as error:
                if not complete:
                    return
                if isinstance(error, BagError):
                    raise
                reason = str(error).splitlines()[0] if str(error) else type(error).__name__
                raise BagError(f"{where}: {reason}") from None
            if batch is not None:
                yield batch


def _chunk_batch(chunk: Any, learn: Callable[[int, bytes], None], topics: dict[int, tuple[str, str]],
                 where: str) -> MessageBatch | None:
    """The messages of one MCAP chunk record (schema and channel records in it go to ``learn``)."""
    import zlib

    import numpy as np
    from mcap.opcode import Opcode

    raw = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
    if len(raw) != chunk.uncompressed_size:
        raise BagError(f"{where}: uncompressed size {len(raw)}, expected {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
        raise BagError(f"{where}: CRC mismatch")
    try:
        starts = _record_starts(raw)
    except BagError as error:
        raise BagError(f"{where}: {error}") from None
    u8 = np.frombuffer(raw, np.uint8)
    opcodes = u8[starts]
    for start in starts[(opcodes == Opcode.SCHEMA) | (opcodes == Opcode.CHANNEL)].tolist():
        (length,) = struct.unpack_from("<Q", raw, start + 1)
        learn(int(u8[start]), raw[start + 9:start + 9 + length])
    starts = starts[opcodes == Opcode.MESSAGE]
    if not starts.size:
        return None
    if int(starts[-1]) + 31 > u8.size:
        raise BagError(f"{where}: message record too short")
    header = byte_windows(u8, 31)[starts].view(np.dtype(_MESSAGE_HEADER)).ravel()  # type: ignore[call-overload]
    lengths = header["length"].astype(np.int64) - 22
    if int(lengths.min()) < 0:
        raise BagError(f"{where}: message record too short")
    channels, log_times = header["channel"], header["log_time"]
    known = np.zeros(1 << 16, bool)
    known[list(topics)] = True
    keep = known[channels] & (log_times >= chunk.message_start_time) & (log_times <= chunk.message_end_time)
    return MessageBatch(raw, channels[keep], log_times[keep].astype(np.int64), starts[keep] + 31, lengths[keep],
                        topics)


_RECORD_WALK = 64  # records read one by one before guessing that the record sizes repeat
_MAX_PERIOD = 16


def _record_starts(raw: bytes) -> Any:
    """Offsets of the records of an uncompressed chunk (opcode u8, length u64, body), checked to end at its end.

    The record chain is sequential; when the sizes of the last records read one by one repeat with a short
    period (the loop topics' messages interleaved in a fixed order, each of a fixed length), the following
    offsets are predicted in one numpy step and kept up to the first one whose length field disagrees. A kept
    offset is a true record start: each one is the previous one plus the length read there."""
    import struct

    import numpy as np

    size = len(raw)
    u8 = np.frombuffer(raw, np.uint8)
    unpack = struct.Struct("<Q").unpack_from
    pieces = []
    pos = 0
    while pos < size:
        starts: list[int] = []
        sizes: list[int] = []
        while pos < size and len(starts) < _RECORD_WALK:
            if pos + 9 > size:
                raise BagError(f"truncated record header at chunk offset {pos}")
            starts.append(pos)
            sizes.append(9 + unpack(raw, pos + 1)[0])
            pos += sizes[-1]
        if pos > size:
            raise BagError(f"record at chunk offset {starts[-1]} runs past the chunk end")
        pieces.append(np.array(starts, np.int64))
        if pos == size:
            break
        period = next((q for q in range(1, min(_MAX_PERIOD, len(sizes) // 2) + 1)
                       if sizes[q:] == sizes[:-q]), None)
        if period is None:
            continue
        cycle = np.array(sizes[-period:], np.int64)
        repeats = (size - pos) // int(cycle.sum()) + 1
        predicted = np.tile(cycle, repeats)
        candidates = pos + np.concatenate(([0], np.cumsum(predicted[:-1])))
        candidates = candidates[candidates <= size - 9]
        lengths = byte_windows(u8, 8)[candidates + 1].view("<u8").ravel()
        agree = lengths + 9 == predicted[:candidates.size].astype(np.uint64)
        kept = int(np.argmin(agree)) if not agree.all() else candidates.size
        if kept:
            pieces.append(candidates[:kept])
            pos = int(candidates[kept - 1] + predicted[kept - 1])
            if pos > size:
                raise BagError(f"record at chunk offset {int(candidates[kept - 1])} runs past the chunk end")
    return np.concatenate(pieces) if pieces else np.zeros(0, np.int64)


def byte_windows(u8: Any, width: int) -> Any:
    """Every ``width`` consecutive bytes of ``u8`` as a row (a view): ``byte_windows(u8, w)[offsets]`` copies the
    rows at ``offsets``, one memcpy each."""
    from numpy.lib.stride_tricks import as_strided

    return as_strided(u8, shape=(max(u8.size - width + 1, 0), width), strides=(1, 1), writeable=False)


_MESSAGE_HEADER = {"names": ["opcode", "length", "channel", "log_time"], "formats": ["u1", "<u8", "<u2", "<u8"],
                   "offsets": [0, 1, 9, 15], "itemsize": 31}  # opcode, record length, then the message record


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return bytes(lz4.frame.decompress(data))
    raise BagError(f"unsupported chunk compression {compression!r}")
