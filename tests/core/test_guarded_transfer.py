"""rtds_core.guarded_transfer through run_closed_loop(..., safety=...): the safety decisions of the reference loop.

Every expected figure comes from the plain loop (no safety) and the stepped graph's rounds worked out by hand:
command 0 releases samples 1..d, each later round of d commands releases the next d, so a trip in command k
comes after samples up to ceil(k / d) d were released.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rtds_core.closed_loop import LoopTrajectory, build_loop, run_closed_loop
from rtds_core.compensation import PolynomialPredictor
from rtds_core.guarded_transfer import GuardedTransfer, SafeStopSettings
from rtds_core.parameters import ExperimentParameters, load_parameters
from rtds_core.safety import DISPLACEMENT, FORCE, VELOCITY, SafeRamp, SafetyLimits, reference_motion
from rtds_core.steppers import Command, DelayLine
from rtds_core.transfer_system import TransferSystem

CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"
H = 1e-3
FIELDS = ("time_s", "displacement_m", "velocity_m_per_s", "acceleration_m_per_s2", "delayed_displacement_m",
          "delayed_velocity_m_per_s", "delayed_acceleration_m_per_s2", "force_n")


def _params(delay_s: float) -> ExperimentParameters:
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    assert isinstance(params, ExperimentParameters)
    return dataclasses.replace(params, delay_s=delay_s)


def _run(delay_s: float, samples: int, safety: SafeStopSettings | None, **parts: object) -> LoopTrajectory:
    loop = build_loop(_params(delay_s), H)
    return run_closed_loop(loop.msd, loop.delay_line, loop.beam, samples, safety=safety, **parts)  # type: ignore[arg-type]


def _settings(delay_s: float, **limits: float) -> SafeStopSettings:
    motion = reference_motion(_params(delay_s))
    return SafeStopSettings(SafetyLimits.derived(motion, H, **limits), 0.0, 2.0 / motion.angular_frequency)


@pytest.mark.parametrize("delay_s", [0.001, 0.017, 0.0125])
def test_a_run_that_never_trips_is_the_plain_loop_bit_for_bit(delay_s: float) -> None:
    plain = _run(delay_s, 4000, None)
    guarded = _run(delay_s, 4000, _settings(delay_s))
    assert guarded.stop is None
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(guarded, field), getattr(plain, field), err_msg=field)


def test_the_adaptive_predictor_sees_the_same_actuator_in_rounds() -> None:
    plain = _run(0.017, 3000, None, predictor=PolynomialPredictor(1, 0.017, 5, H, 0.2, 0.068))
    guarded = _run(0.017, 3000, _settings(0.017, displacement=0.01, velocity=1.0, force=100.0),
                   predictor=PolynomialPredictor(1, 0.017, 5, H, 0.2, 0.068))
    assert guarded.stop is None and np.all(np.isfinite(plain.delayed_displacement_m))
    np.testing.assert_array_equal(guarded.delayed_displacement_m, plain.delayed_displacement_m)
    np.testing.assert_array_equal(guarded.displacement_m, plain.displacement_m)


@pytest.mark.parametrize(("delay_s", "kind", "limit"),
                         [(0.017, DISPLACEMENT, 0.0015), (0.0125, DISPLACEMENT, 0.0015), (0.001, DISPLACEMENT, 0.0015),
                          (0.017, VELOCITY, 0.02), (0.017, FORCE, 0.4)])
def test_a_limit_crossing_stops_at_its_sample_and_ramps_from_the_last_forwarded_motion(delay_s: float, kind: str,
                                                                                      limit: float) -> None:
    samples = 5000
    plain = _run(delay_s, samples, None)
    guarded = _run(delay_s, samples, _settings(delay_s, **{kind: limit}))
    assert guarded.stop is not None
    # the first crossing in the plain loop: the force F_k is checked before command k
    values = {DISPLACEMENT: plain.displacement_m, VELOCITY: plain.velocity_m_per_s, FORCE: plain.force_n}[kind]
    trip = int(np.argmax(np.abs(values) > limit))
    assert trip > 0
    assert (guarded.stop.trip.kind, guarded.stop.trip.sample) == (kind, trip)
    d = int(delay_s / H + 1e-9)
    forwarded = math.ceil(trip / d) * d
    assert guarded.stop.forwarded == forwarded
    # up to the last forwarded sample the plain loop (the MSD stops at the ramp's first force)
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(guarded, field), getattr(plain, field)[:forwarded + 1], err_msg=field)
    start = Command(forwarded * H, float(plain.delayed_displacement_m[forwarded]),
                    float(plain.delayed_velocity_m_per_s[forwarded]),
                    float(plain.delayed_acceleration_m_per_s2[forwarded]))
    duration = _settings(delay_s).ramp_duration_s
    ramp = SafeRamp(start, 0.0, duration)
    count = math.ceil(duration / H - 1e-9)
    assert len(guarded.stop.ramp) == count
    assert list(guarded.stop.ramp) == [ramp.at((forwarded + i) * H) for i in range(1, count + 1)]
    assert guarded.stop.ramp[-1] == Command((forwarded + count) * H, 0.0, 0.0, 0.0)


def test_an_actuator_motion_beyond_the_limit_is_never_sent() -> None:
    """The chain's output is checked as well: a predictor overshooting the displacement limit trips on the
    sample it would have sent, and nothing from it on goes to the actuator."""
    line = DelayLine(0.003, H)
    transfer = TransferSystem(line, PolynomialPredictor(2, 0.003, 1, H))
    limits = SafetyLimits(1.0, 1e4, 1e3, math.inf, 10)
    guarded = GuardedTransfer.from_settings(transfer, SafeStopSettings(limits, 0.0, 0.01))
    for k in range(4):  # a ramp in x at 0.3 per sample: within the limit, the prediction 3 samples ahead is not
        assert guarded.admit(k, 0.3 * k, 300.0, 0.0, 0.0) is None
    released, trip = guarded.release_up_to(guarded.pushed + transfer.lookahead)
    assert trip is not None and trip.kind == DISPLACEMENT and trip.detail.startswith("actuator displacement")
    assert all(abs(c.displacement_m) <= 1.0 for c in released)
    assert guarded.released == trip.sample - 1 == len(released)
    guarded.start_ramp()
    first, ramp = guarded.ramp_commands()
    assert first == trip.sample and ramp[-1].displacement_m == 0.0
    assert guarded.ramp_running() is False and guarded.admit(10, 5.0, 0.0, 0.0) is None  # stopped: checked only
    assert guarded.pushed == 3
