"""rtds_common.compiled_hop: the compiled steady-state hops give the Python path's bytes and state bit for bit, and
take nothing else (None, no state changed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtds_beam_emulator.driver import EmulatedBeamDriver
from rtds_common.compiled_hop import Layout, MsdHop, SingleModeBeamHop, TransferHop
from rtds_common.loop_node import SAFE_STOP_FRAME_ID
from rtds_common.start_handshake import PROBE_FRAME_ID
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import decode_trajectory, encode_one_point, encode_trajectory
from rtds_core.guarded_transfer import GuardedTransfer
from rtds_core.safety import SafetyLimits, SafetyMonitor
from rtds_core.steppers import DelayLine, MsdStepper, SingleModeBeamStepper
from rtds_core.transfer_system import TransferSystem

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

H_NS = 1_000_000
DELAY_NS = 17_000_000


def _msd() -> MsdStepper:
    return MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, 1e-3)


def _force(k: int, force: float, position: float = 1e-3, **kwargs: object) -> bytes:
    """beam_node's answer for sample k."""
    return encode_one_point(k * H_NS - DELAY_NS, DELAY_NS, JOINT_NAME, position=position, effort=force,
                            **kwargs)  # type: ignore[arg-type]


def _state(msd: MsdStepper) -> list[float]:
    out = np.zeros(6)
    msd.export_state(out)
    return out.tolist()


@pytest.mark.parametrize("present", [(True, False, False, True), (True, True, True, False), (True, True, True, True)])
def test_layout_is_the_encoders_and_the_general_decoder_parses_it(present: tuple[bool, bool, bool, bool]) -> None:
    layout = Layout(present, JOINT_NAME)
    values = [0.5, -1.25, 3.0, 7.5]
    message = encode_one_point(12_000_000_123, 4_000_000_005, JOINT_NAME,
                               *[v if has else None for v, has in zip(values, present, strict=True)])
    assert len(message) == layout.template.size
    data = np.frombuffer(message, np.uint8)
    constant = layout.variable == 0
    np.testing.assert_array_equal(data[constant], layout.template[constant])  # only the variables differ
    assert int(layout.variable.sum()) == 16 + 8 * sum(present)
    batch = decode_trajectory(layout.template.tobytes())
    assert batch.size == 1 and batch.stamp_ns == 0 and batch.joint_name == JOINT_NAME
    assert [getattr(batch, f) is not None for f in ("positions", "velocities", "accelerations", "effort")] == \
        list(present)


def test_msd_hop_equals_the_python_path_bit_for_bit() -> None:
    python, compiled = _msd(), _msd()
    python.start(0.0)
    compiled.start(0.0)
    hop = MsdHop(compiled, H_NS, 10_000, JOINT_NAME)
    rng = np.random.default_rng(3)
    for k in range(1, 5001):
        force = float(rng.normal()) * 10.0 ** float(rng.integers(-6, 3))
        command = python.advance(force)
        out = hop.step(_force(k, force))
        assert out == encode_one_point(k * H_NS, 0, JOINT_NAME, command.displacement_m, command.velocity_m_per_s,
                                       command.acceleration_m_per_s2, force), k
    assert hop.index == 5000
    hop.store(compiled)
    assert _state(compiled) == _state(python)
    # and the Python path goes on from there exactly
    assert compiled.advance(0.25) == python.advance(0.25)


def _not_taken_msd() -> list[tuple[str, bytes]]:
    k = 4  # the hop below has published command 3: the next force is F_4
    return [
        ("repeated", _force(3, 0.1)),
        ("ahead", _force(5, 0.1)),
        ("not on the sample time", encode_one_point(k * H_NS + 1, 0, JOINT_NAME, position=0.0, effort=0.1)),
        ("nan force", _force(k, math.nan)),
        ("infinite force", _force(k, math.inf)),
        ("nan position", _force(k, 0.1, position=math.nan)),
        ("no position (another layout)", encode_one_point(k * H_NS, 0, JOINT_NAME, effort=0.1)),
        ("another joint", encode_one_point(k * H_NS, 0, "other", position=0.0, effort=0.1)),
        ("a stop frame", _force(k, 0.1, frame_id=SAFE_STOP_FRAME_ID)),
        ("a batch of two", encode_trajectory(k * H_NS, np.array([0, H_NS]), JOINT_NAME, positions=np.zeros(2),
                                             effort=np.ones(2))),
        ("the end marker", encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME)),
        ("truncated", _force(k, 0.1)[:-1]),
        ("a trailing byte", _force(k, 0.1) + b"\x00"),
        ("a constant byte changed", _force(k, 0.1)[:20] + b"X" + _force(k, 0.1)[21:]),
    ]


@pytest.mark.parametrize(("what", "data"), _not_taken_msd(), ids=[w for w, _ in _not_taken_msd()])
def test_msd_hop_takes_nothing_else_and_changes_nothing(what: str, data: bytes) -> None:
    msd = _msd()
    msd.start(0.0)
    hop = MsdHop(msd, H_NS, 10_000, JOINT_NAME)
    for k in range(1, 4):
        assert hop.step(_force(k, 0.01 * k)) is not None
    before, out_before = hop.state.copy(), hop.out.copy()
    assert hop.step(data) is None, what
    np.testing.assert_array_equal(hop.state, before)
    np.testing.assert_array_equal(hop.out, out_before)
    assert hop.step(_force(4, 0.04)) is not None  # and the next valid force is taken


def test_msd_hop_stops_at_the_runs_end_and_beyond_int32_seconds() -> None:
    msd = _msd()
    msd.start(0.0)
    hop = MsdHop(msd, H_NS, 2, JOINT_NAME)
    assert hop.step(_force(1, 0.1)) is not None and hop.step(_force(2, 0.1)) is not None
    assert hop.step(_force(3, 0.1)) is None  # sample_count reached: the node's Python path drops it
    far = MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, 1e-3)
    far.start(0.0)
    hop = MsdHop(far, 2**31 * 1_000_000_000, 10, JOINT_NAME)  # the next stamp does not fit int32 seconds
    assert hop.step(encode_one_point(0, 0, JOINT_NAME, position=0.0, effort=0.1)) is None


def _actuator(k: int, x: float, v: float, a: float, **kwargs: object) -> bytes:
    """transfer_node's actuator command for sample k."""
    return encode_one_point(k * H_NS - DELAY_NS, DELAY_NS, JOINT_NAME, x, v, a, **kwargs)  # type: ignore[arg-type]


def test_single_mode_beam_hop_equals_the_python_path_bit_for_bit() -> None:
    stepper = SingleModeBeamStepper(0.12, 1700.0, 0.8)
    driver = EmulatedBeamDriver(stepper)
    hop = SingleModeBeamHop(stepper.tip_mass_kg, stepper.tip_damping_n_s_per_m, stepper.tip_stiffness_n_per_m, 1,
                            H_NS, JOINT_NAME)
    rng = np.random.default_rng(5)
    for k in range(1, 5001):
        x, v, a = (float(value) for value in rng.normal(size=3) * [1e-3, 1e-2, 1.0])
        measured = driver.apply(x, v, a)
        out = hop.step(_actuator(k, x, v, a))
        assert out == encode_one_point(k * H_NS - DELAY_NS, DELAY_NS, JOINT_NAME, position=measured.tip_displacement_m,
                                       effort=measured.force_n), k
        assert hop.measured.tolist() == [measured.force_n, measured.tip_displacement_m, v]
        assert hop.time_ns == k * H_NS
    assert hop.next_index == 5001


def _not_taken_beam() -> list[tuple[str, bytes]]:
    k = 4
    return [
        ("repeated", _actuator(3, 0.0, 0.0, 0.0)),
        ("ahead", _actuator(5, 0.0, 0.0, 0.0)),
        ("nan velocity", _actuator(k, 0.0, math.nan, 0.0)),
        ("infinite acceleration", _actuator(k, 0.0, 0.0, -math.inf)),
        ("the safe-stop ramp (another frame id)", _actuator(k, 0.0, 0.0, 0.0, frame_id=SAFE_STOP_FRAME_ID)),
        ("no acceleration (another layout)", encode_one_point(k * H_NS, 0, JOINT_NAME, 0.0, 0.0)),
        ("a batch of two", encode_trajectory(k * H_NS, np.array([0, H_NS]), JOINT_NAME, positions=np.zeros(2),
                                             velocities=np.zeros(2), accelerations=np.zeros(2))),
        ("a probe", encode_trajectory(7, np.zeros(0, np.int64), JOINT_NAME, frame_id=PROBE_FRAME_ID)),
    ]


@pytest.mark.parametrize(("what", "data"), _not_taken_beam(), ids=[w for w, _ in _not_taken_beam()])
def test_single_mode_beam_hop_takes_nothing_else_and_changes_nothing(what: str, data: bytes) -> None:
    hop = SingleModeBeamHop(0.12, 0.8, 1700.0, 1, H_NS, JOINT_NAME)
    for k in range(1, 4):
        assert hop.step(_actuator(k, 1e-3, 0.0, 0.0)) is not None
    counters, measured, out = hop.counters.copy(), hop.measured.copy(), hop.out.copy()
    assert hop.step(data) is None, what
    np.testing.assert_array_equal(hop.counters, counters)
    np.testing.assert_array_equal(hop.measured, measured)
    np.testing.assert_array_equal(hop.out, out)
    assert hop.step(_actuator(4, 1e-3, 0.0, 0.0)) is not None


# --- transfer_node's hop ---------------------------------------------------------------------------------------


class _PythonTransfer:
    """transfer_node's Python path with command k in the steady state: rtds_core's GuardedTransfer on the bare
    delay line (one sample to release)."""

    def __init__(self, delay_s: float, monitor: SafetyMonitor | None) -> None:
        self.line = DelayLine(delay_s, 1e-3)
        self.monitor = monitor
        self.guarded = GuardedTransfer(TransferSystem(self.line), monitor)
        self.lookahead = self.line.whole_samples
        self.delay_ns = round(delay_s * 1e9)

    def command(self, k: int, x: float, v: float, a: float, force: float = 0.0) -> bytes | None:
        """The actuator command released, or None: a trip (the force F_k the command carries is checked first)."""
        if self.guarded.admit(k, x, v, a, force) is not None:
            return None
        released, trip = self.guarded.release_up_to(k + self.lookahead)
        if trip is not None:
            return None
        assert len(released) == 1 and self.guarded.released == k + self.lookahead
        out = released[0]
        return encode_one_point(self.guarded.released * H_NS - self.delay_ns, self.delay_ns, JOINT_NAME,
                                out.displacement_m, out.velocity_m_per_s, out.acceleration_m_per_s2)


def _monitor(window: int = 50, displacement: float = 1.0) -> SafetyMonitor:
    return SafetyMonitor(SafetyLimits(displacement, 50.0, 100.0, 0.5, window))


def _msd_command(k: int, x: float, v: float, a: float, force: float = 0.0) -> bytes:
    """msd_node's command k, with the force F_k it integrated."""
    return encode_one_point(k * H_NS, 0, JOINT_NAME, x, v, a, force)


def _motion(k: int) -> tuple[float, float, float]:
    w = 2.0 * math.pi * 2.0
    t = k * 1e-3
    return 0.3 * math.sin(w * t), 0.3 * w * math.cos(w * t), -0.3 * w * w * math.sin(w * t)


@pytest.mark.parametrize("delay_s", [0.001, 0.017, 0.0125])
@pytest.mark.parametrize("safety", [True, False])
def test_transfer_hop_equals_the_python_path_bit_for_bit(delay_s: float, safety: bool) -> None:
    """Commands 1..3000 (the node's Python path takes command 0 and, with the monitor, the last sample of each
    guard window: the hop declines those, changing nothing, and is loaded again after)."""
    python = _PythonTransfer(delay_s, _monitor() if safety else None)
    compiled = _PythonTransfer(delay_s, _monitor() if safety else None)
    lookahead = python.lookahead
    for side in (python, compiled):  # command 0 (and the first d samples it releases): the node's Python path
        assert side.guarded.admit(0, *_motion(0)) is None
        assert side.guarded.release_up_to(lookahead)[1] is None
    hop = TransferHop(compiled.line, lookahead, compiled.monitor, 0, lookahead, H_NS, compiled.delay_ns, JOINT_NAME)
    declined = 0
    for k in range(1, 3001):
        x, v, a = _motion(k)
        force = -99.0 * math.cos(0.01 * k)  # within the limit (100)
        expected = python.command(k, x, v, a, force)
        assert expected is not None
        out = hop.step(_msd_command(k, x, v, a, force))
        if out is None:  # the node: store, its Python path, load
            declined += 1
            pushed, released, _ = hop.store()
            assert (pushed, released) == (k - 1, k - 1 + lookahead)
            compiled.guarded.pushed, compiled.guarded.released = pushed, released
            out = compiled.command(k, x, v, a, force)
            hop.load(compiled.guarded.pushed, compiled.guarded.released)
        assert out == expected, k
    pushed, released, last = hop.store()
    assert (pushed, released) == (3000, 3000 + lookahead) and compiled.line.count == python.line.count == 3001
    final = python.line.delayed_at(3000 + lookahead)
    assert last == (final.displacement_m, final.velocity_m_per_s, final.acceleration_m_per_s2)
    np.testing.assert_array_equal(compiled.line.buffer, python.line.buffer)
    # a window's last sample each window_samples commands (the guard's own: add()), nothing else
    assert declined == (3001 // 50 if safety else 0)
    if safety:
        assert compiled.monitor is not None and python.monitor is not None
        np.testing.assert_array_equal(compiled.monitor.guard.window, python.monitor.guard.window)
        assert compiled.monitor.guard.peaks == python.monitor.guard.peaks
        assert (compiled.monitor.last_displacement, compiled.monitor.last_velocity, compiled.monitor.last_force) == \
            (python.monitor.last_displacement, python.monitor.last_velocity, python.monitor.last_force)
        assert python.monitor.last_force == -99.0 * math.cos(30.0)


def _not_taken_transfer() -> list[tuple[str, bytes]]:
    k = 4  # commands 1..3 were taken
    return [
        ("repeated", _msd_command(3, 0.0, 0.0, 0.0)),
        ("ahead (a lost command)", _msd_command(5, 0.0, 0.0, 0.0)),
        ("nan displacement", _msd_command(k, math.nan, 0.0, 0.0)),
        ("beyond the displacement limit", _msd_command(k, 1.5, 0.0, 0.0)),
        ("beyond the velocity limit", _msd_command(k, 0.0, -60.0, 0.0)),
        ("a force beyond the force limit", _msd_command(k, 0.0, 0.0, 0.0, 100.5)),
        ("a nan force", _msd_command(k, 0.0, 0.0, 0.0, math.nan)),
        ("without the force (another layout)", encode_one_point(k * H_NS, 0, JOINT_NAME, 0.0, 0.0, 0.0)),
        ("a batch of two", encode_trajectory(k * H_NS, np.array([0, H_NS]), JOINT_NAME, positions=np.zeros(2),
                                             velocities=np.zeros(2), accelerations=np.zeros(2), effort=np.zeros(2))),
        ("the end marker", encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME)),
    ]


@pytest.mark.parametrize(("what", "data"), _not_taken_transfer(), ids=[w for w, _ in _not_taken_transfer()])
def test_transfer_hop_takes_nothing_else_and_changes_nothing(what: str, data: bytes) -> None:
    line = DelayLine(0.001, 1e-3)
    line.push_values(0.0, 0.0, 0.0)
    hop = TransferHop(line, 1, _monitor(), 0, 1, H_NS, 1_000_000, JOINT_NAME)
    for k in range(1, 4):
        assert hop.step(_msd_command(k, 0.01 * k, 0.0, 0.0)) is not None
    ints, floats, out, ring = hop.ints.copy(), hop.floats.copy(), hop.out.copy(), line.buffer.copy()
    assert hop.monitor is not None
    last, window = hop.monitor.last.copy(), hop.monitor.guard.window.copy()
    assert window[0] == 3.0 and last[0] == 0.03  # the hop's kernels wrote the monitor's own arrays
    assert hop.step(data) is None, what
    np.testing.assert_array_equal(hop.ints, ints)
    np.testing.assert_array_equal(hop.floats, floats)
    np.testing.assert_array_equal(hop.monitor.last, last)
    np.testing.assert_array_equal(hop.monitor.guard.window, window)
    np.testing.assert_array_equal(hop.out, out)
    np.testing.assert_array_equal(line.buffer[:4], ring[:4])  # (a declined row k may be written: rewritten after)
    assert hop.step(_msd_command(4, 0.04, 0.0, 0.0)) is not None


def test_transfer_hop_declines_an_actuator_command_beyond_the_limits_and_command_zero() -> None:
    line = DelayLine(0.001, 1e-3)
    line.push_values(0.0, 0.0, 0.0)
    hop = TransferHop(line, 1, _monitor(), 0, 1, H_NS, 1_000_000, JOINT_NAME)
    assert hop.step(_msd_command(0, 0.0, 0.0, 0.0)) is None  # command 0: the node's Python path
    # the released sample is checked too: at 1.5 samples it interpolates samples k - 1 and k, and a sample k - 1
    # beyond the limit (written here behind the hop's back) makes the hop decline command k
    line = DelayLine(0.0015, 1e-3)
    line.push_values(0.0, 0.0, 0.0)
    tight = TransferHop(line, 1, _monitor(displacement=0.005), 0, 1, H_NS, 1_500_000, JOINT_NAME)
    assert tight.step(_msd_command(1, 0.004, 0.0, 0.0)) is not None
    line.buffer[1] = (0.05, 0.0, 0.0)
    ints = tight.ints.copy()
    assert tight.step(_msd_command(2, 0.004, 0.0, 0.0)) is None
    np.testing.assert_array_equal(tight.ints, ints)


def test_transfer_hop_checks_the_commands_force_against_the_limit_only_with_the_monitor() -> None:
    line = DelayLine(0.001, 1e-3)
    line.push_values(0.0, 0.0, 0.0)
    monitor = _monitor()  # force limit 100
    hop = TransferHop(line, 1, monitor, 0, 1, H_NS, 1_000_000, JOINT_NAME)
    assert hop.step(_msd_command(1, 0.0, 0.0, 0.0, -99.5)) is not None
    assert monitor.last_force == -99.5  # the monitor's own array, as the hop's kernel wrote it
    line = DelayLine(0.001, 1e-3)
    line.push_values(0.0, 0.0, 0.0)
    without = TransferHop(line, 1, None, 0, 1, H_NS, 1_000_000, JOINT_NAME)
    assert without.step(_msd_command(1, 0.0, 0.0, 0.0, 1e9)) is not None  # no monitor: no limit
