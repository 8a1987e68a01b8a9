"""A recorded run read from its bag: the loop topics on the run's sample grid, the final statuses, custom data.

``read_run`` takes interface_command (the commanded interface displacement) and the measured tip
displacement (interface_force positions, else encoder) by topic name in any namespace, /diagnostics (the
nodes' final statuses) and metadata.yaml's custom data. The messages come in batches (bag.MessageBatch) and
are decoded in numpy batches where they are one-point messages of the codec's layout, one by one through
the codec otherwise. No ROS import.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.bag import (
    BagError,
    MessageBatch,
    custom_data,
    iter_mcap_batches,
    iter_reader_batches,
    open_reader,
    single_mcap_file,
)
from rtds_common.sensor_codec import decode_joint_state_position
from rtds_core.parameters import (
    AnyParameters,
    experiment_from_mapping,
    load_experiment,
)

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass
class RunData:
    """The run on its sample grid: time (time units from sample 0), commanded and measured displacement."""

    time: FloatArray
    commanded: FloatArray
    measured: FloatArray
    sample_period: float
    statuses: dict[str, dict[str, str]]
    custom: dict[str, str]
    messages: int
    messages_by_topic: dict[str, int]


class _Column:
    """(time ns, value) samples in preallocated numpy buffers that double when full: memory is two arrays
    of the run's length, not one Python object per message."""

    def __init__(self, capacity: int) -> None:
        self.times = np.empty(max(capacity, 16), dtype=np.int64)
        self.values = np.empty(max(capacity, 16), dtype=np.float64)
        self.size = 0

    def extend(self, times: npt.ArrayLike, values: npt.ArrayLike) -> None:
        t, v = np.atleast_1d(times), np.atleast_1d(values)
        end = self.size + t.size
        if end > self.times.size:
            grown = max(end, 2 * self.times.size)
            self.times = np.resize(self.times, grown)
            self.values = np.resize(self.values, grown)
        self.times[self.size:end] = t
        self.values[self.size:end] = v
        self.size = end

    def append(self, time_ns: int, value: float) -> None:
        if self.size == self.times.size:
            self.times = np.resize(self.times, 2 * self.size)
            self.values = np.resize(self.values, 2 * self.size)
        self.times[self.size] = time_ns
        self.values[self.size] = value
        self.size += 1

    def arrays(self) -> tuple[npt.NDArray[np.int64], FloatArray]:
        return self.times[:self.size], self.values[:self.size]


def _topic(connections: list[Any], suffix: str) -> Any | None:
    matches = [c for c in connections if c.topic.rstrip("/").split("/")[-1] == suffix]
    return matches[0] if matches else None


#: read_run shows a progress bar (stderr) on bags with more loop and diagnostics messages than this
PROGRESS_MIN_MESSAGES = 200_000


def read_run(path: Path, progress: bool = True, fast: bool = True) -> RunData:
    """Decode the loop topics and final statuses of a bag; BagError/AnalysisError with the reason.

    The messages come in batches (``_read_batches`` decodes them): ``fast``, a one-file MCAP bag's chunks
    read with numpy (bag.iter_mcap_batches); anything that does not cover (sqlite3, split or compressed-file
    bags, messages of a topic not in log-time order) rosbags' reader's messages (bag.iter_reader_batches).
    Both give the same arrays."""
    reader = open_reader(path)
    try:
        connections = list(reader.connections)
        command = _topic(connections, "interface_command")
        force = _topic(connections, "interface_force")
        encoder = _topic(connections, "encoder")
        diagnostics = _topic(connections, "diagnostics")
        if command is None:
            raise BagError(f"{path}: topic interface_command missing (topics: "
                           f"{', '.join(sorted(c.topic for c in connections)) or 'none'})")
        if force is None and encoder is None:
            raise BagError(f"{path}: no measured displacement: topics interface_force and encoder both missing")
        measured_source: Any = force if force is not None else encoder
        loop = _LoopTopics(command, force, measured_source, diagnostics)
        total = sum(c.msgcount for c in loop.wanted)
        bar = None
        if progress and total > PROGRESS_MIN_MESSAGES:
            from tqdm import tqdm

            bar = tqdm(total=total, desc="reading bag", unit="msg", file=sys.stderr)
        try:
            mcap = single_mcap_file(path, reader) if fast else None
            read = _read_batches(path, iter_mcap_batches(mcap), loop, bar) if mcap is not None else None
            if read is None:
                if bar is not None:
                    bar.reset()
                read = _read_batches(path, iter_reader_batches(reader, loop.wanted, path), loop, bar)
                assert read is not None  # rosbags yields in log-time order
        finally:
            if bar is not None:
                bar.close()
        columns, statuses, count, by_topic = read
        custom = custom_data(path)
    finally:
        reader.close()
    if columns["commanded"].size < 16:
        raise BagError(f"{path}: only {columns['commanded'].size} interface_command samples (empty run?)")
    command_ns, _ = columns["commanded"].arrays()
    period_ns = int(np.median(np.diff(np.sort(command_ns))))
    if period_ns <= 0:
        raise BagError(f"{path}: interface_command stamps do not advance")
    t0 = int(command_ns.min())
    n = round((int(command_ns.max()) - t0) / period_ns) + 1
    del command_ns
    grid: dict[str, FloatArray] = {}
    for key in list(columns):  # one column at a time, each freed once on the grid (peak memory)
        stamps, values = columns.pop(key).arrays()
        index = stamps - t0  # the nearest sample, in integer ns (one temporary of the column's length)
        index += period_ns // 2
        index //= period_ns
        keep = (index >= 0) & (index < n)
        grid[key] = np.full(n, np.nan)
        if keep.all():
            grid[key][index] = values
        else:
            grid[key][index[keep]] = values[keep]
        del stamps, values, index, keep
    scale = 1e-9  # stamps are ns of the run's time unit (s, or one equation time unit)
    return RunData(np.arange(n, dtype=np.float64) * (period_ns * scale), grid["commanded"], grid["measured"],
                   period_ns * scale, statuses, custom, count, by_topic)


@dataclasses.dataclass(frozen=True)
class _LoopTopics:
    """The connections read_run reads: interface_command, the measured source (interface_force, else
    encoder), /diagnostics (optional)."""

    command: Any
    force: Any | None
    measured: Any
    diagnostics: Any | None

    @property
    def wanted(self) -> list[Any]:
        return [c for c in (self.command, self.measured, self.diagnostics) if c is not None]


_ReadResult = tuple[dict[str, _Column], dict[str, dict[str, str]], int, dict[str, int]]


def _columns(loop: _LoopTopics) -> dict[str, _Column]:
    return {"commanded": _Column(loop.command.msgcount), "measured": _Column(loop.measured.msgcount)}


def _add_statuses(statuses: dict[str, dict[str, str]], message: Any) -> None:
    for status in message.status:
        if status.message == "finished" or status.level >= 2:
            statuses[status.name.rsplit("/", 1)[-1]] = {"message": status.message,
                                                         **{kv.key: kv.value for kv in status.values}}


def _append_batch(column: _Column, data: bytes, decode: Any) -> None:
    """One loop message through ``decode`` (decode_trajectory, the reference; start probes and end markers
    carry no sample)."""
    batch = decode(data)
    if batch.size == 0 or batch.positions is None:
        return
    if batch.size == 1:
        column.append(int(batch.stamp_ns) + int(batch.offsets_ns[0]), float(batch.positions[0]))
    else:
        column.extend(batch.sample_times_ns(), batch.positions)


@dataclasses.dataclass(frozen=True)
class _OnePointLayout:
    """A one-point JointTrajectory of a fixed length: the message it was learned from, which bytes must
    equal it (``constant``: 0xff) and a record dtype of the variable fields at their offsets."""

    reference: npt.NDArray[np.uint8]
    constant: npt.NDArray[np.uint8]
    dtype: np.dtype[np.void]


_NS = 1_000_000_000
_MAX_LAYOUTS_PER_LENGTH = 4


def _one_point_layout(data: bytes) -> _OnePointLayout | None:
    """The field offsets of the one-point loop message ``data`` (with positions), or None: other batches, and
    bytes that differ from what the codec writes for their layout (e.g. another publisher's padding bytes;
    such messages are decoded one by one).

    The layout is the codec's own (trajectory_codec.one_point_layout): the message ``encode_one_point``
    writes for data's fields, joint name and frame id, and where its variables are. A message with all the
    other bytes equal to that one is of that layout, so decode_trajectory (the reference) reads these
    fields from it; the first message is checked against the reference too."""
    from rtds_common.trajectory_codec import FIELDS, TrajectoryFormatError, decode_trajectory, one_point_layout

    try:
        batch = decode_trajectory(data)
    except TrajectoryFormatError:
        return None
    if batch.size != 1 or batch.positions is None:
        return None
    present = tuple(getattr(batch, field) is not None for field in FIELDS)
    message, offsets = one_point_layout((present[0], present[1], present[2], present[3]), batch.joint_name,
                                        batch.frame_id)
    if len(message) != len(data):
        return None
    reference = np.frombuffer(message, np.uint8).copy()
    constant = np.full(len(message), 0xFF, np.uint8)
    for name, offset in offsets.items():
        constant[offset:offset + (8 if name in FIELDS else 4)] = 0
    if np.any((np.frombuffer(data, np.uint8) ^ reference) & constant):
        return None
    dtype = np.dtype({"names": ["sec", "nanosec", "position", "point_sec", "point_nanosec"],
                      "formats": ["<i4", "<u4", "<f8", "<i4", "<u4"],
                      "offsets": [offsets["sec"], offsets["nanosec"], offsets["positions"], offsets["point_sec"],
                                  offsets["point_nanosec"]], "itemsize": len(message)})
    record = np.frombuffer(data, dtype)[0]
    if (int(record["sec"]) * _NS + int(record["nanosec"]) != batch.stamp_ns
            or int(record["point_sec"]) * _NS + int(record["point_nanosec"]) != int(batch.offsets_ns[0])
            or np.float64(record["position"]).tobytes() != batch.positions[:1].tobytes()):
        return None  # never for the codec's layout; the reference decides
    return _OnePointLayout(reference, constant, dtype)


def _decode_loop_messages(raw: bytes, starts: npt.NDArray[np.int64], lengths: npt.NDArray[np.int64],
                          layouts: dict[int, list[_OnePointLayout | None]], column: _Column) -> None:
    """Append the samples of the loop messages raw[starts[i]:starts[i] + lengths[i]] (file order) to
    ``column``: the one-point messages of a known layout in numpy batches per length, the rest one by one
    through the reference decoder, in message order."""
    from rtds_analysis.bag import byte_windows
    from rtds_common.trajectory_codec import decode_trajectory

    n = starts.size
    times = np.empty(n, np.int64)
    values = np.empty(n, np.float64)
    done = np.zeros(n, bool)
    u8 = np.frombuffer(raw, np.uint8)
    if not n:
        return
    same = int(lengths.min()) == int(lengths.max())
    for length in [int(lengths[0])] if same else np.unique(lengths).tolist():
        todo = np.arange(n) if same else np.flatnonzero(lengths == length)
        known = layouts.setdefault(length, [])
        tried = 0
        while todo.size:
            if tried == len(known):
                if len(known) >= _MAX_LAYOUTS_PER_LENGTH:
                    break
                first = int(starts[todo[0]])
                known.append(_one_point_layout(raw[first:first + length]))
                if known[-1] is None:
                    break
            layout = known[tried]
            tried += 1
            if layout is None:
                continue
            rows = byte_windows(u8, length)[starts[todo]]
            ok = ~np.any((rows ^ layout.reference) & layout.constant, axis=1)
            if ok.any():
                records = (rows if ok.all() else rows[ok]).view(layout.dtype).ravel()
                index = todo[ok]
                times[index] = (records["sec"].astype(np.int64) * _NS + records["nanosec"].astype(np.int64)
                                + records["point_sec"].astype(np.int64) * _NS
                                + records["point_nanosec"].astype(np.int64))
                values[index] = records["position"]
                done[index] = True
            todo = todo[~ok]
    previous = 0
    for i in np.flatnonzero(~done).tolist():
        column.extend(times[previous:i], values[previous:i])
        _append_batch(column, raw[int(starts[i]):int(starts[i] + lengths[i])], decode_trajectory)
        previous = i + 1
    column.extend(times[previous:], values[previous:])


def _read_batches(path: Path, batches: Iterator[MessageBatch], loop: _LoopTopics, bar: Any) -> _ReadResult | None:
    """The wanted topics' messages of ``batches``, loop messages decoded in numpy batches, statuses from the
    last /diagnostics messages. The result does not depend on how the messages are cut into batches, and only
    the order of a topic's own messages matters (duplicate samples: the last one wins; statuses: the last
    wins); rosbags yields messages in log-time order, file order within ties, so None (read it through
    rosbags' reader instead) when a topic's log times ever decrease."""
    from rtds_common.trajectory_codec import TrajectoryFormatError

    command, diagnostics = loop.command, loop.diagnostics
    names = ["commanded", "diagnostics", "encoder", "measured"]
    group_of = np.full(1 << 16, -1, np.int8)  # channel id -> index in names (-1: not wanted)
    matched: set[int] = set()
    wanted_topics: dict[int, str] = {}  # channel id -> its wanted connection's topic
    columns = _columns(loop)
    layouts: dict[str, dict[int, list[_OnePointLayout | None]]] = {"commanded": {}, "measured": {}}
    last = dict.fromkeys(names, -(2**63))
    diagnostic_messages: list[tuple[int, int, bytes, str]] = []
    first_seen: dict[str, tuple[int, int, int]] = {}  # topic -> (log time, batch, index) of its first message
    counts: dict[str, int] = {}
    count = 0
    try:
        for number, batch in enumerate(batches):
            for cid in set(batch.topics) - matched:  # channels named since the last batch
                matched.add(cid)
                topic, msgtype = batch.topics[cid]
                connection = next((c for c in loop.wanted if c.topic == topic and c.msgtype == msgtype), None)
                if connection is None:
                    continue
                wanted_topics[cid] = connection.topic
                if diagnostics is not None and connection.id == diagnostics.id:
                    group_of[cid] = names.index("diagnostics")
                elif connection.id == command.id:
                    group_of[cid] = names.index("commanded")
                else:
                    group_of[cid] = names.index("measured" if loop.force is not None else "encoder")
            group = group_of[batch.channels]
            wanted = group >= 0
            count += int(np.count_nonzero(wanted))
            if bar is not None:
                bar.update(int(np.count_nonzero(wanted)))
            for cid in np.unique(batch.channels[wanted]).tolist():
                where = np.flatnonzero(batch.channels == cid)
                topic = wanted_topics[cid]
                counts[topic] = counts.get(topic, 0) + where.size
                first = int(where[np.argmin(batch.log_times[where])])
                key = (int(batch.log_times[first]), number, first)
                if topic not in first_seen or key < first_seen[topic]:
                    first_seen[topic] = key
            for g, name in enumerate(names):
                select = np.flatnonzero(group == g)
                if not select.size:
                    continue
                stamps = batch.log_times[select]
                if stamps[0] < last[name] or np.any(np.diff(stamps) < 0):
                    return None
                last[name] = int(stamps[-1])
                starts, lengths = batch.starts[select], batch.lengths[select]
                if name == "diagnostics":
                    for i in range(select.size):
                        s = int(starts[i])
                        diagnostic_messages.append((int(stamps[i]), len(diagnostic_messages),
                                                    batch.raw[s:s + int(lengths[i])],
                                                    batch.topics[int(batch.channels[select[i]])][1]))
                elif name == "encoder":
                    for s, size in zip(starts.tolist(), lengths.tolist(), strict=True):
                        try:
                            stamp, position = decode_joint_state_position(batch.raw[s:s + size])
                        except ValueError as error:
                            raise BagError(f"{path}: malformed {loop.measured.topic} message: {error}") from None
                        columns["measured"].append(stamp, position)
                else:
                    _decode_loop_messages(batch.raw, starts, lengths, layouts[name], columns[name])
    except TrajectoryFormatError as error:
        raise BagError(f"{path}: malformed loop message: {error}") from None
    statuses: dict[str, dict[str, str]] = {}
    if diagnostic_messages:
        from rosbags.typesys import Stores, get_typestore

        types = get_typestore(Stores.ROS2_JAZZY)
        for _, _, data, msgtype in sorted(diagnostic_messages):
            try:
                _add_statuses(statuses, types.deserialize_cdr(data, msgtype))
            except (ValueError, KeyError) as error:
                raise BagError(f"{path}: cannot read messages: {str(error).splitlines()[0]}") from None
    by_topic = {topic: counts[topic] for topic in sorted(first_seen, key=first_seen.__getitem__)}
    return columns, statuses, count, by_topic


def run_parameters(data: RunData, params_file: Path | None) -> AnyParameters | None:
    if params_file is not None:
        return load_experiment(params_file)
    text = data.custom.get("rtds.parameters")
    return experiment_from_mapping(json.loads(text), source="bag custom data") if text else None
