"""rtds_core.safety: reference motion, derived limits, the instability guard, the latch, the safe ramp."""

from __future__ import annotations

import cmath
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rtds_core.characteristic import SingleModeLoop
from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.parameters import EquationParameters, load_parameters
from rtds_core.safety import (
    DISPLACEMENT,
    DISPLACEMENT_CROSSED,
    FORCE,
    INSTABILITY,
    NO_CROSSING,
    VELOCITY,
    VELOCITY_CROSSED,
    WATCHDOG,
    EnvelopeGuard,
    SafeRamp,
    SafetyLimits,
    SafetyMonitor,
    force_crossed,
    motion_crossing,
    reference_motion,
    window_accumulate,
    window_completes,
)
from rtds_core.stability import rightmost_roots
from rtds_core.steppers import Command
from rtds_core.validation import ParameterError

CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"


def test_reference_amplitude_of_the_rig_is_the_si_forced_response_written_out() -> None:
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    reference = reference_motion(params)
    # written independently in SI: X = A / |K - M w^2 + i C w + (k_tip - m_tip w^2) exp(-i w tau)|
    w = 2 * math.pi * params.forcing_frequency_hz
    m_tip, k_tip = params.beam.tip_mass_kg, params.beam.tip_stiffness_n_per_m
    amplitudes = [params.forcing_amplitude_n / abs(
        params.msd_stiffness_n_per_m - params.msd_mass_kg * w**2 + 1j * params.msd_damping_n_s_per_m * w
        + (k_tip - m_tip * w**2) * cmath.exp(-1j * w * tau)) for tau in (0.0, params.delay_s)]
    assert reference.displacement_amplitude == pytest.approx(max(amplitudes), rel=1e-12)
    assert reference.tip_mass == pytest.approx(m_tip, rel=1e-12)
    assert reference.tip_stiffness == pytest.approx(k_tip, rel=1e-12)
    msd_frequency = math.sqrt(params.msd_stiffness_n_per_m / params.msd_mass_kg)
    assert reference.angular_frequency == pytest.approx(max(w, msd_frequency, math.sqrt(k_tip / m_tip)), rel=1e-12)


def test_reference_amplitude_is_what_the_stable_loop_settles_to() -> None:
    params = load_parameters(CONFIG / "paper_experiment.yaml")  # 17 ms: stable, lightly damped by the delay
    loop = build_loop(params, 1e-3)
    run = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 60_000)
    tail = np.abs(run.displacement_m[-2000:]).max()  # 4 forcing periods after 58 s
    assert tail == pytest.approx(reference_motion(params).displacement_amplitude, rel=2e-3)


def test_derived_limits_scale_the_reference_and_overrides_win() -> None:
    reference = reference_motion(load_parameters(CONFIG / "paper_section5.yaml"))
    limits = SafetyLimits.derived(reference, 1e-3, limit_factor=10.0, envelope_factor=2.5)
    assert limits.displacement == pytest.approx(10 * reference.displacement_amplitude)
    assert limits.velocity == pytest.approx(limits.displacement * reference.angular_frequency)
    assert limits.force == pytest.approx(limits.displacement * (reference.tip_stiffness
                                                                + reference.tip_mass * reference.angular_frequency**2))
    assert limits.envelope_floor == pytest.approx(2.5 * reference.displacement_amplitude)
    assert limits.window_samples == round(2 * math.pi / reference.angular_frequency / 1e-3)
    given = SafetyLimits.derived(reference, 1e-3, displacement=1.0, velocity=2.0, force=3.0, instability_guard=False)
    assert (given.displacement, given.velocity, given.force, given.envelope_floor) == (1.0, 2.0, 3.0, math.inf)


def test_no_forcing_cannot_derive_limits() -> None:
    with pytest.raises(ParameterError, match=r"set safety\.displacement_limit"):
        reference_motion(EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, alpha_star=0.0, omega=5.0, delay=0.2))
    with pytest.raises(ParameterError, match="displacement limit must be > 0"):
        SafetyLimits(0.0, 1.0, 1.0, 1.0, 10)


def _guarded(delay: float, samples: int) -> tuple[SafetyMonitor, np.ndarray, float]:
    params = dataclasses.replace(load_parameters(CONFIG / "paper_section5.yaml"), delay=delay)
    loop = build_loop(params, 1e-3)
    run = run_closed_loop(loop.msd, loop.delay_line, loop.beam, samples)
    monitor = SafetyMonitor(SafetyLimits.derived(reference_motion(params), 1e-3))
    for k, (x, v) in enumerate(zip(run.displacement_m, run.velocity_m_per_s, strict=True)):
        if monitor.check_command(k, x, v) is not None:
            break
    assert isinstance(params, EquationParameters)
    root = rightmost_roots(SingleModeLoop(params.zeta, params.kappa, params.mu_star, params.v), delay, 1).roots[0]
    return monitor, run.displacement_m, float(root.real)


def test_guard_lets_the_stable_start_up_transient_run() -> None:
    monitor, x, growth = _guarded(0.2, 60_000)  # 60 time units: the start-up beating included
    assert growth < 0.0
    assert monitor.trip is None, monitor.trip
    peaks = monitor.guard.peaks  # it watched the whole run, start-up growth included
    assert len(peaks) == x.size // monitor.limits.window_samples and peaks[1] > 1.01 * peaks[0]


@pytest.mark.parametrize("delay", [0.9, 1.2])
def test_guard_stops_a_growing_loop_before_the_stroke_limit_at_the_roots_growth(delay: float) -> None:
    monitor, x, growth = _guarded(delay, 200_000)
    assert growth > 0.0
    trip = monitor.trip
    assert trip is not None and trip.kind == INSTABILITY, trip
    assert np.abs(x[: trip.sample + 1]).max() < monitor.limits.displacement  # before the stroke limit
    assert trip.value > monitor.limits.envelope_floor
    # promptly: at most growing_windows + 1 windows after the motion first crossed the guard's floor
    first_above = int(np.argmax(np.abs(x) > monitor.limits.envelope_floor))
    assert trip.sample - first_above <= (monitor.limits.growing_windows + 1) * monitor.limits.window_samples


def test_limits_latch_the_first_trip_and_reset_waits_for_the_condition() -> None:
    monitor = SafetyMonitor(SafetyLimits(1.0, 10.0, 5.0, math.inf, 100))
    assert monitor.check_command(0, 0.5, 1.0) is None
    trip = monitor.check_command(1, 1.5, 1.0)
    assert trip is not None and trip.kind == DISPLACEMENT and trip.value == 1.5 and trip.limit == 1.0
    assert "displacement 1.5 beyond the limit 1" in trip.reason
    assert monitor.check_command(2, 0.0, 20.0) is None  # latched: the first trip stays
    assert monitor.trip is trip
    accepted, message = monitor.reset()
    assert not accepted and "velocity 20 is still beyond 10" in message
    monitor.check_command(3, 0.2, 0.0)
    assert monitor.check_force(3, -6.0) is None and monitor.trip is trip  # still latched; but the force holds
    accepted, message = monitor.reset()
    assert not accepted and "force -6 is still beyond 5" in message
    monitor.check_force(4, 1.0)
    assert monitor.reset("the safe ramp is still running") == (False, "reset refused: the safe ramp is still running")
    accepted, message = monitor.reset()
    assert accepted and "displacement 1.5" in message and monitor.trip is None
    trip = monitor.check_force(5, 7.0)
    assert trip is not None and trip.kind == FORCE and monitor.trips == 2
    monitor.check_force(6, 0.0)
    monitor.reset()
    trip = monitor.check_command(7, 0.0, -11.0)
    assert trip is not None and trip.kind == VELOCITY
    monitor.check_command(8, 0.0, 0.0)
    monitor.reset()
    trip = monitor.stop(WATCHDOG, 9, "no interface_command from msd_node for 0.01 s")
    assert trip is not None and trip.reason.endswith("no interface_command from msd_node for 0.01 s")


def test_guard_ignores_growth_below_its_floor_and_needs_consecutive_windows() -> None:
    guard = EnvelopeGuard(floor=10.0, window_samples=4, growth_ratio=1.01, growing_windows=3)
    peaks = [1, 2, 4, 8, 8, 16, 17, 18]  # growth below the floor, a pause, then 3 growing windows above it
    results = [next((r for r in (guard.add(p if i == 0 else 0.0) for i in range(4)) if r is not None), None)
               for p in peaks]
    assert results[:7] == [None] * 7
    assert results[7] is not None and "3 windows in a row" in results[7] and "to 18," in results[7]


def test_safe_ramp_is_a_minimum_jerk_move_to_rest() -> None:
    start = Command(2.0, 1.0, 0.0, 0.0)
    ramp = SafeRamp(start, 0.0, 0.5)
    t = 2.0 + np.linspace(0.0, 0.5, 50001)
    points = [ramp.at(float(s)) for s in t]
    x = np.array([p.displacement_m for p in points])
    v = np.array([p.velocity_m_per_s for p in points])
    a = np.array([p.acceleration_m_per_s2 for p in points])
    assert (x[0], v[0], a[0]) == (1.0, 0.0, 0.0)
    assert abs(x[-1]) < 1e-12 and abs(v[-1]) < 1e-9 and abs(a[-1]) < 1e-6
    np.testing.assert_allclose(np.gradient(x, t), v, atol=1e-3)  # consistent derivatives
    np.testing.assert_allclose(np.gradient(v, t), a, atol=2e-2)
    assert np.abs(v).max() == pytest.approx(1.875 / 0.5, rel=1e-6)  # 1.875 |dx| / T
    assert np.abs(a).max() == pytest.approx(5.7735 / 0.25, rel=1e-3)  # 5.77 |dx| / T^2
    assert ramp.at(10.0) == Command(10.0, 0.0, 0.0, 0.0) and ramp.done(2.5) and not ramp.done(2.49)
    moving = SafeRamp(Command(0.0, 0.0, 1.0, 0.0), 0.0, 1.0)  # from a velocity: overshoot 0.198 v0 T at most
    overshoot = max(moving.at(s).displacement_m for s in np.linspace(0.0, 1.0, 10001))
    assert overshoot == pytest.approx(0.19753, rel=1e-3)
    with pytest.raises(ValueError, match="duration"):
        SafeRamp(start, 0.0, 0.0)


def test_after_the_stream_ended_the_last_values_no_longer_block_a_reset() -> None:
    monitor = SafetyMonitor(SafetyLimits(1.0, 10.0, 5.0, math.inf, 100))
    monitor.check_command(0, 2.0, 0.0)
    monitor.check_force(0, 9.0)
    assert not monitor.reset()[0]  # the displacement (and the force) are still beyond their limits
    monitor.stream_ended()  # the run is over: a managed node's next run starts from rest
    accepted, message = monitor.reset()
    assert accepted and "displacement 2" in message and monitor.blocking_condition() is None


def test_envelope_guard_shares_its_window_with_a_compiled_caller() -> None:
    """A compiled caller (rtds_common.compiled_hop) adds the samples inside a window to the guard's own window
    array with the guard's kernel and leaves each window's last sample (``window_completes``) to ``add``: the
    windows and peaks come out as if ``add`` had seen every sample."""
    whole, split = EnvelopeGuard(0.1, 10, 1.01, 3), EnvelopeGuard(0.1, 10, 1.01, 3)
    samples = [0.2 * math.sin(0.7 * k) * 1.05 ** (k // 10) for k in range(200)]
    handed_over = 0
    for x in samples:
        whole.add(x)
        if window_completes(split.window, split.window_samples):
            split.add(x)
        else:
            assert window_accumulate(split.window, split.window_samples, abs(x)) == -1.0
            handed_over += 1
    assert handed_over == 180
    assert split.peaks == whole.peaks and len(whole.peaks) == 20
    np.testing.assert_array_equal(split.window, whole.window)


def test_the_limit_kernels_decide_as_the_monitor_reports() -> None:
    """``motion_crossing`` and ``force_crossed`` (the kernels the compiled hop calls) are the monitor's checks."""
    limits = np.array([1.0, 10.0, 5.0])
    assert motion_crossing(limits, 1.0, 10.0) == NO_CROSSING  # at the limit: within
    assert motion_crossing(limits, -1.0000001, 0.0) == DISPLACEMENT_CROSSED
    assert motion_crossing(limits, 2.0, 20.0) == DISPLACEMENT_CROSSED  # displacement first
    assert motion_crossing(limits, 0.5, -10.5) == VELOCITY_CROSSED
    assert force_crossed(limits, -5.0001) and not force_crossed(limits, 5.0)
    monitor = SafetyMonitor(SafetyLimits(1.0, 10.0, 5.0, math.inf, 100))
    np.testing.assert_array_equal(monitor.limit_values, limits)
    trip = monitor.check_command(7, 0.5, -10.5)
    assert trip is not None and trip.kind == VELOCITY and trip.sample == 7
    assert (monitor.last_displacement, monitor.last_velocity) == (0.5, -10.5)
