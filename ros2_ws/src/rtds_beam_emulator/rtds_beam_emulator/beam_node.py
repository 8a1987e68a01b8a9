"""beam_node: the physical substructure. Emulated (rtds_core single-mode or FE beam) or a lab's driver.

Subscribes ``actuator_command``, answers each sample with ``interface_force`` (trajectory_msgs/
JointTrajectory: effort = load-cell force in N, positions = encoder tip displacement in m; same stamps as
the command it answers) and, when ``publish_sensor_topics`` is true, one ``load_cell``
(geometry_msgs/WrenchStamped, force.z) and one ``encoder`` (sensor_msgs/JointState) message per sample
stamped with the execution time. Event driven in both modes: a sample is applied when its command
arrives. Real time: reported ``execution_lag_s``, how late each sample is applied against its execution time,
is measured on the MSD's clock (this node's clock less its measured offset to the MSD's, rtds_common.clock_sync).
The driver interface is documented in rtds_beam_emulator/driver.py.

Deflection profile (``beam_model: fe``, or a lab driver with ``profile()``; nothing with the single-mode
beam): every ``d = round(1 / (profile_rate_hz h))`` samples (the samples whose index k, execution time / h,
is a multiple of d; ``profile_rate_hz: 0`` = off) one ``beam_profile`` message, sensor_msgs/JointState:
header.stamp = the execution time of sample k (the time base of the other loop stamps), header.frame_id
empty, one joint per FE node 1 .. n (clamp excluded, tip last) named ``x=<position>m`` (SI: m from the
clamp, e.g. ``x=0.1000m``; ``units: equation``: ``x=<position>`` in beam lengths, no unit), position =
deflection (m, or equation length units) after sample k, velocity = transverse velocity (empty when the
driver has none), effort empty. Published raw (a CDR template filled from numpy) right after the driver
call of sample k; in real time a batch is one sample, so at most one profile per received batch; a
stepped lookahead batch of B samples carries about B / d of them.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from rtds_beam_emulator.driver import BeamDriver, EmulatedBeamDriver, make_plugin_driver, profile_function
from rtds_common.compiled_hop import SingleModeBeamHop
from rtds_common.experiment_parameters import BEAM_MODEL_SPECS
from rtds_common.loop_node import COMPILED_HOP_SPEC, STOP_FRAME_IDS, LoopNode
from rtds_common.qos import SENSOR_QOS
from rtds_common.rclpy_private import parameter_overrides
from rtds_common.runtime import ParameterSpec, run_node
from rtds_common.sampled_joint_states import SampledJointStates
from rtds_common.sensor_codec import JointStateEncoder, WrenchStampedEncoder
from rtds_common.tick_timer import percentiles
from rtds_common.topics import ACTUATOR_COMMAND, BEAM_PROFILE, ENCODER, INTERFACE_FORCE, JOINT_NAME, LOAD_CELL
from rtds_core.steppers import SingleModeBeamStepper
from rtds_core.validation import ParameterError

SPECS: tuple[ParameterSpec, ...] = (
    *BEAM_MODEL_SPECS,
    ParameterSpec("driver", "emulated", "'emulated' or a lab driver 'package.module:ClassName'"),
    ParameterSpec("nonlinearity.cubic_stiffness", 0.0,
                  "rig-side nonlinearity of the single-mode beam: a cubic tip spring k3 x^3 (N/m^3, or equation "
                  "units); > 0 hardening; 0 = linear (default)", -1e15, 1e15),
    ParameterSpec("publish_sensor_topics", True, "also publish load_cell and encoder, one message per sample"),
    ParameterSpec("sensor.force_noise_n", 0.0, "emulated load-cell noise, standard deviation (N)", 0.0, 1e6),
    ParameterSpec("sensor.force_resolution_n", 0.0, "emulated load-cell quantisation step (N), 0 = off", 0.0, 1e6),
    ParameterSpec("sensor.encoder_noise_m", 0.0, "emulated encoder noise, standard deviation (m)", 0.0, 10.0),
    ParameterSpec("sensor.encoder_resolution_m", 0.0, "emulated encoder quantisation step (m), 0 = off", 0.0, 10.0),
    ParameterSpec("sensor.seed", 0, "seed of the emulated sensor noise", 0, 2**31 - 1),
    ParameterSpec("sensor.observers", 0, "processes that must see every load_cell and encoder sample (a recorder "
                  "with a bag, an online analysis): before starting, each waits for this many readers", 0, 16),
    ParameterSpec("profile_rate_hz", 50.0,
                  "FE beam (or a driver with profile()): rate of the deflection profile on beam_profile "
                  "(1/s, or per equation time unit; every round(1/(rate h)) samples); 0 = off; the single-mode "
                  "beam publishes nothing", 0.0, 1000.0),
    COMPILED_HOP_SPEC,
)


def profile_joint_names(positions: np.ndarray, si_units: bool) -> list[str]:
    """``x=0.1000m`` per node (``x=0.1000`` in equation units): at least 4 decimals, enough for the spacing."""
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 1 or x.size == 0 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0.0):
        raise ValueError(f"profile positions must be a non-empty increasing 1-D array, got {x!r}")
    spacing = float(np.min(np.diff(x))) if x.size > 1 else abs(float(x[0])) or 1.0
    decimals = max(4, math.ceil(-math.log10(spacing)) + 2)
    unit = "m" if si_units else ""
    return [f"x={value:.{decimals}f}{unit}" for value in x.tolist()]


class BeamNode(LoopNode):
    def __init__(self) -> None:
        super().__init__("beam_node", SPECS)

    def build(self) -> None:
        o = self.options
        self.driver: BeamDriver
        if o["driver"] == "emulated":
            loop = self.setup.loop(o["beam_model"], int(o["fe.element_count"]), float(o["fe.modal_damping_ratio"]))
            stepper = loop.beam
            cubic = float(o["nonlinearity.cubic_stiffness"])
            if cubic:
                if not isinstance(stepper, SingleModeBeamStepper):
                    raise ParameterError("parameter nonlinearity.cubic_stiffness needs beam_model single_mode")
                stepper = SingleModeBeamStepper(stepper.tip_mass_kg, stepper.tip_stiffness_n_per_m,
                                                stepper.tip_damping_n_s_per_m, cubic)
            self.driver = EmulatedBeamDriver(stepper, o["sensor.force_noise_n"], o["sensor.force_resolution_n"],
                                             o["sensor.encoder_noise_m"], o["sensor.encoder_resolution_m"],
                                             int(o["sensor.seed"]))
        else:
            prefix = "driver_parameters."
            plugin_parameters = {name[len(prefix):]: value for name, value in parameter_overrides(self).items()
                                 if name.startswith(prefix)}
            try:
                self.driver = make_plugin_driver(o["driver"], plugin_parameters, self.setup.sample_period)
            except ValueError as error:
                raise ParameterError(f"parameter driver: {error}") from None
        self.driver.reset()
        self.publisher = self.raw_publisher(INTERFACE_FORCE)
        self.probe_forward = self.publisher
        self.sensors = bool(o["publish_sensor_topics"])
        self.load_cell = self.create_publisher(WrenchStamped, LOAD_CELL, SENSOR_QOS) if self.sensors else None
        self.encoder = self.create_publisher(JointState, ENCODER, SENSOR_QOS) if self.sensors else None
        self.wrench_bytes = WrenchStampedEncoder("load_cell")
        self.joint_state_bytes = JointStateEncoder(JOINT_NAME)
        self._setup_profile(float(o["profile_rate_hz"]))
        self.loop.subscribe_raw(JointTrajectory, ACTUATOR_COMMAND, self._on_command)
        self.applied = 0
        self.next_index = 1  # stepped: sample 1 first; real time: set by the first command
        self.safe_stop_seen = False  # the transfer node's safe-stop motion arrived (its silence after is expected)
        self.out_of_order = 0
        self.execution_lags_ns: list[int] = []
        self.hop: SingleModeBeamHop | None = None  # stepped, exact single-mode beam: the compiled hop (at the start)

    def _compiled_hop(self) -> SingleModeBeamHop | None:
        """Stepped with the emulated single-mode beam and exact sensors (no noise, quantisation or cubic term):
        the compiled steady-state hop (rtds_common.compiled_hop); else None."""
        driver = self.driver
        if not (self.stepped and self.options["stepped.compiled_hop"] and isinstance(driver, EmulatedBeamDriver)
                and type(driver.stepper) is SingleModeBeamStepper and self.profile is None):
            return None
        stepper = driver.stepper
        if stepper.tip_cubic_stiffness_n_per_m3 or driver.force_noise_n or driver.force_resolution_n \
                or driver.encoder_noise_m or driver.encoder_resolution_m:
            return None
        return SingleModeBeamHop(stepper.tip_mass_kg, stepper.tip_damping_n_s_per_m, stepper.tip_stiffness_n_per_m,
                                 self.next_index, self.sample_period_ns, JOINT_NAME)

    def _setup_profile(self, rate: float) -> None:
        """beam_profile stream when the driver has a profile and the rate is > 0 (module doc)."""
        self.profile: Callable[[], Any] | None = profile_function(self.driver) if rate > 0.0 else None
        self.profile_stream: SampledJointStates | None = None
        if self.profile is None:
            return
        first = self.profile()
        try:
            names = profile_joint_names(first.positions_m, self.setup.values["units"] == "SI")
        except ValueError as error:
            raise ParameterError(f"parameter driver: profile(): {error}") from None
        self.profile_stream = SampledJointStates(self, BEAM_PROFILE, names, rate, self.setup.sample_period,
                                                 with_velocity=first.velocity_m_per_s is not None)

    def _publish_profile(self, stamp_ns: int) -> None:
        assert self.profile is not None and self.profile_stream is not None
        profile = self.profile()
        try:
            self.profile_stream.publish(stamp_ns, profile.deflection_m, profile.velocity_m_per_s)
        except ValueError as error:
            self.failure = self.failure or f"driver profile() changed its layout: {error}"

    def _on_command(self, data: bytes) -> None:
        hop = self.hop
        if self.publish_compiled(hop, data):  # the steady state: what _take_command does, the same bytes
            assert hop is not None
            self.applied += 1
            self.next_index += 1
            if self.sensors:
                force, position, velocity = hop.measured.tolist()
                self._publish_sensor_sample(hop.time_ns, position, force, velocity)
            return
        self._take_command(data)  # anything else (or no hop): the Python path
        if hop is not None:
            hop.next_index = self.next_index

    def _take_command(self, data: bytes) -> None:
        point = self.take_one_point(data, ("position", "velocity", "acceleration"))
        if point is not None:  # one command as plain numbers (the same as the batch path below, faster)
            assert point.position is not None and point.velocity is not None and point.acceleration is not None
            time_ns = point.stamp_ns + point.offset_ns
            first = self._first_sample(time_ns, time_ns)
            if first is None:
                return
            measured = self.driver.apply(point.position, point.velocity, point.acceleration)
            if self.profile_stream is not None and self.profile_stream.due(first):
                self._publish_profile(time_ns)
            self.applied += 1
            self.next_index = first + 1
            self.publish_one(self.publisher, point.stamp_ns, point.offset_ns, position=measured.tip_displacement_m,
                             effort=measured.force_n)
            if self.sensors:
                self._publish_sensor_sample(time_ns, measured.tip_displacement_m, measured.force_n, point.velocity)
            return
        batch = self.take_batch(data, ACTUATOR_COMMAND, ("positions", "velocities", "accelerations"))
        if batch is None:
            return
        assert batch.positions is not None and batch.velocities is not None and batch.accelerations is not None
        first = self._first_sample(int(batch.stamp_ns) + int(batch.offsets_ns[0]),
                                   int(batch.stamp_ns + batch.offsets_ns[-1]))
        if first is None:
            return
        if batch.frame_id in STOP_FRAME_IDS and not self.safe_stop_seen:
            self.safe_stop_seen = True
            self.get_logger().warning("the transfer node stopped the test: following its safe-stop motion")
        forces = np.empty(batch.size)
        positions = np.empty(batch.size)
        stream = self.profile_stream
        due = -1 if stream is None else stream.first_due(first, batch.size)  # the next profile's place (-1: none)
        for i in range(batch.size):
            measured = self.driver.apply(float(batch.positions[i]), float(batch.velocities[i]),
                                         float(batch.accelerations[i]))
            forces[i], positions[i] = measured.force_n, measured.tip_displacement_m
            if i == due:
                self._publish_profile(int(batch.stamp_ns) + int(batch.offsets_ns[i]))
                assert stream is not None
                due = due + stream.every if due + stream.every < batch.size else -1
        self.applied += batch.size
        self.next_index = first + batch.size
        self.publish_batch(self.publisher, int(batch.stamp_ns), batch.offsets_ns, positions=positions, effort=forces,
                           frame_id=batch.frame_id)
        if self.sensors:
            self._publish_sensors(batch.sample_times_ns(), positions, forces, batch.velocities)

    def _first_sample(self, first_ns: int, last_ns: int) -> int | None:
        """The sample index of a command's first point (executed at ``first_ns``); real time: note how late
        the last one (``last_ns``) is executed; stepped: None (and a failure) unless it is the next sample."""
        if not self.stepped:  # how late the actuator executes the sample against its nominal time (MSD's clock)
            self.execution_lags_ns.append(self.loop_time_ns() - last_ns)
        first = round(first_ns / self.sample_period_ns)
        if not self.stepped and self.applied == 0:
            self.next_index = first
        if first != self.next_index:  # repeated, older or ahead of the sequence: rejected, never applied
            self.out_of_order += 1
            self.reject(f"actuator command for sample {first}, expected {self.next_index}", "out of sequence")
            return None
        return first

    def _publish_sensors(self, times_ns: np.ndarray, positions: np.ndarray, forces: np.ndarray,
                         velocities: np.ndarray) -> None:
        for t, x, f, v in zip(times_ns.tolist(), positions.tolist(), forces.tolist(), velocities.tolist(), strict=True):
            self._publish_sensor_sample(t, x, f, v)

    def _publish_sensor_sample(self, time_ns: int, position: float, force: float, velocity: float) -> None:
        assert self.load_cell is not None and self.encoder is not None
        self.load_cell.publish(self.wrench_bytes.encode(time_ns, 0.0, 0.0, force))
        self.encoder.publish(self.joint_state_bytes.encode(time_ns, position, velocity))

    def run(self) -> int:
        # the force is read by msd_node (and in real time by transfer_node's force check, unless its safety is off:
        # that reader waits for this writer itself); the sensors by observers only
        sensors = [sensor for sensor in (self.load_cell, self.encoder) if sensor is not None]
        if not self.wait_for_peers([(self.publisher, 1)], [ACTUATOR_COMMAND], sensors,
                                   int(self.options["sensor.observers"])):
            self.report({})
            return 0 if self.failure is None else 1  # a deactivate before the start: not a failure
        if not self.stepped:  # a lab driver is never exercised: only the emulated beam, on a copy
            emulated = isinstance(self.driver, EmulatedBeamDriver)
            self.warm_up((lambda: copy.deepcopy(self.driver).apply(0.0, 0.0, 0.0)) if emulated else None)
        scheduling = self.enter_realtime_scheduling() if not self.stepped else "other"
        self.hop = self._compiled_hop()
        started = time.perf_counter()
        self.serve_until_end(lambda: self.applied, "transfer_node (actuator_command)", lambda: not self.safe_stop_seen)
        self.hop = None
        self.driver.stop()  # the driver's safe state (a lab driver: e.g. the actuator's hydraulics off)
        self.publish_end(self.publisher)
        stream = self.profile_stream
        for sensor in (self.load_cell, self.encoder, stream.publisher if stream is not None else None):
            if sensor is not None:  # the process exits next: what a recorder has not acknowledged would be lost
                sensor.wait_for_all_acked(Duration(seconds=2))
        values: dict[str, Any] = {"mode": self.options["mode"], "applied": self.applied, "rejected": self.rejected,
                                  "out_of_order": self.out_of_order, "safe_stop_seen": self.safe_stop_seen,
                                  "driver": self.options["driver"],
                                  "beam_model": self.options["beam_model"], "scheduling": scheduling,
                                  "wall_time_s": time.perf_counter() - started,
                                  "profiles": stream.published if stream else 0,
                                  "profile_every_samples": stream.every if stream else 0,
                                  "compiled_hops": self.compiled_hops}
        for name, value in percentiles(self.execution_lags_ns, 1e-9).items():
            values[f"execution_lag_s.{name}"] = value
        self.report(values)
        return 0 if self.failure is None else 1


def main(argv: list[str] | None = None) -> int:
    return run_node("beam_node", BeamNode, argv)


if __name__ == "__main__":
    sys.exit(main())
