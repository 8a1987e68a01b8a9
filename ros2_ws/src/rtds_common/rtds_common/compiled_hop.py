"""Compiled one-point hops of the stepped loop: take a node's input message, step its model and write its answer
in one numba call.

Why: in the running graph every node wakes once per sample with cold caches, and each Python object and call of
a hop then costs several times its hot-loop time (``bench/hop_timing.py``, ``bench/gap_experiments.py``):
decoding, stepping and encoding one sample in Python took 20-38 us per node against ~2 us of forwarding in the
bare ring, and that work is most of the gap between the graph's period and the ring's round trip at a
one-sample delay (BENCHMARKS.md row 6). One compiled call does the same work in a fraction of it.

What it takes: only the steady state of the stepped loop. A message is taken when it is a one-point message
with exactly the bytes ``encode_one_point`` writes for the layout the peer node publishes (same length, every
constant byte equal: ``trajectory_codec.one_point_layout``; the codec's own fast path has the same rule), its
values are finite, its time is exactly the next sample's (k h) and the answer's time fits int32 seconds. The
arithmetic is rtds_core's own kernels (``msd_advance``, ``single_mode_force``), so the result is the Python
path's bit for bit, and the answer is the bytes ``encode_one_point`` writes for it (tests/graph/
test_compiled_hop.py compares both). Anything else (another layout or frame id, a batch, an end marker, a probe,
a non-finite value, a sample out of sequence) returns None and changes nothing: the node's Python path then
handles that message as before.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from rtds_common.trajectory_codec import FIELDS, one_point_layout
from rtds_core.safety import (
    DISPLACEMENT_INDEX,
    FORCE_INDEX,
    NO_CROSSING,
    VELOCITY_INDEX,
    SafetyMonitor,
    force_crossed,
    motion_crossing,
    window_accumulate,
    window_completes,
)
from rtds_core.steppers import (
    DelayLine,
    MsdStepper,
    delay_read,
    delay_source_index,
    msd_advance,
    ring_push,
    single_mode_force,
    typed_njit,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ByteArray = npt.NDArray[np.uint8]
Message = bytes | ByteArray  # the kernels read a message's bytes (numba: a read-only uint8 buffer)

# slots array of a layout (int64): the offset of each variable (-1: field absent)
_SEC, _NANOSEC, _POINT_SEC, _POINT_NANOSEC = 0, 1, 2, 3
_FIELD_SLOT = 4  # positions, velocities, accelerations, effort: slots 4..7
_INT32_MAX = 2**31 - 1


class Hop(Protocol):
    """What a node's loop calls: the answer's bytes for a message, or None (not taken, nothing changed)."""

    def step(self, data: bytes) -> bytes | None: ...


class Layout:
    """A one-point layout as the kernels read and write it: the template bytes (every variable 0), a mask of
    the variable bytes and the slots (the variables' offsets)."""

    def __init__(self, present: tuple[bool, bool, bool, bool], joint_name: str, frame_id: str = "") -> None:
        message, offsets = one_point_layout(present, joint_name, frame_id)
        self.template: ByteArray = np.frombuffer(message, np.uint8).copy()
        self.variable: ByteArray = np.zeros(len(message), np.uint8)
        self.slots: IntArray = np.full(_FIELD_SLOT + len(FIELDS), -1, np.int64)
        for slot, name in ((_SEC, "sec"), (_NANOSEC, "nanosec"), (_POINT_SEC, "point_sec"),
                           (_POINT_NANOSEC, "point_nanosec")):
            self.slots[slot] = offsets[name]
            self.variable[offsets[name]:offsets[name] + 4] = 1
        for number, field in enumerate(FIELDS):
            if field in offsets:
                self.slots[_FIELD_SLOT + number] = offsets[field]
                self.variable[offsets[field]:offsets[field] + 8] = 1


# --- byte access (little endian, unaligned) ---------------------------------------------------------------------


@typed_njit
def _u32(data: Message, offset: int) -> int:
    return int(np.int64(data[offset]) | (np.int64(data[offset + 1]) << 8) | (np.int64(data[offset + 2]) << 16)
               | (np.int64(data[offset + 3]) << 24))


@typed_njit
def _i32(data: Message, offset: int) -> int:
    value = _u32(data, offset)
    return value - (1 << 32) if value >= (1 << 31) else value


@typed_njit
def _f64(data: Message, offset: int, scratch: ByteArray) -> float:
    for i in range(8):
        scratch[i] = data[offset + i]
    value: float = scratch.view(np.float64)[0]
    return value


@typed_njit
def _put_u32(out: ByteArray, offset: int, value: int) -> None:
    for i in range(4):
        out[offset + i] = (value >> (8 * i)) & 255


@typed_njit
def _put_f64(out: ByteArray, offset: int, value: float, scratch: ByteArray) -> None:
    scratch.view(np.float64)[0] = value
    for i in range(8):
        out[offset + i] = scratch[i]


@typed_njit
def _matches(data: Message, template: ByteArray, variable: ByteArray) -> bool:
    """``data`` has the template's length and all its constant bytes."""
    if len(data) != template.size:
        return False
    for i in range(template.size):  # noqa: SIM110  (a loop: numba compiles no generator into all())
        if variable[i] == 0 and data[i] != template[i]:
            return False
    return True


@typed_njit
def _time_ns(data: Message, slots: IntArray) -> int:
    """Header stamp + the point's time_from_start (ns)."""
    stamp = _i32(data, slots[_SEC]) * 1_000_000_000 + _u32(data, slots[_NANOSEC])
    return stamp + _i32(data, slots[_POINT_SEC]) * 1_000_000_000 + _u32(data, slots[_POINT_NANOSEC])


@typed_njit
def _finite_values(data: Message, slots: IntArray, scratch: ByteArray) -> bool:
    for number in range(4):
        offset = slots[_FIELD_SLOT + number]
        if offset >= 0 and not np.isfinite(_f64(data, offset, scratch)):
            return False
    return True


@typed_njit
def _put_times(out: ByteArray, slots: IntArray, stamp_ns: int, offset_ns: int) -> bool:
    """Header stamp and time_from_start as encode_one_point writes them (False: beyond int32 seconds)."""
    sec, nanosec = stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000
    point_sec, point_nanosec = offset_ns // 1_000_000_000, offset_ns % 1_000_000_000
    if not (-(1 << 31) <= sec <= _INT32_MAX and -(1 << 31) <= point_sec <= _INT32_MAX):
        return False
    _put_u32(out, slots[_SEC], sec & 0xFFFFFFFF)
    _put_u32(out, slots[_NANOSEC], nanosec)
    _put_u32(out, slots[_POINT_SEC], point_sec & 0xFFFFFFFF)
    _put_u32(out, slots[_POINT_NANOSEC], point_nanosec)
    return True


# --- the MSD's hop: F_{k+1} in, command k+1 out ------------------------------------------------------------------

# state (float64) of msd_hop: the MsdStepper's (index k, x, v, sin, cos, F_k), then h (ns) and the run's samples
_MSD_INDEX, _MSD_SAMPLE_PERIOD_NS, _MSD_SAMPLE_COUNT = 0, 6, 7


@typed_njit
def msd_hop(data: Message, force_template: ByteArray, force_variable: ByteArray, force_slots: IntArray,
            command: ByteArray, command_slots: IntArray, scratch: ByteArray, coefficients: FloatArray,
            state: FloatArray) -> bool:
    """Force F_{k+1} (``data``, effort) -> MSD k -> k+1 (``msd_advance``) -> command k+1 in ``command``
    (stamp (k+1) h, positions, velocities, accelerations, and effort = F_{k+1}, the force it integrated);
    False (nothing changed) for anything else."""
    if not _matches(data, force_template, force_variable) or not _finite_values(data, force_slots, scratch):
        return False
    index = int(state[_MSD_INDEX])
    period = int(state[_MSD_SAMPLE_PERIOD_NS])
    if index >= int(state[_MSD_SAMPLE_COUNT]) or _time_ns(data, force_slots) != (index + 1) * period:
        return False
    if not _put_times(command, command_slots, (index + 1) * period, 0):
        return False
    force = _f64(data, force_slots[_FIELD_SLOT + 3], scratch)
    x, v, a, sin1, cos1 = msd_advance(coefficients, index + 1, state[1], state[2], state[3], state[4], state[5],
                                      force)
    state[0], state[1], state[2], state[3], state[4], state[5] = index + 1, x, v, sin1, cos1, force
    _put_f64(command, command_slots[_FIELD_SLOT], x, scratch)
    _put_f64(command, command_slots[_FIELD_SLOT + 1], v, scratch)
    _put_f64(command, command_slots[_FIELD_SLOT + 2], a, scratch)
    _put_f64(command, command_slots[_FIELD_SLOT + 3], force, scratch)
    return True


class MsdHop:
    """msd_node's stepped hop (module doc): the force F_{k+1} in, the command k+1 out.

    While it runs, the MSD's state is here (``state``); ``store(msd)`` writes it back to the MsdStepper before the
    node's Python path takes a message, ``load(msd)`` takes it again after."""

    def __init__(self, msd: MsdStepper, sample_period_ns: int, sample_count: int, joint_name: str) -> None:
        self.force = Layout((True, False, False, True), joint_name)  # beam_node's interface_force
        self.command = Layout((True, True, True, True), joint_name)  # interface_command (with the force used)
        self.out: ByteArray = self.command.template.copy()
        self.scratch: ByteArray = np.zeros(8, np.uint8)
        self.coefficients = msd.coefficients
        self.state: FloatArray = np.zeros(8)
        self.state[_MSD_SAMPLE_PERIOD_NS] = sample_period_ns
        self.state[_MSD_SAMPLE_COUNT] = sample_count
        self.load(msd)
        self.step(b"")  # compiled (or loaded from numba's cache) now, not at the first force

    def load(self, msd: MsdStepper) -> None:
        msd.export_state(self.state[:6])

    def store(self, msd: MsdStepper) -> None:
        msd.import_state(self.state[:6])

    @property
    def index(self) -> int:
        return int(self.state[_MSD_INDEX])

    def step(self, data: bytes) -> bytes | None:
        """The command's bytes, or None: not taken (nothing changed)."""
        if msd_hop(data, self.force.template, self.force.variable, self.force.slots, self.out, self.command.slots,
                   self.scratch, self.coefficients, self.state):
            return self.out.tobytes()
        return None


# --- the single-mode beam's hop: actuator command k in, force k out ------------------------------------------------

# counters (int64) of single_mode_hop: next sample index, h (ns), then the outputs' sample time (ns)
_BEAM_NEXT, _BEAM_SAMPLE_PERIOD_NS, _BEAM_TIME_NS = 0, 1, 2


@typed_njit
def single_mode_hop(data: Message, command_template: ByteArray, command_variable: ByteArray,
                    command_slots: IntArray, force: ByteArray, force_slots: IntArray, scratch: ByteArray,
                    beam: FloatArray, counters: IntArray, measured: FloatArray) -> bool:
    """Actuator command k (``data``: x, v, a) -> the single-mode beam's force m a + c v + k x
    (``single_mode_force``; ``beam`` = (m, c, k)) -> ``force`` (the command's stamps, positions = x,
    effort = F); ``measured`` = (F, x, v) for the sensor topics; False (nothing changed) for anything else."""
    if not _matches(data, command_template, command_variable) or not _finite_values(data, command_slots, scratch):
        return False
    index = int(counters[_BEAM_NEXT])
    time_ns = _time_ns(data, command_slots)
    if time_ns != index * int(counters[_BEAM_SAMPLE_PERIOD_NS]):
        return False
    stamp = _i32(data, command_slots[_SEC]) * 1_000_000_000 + _u32(data, command_slots[_NANOSEC])
    if not _put_times(force, force_slots, stamp, time_ns - stamp):
        return False
    x = _f64(data, command_slots[_FIELD_SLOT], scratch)
    v = _f64(data, command_slots[_FIELD_SLOT + 1], scratch)
    a = _f64(data, command_slots[_FIELD_SLOT + 2], scratch)
    f = single_mode_force(beam[0], beam[1], beam[2], x, v, a)
    _put_f64(force, force_slots[_FIELD_SLOT], x, scratch)
    _put_f64(force, force_slots[_FIELD_SLOT + 3], f, scratch)
    counters[_BEAM_NEXT] = index + 1
    counters[_BEAM_TIME_NS] = time_ns
    measured[0], measured[1], measured[2] = f, x, v
    return True


class SingleModeBeamHop:
    """beam_node's stepped hop for the exact single-mode beam (no noise, quantisation or cubic term: the
    caller decides): the actuator command k in, the force (and encoder position) k out (module doc)."""

    def __init__(self, tip_mass_kg: float, tip_damping_n_s_per_m: float, tip_stiffness_n_per_m: float,
                 next_index: int, sample_period_ns: int, joint_name: str) -> None:
        self.command = Layout((True, True, True, False), joint_name)  # transfer_node's actuator_command
        self.force = Layout((True, False, False, True), joint_name)  # interface_force
        self.out: ByteArray = self.force.template.copy()
        self.scratch: ByteArray = np.zeros(8, np.uint8)
        self.beam: FloatArray = np.array([tip_mass_kg, tip_damping_n_s_per_m, tip_stiffness_n_per_m])
        self.counters: IntArray = np.array([next_index, sample_period_ns, 0], np.int64)
        #: the last sample taken: force (N), tip displacement (m), tip velocity (m/s)
        self.measured: FloatArray = np.zeros(3)
        self.step(b"")  # compiled (or loaded from numba's cache) now, not at the first command

    @property
    def next_index(self) -> int:
        return int(self.counters[_BEAM_NEXT])

    @next_index.setter
    def next_index(self, index: int) -> None:
        self.counters[_BEAM_NEXT] = index

    @property
    def time_ns(self) -> int:
        """Execution time of the last sample taken (ns)."""
        return int(self.counters[_BEAM_TIME_NS])

    def step(self, data: bytes) -> bytes | None:
        """The force message's bytes, or None: not taken (nothing changed)."""
        if single_mode_hop(data, self.command.template, self.command.variable, self.command.slots, self.out,
                           self.force.slots, self.scratch, self.beam, self.counters, self.measured):
            return self.out.tobytes()
        return None


# --- the transfer system's hop: MSD command k in, actuator command k + d out ------------------------------------

# ints (int64) of transfer_hop
(_PUSHED, _RELEASED, _LOOKAHEAD, _WHOLE, _ON_GRID, _MASK, _CAPACITY, _PERIOD_NS, _DELAY_NS, _SAFETY,
 _GUARD_WINDOW) = range(11)
# floats (float64) of transfer_hop: the last actuator command released (x, v, a)
_OUT_X, _OUT_V, _OUT_A = range(3)


@typed_njit
def transfer_hop(data: Message, command_template: ByteArray, command_variable: ByteArray, command_slots: IntArray,
                 actuator: ByteArray, actuator_slots: IntArray, scratch: ByteArray, ring: FloatArray,
                 weights: FloatArray, ints: IntArray, floats: FloatArray, limit_values: FloatArray,
                 last: FloatArray, window: FloatArray) -> bool:
    """MSD command k = pushed + 1 (``data``, with the force F_k it integrated as effort) -> the safety monitor's
    kernels on its own arrays (rtds_core.safety: ``force_crossed`` for F_k, ``motion_crossing`` for the command,
    ``window_accumulate`` inside a guard window) -> the delay line (``ring_push``) -> the one sample k + d it
    releases (``delay_read``) -> ``motion_crossing`` for the actuator's command -> ``actuator`` (stamp first
    h - tau, time_from_start tau). False, with nothing changed, for anything else, and wherever the Python path
    has more to do: a limit crossed, the last sample of a guard window, a sample not in the line, more or less
    than one to release."""
    if not _matches(data, command_template, command_variable) or not _finite_values(data, command_slots, scratch):
        return False
    period = int(ints[_PERIOD_NS])
    k = int(ints[_PUSHED]) + 1
    first = int(ints[_RELEASED]) + 1
    if k < 1 or _time_ns(data, command_slots) != k * period or k + int(ints[_LOOKAHEAD]) != first:
        return False  # (command 0 starts the node's run: its Python path)
    x = _f64(data, command_slots[_FIELD_SLOT], scratch)
    v = _f64(data, command_slots[_FIELD_SLOT + 1], scratch)
    a = _f64(data, command_slots[_FIELD_SLOT + 2], scratch)
    force = _f64(data, command_slots[_FIELD_SLOT + 3], scratch)
    guard_window = int(ints[_GUARD_WINDOW])
    safety = ints[_SAFETY] != 0
    if safety and (force_crossed(limit_values, force) or motion_crossing(limit_values, x, v) != NO_CROSSING
                   or window_completes(window, guard_window)):
        return False
    on_grid = ints[_ON_GRID] != 0
    source = delay_source_index(first, int(ints[_WHOLE]), on_grid)
    if source >= 0 and ((source if on_grid else source + 1) > k or source < k + 1 - ints[_CAPACITY]):
        return False
    delay_ns = int(ints[_DELAY_NS])
    if not _put_times(actuator, actuator_slots, first * period - delay_ns, delay_ns):
        return False
    mask = int(ints[_MASK])
    ring_push(ring, mask, k, x, v, a)  # the row of sample k: the Python path writes the same if it takes over
    xd, vd, ad = delay_read(ring, mask, source, on_grid, weights)
    if safety and motion_crossing(limit_values, xd, vd) != NO_CROSSING:
        return False
    if safety:
        window_accumulate(window, guard_window, abs(x))
        last[DISPLACEMENT_INDEX], last[VELOCITY_INDEX], last[FORCE_INDEX] = x, v, force
    ints[_PUSHED], ints[_RELEASED] = k, first
    floats[_OUT_X], floats[_OUT_V], floats[_OUT_A] = xd, vd, ad
    _put_f64(actuator, actuator_slots[_FIELD_SLOT], xd, scratch)
    _put_f64(actuator, actuator_slots[_FIELD_SLOT + 1], vd, scratch)
    _put_f64(actuator, actuator_slots[_FIELD_SLOT + 2], ad, scratch)
    return True


@typed_njit
def force_check(data: Message, force_template: ByteArray, force_variable: ByteArray, force_slots: IntArray,
                scratch: ByteArray, limit_values: FloatArray, last: FloatArray) -> bool:
    """The monitor's ``force_crossed`` for a measured force (``data``: beam_node's interface_force, one point)
    within the limit, recorded as its last force; False, with nothing changed, for anything else (a force beyond
    the limit: the Python path trips)."""
    if not _matches(data, force_template, force_variable) or not _finite_values(data, force_slots, scratch):
        return False
    force = _f64(data, force_slots[_FIELD_SLOT + 3], scratch)
    if force_crossed(limit_values, force):
        return False
    last[FORCE_INDEX] = force
    return True


class TransferHop:
    """transfer_node's stepped hop for the bare delay line (no prediction, actuator model, limits, delay profile,
    loss or reordering: the caller decides), with or without the safety monitor: the MSD command k (and the force
    F_k it carries) in, the actuator command k + d out (module doc).

    The monitor's state (its last command and force, the guard's window) is the monitor's own arrays, which the
    hop's kernels update in place. While it runs, the node's counters and the delay line's count are here;
    ``store`` writes them back (and returns pushed, released and the last actuator command) before anything else
    reads or changes them, ``load`` takes them again after."""

    def __init__(self, delay_line: DelayLine, lookahead: int, monitor: SafetyMonitor | None, pushed: int,
                 released: int, sample_period_ns: int, delay_ns: int, joint_name: str) -> None:
        self.command = Layout((True, True, True, True), joint_name)  # msd_node's interface_command (with F_k)
        self.actuator = Layout((True, True, True, False), joint_name)  # actuator_command
        self.force = Layout((True, False, False, True), joint_name)  # beam_node's interface_force
        self.out: ByteArray = self.actuator.template.copy()
        self.scratch: ByteArray = np.zeros(8, np.uint8)
        self.delay_line = delay_line
        self.monitor = monitor
        self.ints: IntArray = np.zeros(11, np.int64)
        self.ints[[_LOOKAHEAD, _WHOLE, _ON_GRID, _MASK, _CAPACITY, _PERIOD_NS, _DELAY_NS, _SAFETY]] = (
            lookahead, delay_line.whole_samples, int(delay_line.on_grid), delay_line.mask, delay_line.capacity,
            sample_period_ns, delay_ns, int(monitor is not None))
        self.floats: FloatArray = np.zeros(3)
        if monitor is not None:  # the monitor's own arrays (not copies)
            self.limit_values, self.last, self.window = monitor.limit_values, monitor.last, monitor.guard.window
            self.ints[_GUARD_WINDOW] = monitor.guard.window_samples
        else:
            self.limit_values, self.last, self.window = np.full(3, np.inf), np.zeros(3), np.zeros(2)
            self.ints[_GUARD_WINDOW] = 1
        self.load(pushed, released)
        self.step(b"")  # compiled (or loaded from numba's cache) now, not at the first command
        self.check_force(b"")

    def load(self, pushed: int, released: int) -> None:
        """Take the node's counters and the line's count (after its Python path ran)."""
        if self.delay_line.count != pushed + 1:
            raise AssertionError(f"delay line holds {self.delay_line.count} samples, pushed is {pushed}")
        self.ints[_PUSHED], self.ints[_RELEASED] = pushed, released
        self.steps_since_load = 0  # commands taken and measured forces checked
        self.released_since_load = 0  # commands taken

    def store(self) -> tuple[int, int, tuple[float, float, float] | None]:
        """Write the line's count back; (pushed, released, the last actuator command (x, v, a) the hop released, or
        None if it released none since ``load`` or the last ``store``)."""
        pushed, released = int(self.ints[_PUSHED]), int(self.ints[_RELEASED])
        if self.steps_since_load == 0:
            return pushed, released, None
        self.delay_line.set_count(pushed + 1)
        x, v, a = self.floats[_OUT_X:_OUT_A + 1].tolist()
        last = (x, v, a) if self.released_since_load else None
        self.steps_since_load = self.released_since_load = 0
        return pushed, released, last

    def step(self, data: bytes) -> bytes | None:
        """The actuator command's bytes, or None: not taken (nothing changed)."""
        if transfer_hop(data, self.command.template, self.command.variable, self.command.slots, self.out,
                        self.actuator.slots, self.scratch, self.delay_line.buffer, self.delay_line.weights,
                        self.ints, self.floats, self.limit_values, self.last, self.window):
            self.steps_since_load += 1
            self.released_since_load += 1
            return self.out.tobytes()
        return None

    def check_force(self, data: bytes) -> bool:
        """A measured force (beam_node's interface_force, read with ``safety.independent_force_check``) checked
        (``force_check``; with the monitor only); False: not taken."""
        if self.monitor is not None and force_check(data, self.force.template, self.force.variable, self.force.slots,
                                                    self.scratch, self.limit_values, self.last):
            self.steps_since_load += 1
            return True
        return False
