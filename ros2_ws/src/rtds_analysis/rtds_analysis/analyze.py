"""rtds_analyze: offline analysis of a recorded run (a rosbag2 bag, MCAP or sqlite3).

    rtds_analyze BAG [--json] [--out DIR] [--params FILE] [--start T] [--end T]

Reads ``interface_command`` (commanded interface displacement, the MSD's output) and the measured tip
displacement (``interface_force`` positions, else ``encoder``) from the bag (topics found by name, any
namespace), plus /diagnostics (the nodes' final figures: injected delay, execution lag) and the run's
parameters (stored by rtds_experiment in the bag's custom data, or ``--params`` for other bags).

Quantities (frequencies in cycles per time unit, Hz for SI runs; roots: real part 1/time unit, imaginary
part rad/time unit):
* over the *spectrum window* (the second half of [start, end] unless --start is given): amplitude spectrum
  and peaks, forcing frequency (from the parameters), envelope growth rate, regime (``growing`` when the
  envelope grows by > 20 %; ``quasi-periodic`` when a free oscillation is sustained or growing; else
  ``periodic``, also with a decaying transient), Hopf frequency (``hopf_frequency``: that of a sustained or
  growing free oscillation, from the spectrum where it resolves it and from the identified root where it
  does not, ``hopf_frequency_source``; null for a decaying one), steady forced amplitude (null when growing);
* over [start, end]: the roots of the free response (response minus its forced sinusoid; matrix pencil with
  model-order selection, rtds_analysis.signals.identify_roots), ``identified_roots`` strongest first, each
  with its amplitude, the nearest of the theory's rightmost roots (``theory_match``) and |s - s_theory| /
  |s_theory| (``relative_error``); ``fit_quality`` (residual RMS / free-response RMS, trusted <= 0.2, and
  the strongest root's shift when the model order grows by 2, trusted <= 2 % of |s|; when not trustworthy
  ``identified_roots`` is null and ``reason`` says why); ``identified_root``: the first of them;
  ``free_oscillation``: the strongest oscillating root (frequency, growth rate, amplitude, state growing /
  sustained / decaying over the spectrum window; without a trustworthy fit the strongest non-harmonic peak,
  ``source`` says which); the RTHS-benchmark tracking criteria J1 (ms), J2 (%),
  J3 (%) of measured against commanded;
* loop delay: injected delay + the beam's median execution lag (from /diagnostics; J1 if absent), and the
  theory (rtds_core rightmost roots and exact forced amplitude) at that delay.
Writes report.md and PNG figures (time series, phase portrait (u(t), u(t - tau)), spectrum with the peaks
labelled, synchronisation subspace) into --out (default: BAG_analysis next to the bag). With profile messages
on ``beam_profile`` (FE beam) also ``space_time.png`` and ``profile_snapshots.png`` and ``profile_samples`` in
the JSON (rtds_analysis/profile.py); without them nothing changes.
Bad input (not a bag, missing topics, empty or truncated bag) is one line on stderr, exit 2.
``rtds_analyze SWEEP_DIR`` analyses a sweep instead (see rtds_analysis.sweep): amplitude response figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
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
from rtds_analysis.profile import profile_outputs
from rtds_analysis.signals import (
    FIT_POLE_SHIFT_MAX,
    FIT_RESIDUAL_MAX,
    AnalysisError,
    RootFit,
    amplitude_spectrum,
    match_roots,
    spectral_summary,
    tracking_criteria,
)
from rtds_common.sensor_codec import decode_joint_state_position
from rtds_core.characteristic import SingleModeLoop
from rtds_core.parameters import (
    EquationParameters,
    ExperimentParameters,
    equation_form,
    load_parameters,
    parameters_from_mapping,
)
from rtds_core.response import exact_steady_response, multiple_scales_response
from rtds_core.stability import rightmost_roots
from rtds_core.validation import ParameterError

PROGRAM = "rtds_analyze"
FloatArray = npt.NDArray[np.float64]


class UsageError(Exception):
    pass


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


def run_parameters(data: RunData, params_file: Path | None) -> ExperimentParameters | EquationParameters | None:
    if params_file is not None:
        return load_parameters(params_file)
    text = data.custom.get("rtds.parameters")
    return parameters_from_mapping(json.loads(text), source="bag custom data") if text else None


def theory_amplitudes(params: ExperimentParameters | EquationParameters, frequencies: npt.ArrayLike,
                      delays: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(exact linear, corrected multiple-scales (3.9)) steady forced amplitudes in the run's displacement
    unit, broadcast over ``frequencies`` (cycles per time unit, Hz for SI runs) and ``delays`` (time units).
    Meaningful where the loop is stable."""
    f = np.asarray(frequencies, dtype=np.float64)
    d = np.asarray(delays, dtype=np.float64)
    equation, time_unit, length = equation_form(params, 0.0)
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    omega, tau = 2.0 * math.pi * f * time_unit, d / time_unit
    exact = exact_steady_response(loop, equation.alpha_star, omega, tau).amplitude
    scales = multiple_scales_response(loop, equation.alpha_star, omega, tau).amplitude
    return length * np.asarray(exact), length * np.asarray(scales)


#: how many rightmost theory roots the identified roots are matched against
THEORY_ROOT_COUNT = 6


def theory(params: ExperimentParameters | EquationParameters, delay: float) -> dict[str, Any]:
    """The THEORY_ROOT_COUNT rightmost roots (rightmost first, Im >= 0; 1/time unit, rad/time unit), the
    rightmost one, exact forced amplitude (displacement unit) and the forcing frequency at ``delay`` (time
    units), from the single-mode model of rtds_core."""
    equation, time_unit, length = equation_form(params, delay)
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    roots = [complex(r) / time_unit for r in rightmost_roots(loop, equation.delay, count=THEORY_ROOT_COUNT).roots]
    root = roots[0]
    amplitude = float(exact_steady_response(loop, equation.alpha_star, equation.omega, equation.delay).amplitude)
    return {"root": root, "roots": roots, "stable": root.real < 0.0, "steady_amplitude": length * amplitude,
            "forcing_frequency": equation.omega / (2.0 * math.pi) / time_unit}


def _finite_span(data: RunData, start: float | None, end: float | None) -> slice:
    finite = np.isfinite(data.commanded) & np.isfinite(data.measured)
    first = int(np.argmax(finite)) if finite.any() else 0
    last = int(data.time.size - np.argmax(finite[::-1])) if finite.any() else 0
    lo = max(first, int(np.searchsorted(data.time, start)) if start is not None else 0)
    hi = min(last, int(np.searchsorted(data.time, end)) if end is not None else data.time.size)
    if hi - lo < 64:
        raise AnalysisError(f"the selected time slice has only {max(hi - lo, 0)} samples")
    return slice(lo, hi)


def forcing_frequency(params: ExperimentParameters | EquationParameters | None) -> float | None:
    """Cycles per time unit (Hz for SI runs); None without parameters."""
    if params is None:
        return None
    if isinstance(params, ExperimentParameters):
        return params.forcing_frequency_hz
    return params.omega / (2.0 * math.pi)


def analyse(data: RunData, params: ExperimentParameters | EquationParameters | None, start: float | None = None,
            end: float | None = None) -> dict[str, Any]:
    """Every quantity of the module doc, as one JSON-ready dict (plus arrays under "_arrays")."""
    span = _finite_span(data, start, end)
    t, u, y = data.time[span], data.commanded[span], data.measured[span]
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        gaps = int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(y)))
        raise AnalysisError(f"{gaps} samples missing inside the selected slice")
    rate = 1.0 / data.sample_period
    half = slice(t.size // 2 if start is None else 0, t.size)
    ts, us = t[half], u[half]
    window = spectral_summary(ts, us, rate, forcing_frequency(params), fit_window=(t, u))
    forcing, peaks, hopf = window["forcing_frequency"], window["peaks_list"], window["hopf"]
    frequencies, amplitudes = window["frequencies"], window["amplitudes"]
    growth, free_growth, regime, steady = (window["growth_rate"], window["free_growth_rate"], window["regime"],
                                           window["steady_amplitude"])
    tracking = tracking_criteria(u, y, rate, max_lag_s=min(0.5 * (t[-1] - t[0]), 1.0))
    injected = _float(data.statuses.get("transfer_node", {}).get("injected_delay_s"))
    lag = _float(data.statuses.get("beam_node", {}).get("execution_lag_s.p50"))
    mode = data.custom.get("rtds.mode") or data.statuses.get("msd_node", {}).get("mode")
    if injected is not None:
        loop_delay, delay_source = injected + (lag if (mode == "realtime" and lag is not None) else 0.0), \
            "diagnostics (injected delay + median execution lag)"
    else:
        loop_delay, delay_source = tracking.delay, "J1 (no diagnostics in the bag)"
    predicted = theory(params, loop_delay) if params is not None else None
    fit: RootFit | None = window["root_fit"]
    identified = identified_roots(fit, predicted["roots"] if predicted else [])
    free = window["free_oscillation"]
    return {
        "regime": regime,
        "forcing_frequency": forcing,
        "hopf_frequency": hopf.frequency if hopf is not None else None,
        "hopf_frequency_source": window["hopf_source"],
        "free_oscillation": None if free is None else {
            "frequency": free.frequency, "growth_rate": free.growth_rate, "amplitude": free.amplitude,
            "state": free.state, "source": free.source},
        "growth_rate": growth,
        "free_growth_rate": free_growth,
        "steady_amplitude": steady,
        "loop_delay": loop_delay,
        "loop_delay_source": delay_source,
        "identified_root": ({"real": identified[0]["real"], "imag": identified[0]["imag"]} if identified else None),
        "identified_roots": identified,
        "fit_quality": fit_quality(fit),
        "theory_root": _root(predicted["root"]) if predicted else None,
        "theory_roots": [_root(r) for r in predicted["roots"]] if predicted else None,
        "theory_stable": predicted["stable"] if predicted else None,
        "theory_steady_amplitude": predicted["steady_amplitude"] if predicted else None,
        "tracking": {"J1_ms": tracking.delay * 1e3, "J2_percent": tracking.rms_error_percent,
                     "J3_percent": tracking.peak_error_percent},
        "peaks": [{"frequency": p.frequency, "amplitude": p.amplitude} for p in peaks],
        "samples": int(t.size),
        "windows": {"analysis": [float(t[0]), float(t[-1])], "spectrum": [float(ts[0]), float(ts[-1])]},
        "mode": mode,
        "_arrays": {"t": t, "u": u, "y": y, "frequencies": frequencies, "amplitudes": amplitudes},
    }


def _float(value: str | None) -> float | None:
    try:
        result = float(value) if value is not None else None
    except ValueError:
        return None
    return result if result is not None and math.isfinite(result) else None


def _root(value: complex | None) -> dict[str, float] | None:
    return None if value is None else {"real": float(value.real), "imag": float(value.imag)}


def identified_roots(fit: RootFit | None, theory_roots: list[complex]) -> list[dict[str, Any]] | None:
    """The JSON list of a trustworthy fit's roots, strongest first: real (1/time unit), imag (rad/time unit),
    amplitude (displacement unit), the nearest theory root and |s - s_theory| / |s_theory|; None when there
    is no fit or it is not trustworthy (``fit_quality`` says why)."""
    if fit is None or not fit.trustworthy:
        return None
    roots = [r.root for r in fit.roots]
    return [{"real": float(s.real), "imag": float(s.imag), "amplitude": r.amplitude, "theory_match": _root(match),
             "relative_error": error}
            for s, r, (match, error) in zip(roots, fit.roots, match_roots(roots, theory_roots), strict=True)]


def fit_quality(fit: RootFit | None) -> dict[str, Any]:
    """The JSON form of a RootFit's quality, with the thresholds it is judged by."""
    if fit is None:
        return {"trustworthy": False, "reason": "no free response: the response is its forced part (or too short)"}
    return {"trustworthy": fit.trustworthy, "reason": fit.reason, "model_order": fit.order,
            "residual_ratio": fit.residual_ratio, "residual_ratio_max": FIT_RESIDUAL_MAX,
            "pole_shift": float(fit.pole_shift), "pole_shift_max": FIT_POLE_SHIFT_MAX, "fit_window": fit.span}


#: a figure draws at most this many points per line. Longer runs: the time series becomes a min/max
#: envelope per bin (a stride would alias the oscillation), the spectrum keeps each bin group's maximum
#: (the peaks), and the portraits show the last MAX_PLOT_POINTS samples (a contiguous stretch of the orbit).
MAX_PLOT_POINTS = 20000


def envelope_bins(x: FloatArray, y: FloatArray, bins: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(group start of x, min of y, max of y) over at most ``bins`` groups of equal size (the last one may be
    shorter), consecutive and covering all of x; y finite. No copy of y (long runs)."""
    size = -(-x.size // bins)
    whole = y.size // size
    grouped = y[:whole * size].reshape(whole, size)
    low, high = grouped.min(axis=1), grouped.max(axis=1)
    if whole * size < y.size:
        low, high = np.append(low, y[whole * size:].min()), np.append(high, y[whole * size:].max())
    return x[::size], low, high


#: the spectrum figure zero-pads the spectrum window to this many times its length (a Hann main lobe, 4 bins
#: wide, is drawn with 32 points), up to MAX_PADDED_SAMPLES (memory of long runs: two arrays of that size).
SPECTRUM_PADDING = 8
MAX_PADDED_SAMPLES = 2**22


def analysis_figures(result: dict[str, Any], time_unit: str, run: str = "") -> dict[str, Any]:
    """The four figures of an analysed run (matplotlib Figures by file stem): time series, phase portrait,
    spectrum with its peaks labelled, synchronisation subspace. Units: s, mm, Hz for SI runs (``time_unit``
    "s"), the equation's units otherwise; every title names ``run`` (bag or preset), the loop delay and the
    mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from rtds_core.plots import legend_outside, plot_units, run_title

    units = plot_units(time_unit == "s")
    scale = units.length_per_unit
    arrays = result["_arrays"]
    t, u, y = arrays["t"], arrays["u"], arrays["y"]
    delay, mode = result["loop_delay"], result.get("mode")
    figures: dict[str, Any] = {}
    fig, ax = plt.subplots(figsize=(10, 3.8))
    if t.size <= MAX_PLOT_POINTS:
        ax.plot(t, scale * u, lw=0.8, label="commanded\n(interface_command)")
        ax.plot(t, scale * y, lw=0.8, ls="--", label="measured (tip)")
        subject = f"time series: {result['regime']}"
    else:
        bins = MAX_PLOT_POINTS // 10
        start, low, high = envelope_bins(t, u, bins)
        ax.fill_between(start, scale * low, scale * high, color="C0", alpha=0.6, lw=0,
                        label="commanded\n(interface_command)")
        start, low, high = envelope_bins(t, y, bins)
        ax.plot(start, scale * high, "C1--", lw=0.6, label="measured (tip)")
        ax.plot(start, scale * low, "C1--", lw=0.6)
        subject = f"time series: {result['regime']} (min/max envelope, {bins} bins)"
    ax.set_xlabel(f"time t ({units.time})")
    ax.set_ylabel(f"displacement ({units.length})")
    ax.set_title(run_title(subject, run, delay, units, mode))
    legend_outside(ax)
    figures["time_series"] = fig

    lag = max(1, round(delay / (t[1] - t[0])))
    last = slice(max(0, t.size - MAX_PLOT_POINTS), t.size)  # the portraits: the last stretch of the run
    note = "" if last.start == 0 else f" (last {t[-1] - t[last.start]:.4g} {units.time})"
    fig, ax = plt.subplots(figsize=(6, 5.5))
    ax.plot(scale * u[lag:][last], scale * u[:-lag][last], lw=0.5)
    ax.set_xlabel(f"u(t) ({units.length})")
    ax.set_ylabel(f"u(t - tau) ({units.length})")
    ax.set_title(run_title(f"phase portrait{note}, tau = loop delay", run, delay, units, mode), fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    figures["phase_portrait"] = fig

    fig, ax = plt.subplots(figsize=(8, 3.8))
    f, a = _padded_spectrum(result)
    top = 4.0 * max([p["frequency"] for p in result["peaks"]] + [result["forcing_frequency"] or 0.0,
                                                                  arrays["frequencies"][1] * 10])
    keep = f <= top
    shown_f, shown_a = f[keep], scale * a[keep]
    if shown_f.size > MAX_PLOT_POINTS:  # each group's maximum: a peak is never dropped
        shown_f, _, shown_a = envelope_bins(shown_f, shown_a, MAX_PLOT_POINTS)
    ax.semilogy(shown_f, np.maximum(shown_a, 1e-16), lw=0.8)
    ax.set_ylim(top=10.0 * max(float(np.max(shown_a)), 1e-16))  # headroom for the peak labels
    for peak in result["peaks"][:5]:
        ax.annotate(f"{peak['frequency']:.3g} {units.frequency}", (peak["frequency"], scale * peak["amplitude"]),
                    textcoords="offset points", xytext=(4, 2), fontsize=8)
    ax.set_xlabel(f"frequency ({units.frequency})")
    ax.set_ylabel(f"amplitude ({units.length})")
    window = result["windows"]["spectrum"]
    ax.set_title(run_title(f"amplitude spectrum of u, t = {window[0]:.4g}-{window[1]:.4g} {units.time} "
                           "(zero-padded)", run, delay, units, mode))
    figures["spectrum"] = fig

    fig, ax = plt.subplots(figsize=(7, 5.5))
    ax.plot(scale * u[last], scale * y[last], lw=0.5, label="run")
    lim = scale * float(np.max(np.abs(u[last]))) or 1.0
    ax.plot([-lim, lim], [-lim, lim], "k:", lw=0.8, label="perfect\ntracking")
    ax.set_xlabel(f"commanded ({units.length})")
    ax.set_ylabel(f"measured ({units.length})")
    ax.set_title(run_title("synchronisation subspace" + note, run, delay, units, mode), fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    legend_outside(ax)
    figures["synchronisation"] = fig
    return figures


def _padded_spectrum(result: dict[str, Any]) -> tuple[FloatArray, FloatArray]:
    """The amplitude spectrum of the spectrum window, zero-padded SPECTRUM_PADDING times (for the figure:
    the peaks and numbers of the analysis come from the unpadded spectrum)."""
    t, u = result["_arrays"]["t"], result["_arrays"]["u"]
    first, last = result["windows"]["spectrum"]
    window = u[int(np.searchsorted(t, first, "left")):int(np.searchsorted(t, last, "right"))]  # a view
    padded = max(window.size, min(SPECTRUM_PADDING * window.size, MAX_PADDED_SAMPLES))
    return amplitude_spectrum(window, 1.0 / (t[1] - t[0]), padded_length=padded)


def write_figures(result: dict[str, Any], out: Path, time_unit: str, run: str = "") -> list[Path]:
    """analysis_figures saved as PNGs into ``out``; the paths."""
    from rtds_core.plots import save_figure

    return [save_figure(fig, out / f"{name}.png", dpi=110)
            for name, fig in analysis_figures(result, time_unit, run).items()]


def public(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def frequency_unit(time_unit: str) -> str:
    """Hz for SI runs (time unit s), else cycles per equation time unit."""
    return "Hz" if time_unit == "s" else f"cycles per {time_unit}"


def write_report(result: dict[str, Any], bag: Path, out: Path, figures: list[Path], time_unit: str) -> Path:
    def fmt(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, dict):
            return ", ".join(f"{k} {fmt(v)}" for k, v in value.items())
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    free = result["free_oscillation"]
    hopf = result["hopf_frequency"]
    length_unit = "m" if time_unit == "s" else "equation units"  # the interface displacement
    hz = frequency_unit(time_unit)
    rows = [("regime", result["regime"]), (f"forcing frequency ({hz})", result["forcing_frequency"]),
            (f"Hopf frequency ({hz})",
             f"{fmt(hopf)} (from the {result['hopf_frequency_source']})" if hopf is not None else
             "none (no sustained or growing free oscillation)"),
            (f"free oscillation: frequency ({hz}), growth rate (1/{time_unit}), amplitude, state",
             "none" if free is None else f"{fmt(free['frequency'])}, {fmt(free['growth_rate'])}, "
             f"{fmt(free['amplitude'])}, {free['state']}"),
            (f"envelope growth rate (1/{time_unit})", result["growth_rate"]),
            (f"steady forced amplitude ({length_unit})", result["steady_amplitude"]),
            (f"theory: steady forced amplitude ({length_unit})", result["theory_steady_amplitude"]),
            (f"loop delay ({time_unit})", result["loop_delay"]), ("loop delay from", result["loop_delay_source"])]
    quality = result["fit_quality"]
    if result["identified_roots"] is None:
        rows.append(("identified roots", f"not trustworthy: {quality['reason']}"))
    else:
        rows.append(("root fit: model order, residual / free RMS, pole shift under order + 2",
                     f"{quality['model_order']}, {fmt(quality['residual_ratio'])} (trusted <= "
                     f"{fmt(quality['residual_ratio_max'])}), {fmt(quality['pole_shift'])} (trusted <= "
                     f"{fmt(quality['pole_shift_max'])})"))
        for i, root in enumerate(result["identified_roots"]):
            match = root["theory_match"]
            rows.append((f"identified root {i + 1}: root, amplitude; nearest theory root, relative error (%)",
                         f"{fmt(root['real'])}{root['imag']:+.6g}i, {fmt(root['amplitude'])}; " + (
                             f"{fmt(match['real'])}{match['imag']:+.6g}i, {100 * root['relative_error']:.3g}"
                             if match is not None else "no theory")))
    rows += [("theory rightmost root", result["theory_root"]),
             ("tracking J1 (ms) / J2 (%) / J3 (%)", result["tracking"])]
    lines = [f"# Analysis of `{bag}`", "", "| quantity | value |", "|---|---|"]
    lines += [f"| {name} | {fmt(value)} |" for name, value in rows]
    lines += ["", "Roots: real part 1/time unit, imaginary part rad/time unit.", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _main_sweep(args: argparse.Namespace) -> int:
    """rtds_analyze SWEEP_DIR: every point analysed, the amplitude response against the theory."""
    from rtds_analysis import sweep

    try:
        result = sweep.analyse_sweep(args.bag, progress=not args.json)
        out = args.out if args.out is not None else args.bag / "analysis"
        out.mkdir(parents=True, exist_ok=True)
        figure = sweep.write_sweep_figure(result, out, run=args.bag.name)
        report = sweep.write_sweep_report(result, args.bag, out, figure)
    except (BagError, AnalysisError, ParameterError, UsageError) as error:
        return _fail(error)
    summary = {**sweep.public_sweep(result), "report": str(report), "figures": [str(figure)]}
    return _finish(summary, out / "sweep_analysis.json", args.json,
                   f"sweep of {len(result['points'])} points ({result['kind']}); largest |measured/exact - 1| "
                   f"{result['max_relative_difference']}; report {report}")


def _fail(error: Exception) -> int:
    print(f"{PROGRAM}: error: {str(error).splitlines()[0]}", file=sys.stderr)
    return 2


def _finish(summary: dict[str, Any], path: Path, as_json: bool, line: str) -> int:
    """Write the summary JSON next to the report and print it (--json) or one line."""
    path.write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary) if as_json else line)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("bag", type=Path, help="a bag, or a sweep folder (holding sweep.json from rtds_experiment)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, help="folder for report.md and the figures (default BAG_analysis)")
    parser.add_argument("--params", type=Path, help="parameter file of the run (bags without rtds custom data)")
    parser.add_argument("--start", type=float, help="slice start (time units from sample 0)")
    parser.add_argument("--end", type=float, help="slice end (time units from sample 0)")
    args = parser.parse_args(argv)
    from rtds_analysis import sweep

    if sweep.is_sweep(args.bag):
        return _main_sweep(args)
    try:
        data = read_run(args.bag, progress=not args.json)
        params = run_parameters(data, args.params)
        result = analyse(data, params, args.start, args.end)
        out = args.out if args.out is not None else args.bag.with_name(args.bag.name + "_analysis")
        out.mkdir(parents=True, exist_ok=True)
        unit = "s" if params is None or isinstance(params, ExperimentParameters) else "time unit"
        preset = data.custom.get("rtds.preset")
        figures = write_figures(result, out, unit, run=f"{preset}, bag {args.bag.name}" if preset else args.bag.name)
        profile_figures, profile_summary = profile_outputs(args.bag, out, result, unit)  # FE beam: beam_profile
        figures += profile_figures
        report = write_report(result, args.bag, out, figures, unit)
    except (BagError, AnalysisError, ParameterError, UsageError) as error:
        return _fail(error)
    summary = {**public(result), **profile_summary, "report": str(report), "figures": [str(p) for p in figures]}
    return _finish(summary, out / "analysis.json", args.json, summary_line(result, unit) + f"; report {report}")


def summary_line(result: dict[str, Any], unit: str) -> str:
    """rtds_analyze's one line: regime, forcing and Hopf frequency, the free oscillation, growth, loop delay."""
    def number(value: float | None, digits: int = 4) -> str:
        return "none" if value is None else f"{value:.{digits}g}"

    free = result["free_oscillation"]
    hopf = result["hopf_frequency"]
    hopf_text = "Hopf none" if hopf is None else \
        f"Hopf {number(hopf)} {frequency_unit(unit)} (from the {result['hopf_frequency_source']})"
    free_text = "no free oscillation" if free is None else (
        f"{free['state']} free oscillation {number(free['frequency'])} {frequency_unit(unit)} (rate "
        f"{number(free['growth_rate'])} "
        f"1/{unit})")
    roots = result["identified_roots"]
    root_text = "identified roots: not trustworthy" if roots is None else f"{len(roots)} identified root(s)"
    return (f"{result['regime']}; forcing {number(result['forcing_frequency'])} {frequency_unit(unit)}, {hopf_text}, "
            f"{free_text}, "
            f"growth {number(result['growth_rate'])} 1/{unit}, loop delay {number(result['loop_delay'], 5)} {unit}; "
            f"{root_text}")


if __name__ == "__main__":
    sys.exit(main())
