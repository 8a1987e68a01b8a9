"""transfer_node: the transfer system (actuator) with an injected delay, rtds_core.steppers.DelayLine.

Subscribes ``interface_command``, publishes ``actuator_command``: the command at t - tau for each sample
t = k h (k >= 1). Any tau >= one sample period, also non-integer multiples of h: the delay line
interpolates between the two bracketing samples with a quintic Hermite polynomial through displacement,
velocity and acceleration at both ends (exact for polynomials of degree <= 5).

* stepped: as soon as the commands up to k - floor(tau/h) are in, samples up to k are released, in one
  batch (the lookahead the delay allows).
* realtime: each sample k is released at its wall-clock deadline t0 + k h (t0 = the stamp of the MSD's
  sample 0); a command that has not arrived by then is late: the previous output is held and counted.
  At the end marker, samples up to the MSD's last one that are still due are released before stopping.
Optional (parameters ``compensation.*``, ``actuator.*``, ``delay.*``, ``loss.*``): injected loss, a forward
prediction before the delay line (the lab's compensator), a changing delay, the actuator's dynamics and limits
after it; the published actuator command is then the actuator's motion. The chain is
``rtds_core.transfer_system.TransferSystem``, the one ``run_closed_loop`` runs.
Measured and reported: the injected delay, the middleware delay of the incoming commands (arrival time
minus stamp), late, missing (gaps) and out-of-order samples.
"""

from __future__ import annotations

import copy
import gc
import sys
import time
from typing import Any

import numpy as np
from trajectory_msgs.msg import JointTrajectory

from rtds_common.experiment import TRANSFER_DYNAMICS_SPECS, TRANSFER_MODEL_SPECS, transfer_dynamics, transfer_models
from rtds_common.loop_node import LoopNode, TickTimer, percentiles
from rtds_common.runtime import run_node
from rtds_common.topics import ACTUATOR_COMMAND, INTERFACE_COMMAND
from rtds_core.steppers import Command, DelayLine
from rtds_core.transfer_system import TransferSystem


class TransferNode(LoopNode):
    def __init__(self) -> None:
        super().__init__("transfer_node", TRANSFER_DYNAMICS_SPECS + TRANSFER_MODEL_SPECS)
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
        self.delay_ns = round(self.setup.delay * 1e9)
        self.publisher = self.raw_publisher(ACTUATOR_COMMAND)
        self.probe_forward = self.publisher
        self.loop.subscribe_raw(JointTrajectory, INTERFACE_COMMAND, self._on_command)
        self.pushed = -1  # index of the newest command in the delay line
        self.released = 0  # samples 1..released have been sent
        self.epoch_ns: int | None = None
        self.missing = 0
        self.out_of_order = 0
        self.late = 0
        self.arrival_delays_ns: list[int] = []

    def _on_command(self, data: bytes) -> None:
        h = self.sample_period_ns
        point = self.take_one_point(data, ("position", "velocity", "acceleration"))
        if point is not None:  # one command as plain numbers (the same as the batch path below, faster)
            assert point.position is not None and point.velocity is not None and point.acceleration is not None
            if self.epoch_ns is None:
                self.epoch_ns = 0 if self.stepped else point.stamp_ns
            time_ns = point.stamp_ns + point.offset_ns
            if not self.stepped:
                self.arrival_delays_ns.append(time.time_ns() - time_ns)
            if self._push(round((time_ns - self.epoch_ns) / h), point.position, point.velocity, point.acceleration) \
                    and self.stepped:
                self._release_up_to(self.pushed + self.transfer.lookahead)
            return
        batch = self.take_batch(data, INTERFACE_COMMAND, ("positions", "velocities", "accelerations"))
        if batch is None:
            return
        assert batch.positions is not None and batch.velocities is not None and batch.accelerations is not None
        if self.epoch_ns is None:
            self.epoch_ns = 0 if self.stepped else int(batch.stamp_ns)
        if not self.stepped:
            self.arrival_delays_ns.append(time.time_ns() - int(batch.stamp_ns + batch.offsets_ns[-1]))
        times = batch.sample_times_ns() - self.epoch_ns
        for i in range(batch.size):
            if not self._push(round(int(times[i]) / h), float(batch.positions[i]), float(batch.velocities[i]),
                              float(batch.accelerations[i])):
                return
        if self.stepped:
            self._release_up_to(self.pushed + self.transfer.lookahead)

    def _push(self, index: int, position: float, velocity: float, acceleration: float) -> bool:
        """Command ``index`` into the delay line: a repeated or older one is skipped (out_of_order), a gap is
        a failure (False: stop handling this message)."""
        if index <= self.pushed:
            self.out_of_order += 1
            return True
        if index > self.pushed + 1:
            self.missing += index - self.pushed - 1
            self.failure = self.failure or f"commands {self.pushed + 1}..{index - 1} missing"
            return False
        self.transfer.push_values(index, position, velocity, acceleration)  # `index` = the line's count: in order
        if not self.transfer.observe(index):  # real time: the actuator has not executed that sample yet
            self.unobserved += 1
        self.pushed = index
        return True

    def _release_up_to(self, last: int) -> None:
        first = self.released + 1
        if last < first:
            return
        if last == first:
            self._publish_one_sample(first, self.transfer.release(first))
        else:
            count = last - first + 1
            xs, vs, accs = np.empty(count), np.empty(count), np.empty(count)
            for i in range(count):
                _, xs[i], vs[i], accs[i] = self.transfer.release(first + i)
            self._publish(first, xs, vs, accs)
        self.released = last

    def _publish(self, first: int, xs: np.ndarray, vs: np.ndarray, accs: np.ndarray) -> None:
        h = self.sample_period_ns
        assert self.epoch_ns is not None
        source = self.epoch_ns + first * h - self.delay_ns
        offsets = np.arange(xs.size, dtype=np.int64) * h + self.delay_ns
        self.publish_batch(self.publisher, source, offsets, positions=xs, velocities=vs, accelerations=accs)

    def _publish_one_sample(self, k: int, command: Command) -> None:
        """``_publish`` of the one sample k (plain numbers: the same bytes)."""
        assert self.epoch_ns is not None
        self.publish_one(self.publisher, self.epoch_ns + k * self.sample_period_ns - self.delay_ns, self.delay_ns,
                         command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2)

    def run(self) -> int:
        if not self.wait_for_peers([self.publisher], [INTERFACE_COMMAND]):
            self.report({})
            return 1
        started = time.perf_counter()
        values: dict[str, Any] = {}
        if self.stepped:
            self.serve_until_end()
        else:
            values = self._run_realtime()
        self.publish_end(self.publisher)
        values.update({
            "mode": self.options["mode"], "released": self.released, "injected_delay_s": self.setup.delay,
            "rejected": self.rejected, "missing": self.missing, "out_of_order": self.out_of_order,
            "late": self.late, "wall_time_s": time.perf_counter() - started,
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

    def _run_realtime(self) -> dict[str, Any]:
        self.warm_up(self._exercise_delay_line)
        scheduling = self.enter_realtime_scheduling()
        while self.epoch_ns is None:
            if not self.loop.spin_once(0.1) or (self.end_seen and self.epoch_ns is None):
                return {}  # shut down, or the run ended before its first command
        timer = TickTimer(self, self.epoch_ns)
        held = Command(0.0, 0.0, 0.0, 0.0)
        k = 1
        gc.disable()  # no collector pauses inside the deadline loop
        idle_ticks = round(float(self.options["idle_timeout_s"]) / self.setup.sample_period)
        last_received, last_input_tick = self.received, 0
        # After the end marker, the samples up to the MSD's last one that are still due (the node ran late)
        # are released too, each at its deadline or at once if that has passed.
        while self.failure is None and not (self.end_seen and k > self.pushed):
            if timer.wait(k) is None:
                break
            if self.received != last_received:
                last_received, last_input_tick = self.received, k
            elif k - last_input_tick > idle_ticks:
                self.failure = "no command within idle_timeout_s"
                break
            try:
                if self.pushed < k - self.transfer.lookahead:
                    raise LookupError("not arrived yet")
                held = self.transfer.delayed(k)
            except LookupError:  # not arrived, or (after a long stall) already overwritten: hold, count
                self.late += 1
            self._publish_one_sample(k, self.transfer.actuate(k, held))
            self.released = k
            k += 1
        gc.enable()
        return {**timer.summary(), "scheduling": scheduling}


def main(argv: list[str] | None = None) -> int:
    return run_node("transfer_node", TransferNode, argv)


if __name__ == "__main__":
    sys.exit(main())
