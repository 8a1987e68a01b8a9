"""msd_node: the numerical substructure (rtds_core.steppers.MsdStepper) behind ROS topics.

Publishes ``interface_command`` (trajectory_msgs/JointTrajectory: displacement, velocity, acceleration of
the interface per sample, and in ``effort`` the interface force F_k the model integrated for that sample, 0 at
k = 0: the transfer node's stepped force check reads it there), subscribes ``interface_force`` (the load-cell
force per sample, in ``effort``).

* stepped: sample k+1 is computed when the force F_{k+1} arrives (it depends on commands up to
  k + 1 - floor(tau/h) only, so the beam answers a batch of up to floor(tau/h) samples at once); the run
  equals ``rtds_core.closed_loop.run_closed_loop`` sample for sample.
* realtime: deadlines t0 + k h on the wall clock (no drift); at each deadline F_k is used if it has
  arrived, else the newest F_j with j < k (held; a force that arrived early for a later sample waits);
  overruns and stale forces are counted, and the loop delay (now minus the source time of the force
  used) is measured.

An n-DOF model (``numerical.*``) also publishes every DOF on ``numerical_state`` (sensor_msgs/JointState,
rtds_common.sampled_joint_states): every ``d = round(1 / (state_rate_hz h))`` samples, the samples whose index k
is a multiple of d, one message stamped like sample k's command, joints ``dof_0`` .. ``dof_<n-1>`` in the order
of the model's matrices, position = displacement (m) and velocity (m/s) of each DOF after sample k, effort
empty. The MSD publishes nothing there: its one DOF is the interface, on interface_command.
"""

from __future__ import annotations

import copy
import gc
import math
import sys
import time
from typing import Any

import numpy as np
from rclpy.duration import Duration
from trajectory_msgs.msg import JointTrajectory

from rtds_common.compiled_hop import MsdHop
from rtds_common.loop_node import COMPILED_HOP_SPEC, DISARM_FRAME_ID, NS, SAFE_STOP_FRAME_ID, LoopNode
from rtds_common.runtime import ParameterSpec, run_node
from rtds_common.sampled_joint_states import SampledJointStates
from rtds_common.tick_timer import TickTimer, percentiles
from rtds_common.topics import INTERFACE_COMMAND, INTERFACE_FORCE, JOINT_NAME, NUMERICAL_STATE, dof_joint_names
from rtds_core.linear_stepper import LinearModelStepper
from rtds_core.steppers import MsdStepper
from rtds_core.validation import run_sample_count

SPECS = (
    ParameterSpec("duration_s", 10.0, "length of the run (s, or equation time units)", 0.0, 1e7),
    ParameterSpec("realtime.force_wait_fraction", 0.6,
                  "realtime: sample k is computed this fraction of a period after t_k, to let F_k arrive", 0.0, 0.95),
    ParameterSpec("state_rate_hz", 50.0,
                  "numerical.* model: rate of every DOF's displacement and velocity on numerical_state (1/s; every "
                  "round(1/(rate h)) samples, at most every sample); 0 = off; the MSD publishes nothing", 0.0, 1e9),
    ParameterSpec("state_observers", 0, "processes that must see every numerical_state message (a recorder with a "
                  "bag): before starting, the node waits for this many readers of it", 0, 16),
    COMPILED_HOP_SPEC,
)


class MsdNode(LoopNode):
    def __init__(self) -> None:
        super().__init__("msd_node", SPECS)

    def build(self) -> None:
        components = self.setup.loop()
        self.msd = components.msd
        self.sample_count = run_sample_count(self.options["duration_s"], self.setup.sample_period,
                                             "parameter duration_s")
        self.publisher = self.raw_publisher(INTERFACE_COMMAND)
        self.loop.subscribe_raw(JointTrajectory, INTERFACE_FORCE, self._on_force)
        self.index = 0
        # realtime bookkeeping
        self.latest_force = 0.0
        self.latest_force_source_ns: int | None = None
        self.latest_force_index = -1
        self.pending_forces: dict[int, tuple[float, int]] = {}  # realtime: sample index -> (F, source ns)
        self.realtime_index_offset = 0
        self.delay_ns = round(self.setup.delay * NS)
        self.loop_delays_ns: list[int] = []
        self.stale = 0
        self.out_of_sequence = 0  # forces rejected for their sample index
        self.lookahead = components.delay_line.whole_samples  # floor(tau / h), as the transfer node's line
        self.startup: dict[str, float] = {}  # start handshake figures
        self.hop: MsdHop | None = None  # stepped: the compiled steady-state hop (set when the run starts)
        rate = float(self.options["state_rate_hz"])
        self.states = (SampledJointStates(self, NUMERICAL_STATE, dof_joint_names(self.msd.model.size), rate,
                                          self.setup.sample_period)
                       if isinstance(self.msd, LinearModelStepper) and rate > 0.0 else None)

    def _publish_state(self, index: int, stamp_ns: int) -> None:
        """numerical_state of sample ``index`` when it is due (an n-DOF model; module doc)."""
        if self.states is not None and self.states.due(index):
            assert isinstance(self.msd, LinearModelStepper)
            self.states.publish(stamp_ns, self.msd.displacements_m, self.msd.velocities_m_per_s)

    def _end_states(self) -> dict[str, Any]:
        """The end of a run: wait for numerical_state's readers (the process exits next); its counts for the report."""
        if self.states is None:
            return {}
        self.states.publisher.wait_for_all_acked(Duration(seconds=2))
        return {"states_published": self.states.published, "state_every_samples": self.states.every}

    # --- stepped ----------------------------------------------------------------------------
    def _on_force(self, data: bytes) -> None:
        if self.publish_compiled(self.hop, data):  # the steady state: what _take_force does, the same bytes
            self.index += 1
            return
        if self.hop is None:
            self._take_force(data)
            return
        self.hop.store(self._hop_stepper)  # anything else: the Python path, on the MSD state the hop has advanced
        self._take_force(data)
        self.hop.load(self._hop_stepper)

    @property
    def _hop_stepper(self) -> MsdStepper:
        """The MSD stepper the compiled hop advances (an n-DOF model has no hop: the Python path)."""
        assert isinstance(self.msd, MsdStepper)
        return self.msd

    def _take_force(self, data: bytes) -> None:
        point = self.take_one_point(data, ("effort",))
        if point is not None:  # one force as plain numbers (the same as the batch path below, faster)
            assert point.effort is not None
            first = self._force_index(point.stamp_ns, point.offset_ns)
            if not self.stepped:
                if not self._realtime_force_plausible(first - self.realtime_index_offset, 1):
                    return
                self.pending_forces[first - self.realtime_index_offset] = (
                    point.effort, point.stamp_ns + point.offset_ns - self.delay_ns)
            elif self._stepped_force_fits(first):
                command = self.msd.advance(point.effort)
                self.index += 1
                self.publish_one(self.publisher, self.index * self.sample_period_ns, 0, command.displacement_m,
                                 command.velocity_m_per_s, command.acceleration_m_per_s2, point.effort)
                self._publish_state(self.index, self.index * self.sample_period_ns)
            return
        batch = self.take_batch(data, INTERFACE_FORCE, ("effort",))
        if batch is None:
            return
        assert batch.effort is not None
        if batch.frame_id == SAFE_STOP_FRAME_ID:  # the beam following the safe ramp: the test is over
            if self.failure is None:
                self.failure = ("stopped by the transfer node's emergency stop (its reason is on safety_status and "
                                "/diagnostics)")
                self.get_logger().error(self.failure)
            return
        if batch.frame_id == DISARM_FRAME_ID:  # ... after the transfer node was deactivated: a deliberate stop
            if self.stop_requested is None:
                self.stop_requested = "deactivated: stopped by the transfer node's safe stop (it was deactivated)"
                self.get_logger().warning(self.stop_requested)
            return
        if not self.stepped:  # kept by sample index until its tick: a force from ahead is not used early
            first = self._force_index(batch.stamp_ns, int(batch.offsets_ns[0])) - self.realtime_index_offset
            if not self._realtime_force_plausible(first, batch.size):
                return
            for i in range(batch.size):
                source_ns = int(batch.stamp_ns) + int(batch.offsets_ns[i]) - self.delay_ns
                self.pending_forces[first + i] = (float(batch.effort[i]), source_ns)
            return
        if not self._stepped_force_fits(self._force_index(batch.stamp_ns, int(batch.offsets_ns[0]))):
            return
        count = min(batch.size, self.sample_count - self.index)
        xs = np.empty(count)
        vs = np.empty(count)
        accs = np.empty(count)
        start = self.index + 1
        for i in range(count):
            command = self.msd.advance(float(batch.effort[i]))
            xs[i], vs[i], accs[i] = command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2
            self._publish_state(start + i, (start + i) * self.sample_period_ns)
        self.index += count
        self._publish_commands(start, xs, vs, accs, batch.effort[:count])

    def _stepped_force_fits(self, first_index: int) -> bool:
        """Stepped: forces whose first sample is ``first_index`` are the next ones (else: failure) and the run
        is not over (forces the lookahead produced beyond its end are dropped)."""
        if self.index >= self.sample_count:
            return False
        if first_index != self.index + 1:  # repeated, older or ahead: rejected (a real gap: idle_timeout_s)
            self.out_of_sequence += 1
            self.reject(f"force for sample {first_index}, expected {self.index + 1}", "out of sequence")
            return False
        return True

    def _realtime_force_plausible(self, first: int, count: int) -> bool:
        """Real time: forces for samples already used, or further ahead than the delay allows (a force F_j
        depends on the command j - floor(tau/h), sent at tick j - floor(tau/h)), are rejected and counted."""
        if first <= self.latest_force_index or first + count - 1 > self.index + self.lookahead + 1:
            self.out_of_sequence += 1
            self.reject(f"force for samples {first}..{first + count - 1} at tick {self.index}", "out of sequence")
            return False
        return True

    def _exercise_msd(self) -> None:
        msd = copy.deepcopy(self.msd)
        msd.start(0.0)
        msd.advance(0.0)

    def _take_forces_up_to(self, k: int) -> None:
        """Real time, at tick k: the newest arrived force F_j with j <= k becomes the one used (held after)."""
        due = [j for j in self.pending_forces if j <= k]
        if not due:
            return
        newest = max(due)
        if newest > self.latest_force_index:
            self.latest_force, self.latest_force_source_ns = self.pending_forces[newest]
            self.latest_force_index = newest
        for j in due:
            del self.pending_forces[j]

    def _force_index(self, stamp_ns: int, first_offset_ns: int) -> int:
        """Sample index at which point 0 of a force batch is executed (stamp + time_from_start)."""
        return round((stamp_ns + first_offset_ns) / self.sample_period_ns)

    def _publish_commands(self, start_index: int, xs: np.ndarray, vs: np.ndarray, accs: np.ndarray,
                          forces: np.ndarray) -> None:
        """Commands start_index, ... with the interface forces F (N) the MSD integrated for them (effort)."""
        offsets = np.arange(xs.size, dtype=np.int64) * self.sample_period_ns
        self.publish_batch(self.publisher, start_index * self.sample_period_ns, offsets,
                           positions=xs, velocities=vs, accelerations=accs, effort=forces)

    def run(self) -> int:
        states = [self.states.publisher] if self.states is not None else []  # read by observers only
        if not self.wait_for_peers([(self.publisher, 1)], [INTERFACE_FORCE], states,  # read by transfer_node
                                   int(self.options["state_observers"])):
            self.report({})
            return 0 if self.failure is None else 1  # a deactivate before the start: not a failure
        handshake = self.start_handshake(self.publisher)
        if handshake is None:
            self.report({})
            return 0 if self.failure is None else 1  # a deactivate before the start: not a failure
        self.startup = handshake
        return self._run_stepped() if self.stepped else self._run_realtime()

    def _run_stepped(self) -> int:
        command = self.msd.start(0.0)
        if self.options["stepped.compiled_hop"] and isinstance(self.msd, MsdStepper):  # n-DOF: the Python path
            self.hop = MsdHop(self.msd, self.sample_period_ns, self.sample_count, JOINT_NAME)
        self._publish_commands(0, np.array([command.displacement_m]), np.array([command.velocity_m_per_s]),
                               np.array([command.acceleration_m_per_s2]), np.zeros(1))
        self._publish_state(0, 0)
        started = time.perf_counter()
        idle = float(self.options["idle_timeout_s"])
        last_index, last_progress = self.index, time.monotonic()
        while self.index < self.sample_count and self.failure is None and self.stop_requested is None:
            if not self.loop.spin_once(0.1):
                self.failure = "shut down before the end of the run"
                break
            if self.index != last_index:
                last_index, last_progress = self.index, time.monotonic()
            elif time.monotonic() - last_progress > idle:
                self.failure = f"no force for sample {self.index + 1} within idle_timeout_s"
        elapsed = time.perf_counter() - started
        if self.hop is not None:
            self.hop.store(self._hop_stepper)
            self.hop = None
        self.publish_end(self.publisher, aborted=self.failure is not None)
        self.loop.spin_until(lambda: self.end_seen, 2.0)
        self.report({"samples": self.index, "samples_planned": self.sample_count, "mode": "stepped", "epoch_ns": 0,
                     "sample_period_ns": self.sample_period_ns,
                     "wall_time_s": elapsed,
                     "samples_per_s": self.index / elapsed if elapsed > 0 else math.nan, "rejected": self.rejected,
                     "out_of_sequence": self.out_of_sequence, "compiled_hops": self.compiled_hops,
                     **self.startup, **self._end_states()})
        return 0 if self.failure is None else 1

    def _run_realtime(self) -> int:
        """Sample k is computed at t_k + f h (f = realtime.force_wait_fraction) with F_k if it has arrived,
        else with the newest force (held, counted as stale). Its command is stamped t_k."""
        h = self.sample_period_ns
        self.warm_up(self._exercise_msd)
        scheduling = self.enter_realtime_scheduling()
        # a sample boundary ~0.5 s ahead of the node being ready (a warm-up that compiled a kernel took seconds)
        epoch = (self.wall_ns() // h + int(0.5 * NS) // h + 1) * h
        self.realtime_index_offset = epoch // h
        wait_ns = round(float(self.options["realtime.force_wait_fraction"]) * h)
        timer = TickTimer(self, epoch + wait_ns)
        watchdog_ticks = max(1, round(self.watchdog_ns / h))
        clock = self.clock
        assert clock is not None
        first_force_due = self.lookahead + 1  # F_k for k <= lookahead is the beam at rest: none comes before
        gc.disable()  # no collector pauses inside the deadline loop
        try:
            for k in range(self.sample_count + 1):
                if timer.wait(k) is None:
                    self.failure = "shut down before the end of the run"
                    break
                if self.failure is not None or self.stop_requested is not None:  # an emergency stop (the
                    break  # transfer node's safe-stop motion), a deactivate
                if k - max(self.latest_force_index, first_force_due) > watchdog_ticks:
                    self.failure = (f"watchdog: no interface_force (transfer_node -> beam_node) for more than "
                                    f"{self.watchdog_ns / NS:.6g} s (gone?)")
                    self.get_logger().error(self.failure)
                    break
                if k == 0:
                    command = self.msd.start(self.latest_force)  # F_0 = 0: the beam at rest
                else:
                    self._take_forces_up_to(k)
                    if self.latest_force_index != k:
                        self.stale += 1
                    if self.latest_force_source_ns is not None:
                        self.loop_delays_ns.append(self.wall_ns() - self.latest_force_source_ns)
                    command = self.msd.advance(self.latest_force)
                self.index = k
                self.publish_one(self.publisher, epoch + k * h, 0, command.displacement_m, command.velocity_m_per_s,
                                 command.acceleration_m_per_s2, self.latest_force)
                self._publish_state(k, epoch + k * h)
                clock.poll()  # (after the sample went out)
        finally:
            gc.enable()
        self.publish_end(self.publisher, aborted=self.failure is not None)
        self.loop.spin_until(lambda: self.end_seen, 2.0)
        values: dict[str, Any] = {"samples": self.index, "samples_planned": self.sample_count, "mode": "realtime",
                                  "epoch_ns": epoch,
                                  "sample_period_ns": h,
                                  "stale_forces": self.stale, "rejected": self.rejected,
                                  "out_of_sequence": self.out_of_sequence, **timer.summary(),
                                  "scheduling": scheduling,
                                  **self.startup, **self._end_states()}
        for name, value in percentiles(self.loop_delays_ns, 1e-9).items():
            values[f"information_age_s.{name}"] = value
        self.report(values)
        return 0 if self.failure is None else 1


def main(argv: list[str] | None = None) -> int:
    return run_node("msd_node", MsdNode, argv)


if __name__ == "__main__":
    sys.exit(main())
