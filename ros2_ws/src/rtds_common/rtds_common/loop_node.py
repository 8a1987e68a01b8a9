"""Base class of the three loop nodes: parameters, raw loop topics and their markers, the idle wait, the report.

LoopNode composes the lifecycle (``rtds_common.run_lifecycle``), the start handshake (``rtds_common.start_handshake``)
and peer matching (``rtds_common.peer_matching``); the real-time nodes tick with ``rtds_common.tick_timer``.

Time stamps (all as ns; in ``units: equation`` runs one "second" is one equation time unit):
* ``interface_command``: header.stamp = sample time of point 0, time_from_start = i h.
* ``actuator_command`` and ``interface_force``: header.stamp = the *source* time of point 0 (the MSD
  sample time whose displacement it carries), time_from_start = i h + applied delay, i.e. the time the
  actuator executes the point (JointTrajectory semantics: executed at stamp + time_from_start).
* An empty JointTrajectory (no points) on a loop topic is the end-of-run marker; each node forwards it
  downstream and finishes. With ``header.frame_id`` = ``rtds/abort`` it is the end of a run that failed (the MSD
  node's failure, e.g. a lost peer or no force): the transfer node then stops the test safely (its emergency
  stop ramps the actuator to the safe position) instead of leaving the actuator where the run broke off.
* Start handshake (``rtds_common.start_handshake``): an empty JointTrajectory with ``header.frame_id`` =
  ``rtds/start_probe`` is a start probe; sample 0 goes out only once a probe came back through the whole ring.
Stepped mode: sample times start at 0. Real-time mode: sample times are wall-clock (CLOCK_REALTIME) ns as the
node reads them (``LoopNode.wall_ns``: the host's clock, plus ``fault.clock_offset_s`` and the transfer node's
``fault.clock_jump_s`` when injected): every stamp a node writes, every deadline it waits for and every time it
measures comes from that one reading, so an injected error acts as a host clock that is off.
Clocks of separate hosts (real time, ``rtds_common.clock_sync``): every loop node measures its clock's offset to
each other loop node by two-way exchanges on ``clock_sync``, before the start and during the run. The loop's time
base is the MSD's clock: the transfer node releases sample k when the MSD's clock, as it measures it, reads the
sample's stamp + delay, and the beam measures its execution lag on the MSD's clock (``loop_time_ns``). Before it
forwards a start probe a forwarding node (transfer, beam) waits for its offset to the MSD
(``rtds_common.start_handshake``; ``realtime.clock_correction: false``: no wait, own clock as is).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from trajectory_msgs.msg import JointTrajectory

from rtds_common.clock_sync import ClockSync
from rtds_common.compiled_hop import Hop
from rtds_common.experiment_parameters import ExperimentSetup, declare_experiment
from rtds_common.peer_matching import PeerMatching
from rtds_common.qos import LOOP_QOS
from rtds_common.run_lifecycle import RunLifecycle
from rtds_common.run_markers import ABORT_FRAME_ID, ABORT_MARKER, END_MARKER
from rtds_common.runtime import LeanLoop, ParameterSpec, declare_parameters, enter_fifo_scheduling
from rtds_common.start_handshake import PROBE_FRAME_ID, StartHandshake
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import (
    FIELDS,
    OnePoint,
    TrajectoryBatch,
    TrajectoryFormatError,
    decode_one_point,
    decode_trajectory,
    encode_one_point,
    encode_trajectory,
)
from rtds_core.validation import ParameterError

NS = 1_000_000_000
#: header.frame_id of the transfer node's safe-stop motion (after an emergency stop) and of the beam's forces
#: answering it: the MSD stops at the first one and never integrates them
SAFE_STOP_FRAME_ID = "rtds/safe_stop"
#: ... of the same ramp after a lifecycle deactivate of the transfer node (a deliberate stop, not a fault): the beam
#: answers in kind, the MSD ends its run as deactivated
DISARM_FRAME_ID = "rtds/disarm"
STOP_FRAME_IDS = (SAFE_STOP_FRAME_ID, DISARM_FRAME_ID)
WATCHDOG_SAMPLES = 10  # the default real-time watchdog, in sample periods

#: the three loop nodes: the stepped loop's steady-state messages in one compiled call
COMPILED_HOP_SPEC = ParameterSpec(
    "stepped.compiled_hop", True, "stepped: take each steady-state message (one point, in sequence) with one compiled "
    "call (rtds_common.compiled_hop: decode, model step, encode); false: the Python path for every message (the same "
    "bytes, slower)")
COMMON_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("mode", "stepped", "'stepped' (one sample per message, deterministic) or 'realtime' (wall clock)"),
    ParameterSpec("min_subscribers", 1, "wait for this many subscribers on each output topic before starting", 1, 16),
    ParameterSpec("observers", 0, "processes besides the loop that must see every sample of this node's loop outputs "
                  "(a recorder, an online analysis): before starting, each waits for its loop readers plus this many, "
                  "and /diagnostics for one (beam_node's sensors: sensor.observers)", 0, 16),
    ParameterSpec("startup_timeout_s", 30.0, "give up if peers are not matched within this time (s)", 0.1, 3600.0),
    ParameterSpec("realtime.sched_priority", 0,
                  "realtime: SCHED_FIFO priority (1-98) of all the node's threads, 0 = normal scheduling; "
                  "needs CAP_SYS_NICE (else a warning and normal scheduling)", 0, 98),
    ParameterSpec("realtime.busy_poll_s", 0.0,
                  "realtime: poll the subscriptions without sleeping for this last part of each tick (s): on time "
                  "where the rcl wait wakes up late, but it burns that CPU, so only for a node alone on its (isolated) "
                  "core (docs/architecture.md, real time). 0 = sleep until the deadline", 0.0, 0.001),
    ParameterSpec("idle_timeout_s", 10.0, "finish with an error after this long without input from the peer (s)",
                  0.1, 3600.0),
    ParameterSpec("fault.clock_offset_s", 0.0,
                  "test option, real time: this node's wall clock reads this much ahead of the host's (s; negative: "
                  "behind), in everything it stamps, waits for and measures: a host clock that is off", -10.0, 10.0),
    ParameterSpec("realtime.clock_correction", True,
                  "realtime: use the measured clock offsets (clock_sync): the transfer node releases on the MSD's "
                  "clock, the beam measures its lag on it, the transfer and beam wait for the offset before the start "
                  "and refuse an uncertain one; false: each node's own clock as it is (measured and reported only)"),
    ParameterSpec("realtime.max_clock_uncertainty_fraction", 0.5,
                  "realtime: transfer and beam refuse the run when their offset to the MSD's clock is less certain "
                  "than this fraction of the sample period after 2 s of exchanges (0.5: each release then stays nearer "
                  "its own tick than the neighbouring one); raise it to run anyway", 0.0, 1e6),
    ParameterSpec("watchdog_timeout_s", 0.0,
                  "realtime: a peer whose loop messages stop for this long is gone: the test is stopped (the transfer "
                  f"node ramps the actuator to safety.safe_position) (s); 0 = {WATCHDOG_SAMPLES} sample periods",
                  0.0, 60.0),
)


class LoopNode(RunLifecycle, StartHandshake, PeerMatching):
    """Common plumbing of a managed (lifecycle) loop node; subclasses implement ``build()`` and ``run()``.

    The lifecycle (``RunLifecycle``: configure builds the run with ``configure_run()``), the start handshake
    (``StartHandshake``) and the peer checks (``PeerMatching``) are parts of it; this class reads the common
    parameters, holds the run's state and takes, checks and publishes the loop messages.
    """

    def __init__(self, name: str, extra_specs: tuple[ParameterSpec, ...] = ()) -> None:
        super().__init__(name)
        self.specs = COMMON_SPECS + extra_specs

    def configure_run(self) -> None:
        """Read and validate the parameters and build everything one run needs (``build()``)."""
        self.setup: ExperimentSetup = declare_experiment(self)
        self.options: dict[str, Any] = declare_parameters(self, self.specs)
        if self.options["mode"] not in ("stepped", "realtime"):
            raise ParameterError(f"parameter mode must be 'stepped' or 'realtime', got {self.options['mode']!r}")
        self.stepped = self.options["mode"] == "stepped"
        self.sample_period_ns = round(self.setup.sample_period * NS)
        #: the injected error of this node's wall clock (wall_ns; a clock step adds to it)
        self.clock_error_ns = round(float(self.options["fault.clock_offset_s"]) * NS)
        self.loop = LeanLoop(self)
        self.loop.adopt(self.parameter_services + self.lifecycle_services)  # autostart too: ros2 lifecycle get
        #: real time: the clock offset exchanges with the other loop nodes (module doc)
        self.clock = ClockSync(self, self.loop) if not self.stepped else None
        self.clock_correction = bool(self.options["realtime.clock_correction"]) and self.clock is not None
        self.max_clock_uncertainty_ns = float(self.options["realtime.max_clock_uncertainty_fraction"]) * \
            self.sample_period_ns
        self.failure = None
        self.stop_requested = None
        self.rejected = 0  # malformed loop messages (counted, logged, never used)
        self.rejected_reasons: dict[str, int] = {}  # reason -> count (logged once per reason)
        self.end_seen = False  # the upstream end-of-run marker arrived
        self.upstream_aborted = False  # ... and it was the abort marker (the run failed upstream)
        self.received = 0  # loop messages taken (any kind)
        self.compiled_hops = 0  # ... of them by the node's compiled hop (publish_compiled)
        self.publisher: Any = None  # the loop output (built by the node)
        self.reset_start_handshake()
        self.reset_peer_matching()
        watchdog = float(self.options["watchdog_timeout_s"])
        #: realtime: the watchdog in ns (stepped runs have no time base: idle_timeout_s watches them)
        self.watchdog_ns = round((watchdog if watchdog > 0.0 else WATCHDOG_SAMPLES * self.setup.sample_period) * NS)
        self.build()

    def wall_ns(self) -> int:
        """This node's wall clock (CLOCK_REALTIME ns) with its injected error (module doc): the one reading of the
        time that real-time stamps, deadlines and measured delays use."""
        return time.time_ns() + self.clock_error_ns

    def loop_time_ns(self) -> int:
        """The loop's time base, the MSD's clock, as this node reads it: ``wall_ns`` less the measured offset to
        msd_node (with ``realtime.clock_correction``; else this node's own clock)."""
        if self.clock_correction:
            assert self.clock is not None
            return self.wall_ns() - self.clock.offset_to_reference_ns
        return self.wall_ns()

    def build(self) -> None:
        """The node's own part of a run: steppers, topics, services (the parameters are in ``options``)."""

    def start_run(self) -> int:
        """RunLifecycle.start_run; afterwards what ``warm_up`` froze is the collector's again. A frozen node is
        never freed, so its rcl node and DDS participant would outlive the interpreter (run_node refuses that)."""
        try:
            return super().start_run()
        finally:
            gc.unfreeze()

    def enter_realtime_scheduling(self) -> str:
        """Give every thread of this process (the loop and the DDS threads it waits on) SCHED_FIFO at
        ``realtime.sched_priority``; returns the policy in effect ("fifo N" or "other")."""
        priority = int(self.options["realtime.sched_priority"])
        try:
            return enter_fifo_scheduling(priority)
        except OSError as error:  # PermissionError without CAP_SYS_NICE / an RT budget
            self.get_logger().warning(f"SCHED_FIFO {priority} refused ({error}): normal scheduling")
            return "other"

    @staticmethod
    def warm_up(exercise: Callable[[], object] | None = None) -> None:
        """First-call work before the deadline loop instead of at its first ticks (which it would make 5-15 ms
        late): the codec's layouts and templates for the loop's one-point messages, and
        ``exercise`` (the node's own steppers, run on a copy: numba loads each kernel on its first call).
        Then the objects made so far are frozen out of the collector's reach, until the run ends (``start_run``)."""
        if exercise is not None:
            exercise()
        one, at = np.zeros(1), np.zeros(1, np.int64)
        for _ in range(2):  # the second decode of a layout is the one that takes the template path
            decode_trajectory(encode_trajectory(0, at, JOINT_NAME, positions=one, velocities=one, accelerations=one))
            decode_trajectory(encode_trajectory(0, at, JOINT_NAME, positions=one, velocities=one, accelerations=one,
                                                effort=one))  # interface_command (with the force used)
            decode_trajectory(encode_trajectory(0, at, JOINT_NAME, positions=one, effort=one))
        gc.collect()
        gc.freeze()

    # --- topics ---------------------------------------------------------------------------------
    def raw_publisher(self, topic: str) -> Any:
        return self.create_publisher(JointTrajectory, topic, LOOP_QOS)

    def publish_batch(self, publisher: Any, stamp_ns: int, offsets_ns: np.ndarray, **fields: Any) -> None:
        publisher.publish(encode_trajectory(stamp_ns, offsets_ns, JOINT_NAME, **fields))

    def publish_one(self, publisher: Any, stamp_ns: int, offset_ns: int, position: float | None = None,
                    velocity: float | None = None, acceleration: float | None = None,
                    effort: float | None = None) -> None:
        """``publish_batch`` of one point from plain numbers (the same bytes, without numpy)."""
        publisher.publish(encode_one_point(stamp_ns, offset_ns, JOINT_NAME, position, velocity, acceleration, effort))

    def publish_compiled(self, hop: Hop | None, data: bytes) -> bool:
        """``hop`` (an rtds_common.compiled_hop hop, or None) takes ``data`` and its answer goes out on
        ``self.publisher`` (True: counted in ``received`` and ``compiled_hops``); False: not taken, for the
        node's Python path."""
        answer = hop.step(data) if hop is not None else None
        if answer is None:
            return False
        self.received += 1
        self.compiled_hops += 1
        self.publisher.publish(answer)
        return True

    def take_one_point(self, data: bytes, required: tuple[str, ...]) -> OnePoint | None:
        """The fast path of ``take_batch`` (every message of the real-time loop and of the stepped loop at a
        one-sample delay): a one-point message of a layout already seen, with the ``required`` OnePoint
        fields, as plain numbers (counted as received); None: anything else, for ``take_batch``."""
        point = decode_one_point(data, "", JOINT_NAME)
        if point is None:
            return None
        for name in required:
            if getattr(point, name) is None:
                return None
        for value in point[2:]:
            if value is not None and not math.isfinite(value):
                return None  # ``take_batch`` rejects it (once)
        self.received += 1
        return point

    def take_batch(self, data: bytes, topic: str, required: tuple[str, ...],
                   ring_input: bool = True) -> TrajectoryBatch | None:
        """Decode a loop message; count and log a malformed one, note the end marker and handle a start probe
        (None: nothing to do). ``ring_input=False``: a topic this node only watches (the transfer node's
        interface_force): its probes and end marker are the ring's business, ignored here."""
        self.received += 1
        try:
            batch = decode_trajectory(data)
        except TrajectoryFormatError as error:
            self.reject(f"malformed {topic} message ({error})", "malformed")
            return None
        if batch.joint_name != JOINT_NAME:
            self.reject(f"{topic} message for joint {batch.joint_name[:40]!r}, not {JOINT_NAME!r}", "wrong joint name")
            return None
        if batch.size == 0:
            if not ring_input and batch.frame_id in (PROBE_FRAME_ID, ""):
                return None
            if batch.frame_id == PROBE_FRAME_ID:
                self.on_probe(int(batch.stamp_ns))
            elif batch.frame_id in ("", ABORT_FRAME_ID):
                self.end_seen = True
                self.upstream_aborted = batch.frame_id == ABORT_FRAME_ID
            else:
                self.reject(f"empty {topic} message with frame_id {batch.frame_id[:40]!r}", "unknown marker")
            return None
        if batch.frame_id not in ("", *STOP_FRAME_IDS):
            self.reject(f"{topic} message with frame_id {batch.frame_id[:40]!r}", "unknown frame_id")
            return None
        missing = [name for name in required if getattr(batch, name) is None]
        if missing:
            self.reject(f"{topic} message without {missing[0]}", "missing field")
            return None
        for name in FIELDS:
            values = getattr(batch, name)
            if values is not None and not np.all(np.isfinite(values)):
                self.reject(f"{topic} message with a non-finite {name[:-1]}", "non-finite value")
                return None
        if batch.size > 1 and np.any(np.diff(batch.offsets_ns) <= 0):
            self.reject(f"{topic} message whose points are not in time order", "points out of order")
            return None
        return batch

    def reject(self, detail: str, reason: str | None = None) -> None:
        """Count a loop message that is not used; log the first one of each reason (a flood must not flood the
        log)."""
        self.rejected += 1
        key = reason or detail
        count = self.rejected_reasons.get(key, 0)
        self.rejected_reasons[key] = count + 1
        if count == 0:
            self.get_logger().warning(f"rejected: {detail} (further ones counted, not logged)")

    def publish_end(self, publisher: Any, aborted: bool = False) -> None:
        """The end-of-run marker (``aborted``: the abort marker); waits (<= 2 s) until every subscriber acknowledged
        it: the node exits next."""
        publisher.publish(ABORT_MARKER if aborted else END_MARKER)
        publisher.wait_for_all_acked(Duration(seconds=2))

    def serve_until_end(self, progress: Callable[[], int] | None = None, peer: str = "the peer",
                        watching: Callable[[], bool] | None = None) -> None:
        """Event-driven nodes: handle input until the end marker, a failure, shutdown, or no input for
        idle_timeout_s (a lost peer: reported as a failure). Real time, with ``progress`` (a count of the
        inputs accepted): once it has moved, a pause longer than watchdog_timeout_s while ``watching()`` is
        a failure that names ``peer``."""
        idle, startup = float(self.options["idle_timeout_s"]), float(self.options["startup_timeout_s"])
        last = time.monotonic()
        watchdog = progress is not None and not self.stepped
        last_progress, progress_ns = (progress() if progress is not None else 0), time.monotonic_ns()
        poll = min(0.1, self.watchdog_ns / NS / 4) if watchdog else 0.1
        while not self.end_seen and self.failure is None and self.stop_requested is None:
            if self.clock is not None:
                self.clock.poll()
            before = self.received
            if not self.loop.spin_once(poll):
                break
            if self.received != before:
                last = time.monotonic()
            elif time.monotonic() - last > (idle if self.received else startup):  # before any input: the peers may
                # still be matching (startup_timeout_s governs that), the idle timeout counts from the first input
                if watching is not None and not watching():
                    break  # the silence was announced (the beam after the transfer node's safe stop): the end
                self.failure = "no input within idle_timeout_s" if self.received else \
                    "no input within startup_timeout_s (the loop never started)"
            if watchdog:
                assert progress is not None
                now, count = time.monotonic_ns(), progress()
                if count != last_progress:
                    last_progress, progress_ns = count, now
                elif count and now - progress_ns > self.watchdog_ns and (watching is None or watching()):
                    self.failure = (f"watchdog: no message from {peer} for more than {self.watchdog_ns / NS:.6g} s "
                                    "(gone?)")
                    self.get_logger().error(self.failure)




    # --- reporting ------------------------------------------------------------------------------
    def report(self, values: dict[str, Any]) -> None:
        """The final status of a run: ERROR with the failure, WARN with the reason of a deliberate stop
        (``deactivated...``), else OK ``finished``."""
        level, message = DiagnosticStatus.OK, "finished"
        if self.failure is not None:
            level, message = DiagnosticStatus.ERROR, self.failure
        elif self.stop_requested is not None:
            level, message = DiagnosticStatus.WARN, self.stop_requested
        intruders = self.loop.refused_writers() if hasattr(self, "loop") else []
        if intruders:  # named now: a writer's node name may have come after the writer was refused
            values = {**values, "intruders": "; ".join(intruders)}
        if hasattr(self, "reader_allowances"):
            self._note_extra_readers("during the run")  # one that joined after the start
            if self.extra_readers:
                values = {**values, "extra_readers": self.extra_readers}
        if getattr(self, "clock", None) is not None:
            assert self.clock is not None
            values = {**values, **self.clock.report(), "clock_correction": self.clock_correction}
        values = {**values, "run": self.runs,
                  **{f"rejected.{reason}": count for reason, count in sorted(self.rejected_reasons.items())}}
        self.diagnostics.publish(level, message, values)
        self.diagnostics.wait_for_all_acked(2.0)  # the node exits next: do not lose its final status

    def close(self) -> None:
        if hasattr(self, "loop"):
            self.loop.close()
        self.service_loop.close()
