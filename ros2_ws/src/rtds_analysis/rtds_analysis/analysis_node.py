"""analysis_node: online spectra, Hopf frequency, regime and the theory at the measured loop delay.

    ros2 run rtds_analysis analysis_node --ros-args --params-file PRESET [-p window_s:=10.0]

Subscribes ``encoder`` (sensor_msgs/JointState: tip displacement), ``load_cell`` (geometry_msgs/
WrenchStamped: force.z), ``interface_force`` (the loop's force messages, for the loop delay from their
stamps) and ``interface_command`` (the MSD's commanded displacement, for the delay estimate). Keeps the last
``window_s`` of the signals; every ``publish_period_s`` it publishes

* ``estimated_loop_delay`` (std_msgs/Float64, s or equation time units): the delay of the transfer system
  estimated from the signals, J1 of the RTHS benchmark (``rtds_analysis.signals.tracking_criteria``: the lag
  that maximises the cross-correlation of the measured tip displacement with the commanded displacement, both
  by sample time, refined below one sample by a parabola). It sees what the actuator really does: the
  injected delay, plus the lag's, minus what a compensator predicts. Lags up to ``delay_estimation.max_lag_s``
  are searched (default: the preset's delay ``transfer.delay_s`` plus half a forcing period, at least 0.45 of
  a period, at most a quarter of the window). Under sinusoidal forcing the correlation repeats every forcing
  period: maxima of similar height (``signals.delay_estimate``) are resolved by the preset's delay as a
  prior, and the status states the period (``estimation_period_ambiguity``) when the search spans more than
  half of one. A correlation with no maximum inside the search gives no number: the status carries
  ``estimated_delay`` "none" and ``delay_estimation`` the reason, and nothing is published. Else the status
  carries ``estimated_delay`` with J2 and J3 (tracking errors, %) and, in real time,
  ``estimated_total_delay`` = the estimate plus the actuator's median execution lag;

* ``tip_spectrum`` (std_msgs/Float64MultiArray): the single-sided amplitude spectrum of the tip
  displacement over the window. Layout: ``data = [f_0 .. f_{n-1}, A_0 .. A_{n-1}]``, two dims:
  ``dim[0]`` label "frequency_then_amplitude" size 2 stride 2n, ``dim[1]`` label "bin" size n stride n;
  frequencies in cycles per time unit (Hz for SI runs), amplitudes in m (sinusoid amplitude);
* a DiagnosticStatus on /diagnostics (name analysis_node) with the dominant frequencies and amplitudes of
  the tip and of the force, the forcing frequency, the envelope growth rate, the regime, the strongest free
  oscillation of the window (``free_oscillation.frequency``, ``.growth_rate``, ``.state``: growing,
  sustained or decaying; from the roots identified in the tip's free response, ``root_fit`` says whether
  that fit is trustworthy, else from the strongest non-harmonic peak), the Hopf frequency (that of a growing
  or sustained free oscillation, "none" for a decaying one; ``hopf_frequency_source``: the spectrum, or the
  identified root where the spectrum cannot separate it from the forcing), the loop delay measured from the
  stamps (the delay the transfer applied, time_from_start of point 0, plus the median lateness of the force
  messages when the middleware here received them: an upper bound of the actuator's lag by one hop), and
  the theory from rtds_core at that delay (rightmost root real part 1/time unit and imaginary part
  rad/time unit, stable or not, forced amplitude).

The analysis is rtds_analysis.signals.spectral_summary, the same as rtds_analyze's, on the longest stretch of
the window without a missed sample (``window_samples``: its length; the analysis takes samples as uniform).
A ``window_s`` too short to resolve the forcing frequency (fewer than 2 cycles) is refused at start (exit 2,
one line).
Stops on SIGINT/SIGTERM or at the loop's end marker (final status "finished").
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from rtds_analysis.signals import (
    AnalysisError,
    amplitude_spectrum,
    delay_estimate,
    spectral_peaks,
    spectral_summary,
    tracking_criteria,
)
from rtds_analysis.theory_comparison import forcing_frequency, theory_at_loop_delay
from rtds_common.experiment_parameters import declare_experiment
from rtds_common.qos import SENSOR_QOS
from rtds_common.run_markers import ABORT_FRAME_ID
from rtds_common.runtime import DiagnosticsPublisher, LeanLoop, ParameterSpec, declare_parameters, run_node
from rtds_common.topics import ENCODER, ESTIMATED_LOOP_DELAY, INTERFACE_COMMAND, INTERFACE_FORCE, LOAD_CELL
from rtds_common.trajectory_codec import TrajectoryFormatError, decode_trajectory
from rtds_core.validation import ParameterError

TIP_SPECTRUM = "tip_spectrum"
SPECS = (
    ParameterSpec("mode", "realtime", "'stepped' or 'realtime' (only then is the arrival lateness measured)"),
    ParameterSpec("window_s", 10.0, "sliding window length (s, or equation time units)", 0.01, 1e5),
    ParameterSpec("idle_timeout_s", 10.0, "finish after this long without a loop message once some arrived (an end "
                  "marker this observer missed, e.g. joining late on a loaded host) (s)", 0.1, 3600.0),
    ParameterSpec("publish_period_s", 1.0, "how often spectrum and status are published (wall-clock s)", 0.05, 3600.0),
    ParameterSpec("window_function", "hann", "spectral window (scipy.signal.get_window name)"),
    ParameterSpec("peak_threshold", 0.02, "peaks below this fraction of the largest are ignored", 1e-6, 1.0),
    ParameterSpec("peak_count", 5, "dominant peaks reported", 1, 50),
    ParameterSpec("delay_estimation.max_lag_s", -1.0,
                  "longest delay searched by the online estimate (s, or equation time units); < 0: transfer.delay_s "
                  "+ half a forcing period, at least 0.45 of one, at most window_s / 4", -1.0, 1e5),
)


def longest_consecutive_run(index: np.ndarray) -> slice:
    """The longest stretch of ``index`` (sorted sample numbers) that advances by one at each step."""
    breaks = np.flatnonzero(np.diff(index) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [index.size]])
    longest = int(np.argmax(ends - starts))
    return slice(int(starts[longest]), int(ends[longest]))


READY_TIMEOUT_S = 10.0  # how long the "ready" status waits for a /diagnostics reader (a runner)
END_QUIET_S = 0.5  # after the end marker: take what still comes until nothing came for this long (s)


class AnalysisNode(Node):
    def __init__(self) -> None:
        super().__init__("analysis_node")
        self.setup = declare_experiment(self)
        self.options: dict[str, Any] = declare_parameters(self, SPECS)
        if self.options["mode"] not in ("stepped", "realtime"):
            raise ParameterError(f"parameter mode must be 'stepped' or 'realtime', got {self.options['mode']!r}")
        self.forcing = forcing_frequency(self.setup.parameters)
        window = float(self.options["window_s"])
        if self.forcing is not None and self.forcing > 0 and window * self.forcing < 2.0:
            raise ParameterError(f"parameter window_s = {window:g} is too short to resolve the forcing frequency "
                                 f"{self.forcing:g} (needs >= {2.0 / self.forcing:g}: two cycles)")
        try:
            from scipy.signal import get_window

            get_window(self.options["window_function"], 8)
        except ValueError as error:
            raise ParameterError(f"parameter window_function: {error}") from None
        size = max(16, round(window / self.setup.sample_period))
        self.tip: deque[tuple[int, float]] = deque(maxlen=size)
        self.force: deque[tuple[int, float]] = deque(maxlen=size)
        self.commanded: deque[tuple[int, float]] = deque(maxlen=size)
        self.sample_period_ns = round(self.setup.sample_period * 1e9)
        self.prior_delay = self.setup.delay
        self.forcing_period = 1.0 / self.forcing if self.forcing else None
        max_lag = float(self.options["delay_estimation.max_lag_s"])
        if max_lag < 0:
            max_lag = window / 4.0
            if self.forcing_period is not None:
                max_lag = max(0.45 * self.forcing_period, self.prior_delay + 0.5 * self.forcing_period)
        self.max_lag = min(max_lag, window / 4.0)
        self.delays: deque[float] = deque(maxlen=size)
        self.lateness: deque[float] = deque(maxlen=size)
        self.loop = LeanLoop(self)
        # the sensor topics with their writers' deeper history: this niced observer falls behind in a stepped
        # run (two sensor messages a sample), and a reader history of the loop's depth dropped what the writer
        # still held (measured: 190 encoder samples in a row lost in a 12 000-sample run)
        self.loop.subscribe_raw(JointState, ENCODER, self._on_encoder, SENSOR_QOS)
        self.loop.subscribe_raw(WrenchStamped, LOAD_CELL, self._on_load_cell, SENSOR_QOS)
        self.loop.subscribe_raw_with_info(JointTrajectory, INTERFACE_FORCE, self._on_force)
        self.loop.subscribe_raw(JointTrajectory, INTERFACE_COMMAND, self._on_command)
        self.spectrum_publisher = self.create_publisher(Float64MultiArray, TIP_SPECTRUM, 10)
        self.delay_publisher = self.create_publisher(Float64, ESTIMATED_LOOP_DELAY, 10)
        self.diagnostics = DiagnosticsPublisher(self, "analysis_node")
        self.end_seen = False
        self.loop_messages = 0  # interface_command and interface_force messages taken
        self.sensor_messages = 0  # encoder and load_cell messages taken
        self.published = 0
        self.last: dict[str, Any] = {}

    def _on_encoder(self, data: bytes) -> None:
        self.sensor_messages += 1
        message = deserialize_message(data, JointState)
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        if message.position:
            self.tip.append((stamp, float(message.position[0])))

    def _on_load_cell(self, data: bytes) -> None:
        self.sensor_messages += 1
        message = deserialize_message(data, WrenchStamped)
        self.force.append((message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec,
                           float(message.wrench.force.z)))

    def _on_command(self, data: bytes) -> None:
        self.loop_messages += 1
        try:
            batch = decode_trajectory(data)
        except TrajectoryFormatError:
            return
        if batch.size == 0 or batch.positions is None:
            return
        for time_ns, position in zip(batch.sample_times_ns().tolist(), batch.positions.tolist(), strict=True):
            self.commanded.append((int(time_ns), float(position)))

    def estimate_delay(self) -> dict[str, Any]:
        """J1 (delay), J2, J3 of the measured tip against the commanded displacement over the window, on the
        longest stretch of consecutive samples both have ({} while too few; else a note why not)."""
        if len(self.commanded) < 64 or len(self.tip) < 64:
            return {}
        h = self.sample_period_ns
        series = []
        for samples in (self.commanded, self.tip):
            index = np.array([round(stamp / h) for stamp, _ in samples], dtype=np.int64)
            signal = np.array([value for _, value in samples])
            order = np.argsort(index, kind="stable")
            series.append((index[order], signal[order]))
        (command_index, command), (tip_index, tip) = series
        # the longest run of consecutive sample times that both have (an observer can miss samples: in stepped
        # mode the loop does not wait for it)
        common, in_command, in_tip = np.intersect1d(command_index, tip_index, assume_unique=False,
                                                    return_indices=True)
        if common.size < 64:
            return {"estimated_delay": "none", "delay_estimation": f"only {common.size} sample times in common"}
        run = longest_consecutive_run(common)
        count = run.stop - run.start
        needed = max(64, 4 * round(self.max_lag / self.setup.sample_period))
        if count < needed:
            return {"estimated_delay": "none", "delay_estimation": f"the longest stretch of consecutive samples "
                    f"both have is {count} long, {needed} needed (4 x the longest lag searched)"}
        command_run, tip_run = command[in_command[run]], tip[in_tip[run]]
        rate = 1.0 / self.setup.sample_period
        try:
            tracking = tracking_criteria(command_run, tip_run, rate, self.max_lag, normalised=True)
        except AnalysisError as error:
            return {"estimated_delay": "none", "delay_estimation": str(error)}
        estimate = delay_estimate(tracking, rate, self.prior_delay if self.prior_delay > 0 else None,
                                  self.forcing_period)
        values: dict[str, Any] = {"estimated_delay": estimate.delay if estimate.delay is not None else "none",
                                  "estimation_missed_samples": int(common[-1] - common[0] + 1 - common.size),
                                  "tracking_rms_error_percent": tracking.rms_error_percent,
                                  "tracking_peak_error_percent": tracking.peak_error_percent,
                                  "estimation_samples": count, "estimation_max_lag": self.max_lag}
        if self.forcing_period is not None and self.max_lag > 0.5 * self.forcing_period:
            values["estimation_period_ambiguity"] = self.forcing_period
        if estimate.reason is not None or estimate.note is not None:
            values["delay_estimation"] = estimate.reason or estimate.note
        if estimate.delay is None:
            return values
        if self.lateness:
            values["estimated_total_delay"] = estimate.delay + max(float(np.median(self.lateness)), 0.0)
        self.delay_publisher.publish(Float64(data=float(estimate.delay)))
        return values

    def _on_force(self, data: bytes, info: dict[str, Any]) -> None:
        self.loop_messages += 1
        try:
            batch = decode_trajectory(data)
        except TrajectoryFormatError:
            return
        if batch.size == 0:
            self.end_seen = self.end_seen or batch.frame_id in ("", ABORT_FRAME_ID)  # probes carry another
            return
        self.delays.append(int(batch.offsets_ns[0]) * 1e-9)
        if self.options["mode"] == "realtime":
            # arrival = when the middleware received it, not when this (niced) observer took it: its own
            # backlog must not count as the actuator's lag (measured: 54 ms reported for a 17.5 ms loop)
            received = int(info.get("received_timestamp") or 0) or time.time_ns()
            self.lateness.append((received - int(batch.stamp_ns + batch.offsets_ns[-1])) * 1e-9)

    def _series(self, samples: deque[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray] | None:
        """(time from its first sample, values) of the longest stretch of consecutive samples in the window (the
        analysis takes its samples as uniform: a missed sample would shift every later one); None under 64."""
        if len(samples) < 64:
            return None
        stamps = np.array([s for s, _ in samples], dtype=np.int64)
        values = np.array([v for _, v in samples])
        order = np.argsort(stamps, kind="stable")
        stamps, values = stamps[order], values[order]
        run = longest_consecutive_run(np.round(stamps / self.sample_period_ns).astype(np.int64))
        if run.stop - run.start < 64:
            return None
        stamps, values = stamps[run], values[run]
        return (stamps - stamps[0]) * 1e-9, values

    def analyse(self) -> dict[str, Any]:
        """The status values of the current window ({} when the window is still too short)."""
        tip = self._series(self.tip)
        if tip is None:
            return {}
        t, x = tip
        rate = 1.0 / self.setup.sample_period
        values: dict[str, Any] = {"window_samples": int(t.size)}
        try:
            summary = spectral_summary(t, x, rate, self.forcing, self.options["window_function"],
                                       float(self.options["peak_threshold"]), int(self.options["peak_count"]))
        except AnalysisError as error:
            return {"window_samples": int(t.size), "analysis": str(error)}
        self._publish_spectrum(summary["frequencies"], summary["amplitudes"])
        for i, peak in enumerate(summary["peaks_list"]):
            values[f"tip_peak_{i}.frequency"] = peak.frequency
            values[f"tip_peak_{i}.amplitude"] = peak.amplitude
        force = self._series(self.force)
        if force is not None:  # its peaks only (the root fit of spectral_summary is for the tip)
            for i, peak in enumerate(spectral_peaks(*amplitude_spectrum(force[1], rate))[:3]):
                values[f"force_peak_{i}.frequency"] = peak.frequency
                values[f"force_peak_{i}.amplitude"] = peak.amplitude
        hopf, free, fit = summary["hopf"], summary["free_oscillation"], summary["root_fit"]
        values.update({"forcing_frequency": summary["forcing_frequency"],
                       "hopf_frequency": hopf.frequency if hopf is not None else "none",
                       "hopf_frequency_source": summary["hopf_source"] or "none",
                       "growth_rate": summary["growth_rate"], "regime": summary["regime"]})
        if free is None:
            values["free_oscillation"] = "none"
        else:
            values.update({"free_oscillation.frequency": free.frequency, "free_oscillation.growth_rate":
                           free.growth_rate, "free_oscillation.state": free.state})
        values["root_fit"] = "none" if fit is None else ("trustworthy" if fit.trustworthy else
                                                         f"not trustworthy: {fit.reason}")
        values.update(self.estimate_delay())
        if self.delays:
            lag = float(np.median(self.lateness)) if self.lateness else 0.0
            delay = float(np.median(self.delays)) + max(lag, 0.0)
            predicted, note = theory_at_loop_delay(self.setup.parameters, delay)
            values["loop_delay"] = delay
            if predicted is None:
                values["theory"] = note
            else:
                values.update({"theory_root.real": predicted["root"].real, "theory_root.imag": predicted["root"].imag,
                               "theory_stable": predicted["stable"],
                               "theory_steady_amplitude": predicted["steady_amplitude"]})
        return values

    def _publish_spectrum(self, frequencies: np.ndarray, amplitudes: np.ndarray) -> None:
        n = int(frequencies.size)
        message = Float64MultiArray()
        message.layout.dim = [MultiArrayDimension(label="frequency_then_amplitude", size=2, stride=2 * n),
                              MultiArrayDimension(label="bin", size=n, stride=n)]
        message.data = np.concatenate([frequencies, amplitudes]).tolist()
        self.spectrum_publisher.publish(message)

    def run(self) -> int:
        # "ready": a runner that started this observer first starts the loop once it has it (a stepped run can be
        # over within a second, before a late observer has matched anything)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while self.diagnostics.subscription_count() < 1 and time.monotonic() < deadline and self.context.ok():
            time.sleep(0.01)
        self.diagnostics.publish(DiagnosticStatus.OK, "ready", {})
        self.diagnostics.wait_for_all_acked(2.0)
        period = float(self.options["publish_period_s"])
        next_publish = time.monotonic() + period
        idle = float(self.options["idle_timeout_s"])
        seen, last_input = 0, time.monotonic()
        while not self.end_seen:
            if not self.loop.spin_once(min(0.05, max(0.0, next_publish - time.monotonic()))):
                break
            if self.loop_messages != seen:
                seen, last_input = self.loop_messages, time.monotonic()
            elif seen and time.monotonic() - last_input > idle:
                break  # the loop went quiet without an end marker reaching this observer
            if time.monotonic() >= next_publish:
                next_publish += period
                self.last = self.analyse()
                if self.last:
                    self.published += 1
                    self.diagnostics.publish(DiagnosticStatus.OK, "running", self.last)
        if self.end_seen:
            self._drain(END_QUIET_S, idle)
        self.last = self.analyse() or self.last
        self.diagnostics.publish(DiagnosticStatus.OK, "finished", {**self.last, "statuses_published": self.published,
                                                                  "end_marker_seen": self.end_seen})
        self.diagnostics.wait_for_all_acked(2.0)
        return 0

    def _drain(self, quiet_s: float, limit_s: float) -> None:
        """Take what is still queued or on its way after the end marker, until nothing came for ``quiet_s``
        (at most ``limit_s``): topics are not ordered among each other, and the force's end marker overtook
        commands and encoder samples of this niced observer (measured: the last 2429 commands of a 12 000-sample
        stepped run were not yet taken when it finished)."""
        deadline = time.monotonic() + limit_s
        taken, quiet_since = -1, time.monotonic()
        while time.monotonic() < deadline and self.loop.spin_once(0.02):
            now, count = time.monotonic(), self.loop_messages + self.sensor_messages
            if count != taken:
                taken, quiet_since = count, now
            elif now - quiet_since >= quiet_s:
                return

    def close(self) -> None:
        self.loop.close()


def main(argv: list[str] | None = None) -> int:
    return run_node("analysis_node", AnalysisNode, argv)


if __name__ == "__main__":
    sys.exit(main())
