"""transfer_node: the transfer system (actuator) with an injected delay, rtds_core.steppers.DelayLine.

Subscribes ``interface_command``, publishes ``actuator_command``: the command at t - tau for each sample
t = k h (k >= 1). Any tau >= one sample period, also non-integer multiples of h: the delay line
interpolates between the two bracketing samples with a quintic Hermite polynomial through displacement,
velocity and acceleration at both ends (exact for polynomials of degree <= 5).

* stepped: as soon as the commands up to k - floor(tau/h) are in, samples up to k are released, in one
  batch (the lookahead the delay allows).
* realtime: each sample k is released at its deadline t0 + k h on the MSD's clock (t0 = the stamp of the MSD's
  sample 0): on this node's clock, that plus its measured offset to the MSD's (rtds_common.clock_sync, refreshed
  during the run; ``realtime.clock_correction: false``: its own clock as it is); a command that has not arrived
  by then is late: the previous position is held, at rest (zero velocity and acceleration), and counted.
  At the end marker, samples up to the MSD's last one that are still due are released before stopping.
Optional (parameters ``compensation.*``, ``actuator.*``, ``delay.*``, ``loss.*``): injected loss, a forward
prediction before the delay line (the lab's compensator), a changing delay, the actuator's dynamics and limits
after it; the published actuator command is then the actuator's motion. The chain is
``rtds_core.transfer_system.TransferSystem``, the one ``run_closed_loop`` runs.
Measured and reported: the injected delay, the middleware delay of the incoming commands (arrival time on the
MSD's clock minus stamp), late samples, and rejected commands: malformed, non-finite, for another joint, repeated or
older than the newest (``out_of_order``) or ahead of the next one expected (``missing``: the expected one had not come).

Safety (``safety.*``, rtds_core.safety; on by default): every MSD command, every command about to go to the
actuator and every measured force is checked against the limits, the
displacement envelope against the instability guard, and in real time each peer against the watchdog and the
late samples against their budget. The first crossing latches an emergency stop: the transfer node stops
forwarding commands, ramps the actuator from where it is to ``safety.safe_position`` (rtds_core.safety.SafeRamp,
sent with header.frame_id ``rtds/safe_stop``: the beam answers it with the same frame id and the MSD stops at
the first such force, never integrating it), publishes the reason on ``safety_status`` (latched) and
/diagnostics (ERROR), and stays stopped. ``safety_reset`` (std_srvs/Trigger) clears the latch, refused while
the condition holds (a command or force still beyond its limit, the ramp still running, a peer still silent);
the stopped run does not resume: a reset arms the node for the next run.
The measured force: stepped, the force F_k the MSD integrated for its command k, which the command carries
(``effort``; a stepped command without it is rejected), checked before that command moves anything: the MSD
computes command k from the beam's F_k and nothing moves in between, so this is the check of every force the
beam measured, in the same order, without a second reader of ``interface_force`` on the loop's critical path
(docs/safety.md). With ``safety.independent_force_check`` (stepped; rtds_experiment sets it with a lab driver) it
also reads ``interface_force`` and checks the beam's own force, independently of the MSD, when the next command
wakes it. Real time: it reads ``interface_force`` as it comes (its watchdog watches the beam).
"""

from __future__ import annotations

import copy
import gc
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from rtds_common.compiled_hop import TransferHop
from rtds_common.experiment_parameters import (
    SAFETY_SPECS,
    TRANSFER_DYNAMICS_SPECS,
    TRANSFER_MODEL_SPECS,
    CommandValues,
    safety_settings,
    sample_reordering,
    transfer_dynamics,
    transfer_models,
)
from rtds_common.loop_node import (
    COMPILED_HOP_SPEC,
    DISARM_FRAME_ID,
    NS,
    SAFE_STOP_FRAME_ID,
    LoopNode,
)
from rtds_common.qos import LATCHED_QOS
from rtds_common.runtime import key_values, run_node
from rtds_common.tick_timer import TickTimer, percentiles
from rtds_common.topics import (
    ACTUATOR_COMMAND,
    INTERFACE_COMMAND,
    INTERFACE_FORCE,
    JOINT_NAME,
    SAFETY_RESET,
    SAFETY_STATUS,
)
from rtds_core.guarded_transfer import GuardedTransfer
from rtds_core.safety import FAULT, LATE, WATCHDOG, SafetyMonitor, Trip
from rtds_core.steppers import Command, DelayLine
from rtds_core.transfer_models import Resequencer
from rtds_core.transfer_system import TransferSystem

ABORTED = "msd_node aborted the run (its reason is on /diagnostics)"
MSD_SILENT = "msd_node (interface_command)"


#: transfer_node's own parameters (besides LoopNode's and the experiment's)
SPECS = TRANSFER_DYNAMICS_SPECS + TRANSFER_MODEL_SPECS + SAFETY_SPECS + (COMPILED_HOP_SPEC,)


class TransferNode(LoopNode):
    def __init__(self) -> None:
        super().__init__("transfer_node", SPECS)
        #: the emergency stop that is latched (kept across the runs of a managed node until a reset is accepted)
        self.latched: Trip | None = None

    def build(self) -> None:
        self.setup.loop()  # validates the delay (>= one sample) with the parameter's name
        self.dynamics = transfer_dynamics(self.options)
        delay_profile, loss = transfer_models(self.options, self.setup.delay, self.setup.sample_period)
        longest = self.setup.delay if delay_profile is None else delay_profile.max_delay_s
        # extra history: a real-time stall of up to 1 s must not overwrite samples still to be released (and
        # room for the longest delay of a profile)
        self.delay_line = DelayLine(self.setup.delay, self.setup.sample_period,
                                    extra_history_samples=round((1.0 + max(longest - self.setup.delay, 0.0))
                                                                / self.setup.sample_period))
        #: the chain run_closed_loop runs: loss, prediction, delay line, actuator, limits (rtds_core)
        self.transfer = TransferSystem(self.delay_line, self.dynamics.predictor(self.setup.delay,
                                                                              self.setup.sample_period),
                                       self.dynamics.actuator(self.setup.sample_period), self.dynamics.limits(),
                                       delay_profile, loss)
        self.unobserved = 0  # adaptive predictor: samples whose actuator displacement was not there in time
        #: test option: commands delivered out of order (loss.reorder_probability); and the resequencer that puts
        #: commands arriving ahead back in order (loss.resequence_depth > 0; 0: each is rejected)
        self.reordering = sample_reordering(self.options)
        depth = int(self.options["loss.resequence_depth"])
        self.resequencer: Resequencer[CommandValues] | None = None
        if depth > 0:
            self.resequencer = Resequencer(depth)
        self.clock_jump_ns = round(float(self.options["fault.clock_jump_s"]) * NS)  # test option (real time)
        self.clock_jump_at_tick = round(float(self.options["fault.clock_jump_at_s"]) / self.setup.sample_period)
        self.delay_ns = round(self.setup.delay * 1e9)
        self.publisher = self.raw_publisher(ACTUATOR_COMMAND)
        self.probe_forward = self.publisher
        self.loop.subscribe_raw(JointTrajectory, INTERFACE_COMMAND, self._on_command)
        self.epoch_ns: int | None = None
        self.missing = 0
        self.out_of_order = 0
        self.late = 0
        self.arrival_delays_ns: list[int] = []
        # --- safety (module doc)
        self.safety = safety_settings(self.options, self.setup)
        self.monitor = SafetyMonitor(self.safety.limits) if self.safety.limits is not None else None
        #: the chain under the monitor (rtds_core.guarded_transfer, the one run_closed_loop runs): the newest
        #: command pushed, the samples released, the last motion sent, the safe ramp after a stop
        self.guarded = GuardedTransfer(self.transfer, self.monitor, self.safety.safe_position,
                                       self.safety.ramp_duration)
        self.last_command_ns: int | None = None  # monotonic arrival of the newest accepted MSD command
        self.silent_at_stop: str | None = None  # the peer whose silence the watchdog stopped the run for
        self.last_force_ns: int | None = None  # ... of the newest measured force
        self.forces_checked = 0  # measured forces checked: carried in the commands or read on interface_force
        self.load_cell_forces_checked = 0  # ... of them read on interface_force
        #: stepped with the monitor: each command carries the force its MSD integrated (effort), checked (module doc)
        self.forces_in_commands = self.monitor is not None and self.stepped
        #: the transfer node's own reading of interface_force: always in real time, stepped on request
        self.reads_load_cell = self.monitor is not None and (
            not self.stepped or bool(self.options["safety.independent_force_check"]))
        self.command_fields = ("positions", "velocities", "accelerations") + (
            ("effort",) if self.forces_in_commands else ())
        self.command_point_fields = ("position", "velocity", "acceleration") + (  # OnePoint's names of those
            ("effort",) if self.forces_in_commands else ())
        #: stepped, bare delay line: the compiled steady-state hop (set when the run starts; dropped at a safe stop)
        self.hop: TransferHop | None = None
        self.compiled_force_checks = 0  # forces it checked
        self.status_publisher = self.create_publisher(DiagnosticStatus, SAFETY_STATUS, LATCHED_QOS)
        if self.reads_load_cell:
            # real time: the forces as they come (the watchdog needs them). Stepped: they are checked when the node
            # wakes for the next command, before it moves the actuator again (nothing moves in between), so they
            # need not wake it: one wake-up per sample instead of two
            self.loop.subscribe_raw(JointTrajectory, INTERFACE_FORCE, self._on_force, wake=not self.stepped)
        if self.monitor is not None:
            self.loop.serve(Trigger, SAFETY_RESET, self._on_reset)
        self.stop_frame = SAFE_STOP_FRAME_ID  # the frame of the ramp once one runs (DISARM_FRAME_ID after a deactivate)
        if self.latched is not None:
            self._publish_safety_status(DiagnosticStatus.ERROR, f"stopped (latched): {self.latched.reason}")
        else:
            self._publish_safety_status(DiagnosticStatus.OK, "armed" if self.monitor is not None else "safety disabled")

    def _compiled_hop(self) -> TransferHop | None:
        """Stepped with the bare delay line (no prediction, actuator model, limits, delay profile, loss or
        reordering): the compiled steady-state hop (rtds_common.compiled_hop); else None."""
        if not (self.stepped and self.options["stepped.compiled_hop"] and self.transfer.plain
                and self.reordering is None and self.resequencer is None and self.guarded.ramp is None):
            return None
        return TransferHop(self.delay_line, self.transfer.lookahead, self.monitor, self.guarded.pushed,
                           self.guarded.released, self.sample_period_ns, self.delay_ns, JOINT_NAME)

    def _settle_hop(self) -> None:
        """The compiled hop's state back into the node, before anything else reads or changes it (nothing when the
        hop took nothing since it was loaded: the node's own state is then the newer one)."""
        if self.hop is None or self.hop.steps_since_load == 0:
            return
        self.guarded.pushed, self.guarded.released, last = self.hop.store()
        if last is not None:
            self.guarded.last_output = Command(self.guarded.released * self.delay_line.sample_period_s, *last)

    def _on_command(self, data: bytes) -> None:
        if self.publish_compiled(self.hop, data):  # the steady state: what _take_command does, the same bytes
            if self.monitor is not None:
                self.last_command_ns = self.last_force_ns = time.monotonic_ns()
                self.forces_checked += 1
                self.compiled_force_checks += 1
            return
        self._through_python(self._take_command, data)  # anything else (or no hop)

    def _through_python(self, take: Callable[[bytes], None], data: bytes) -> None:
        """``take`` (a Python path) of ``data`` on the state the compiled hop has advanced; the hop takes the
        state again after (unless a safe stop dropped it)."""
        self._settle_hop()
        take(data)
        if self.hop is not None:
            self.hop.load(self.guarded.pushed, self.guarded.released)

    def _take_command(self, data: bytes) -> None:
        """An MSD command message: its commands in, then (stepped) everything they let the chain release, in one
        message (run_closed_loop's rounds: guarded_transfer.py)."""
        h = self.sample_period_ns
        point = self.take_one_point(data, self.command_point_fields)
        if point is not None:  # one command as plain numbers (the same as the batch path below, faster)
            assert point.position is not None and point.velocity is not None and point.acceleration is not None
            if self.epoch_ns is None:
                self.epoch_ns = 0 if self.stepped else point.stamp_ns
            time_ns = point.stamp_ns + point.offset_ns
            if not self.stepped:
                self.arrival_delays_ns.append(self.loop_time_ns() - time_ns)
            force = point.effort if self.forces_in_commands else None  # (real time: the load cell's, as it comes)
            if self._push(round((time_ns - self.epoch_ns) / h), point.position, point.velocity, point.acceleration,
                          force) and self.stepped:
                self._release_up_to(self.guarded.pushed + self.transfer.lookahead)
            return
        batch = self.take_batch(data, INTERFACE_COMMAND, self.command_fields)
        if batch is None:
            if self.end_seen:
                self._flush_reordering()
            return
        assert batch.positions is not None and batch.velocities is not None and batch.accelerations is not None
        if self.epoch_ns is None:
            self.epoch_ns = 0 if self.stepped else int(batch.stamp_ns)
        if not self.stepped:
            self.arrival_delays_ns.append(self.loop_time_ns() - int(batch.stamp_ns + batch.offsets_ns[-1]))
        times = batch.sample_times_ns() - self.epoch_ns
        forces = batch.effort.tolist() if self.forces_in_commands and batch.effort is not None else [None] * batch.size
        for i in range(batch.size):
            if not self._push(round(int(times[i]) / h), float(batch.positions[i]), float(batch.velocities[i]),
                              float(batch.accelerations[i]), forces[i]):
                return
        if self.stepped:
            self._release_up_to(self.guarded.pushed + self.transfer.lookahead)

    def _push(self, index: int, position: float, velocity: float, acceleration: float,
              force: float | None = None) -> bool:
        """Command ``index`` as it arrived (stepped with the monitor: with the force F_index it carries): through the
        injected reordering and the resequencer (when set) into ``_push_in_order`` (False: stop handling this
        message)."""
        if self.reordering is None and self.resequencer is None:
            return self._push_in_order(index, position, velocity, acceleration, force)
        if self.reordering is None:
            return self._resequence(index, (position, velocity, acceleration, force))
        arrivals = self.reordering.deliver(index, (position, velocity, acceleration, force))
        return all(self._resequence(i, values) for i, values in arrivals)

    def _resequence(self, index: int, values: CommandValues) -> bool:
        if self.resequencer is None or self.guarded.ramp is not None:
            return self._push_in_order(index, *values)
        ready = self.resequencer.accept(index, values)
        if ready is None:  # repeated, older or too far ahead: rejected and counted there
            return self._push_in_order(index, *values)
        return all(self._push_in_order(i, *v) for i, v in ready)

    def _flush_reordering(self) -> None:
        """The end marker came: a command the injected reordering still holds back is delivered now."""
        if self.reordering is not None:
            for index, values in self.reordering.flush():
                self._resequence(index, values)
            if self.stepped:
                self._release_up_to(self.guarded.pushed + self.transfer.lookahead)

    def _push_in_order(self, index: int, position: float, velocity: float, acceleration: float,
                       force: float | None = None) -> bool:
        """Command ``index`` into the delay line (False: stop handling this message). Rejected and counted: a
        repeated or older one (out_of_order), one ahead of the next expected (missing); checked against the
        limits first (the force it carries, then the command); after an emergency stop only checked (for the
        reset's condition), never forwarded."""
        if self.guarded.ramp is None and index != self.guarded.pushed + 1:
            if index <= self.guarded.pushed:
                self.out_of_order += 1
                self.reject(f"command for sample {index}, the newest was {self.guarded.pushed}", "repeated or older")
            else:
                self.missing += 1
                self.reject(f"command for sample {index}, expected {self.guarded.pushed + 1}", "ahead of the sequence")
            return True
        if force is not None:
            self.forces_checked += 1
            self.last_force_ns = time.monotonic_ns()
        trip = self.guarded.admit(index, position, velocity, acceleration, force)
        if trip is not None:
            self._emergency_stop(trip)
        if self.guarded.pushed != index:  # stopped: checked only (the reset's condition), or it tripped now
            return False
        if self.monitor is not None:
            self.last_command_ns = time.monotonic_ns()
        if not self.transfer.observe(index):  # real time: the actuator has not executed that sample yet
            self.unobserved += 1
        return True

    # --- safety -------------------------------------------------------------------------------
    def _on_force(self, data: bytes) -> None:
        """The measured force on interface_force (the beam's answer, also read by the MSD), checked against the force
        limit (real time; stepped with safety.independent_force_check)."""
        assert self.monitor is not None
        if self.hop is not None and self.hop.check_force(data):  # within the limit, compiled: what _take_force does
            self.received += 1
            self.forces_checked += 1
            self.load_cell_forces_checked += 1
            self.compiled_force_checks += 1
            self.last_force_ns = time.monotonic_ns()
            return
        self._through_python(self._take_force, data)  # anything else (a force beyond the limit: it trips)

    def _take_force(self, data: bytes) -> None:
        point = self.take_one_point(data, ("effort",))
        if point is not None:
            assert point.effort is not None
            efforts: list[float] = [point.effort]
            first = round((point.stamp_ns + point.offset_ns - (self.epoch_ns or 0)) / self.sample_period_ns)
        else:
            batch = self.take_batch(data, INTERFACE_FORCE, ("effort",), ring_input=False)
            if batch is None:
                return
            assert batch.effort is not None
            efforts = batch.effort.tolist()
            first = round((int(batch.stamp_ns) + int(batch.offsets_ns[0]) - (self.epoch_ns or 0))
                          / self.sample_period_ns)
        self.load_cell_forces_checked += len(efforts)
        self._check_forces(first, efforts)

    def _check_forces(self, first: int, forces: list[float]) -> None:
        """The measured forces F_first, ... read on interface_force against the force limit (every one, also after
        a stop: the reset's condition; rtds_core.guarded_transfer)."""
        self.last_force_ns = time.monotonic_ns()
        self.forces_checked += len(forces)
        trip = self.guarded.check_forces(first, forces)
        if trip is not None:
            self._emergency_stop(trip)

    def _publish_safety_status(self, level: bytes, message: str, values: dict[str, Any] | None = None) -> None:
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), message=message,
                                  hardware_id="transfer_node", values=key_values(values or {}))
        self.status_publisher.publish(status)

    def _emergency_stop(self, trip: Trip) -> None:
        """Latched: stop forwarding, ramp the actuator to the safe position, say why (module doc)."""
        self.failure = self.failure or trip.reason
        self.latched = trip
        self.get_logger().error(trip.reason)
        values = {"kind": trip.kind, "sample": trip.sample, "value": trip.value, "limit": trip.limit,
                  "safe_position": self.safety.safe_position}
        self._publish_safety_status(DiagnosticStatus.ERROR, trip.reason, values)
        self.diagnostics.publish(DiagnosticStatus.ERROR, trip.reason, values)
        self._start_ramp(SAFE_STOP_FRAME_ID)

    def on_stop_request(self) -> None:
        """A lifecycle deactivate during the run: the same ramp to the safe position (frame rtds/disarm), not
        latched (a deliberate stop, no reset needed)."""
        self._settle_hop()
        if self.guarded.ramp is not None:
            return  # already stopping (an emergency stop)
        values = {"safe_position": self.safety.safe_position, "sample": self.guarded.released}
        self._publish_safety_status(DiagnosticStatus.WARN, "deactivated: the actuator ramps to safety.safe_position",
                                    values)
        self._start_ramp(DISARM_FRAME_ID)

    def activation_refusal(self) -> str | None:
        if self.latched is not None:
            return f"the emergency stop is latched ({self.latched.reason}): call safety_reset first"
        return None

    def _start_ramp(self, frame_id: str) -> None:
        """Stop forwarding; the actuator from where it is to rest at safety.safe_position (SafeRamp)."""
        self._settle_hop()
        self.hop = None
        self.stop_frame = frame_id
        self.guarded.start_ramp()
        if self.stepped and self.epoch_ns is not None:  # the whole ramp at once, as the stepped loop runs
            first, points = self.guarded.ramp_commands()
            self._publish(first, np.array([p.displacement_m for p in points]),
                          np.array([p.velocity_m_per_s for p in points]),
                          np.array([p.acceleration_m_per_s2 for p in points]), frame_id)

    def _on_reset(self, _request: Any, response: Any) -> Any:
        assert self.monitor is not None
        self._settle_hop()
        condition = None
        if self.guarded.ramp_running():
            condition = "the safe ramp is still running"
        trip = self.monitor.trip or self.latched
        silent = self._silent_peer() if condition is None and trip is not None and trip.kind == WATCHDOG \
            and self.running else None  # after the run every peer is silent
        if silent is not None:
            condition = f"{silent} is still silent"
        accepted, message = self.monitor.reset(condition)
        if accepted and trip is not None and self.monitor.trip is None:  # a trip of an earlier run: rebuilt since
            message = f"reset accepted (was: {trip.reason})"
        if accepted:
            self.latched = None
        if accepted and trip is not None:
            self._publish_safety_status(DiagnosticStatus.WARN, "reset: armed for the next run; this run stays "
                                        f"stopped (it was stopped by: {trip.reason})")
        self.get_logger().info(message)
        response.success, response.message = accepted, message
        return response

    def _silent_peer(self) -> str | None:
        """Real time: the peer whose messages stopped for longer than the watchdog, or None."""
        now = time.monotonic_ns()
        if self.last_command_ns is not None and now - self.last_command_ns > self.watchdog_ns and not self.end_seen:
            return MSD_SILENT
        if self.last_force_ns is not None and now - self.last_force_ns > self.watchdog_ns and not self.end_seen:
            return "beam_node (interface_force)"
        return None

    def _release_up_to(self, last: int) -> None:
        """Stepped: every sample up to ``last`` the chain can release, checked (rtds_core.guarded_transfer), sent
        in one message (plain numbers for one: the same bytes); an emergency stop at the first that crosses a
        limit, after the ones before it went out."""
        commands, trip = self.guarded.release_up_to(last)
        if len(commands) == 1:
            self._publish_one_sample(self.guarded.released, commands[0])
        elif commands:
            first = self.guarded.released - len(commands) + 1
            self._publish(first, np.array([c.displacement_m for c in commands]),
                          np.array([c.velocity_m_per_s for c in commands]),
                          np.array([c.acceleration_m_per_s2 for c in commands]))
        if trip is not None:
            self._emergency_stop(trip)

    def _publish(self, first: int, xs: np.ndarray, vs: np.ndarray, accs: np.ndarray, frame_id: str = "") -> None:
        h = self.sample_period_ns
        assert self.epoch_ns is not None
        source = self.epoch_ns + first * h - self.delay_ns
        offsets = np.arange(xs.size, dtype=np.int64) * h + self.delay_ns
        self.publish_batch(self.publisher, source, offsets, positions=xs, velocities=vs, accelerations=accs,
                           frame_id=frame_id)

    def _publish_one_sample(self, k: int, command: Command) -> None:
        """``_publish`` of the one sample k (plain numbers: the same bytes)."""
        assert self.epoch_ns is not None
        self.publish_one(self.publisher, self.epoch_ns + k * self.sample_period_ns - self.delay_ns, self.delay_ns,
                         command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2)

    def run(self) -> int:
        if not self.wait_for_peers([(self.publisher, 1)], [INTERFACE_COMMAND]):  # read by beam_node
            self.report({})
            return 0 if self.failure is None else 1  # a deactivate before the start: not a failure
        started = time.perf_counter()
        values: dict[str, Any] = {}
        timing: tuple[TickTimer, str] | None = None
        if self.stepped:
            self.hop = self._compiled_hop()
            self.serve_until_end()
            self._settle_hop()
            self.hop = None
            if self.guarded.ramp is None and self.upstream_aborted:
                self._stop_or_fail(FAULT, self.guarded.released, ABORTED)
            if self.guarded.ramp is None and self.failure is not None and self.monitor is not None:
                self._stop_or_fail(FAULT, self.guarded.released, self.failure)  # e.g. no input: the actuator to safety
        else:
            timing = self._run_realtime()
        # the end marker first: the beam's watchdog allows one watchdog period after the last sample, and the
        # tick statistics of a long run take longer than that (17 ms for 60 000 ticks). After a safe stop the
        # beam's stream is complete once the ramp is out: it ends now, not after the MSD.
        self.publish_end(self.publisher)
        if self.guarded.ramp is not None:
            self._serve_while_stopped()
        if self.monitor is not None:
            self.monitor.stream_ended()
        if timing is not None:
            values = {**timing[0].summary(), "scheduling": timing[1]}
        values.update({
            "mode": self.options["mode"], "released": self.guarded.released, "injected_delay_s": self.setup.delay,
            "rejected": self.rejected, "missing": self.missing, "out_of_order": self.out_of_order,
            "late": self.late, "wall_time_s": time.perf_counter() - started, "compiled_hops": self.compiled_hops,
            "compiled_force_checks": self.compiled_force_checks,
            "reordered": self.reordering.swapped if self.reordering is not None else 0,
            "resequenced": self.resequencer.resequenced if self.resequencer is not None else 0,
            "clock_jump_s": self.clock_jump_ns / NS,
            "compensation_order": self.dynamics.prediction_order,
            "actuator_time_constant_s": self.dynamics.actuator_time_constant_s,
            "actuator_servo_natural_frequency_rad_per_s": self.dynamics.servo_natural_frequency_rad_per_s,
        })
        transfer = self.transfer
        if transfer.predictor is not None:
            values["compensation_horizon_s"] = transfer.predictor.horizon_s  # the final one when it adapts
            values["compensation_adaptation_gain"] = transfer.predictor.adaptation_gain
            values["compensation_unobserved"] = self.unobserved
            values["compensation_point_spacing_s"] = transfer.predictor.spacing_s
        if self.monitor is not None:
            limits = self.monitor.limits
            values.update({"safety.displacement_limit": limits.displacement, "safety.velocity_limit": limits.velocity,
                           "safety.force_limit": limits.force, "safety.envelope_floor": limits.envelope_floor,
                           "safety.trips": self.monitor.trips, "safety.forces_checked": self.forces_checked,
                           "safety.load_cell_forces_checked": self.load_cell_forces_checked,
                           "safety.stopped": self.guarded.ramp is not None})
            if self.monitor.trip is not None or self.guarded.ramp is not None:
                values["safety.trip_sample"] = self.monitor.trip.sample if self.monitor.trip is not None else -1
        if transfer.limits is not None:
            values["stroke_limit_hits"] = transfer.limits.stroke_hits
            values["velocity_limit_hits"] = transfer.limits.velocity_hits
            values["acceleration_limit_hits"] = transfer.limits.acceleration_hits
        if transfer.loss is not None:
            values["dropped"] = transfer.loss.dropped
            values["missing_sample_policy"] = transfer.loss.missing_sample
        if transfer.delay_profile is not None:
            values["delay_model"] = transfer.delay_profile.model
            values["delay_min_s"] = transfer.delay_profile.min_delay_s
            values["delay_max_s"] = transfer.delay_profile.max_delay_s
        for name, value in percentiles(self.arrival_delays_ns, 1e-9).items():
            values[f"middleware_delay_s.{name}"] = value
        self.report(values)
        return 0 if self.failure is None else 1

    def _exercise_delay_line(self) -> None:
        line = copy.deepcopy(self.delay_line)
        line.reset()
        for k in range(line.whole_samples + 3):
            line.push(Command(k * self.setup.sample_period, 0.0, 0.0, 0.0))
        line.delayed_at(line.whole_samples + 2)
        predictor, actuator = copy.deepcopy(self.transfer.predictor), copy.deepcopy(self.transfer.actuator)
        if predictor is not None:
            predictor.predict(Command(0.0, 0.0, 0.0, 0.0))
        if actuator is not None:
            actuator.step(Command(0.0, 0.0, 0.0, 0.0))

    def _run_realtime(self) -> tuple[TickTimer, str] | None:
        """The deadline loop; its timer (for the statistics) and the scheduling it ran with, None when the run
        never started."""
        self.warm_up(self._exercise_delay_line)
        scheduling = self.enter_realtime_scheduling()
        clock = self.clock
        assert clock is not None
        while self.epoch_ns is None:
            clock.poll()
            if not self.loop.spin_once(0.02) or (self.end_seen and self.epoch_ns is None) or self.stop_requested \
                    or self.failure is not None:
                return None  # shut down, the run ended before its first command, or it was refused (clock)
        timer = TickTimer(self, self.epoch_ns)
        correcting = self.clock_correction
        if correcting:  # sample k at the MSD's stamp + delay on the MSD's clock: on ours, that + our offset to it
            timer.offset_ns = clock.offset_to_reference_ns
        if self.clock_jump_ns:
            timer.step_clock(self.clock_jump_at_tick, self.clock_jump_ns)
        held = Command(0.0, 0.0, 0.0, 0.0)
        k = 1
        gc.disable()  # no collector pauses inside the deadline loop
        idle_ticks = round(float(self.options["idle_timeout_s"]) / self.setup.sample_period)
        last_received, last_input_tick = self.received, 0
        late_budget, window = self.safety.max_late_samples, self.safety.late_window_samples
        late_marks: list[int] = []  # ticks of the late samples within the last window (when budgeted)
        # After the end marker, the samples up to the MSD's last one that are still due (the node ran late)
        # are released too, each at its deadline or at once if that has passed. After an emergency stop the
        # ticks carry the safe ramp until it is done.
        while (self.failure is None and self.guarded.ramp is None) or (self.guarded.ramp is not None
                                                                        and not self.guarded.ramp_done(k - 1)):
            if self.guarded.ramp is None and self.end_seen and k > self.guarded.pushed:
                if self.upstream_aborted:  # the MSD's run failed: the actuator goes to safety
                    self._stop_or_fail(FAULT, k, ABORTED)
                    continue
                break
            clock.poll()  # (after the previous sample went out: off the path from deadline to release)
            if correcting:
                timer.offset_ns = clock.offset_to_reference_ns  # refreshed during the run
            if timer.wait(k) is None:
                break
            if self.guarded.ramp is not None:
                command = self.guarded.ramp_sample(k)
                self._publish(k, np.array([command.displacement_m]), np.array([command.velocity_m_per_s]),
                              np.array([command.acceleration_m_per_s2]), self.stop_frame)
                k += 1
                continue
            if self.received != last_received:
                last_received, last_input_tick = self.received, k
            elif k - last_input_tick > idle_ticks:
                self._stop_or_fail(WATCHDOG, k, "no command within idle_timeout_s")
                continue
            silent = self._silent_peer()
            if silent is not None:
                self.silent_at_stop = silent
                self._stop_or_fail(WATCHDOG, k, f"watchdog: no message from {silent} for more than "
                                                 f"{self.watchdog_ns / NS:.6g} s")
                continue
            try:
                if self.guarded.pushed < k - self.transfer.lookahead:
                    raise LookupError("not arrived yet")
                held = self.transfer.delayed(k)
            except LookupError:  # not arrived, or (after a long stall) already overwritten: hold, count
                self.late += 1
                # held still: the last position at rest (a held position with the last velocity and acceleration
                # told the beam a motion that is not happening, and the safe ramp started from it overshot)
                held = Command(held.time_s, held.displacement_m, 0.0, 0.0)
                if late_budget:
                    late_marks.append(k)
                    while late_marks[0] <= k - window:
                        del late_marks[0]
                    # a peer that is alive but late (a peer gone silent is the watchdog's to name)
                    alive = self.last_command_ns is not None and \
                        time.monotonic_ns() - self.last_command_ns < self.watchdog_ns // 2
                    if len(late_marks) > late_budget and alive:
                        self._stop_or_fail(LATE, k, f"{len(late_marks)} late samples within {window} samples "
                                                    f"(more than safety.max_late_fraction allows)")
                        continue
            released = self.guarded.actuate(k, held)
            if isinstance(released, Trip):
                self._emergency_stop(released)
                continue
            self._publish_one_sample(k, released)
            k += 1
        gc.enable()
        return timer, scheduling

    def on_new_writer(self, topic: str, who: str) -> None:
        """Another writer on an input during the run: the emergency stop (the actuator to safety), naming it."""
        detail = f"intruder: another writer on {topic} during the run: {who}"
        self.get_logger().error(f"{detail}; its messages are refused")
        self._stop_or_fail(FAULT, self.guarded.released + 1, detail)

    def _stop_or_fail(self, kind: str, k: int, detail: str) -> None:
        """An emergency stop (safety on) or a plain failure (safety off: nothing is ramped)."""
        trip = self.guarded.stop(kind, k, detail)
        if trip is not None:
            self._emergency_stop(trip)
        else:
            self.failure = self.failure or detail

    def _serve_while_stopped(self) -> None:
        """After an emergency stop: hold still (nothing is sent), answer resets, until the MSD's end marker (it
        stops at the safe-stop force), shutdown, or nothing more can come from the MSD: its writer is gone, the
        watchdog stopped the run because the MSD fell silent, or no command for idle_timeout_s."""
        if self.silent_at_stop == MSD_SILENT:
            return
        idle = float(self.options["idle_timeout_s"])
        last, before = time.monotonic(), self.last_command_ns
        while not self.end_seen and time.monotonic() - last <= idle and self.count_publishers(INTERFACE_COMMAND):
            if not self.loop.spin_once(0.1):
                break
            if self.last_command_ns != before:  # the MSD's commands only: the beam's forces say nothing of it
                last, before = time.monotonic(), self.last_command_ns


def main(argv: list[str] | None = None) -> int:
    return run_node("transfer_node", TransferNode, argv)


if __name__ == "__main__":
    sys.exit(main())
