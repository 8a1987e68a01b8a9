"""Base class of the three loop nodes: parameters, raw loop topics, start-up matching, timing, stop.

Time stamps (all as ns; in ``units: equation`` runs one "second" is one equation time unit):
* ``interface_command``: header.stamp = sample time of point 0, time_from_start = i h.
* ``actuator_command`` and ``interface_force``: header.stamp = the *source* time of point 0 (the MSD
  sample time whose displacement it carries), time_from_start = i h + applied delay, i.e. the time the
  actuator executes the point (JointTrajectory semantics: executed at stamp + time_from_start).
* An empty JointTrajectory (no points) on a loop topic is the end-of-run marker; each node forwards it
  downstream and finishes. With ``header.frame_id`` = ``rtds/abort`` it is the end of a run that failed (the MSD
  node's failure, e.g. a lost peer or no force): the transfer node then stops the test safely (its emergency
  stop ramps the actuator to the safe position) instead of leaving the actuator where the run broke off.
* Start handshake: an empty JointTrajectory with ``header.frame_id`` = ``rtds/start_probe`` is a probe
  (stamp = its number). The transfer and beam nodes forward probes at once; the MSD node sends one
  every ``PROBE_INTERVAL_S`` until one comes back and only then publishes sample 0. A probe that made the
  whole round proves that every reader of the ring has matched its writer and is receiving (reliable from
  then on), which graph counts cannot prove: each DDS endpoint learns of its peer by its own discovery.
  Before a forwarding node forwards any probe, it publishes a priming probe (number 0) and waits until
  every reader matched to its output (ring and observers such as a recorder on another host) has
  acknowledged it; the MSD node does the same after its probe came back (``await_acknowledged``). So all
  that waiting is done before sample 0, while nothing can queue up behind it.
Stepped mode: sample times start at 0. Real-time mode: sample times are wall-clock (CLOCK_REALTIME) ns as the
node reads them (``LoopNode.wall_ns``: the host's clock, plus ``fault.clock_offset_s`` and the transfer node's
``fault.clock_jump_s`` when injected): every stamp a node writes, every deadline it waits for and every time it
measures comes from that one reading, so an injected error acts as a host clock that is off.
Clocks of separate hosts (real time, ``rtds_common.clock_sync``): every loop node measures its clock's offset to
each other loop node by two-way exchanges on ``clock_sync``, before the start and during the run. The loop's time
base is the MSD's clock: the transfer node releases sample k when the MSD's clock, as it measures it, reads the
sample's stamp + delay, and the beam measures its execution lag on the MSD's clock (``loop_time_ns``). Before it
forwards a start probe a forwarding node (transfer, beam) waits for its offset to the MSD; when
CLOCK_GATE_EXCHANGES exchanges leave it less certain than ``realtime.max_clock_uncertainty_fraction`` of a sample
period, the node refuses the run (``realtime.clock_correction: false``: no wait, no refusal, own clock as is).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from trajectory_msgs.msg import JointTrajectory

from rtds_common.clock_sync import REFERENCE_NODE, ClockSync
from rtds_common.compiled_hop import Hop
from rtds_common.experiment_parameters import ExperimentSetup, declare_experiment
from rtds_common.qos import LOOP_QOS
from rtds_common.runtime import (
    DiagnosticsPublisher,
    LeanLoop,
    ParameterSpec,
    declare_parameters,
    enter_fifo_scheduling,
)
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
PROBE_FRAME_ID = "rtds/start_probe"
#: the serialized end-of-run marker (an empty JointTrajectory): observers compare received bytes with it
END_MARKER = bytes(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME))
ABORT_FRAME_ID = "rtds/abort"
#: ... of a run that failed (module doc)
ABORT_MARKER = bytes(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME, frame_id=ABORT_FRAME_ID))
PROBE_INTERVAL_S = 0.02
CLOCK_GATE_EXCHANGES = 100  # with the MSD, before a forwarding node refuses an offset beyond the bound
PRIMING_PROBE = 0  # the probe number a forwarding node uses to prove its own output (the origin counts from 1)
#: header.frame_id of the transfer node's safe-stop motion (after an emergency stop) and of the beam's forces
#: answering it: the MSD stops at the first one and never integrates them
SAFE_STOP_FRAME_ID = "rtds/safe_stop"
#: ... of the same ramp after a lifecycle deactivate of the transfer node (a deliberate stop, not a fault): the beam
#: answers in kind, the MSD ends its run as deactivated
DISARM_FRAME_ID = "rtds/disarm"
STOP_FRAME_IDS = (SAFE_STOP_FRAME_ID, DISARM_FRAME_ID)
WATCHDOG_SAMPLES = 10  # the default real-time watchdog, in sample periods

AUTOSTART_SPEC = ParameterSpec(
    "autostart", True, "configure and activate at start-up, run once and exit (false: a managed lifecycle node that "
    "waits for configure/activate/deactivate/cleanup/shutdown and serves runs until shutdown)")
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
                  "realtime: poll the subscriptions without sleeping for this last part of each tick (s); the rcl "
                  "wait wakes up 0.1-0.4 ms late, a busy tail is on time but burns that CPU: only for a node alone on "
                  "its (isolated) core. 0 = sleep until the deadline (measured on a shared 2-core host: as many "
                  "ticks on time, fewer stale forces)", 0.0, 0.001),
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
                  "its own tick than the neighbouring one; at 1 kHz 0.5 ms, the scale of the rcl wait's own late "
                  "wake-ups, 0.1-0.4 ms); raise it to run anyway", 0.0, 1e6),
    ParameterSpec("watchdog_timeout_s", 0.0,
                  "realtime: a peer whose loop messages stop for this long is gone: the test is stopped (the transfer "
                  f"node ramps the actuator to safety.safe_position) (s); 0 = {WATCHDOG_SAMPLES} sample periods",
                  0.0, 60.0),
)


class LoopNode(LifecycleNode):
    """Common plumbing of a managed (lifecycle) loop node; subclasses implement ``build()`` and ``run()``.

    Lifecycle (``lifecycle_msgs`` services ``~/change_state``, ``~/get_state``, ...):
    * configure: declare and validate the parameters (a bad one fails the transition with a one-line reason,
      logged and on /diagnostics; the node stays unconfigured) and build the run: steppers, publishers,
      subscriptions, services (``build()``).
    * activate: start the run (``run()``: wait for the peers, start handshake, loop). A second activate rebuilds
      the run from the parameters first (a run starts from rest); ``activation_refusal()`` may refuse it (the
      transfer node while its emergency stop is latched).
    * deactivate during a run: a safe stop (``on_stop_request()``: the transfer node ramps the actuator to
      safety.safe_position, the others end their run); after a run: nothing to stop.
    * cleanup: destroy the run's entities; shutdown: end the process.
    With ``autostart`` (the default: ``ros2 run`` alone runs a test) the node configures and activates itself,
    runs once and exits (exit status 2 on a bad parameter). With ``autostart:=false`` a lifecycle manager
    (rtds_experiment --managed, or ``ros2 lifecycle set``) drives it, and the process serves runs until shutdown.
    """

    def __init__(self, name: str, extra_specs: tuple[ParameterSpec, ...] = ()) -> None:
        super().__init__(name)
        self.specs = COMMON_SPECS + extra_specs
        self.autostart = bool(declare_parameters(self, (AUTOSTART_SPEC,))["autostart"])
        self.diagnostics = DiagnosticsPublisher(self, name)
        #: the lifecycle services: answered in the run's loop too (a deactivate during a run is a safe stop)
        self.lifecycle_services = [s for s in self.services if "/" + name + "/" in s.srv_name
                                   and s.srv_type.__module__.startswith("lifecycle_msgs")]
        #: the parameter services (ros2 param get/list/describe on a running node): answered by every loop of
        #: the node, the run's too; a value set during a run takes effect at the next configure
        self.parameter_services = [s for s in self.services if s.srv_type.__module__.startswith("rcl_interfaces")]
        self.configure_error: str | None = None  # the last configure's one-line refusal
        self.configure_exception: Exception | None = None  # ... or the unexpected error (autostart re-raises it)
        self.stop_requested: str | None = None  # a deactivate (or shutdown) during the run: why it stopped
        self.running = False
        self.runs = 0  # runs started by this process
        self._fresh = False  # built and not yet run
        self._built: tuple[set[Any], set[Any], set[Any]] | None = None  # entities before the build (kept)
        self._activation_pending = False
        self._shutdown_requested = False
        self.entities_version = 0  # changes whenever the run's entities are built or destroyed
        #: managed: answers the lifecycle services while the node waits for its peers (without taking messages)
        self.service_loop = LeanLoop(self)
        self.service_loop.adopt(self.parameter_services + self.lifecycle_services)

    def build_run(self) -> None:
        """Read and validate the parameters and build everything one run needs (``build()``)."""
        self._built = (set(self.publishers), set(self.subscriptions), set(self.services))
        self.entities_version += 1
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
        self.failure: str | None = None
        self.stop_requested = None
        self.rejected = 0  # malformed loop messages (counted, logged, never used)
        self.rejected_reasons: dict[str, int] = {}  # reason -> count (logged once per reason)
        self.end_seen = False  # the upstream end-of-run marker arrived
        self.upstream_aborted = False  # ... and it was the abort marker (the run failed upstream)
        self.received = 0  # loop messages taken (any kind)
        self.compiled_hops = 0  # ... of them by the node's compiled hop (publish_compiled)
        self.publisher: Any = None  # the loop output (built by the node)
        self.probe_forward: Any = None  # publisher that start probes are forwarded to (transfer, beam)
        self.probes_returned: dict[int, int] = {}  # probe number -> arrival time (ns, monotonic)
        self.output_acknowledged = False  # forwarding nodes: every reader of probe_forward acknowledged
        self.extra_readers = ""  # outputs with readers beyond the loop's and the observers (wait_for_peers)
        self.reader_allowances: list[tuple[Any, int]] = []  # (output, observers it waits for), set by wait_for_peers
        watchdog = float(self.options["watchdog_timeout_s"])
        #: realtime: the watchdog in ns (stepped runs have no time base: idle_timeout_s watches them)
        self.watchdog_ns = round((watchdog if watchdog > 0.0 else WATCHDOG_SAMPLES * self.setup.sample_period) * NS)
        self.build()
        self._fresh = True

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

    def clock_settled(self) -> bool:
        """Real time, a forwarding node before it forwards a probe: True once its offset to the MSD's clock is
        known within the bound (module doc). False while it is not; after CLOCK_GATE_EXCHANGES exchanges (2 s at
        the start's 20 ms: a loaded host gets quiet moments) still beyond the bound the node refuses the run
        (``failure``)."""
        if not self.clock_correction or self.get_name() == REFERENCE_NODE:
            return True
        assert self.clock is not None
        estimate = self.clock.estimate(REFERENCE_NODE)
        if estimate is None:
            return False
        if estimate.uncertainty_ns <= self.max_clock_uncertainty_ns:
            return True
        if self.clock.filters[REFERENCE_NODE].exchanges >= CLOCK_GATE_EXCHANGES and self.failure is None:
            fraction = float(self.options["realtime.max_clock_uncertainty_fraction"])
            bound_ms = self.max_clock_uncertainty_ns / 1e6
            self.failure = (f"clock offset to {REFERENCE_NODE} uncertain by {estimate.uncertainty_ns / 1e6:.3g} ms "
                            f"after {CLOCK_GATE_EXCHANGES} exchanges, more than "
                            f"realtime.max_clock_uncertainty_fraction = {fraction:g} of the sample period "
                            f"({bound_ms:.3g} ms): synchronise the hosts' clocks or raise "
                            "realtime.max_clock_uncertainty_fraction")
            self.get_logger().error(self.failure)
        return False

    def build(self) -> None:
        """The node's own part of a run: steppers, topics, services (the parameters are in ``options``)."""

    def destroy_run(self) -> None:
        """Destroy what ``build_run`` made (the lifecycle services, parameters and /diagnostics stay)."""
        if self._built is None:
            return
        publishers, subscriptions, services = self._built
        self._built = None
        self.entities_version += 1
        if hasattr(self, "loop"):
            self.loop.close()
        for publisher in [p for p in self.publishers if p not in publishers]:
            self.destroy_publisher(publisher)
        for subscription in [s for s in self.subscriptions if s not in subscriptions]:
            self.destroy_subscription(subscription)
        for service in [s for s in self.services if s not in services]:
            self.destroy_service(service)
        self._fresh = False

    # --- lifecycle transitions (called by rclpy's state machine, from a served change_state or trigger_*)
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.configure_error = self.configure_exception = None
        try:
            self.build_run()
        except Exception as error:  # a refusal, never an exception into rclpy's state machine (it hides it)
            if isinstance(error, (ParameterError, ValueError)):
                self.configure_error = str(error).splitlines()[0]
            else:
                self.configure_exception = error
                self.configure_error = f"{type(error).__name__}: {error}".splitlines()[0]
            if not self.autostart:  # (autostart: main() prints it, as the one line of a refusal to start)
                self.get_logger().error(f"configure refused: {self.configure_error}")
            self.diagnostics.publish(DiagnosticStatus.ERROR, f"configure refused: {self.configure_error}", {})
            self.diagnostics.wait_for_all_acked(2.0)  # before the manager hears of the refusal
            self.destroy_run()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        refusal = self.activation_refusal()
        if refusal is None and not self._fresh:  # a run was made since the configure: a new one from rest
            self.destroy_run()
            if self.on_configure(state) != TransitionCallbackReturn.SUCCESS:
                refusal = f"rebuilding the run failed: {self.configure_error}"
        if refusal is not None:
            self.get_logger().error(f"activate refused: {refusal}")
            self.diagnostics.publish(DiagnosticStatus.ERROR, f"activate refused: {refusal}", {})
            self.diagnostics.wait_for_all_acked(2.0)
            return TransitionCallbackReturn.FAILURE
        self._fresh = False
        self._activation_pending = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.running and self.stop_requested is None:
            self.stop_requested = "deactivated"
            self.get_logger().warning("deactivated during the run: safe stop")
            self.on_stop_request()
        self._activation_pending = False
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.destroy_run()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._shutdown_requested = True
        if self.running and self.stop_requested is None:
            self.stop_requested = "deactivated (shutdown)"
            self.on_stop_request()
        return TransitionCallbackReturn.SUCCESS

    def activation_refusal(self) -> str | None:
        """Why the node cannot start a run now (None: it can)."""
        return None

    def on_stop_request(self) -> None:
        """A deactivate during the run (``stop_requested`` is set): the run loops check it; the transfer node
        also starts its safe ramp here."""

    def serve_managed(self) -> int:
        """Managed (``autostart:=false``): answer lifecycle (and parameter, and the run's) services, start a run
        at each activate, until shutdown (exit 0) or SIGINT."""
        self.get_logger().info("unconfigured: waiting for lifecycle transitions (configure, activate)")
        idle: LeanLoop | None = None
        version = -1
        try:
            while not self._shutdown_requested:
                if idle is None or version != self.entities_version:  # served: every service the node has now
                    if idle is not None:
                        idle.close()
                    idle, version = LeanLoop(self), self.entities_version
                    idle.adopt(list(self.services))
                if not idle.spin_once(0.1):
                    break
                if self._activation_pending:
                    self.start_run()
        finally:
            if idle is not None:
                idle.close()
        return 0

    def start_run(self) -> int:
        """One run of the activated node (its exit status: 0 finished or deliberately stopped, 1 failed)."""
        self._activation_pending = False
        self.running, self.runs = True, self.runs + 1
        try:
            return self.run()
        finally:
            self.running = False

    def run(self) -> int:
        raise NotImplementedError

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
        """First-call work before the deadline loop instead of at its first ticks (measured: 5-15 ms late
        first ticks without it): the codec's layouts and templates for the loop's one-point messages, and
        ``exercise`` (the node's own steppers, run on a copy: numba loads each kernel on its first call).
        Then the objects made so far are frozen out of the collector's reach."""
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

    def publish_probe(self, publisher: Any, number: int) -> None:
        publisher.publish(encode_trajectory(number, np.zeros(0, np.int64), JOINT_NAME, frame_id=PROBE_FRAME_ID))

    def on_probe(self, number: int) -> None:
        """A start probe arrived: forward it (transfer, beam) and note it (the MSD node, its origin).

        A forwarding node first proves its own output: at the first probe it publishes a priming probe
        (number 0, which the origin never sent and ignores) and waits until every matched reader has
        acknowledged it, and only then forwards probes. So no probe returns to the origin, and no sample
        is sent, before every reader of every output of the ring has acknowledged; and the wait happens
        while no sample can queue up behind it (a wait during the run let the input queue overflow)."""
        if self.probe_forward is not None:
            if not self.output_acknowledged:
                self.publish_probe(self.probe_forward, PRIMING_PROBE)
                self.output_acknowledged = self.await_acknowledged(self.probe_forward)
                return  # this probe is not forwarded: the origin sends another every PROBE_INTERVAL_S
            if not self.clock_settled():
                return  # (the same: the offset to the MSD's clock first)
            self.publish_probe(self.probe_forward, number)
        self.probes_returned.setdefault(number, time.monotonic_ns())

    def await_acknowledged(self, publisher: Any) -> bool:
        """Wait until every reader matched to ``publisher`` has acknowledged what it sent (the probes).

        A writer can match a reader (and so count it in min_subscribers) before that reader has matched
        the writer: what is sent meanwhile is lost to a volatile reader (e.g. a recorder on another host).
        A reliable reader acknowledges only once it has matched the writer, so after this every reader
        counted receives every sample that follows. Samples queue upstream while this waits."""
        timeout_s = float(self.options["startup_timeout_s"])
        if publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * NS))):
            return True
        self.failure = self.failure or (f"readers of {publisher.topic_name} did not acknowledge the start probes "
                                        "within startup_timeout_s")
        self.get_logger().error(self.failure)
        return False

    def start_handshake(self, publisher: Any) -> dict[str, float] | None:
        """Origin of the ring (MSD node): send probes on ``publisher`` until one comes back through the ring.

        Returns {probes sent, seconds from the first probe to the first one back}; None (and ``failure``
        set) if none came back within startup_timeout_s."""
        deadline = time.monotonic() + float(self.options["startup_timeout_s"])
        sent: dict[int, int] = {}
        while time.monotonic() < deadline and self.stop_requested is None and not self.end_seen:
            if self.clock is not None:
                self.clock.poll()
            number = len(sent) + 1
            sent[number] = time.monotonic_ns()
            self.publish_probe(publisher, number)
            if not self.loop.spin_until(lambda: any(n in sent for n in self.probes_returned), PROBE_INTERVAL_S):
                if not self.context.ok():
                    break
                continue
            first_back = min(self.probes_returned[n] for n in self.probes_returned if n in sent)
            self.get_logger().info(f"start probe came back through the ring after {len(sent)} sent")
            if not self.await_acknowledged(publisher):
                return None
            return {"startup_probes": float(len(sent)), "startup_handshake_s": (first_back - sent[1]) / NS}
        if self.stop_requested is not None:
            return None
        if self.end_seen:  # a forwarding node refused the run (e.g. its clock offset) and ended it
            self.failure = self.failure or "a peer ended the run before its start (its reason is on /diagnostics)"
            self.get_logger().error(self.failure)
            return None
        self.failure = self.failure or "start probe did not come back through the ring within startup_timeout_s"
        self.get_logger().error(self.failure)
        return None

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

    def wait_for_peers(self, outputs: Sequence[tuple[Any, int]], input_topics: list[str],
                       sensors: Sequence[Any] = (), sensor_observers: int = 0) -> bool:
        """Spin until every output publisher has its subscribers and every input topic has a publisher.

        ``outputs``: (publisher, its readers in the loop itself); each waits for max(min_subscribers, loop readers
        + observers) subscribers; each of ``sensors`` (publishers no loop node reads) for ``sensor_observers``.
        With an observer expected (observers >= 1, or min_subscribers >= 2: a recorder) /diagnostics waits for
        one too."""
        minimum, observers = int(self.options["min_subscribers"]), int(self.options["observers"])
        needs = [(publisher, max(minimum, loop_readers + observers)) for publisher, loop_readers in outputs]
        needs += [(sensor, sensor_observers) for sensor in sensors]
        observed = observers >= 1 or minimum >= 2

        def matched() -> bool:
            return all(p.get_subscription_count() >= need for p, need in needs) and all(
                self.count_publishers(t) >= 1 for t in input_topics) and self.loop.inputs_matched() and (
                not observed or self.diagnostics.subscription_count() >= 1)

        # Poll the graph without taking messages: an input that arrives now must wait until our own
        # outputs are matched, or what we publish in answer would be lost (volatile topics).
        deadline = time.monotonic() + float(self.options["startup_timeout_s"])
        while not matched() and time.monotonic() < deadline and self.context.ok() and self.stop_requested is None:
            self.service_loop.spin_once(0.01)  # parameter services; managed: a deactivate ends the run before it starts
        if self.stop_requested is not None:
            return False
        ok = matched()
        if not ok:
            self.failure = "peers not matched within startup_timeout_s"
            self.get_logger().error(self.failure)
        else:
            self.get_logger().info("peers matched")
            self.reader_allowances = [(publisher, max(minimum, loop_readers + observers) - loop_readers)
                                      for publisher, loop_readers in outputs]
            self.reader_allowances += [(sensor, sensor_observers) for sensor in sensors]
            self._note_extra_readers("before the run")
            self.loop.pin_writers(self.on_new_writer)  # from its first take on, each input obeys its writer only
            if observed:  # the observer's reader must have matched ours too, or a stop's reason would be lost
                self.diagnostics.publish(DiagnosticStatus.OK, "starting", {})
                if not self.diagnostics.wait_for_all_acked(float(self.options["startup_timeout_s"])):
                    ok = False
                    self.failure = "the observer did not acknowledge /diagnostics within startup_timeout_s"
                    self.get_logger().error(self.failure)
        # The other ends may still be matching: the start handshake (probes, see module doc) settles it.
        return ok

    def _note_extra_readers(self, when: str) -> None:
        """Keep (``extra_readers``, for the final status) the undeclared readers of the outputs: before the run,
        and again at its end (one may have joined, and the graph names late-announced nodes by then); logged the
        first time they are found."""
        if not self.reader_allowances:
            return
        found = self._extra_readers(self.reader_allowances)
        if not found:
            return
        first, self.extra_readers = not self.extra_readers, found
        if first:
            self.get_logger().warning(
                f"more readers than the loop and its observers on {self.extra_readers} ({when}): a full-rate observer "
                "of a loop topic takes CPU and DDS delivery from the test; read the recorder's monitor/<topic> "
                "instead (docs/observing.md), or count it in -p observers:=N")

    def _extra_readers(self, allowances: Sequence[tuple[Any, int]]) -> str:
        """The outputs read by more processes besides the loop nodes than the observers they wait for, with those
        readers' nodes: "" when there are none. (Which loop nodes read an output can depend on a peer's own
        parameters, e.g. the transfer node's force check, so loop nodes are told apart by name.)"""
        extra = []
        for publisher, allowance in allowances:
            # a reader whose node has not announced itself yet is neither: it is not counted
            others = sorted(f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                            for info in self.get_subscriptions_info_by_topic(publisher.topic_name)
                            if info.node_name not in LOOP_NODE_NAMES and not info.node_name.startswith("_NODE_NAME_"))
            if len(others) > allowance:
                extra.append(f"{publisher.topic_name} ({len(others)} observers for {allowance}: {', '.join(others)})")
        return "; ".join(extra)

    def on_new_writer(self, topic: str, who: str) -> None:
        """Another writer matched a loop input during the run (LeanLoop.pin_writers): the input's messages are
        refused from now on and the run fails, naming it (the transfer node stops the test safely)."""
        self.failure = self.failure or f"intruder: another writer on {topic} during the run: {who}"
        self.get_logger().error(f"{self.failure}; its messages are refused")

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


#: the loop's own nodes (their readers are the loop's, whatever their parameters)
LOOP_NODE_NAMES = frozenset({"msd_node", "transfer_node", "beam_node"})


def percentiles(values: Sequence[float] | np.ndarray, scale: float = 1.0) -> dict[str, float]:
    """p50/p99/max of a sample (empty -> NaNs), multiplied by scale."""
    data = np.asarray(values, dtype=np.float64) * scale
    if data.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(data, 50)), "p99": float(np.percentile(data, 99)), "max": float(data.max())}


class TickTimer:
    """Deadline-driven ticks t0 + k h on the node's wall clock (``LoopNode.wall_ns``): no drift accumulates.

    ``wait(k)`` serves the node's subscriptions until the deadline of tick k, then returns the lateness
    (ns). Statistics: lateness of every tick, |period - h| between consecutive ticks, overruns (ticks
    that started more than one period late).
    """

    def __init__(self, node: LoopNode, epoch_ns: int) -> None:
        self.node = node
        self.epoch_ns = epoch_ns
        self.period_ns = node.sample_period_ns
        #: the last part of each wait is a busy poll of the subscriptions (parameter realtime.busy_poll_s)
        self.busy_tail_ns = round(float(node.options["realtime.busy_poll_s"]) * NS)
        #: the node's clock minus the clock the epoch is on (the transfer node: its offset to the MSD's clock),
        #: added to every deadline
        self.offset_ns = 0
        self.lateness_ns: list[int] = []
        self.periods_ns: list[int] = []
        self.overruns = 0
        self._previous: int | None = None
        self._jump_tick: int | None = None  # fault injection: at this tick the node's clock steps by _jump_ns
        self._jump_ns = 0

    def step_clock(self, at_tick: int, jump_ns: int) -> None:
        """Fault injection: at tick ``at_tick`` the node's wall clock steps ``jump_ns`` ahead (an NTP step of this
        host's clock: every deadline from then on looks that much nearer, every stamp and time measured is that
        much later)."""
        self._jump_tick, self._jump_ns = at_tick, jump_ns

    def _now(self, k: int) -> int:
        if self._jump_tick is not None and k >= self._jump_tick:
            self.node.clock_error_ns += self._jump_ns
            self._jump_tick = None
        return self.node.wall_ns()

    def deadline(self, k: int) -> int:
        return self.epoch_ns + k * self.period_ns + self.offset_ns

    def wait(self, k: int) -> int | None:
        """Block until tick k's deadline (serving messages); None if shut down meanwhile."""
        deadline = self.deadline(k)
        if deadline - self._now(k) <= 0 and not self.node.loop.spin_once(0.0):
            return None  # late: still take what has arrived (a late node must not ignore its input)
        while True:
            remaining = deadline - self._now(k)
            if remaining <= 0:
                break
            timeout = (remaining - self.busy_tail_ns) / NS if remaining > self.busy_tail_ns else 0.0
            if not self.node.loop.spin_once(timeout):
                return None
        now = self._now(k)
        lateness = now - deadline
        self.lateness_ns.append(lateness)
        if lateness > self.period_ns:
            self.overruns += 1
        if self._previous is not None:
            self.periods_ns.append(now - self._previous)
        self._previous = now
        return lateness

    def summary(self) -> dict[str, float]:
        lateness = np.asarray(self.lateness_ns, dtype=np.float64)
        values: dict[str, float] = {
            "ticks": float(lateness.size),
            "on_time_fraction": float(np.mean(lateness <= self.period_ns)) if lateness.size else float("nan"),
            "overruns": float(self.overruns),
        }
        jitter = np.abs(np.asarray(self.periods_ns, dtype=np.float64) - self.period_ns)
        for key, stats in (("period_jitter_ms", percentiles(jitter, 1e-6)),
                           ("lateness_ms", percentiles(lateness, 1e-6))):
            for name, value in stats.items():
                values[f"{key}.{name}"] = value
        return values
