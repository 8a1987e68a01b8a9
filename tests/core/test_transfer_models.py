"""Delay profiles (jitter, trace) and sample loss of the transfer system (rtds_core.transfer_models)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.parameters import EquationParameters, load_parameters
from rtds_core.steppers import DelayLine
from rtds_core.transfer_models import DelayProfile, Resequencer, SampleLoss, SampleReordering, read_delay_trace

CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"
H = 1e-3


def test_jitter_is_bounded_seeded_and_order_independent() -> None:
    profile = DelayProfile("jitter", 0.017, H, jitter_s=0.002, seed=7)
    values = np.array([profile.delay_at(k) for k in range(1, 20001)])
    assert values.min() >= 0.015 and values.max() <= 0.019
    assert values.min() < 0.0151 and values.max() > 0.0189  # it does use its range
    assert abs(values.mean() - 0.017) < 2e-5
    again = DelayProfile("jitter", 0.017, H, jitter_s=0.002, seed=7)
    assert again.delay_at(15000) == values[14999]  # asked out of order: the same value
    assert again.delay_at(3) == values[2]
    other = DelayProfile("jitter", 0.017, H, jitter_s=0.002, seed=8)
    assert other.delay_at(3) != values[2]
    assert profile.min_whole_samples == 15


def test_jitter_below_one_sample_is_refused() -> None:
    with pytest.raises(ValueError, match="below one sample period"):
        DelayProfile("jitter", 0.002, H, jitter_s=0.0015)


def test_trace_is_interpolated_and_held(tmp_path: Path) -> None:
    trace = tmp_path / "delay.txt"
    trace.write_text("# time delay\n0.0 0.010\n1.0, 0.020\n\n2.0 0.015  # settles\n")
    times, delays = read_delay_trace(trace)
    assert times.tolist() == [0.0, 1.0, 2.0] and delays.tolist() == [0.010, 0.020, 0.015]
    profile = DelayProfile("trace", 0.017, H, trace_file=trace)
    assert profile.delay_at(500) == pytest.approx(0.015)
    assert profile.delay_at(1500) == pytest.approx(0.0175)
    assert profile.delay_at(10000) == pytest.approx(0.015)
    assert (profile.min_delay_s, profile.max_delay_s) == (0.010, 0.020)


@pytest.mark.parametrize(("content", "message"), [
    ("0 0.01\n0 0.02\n", "increase"), ("0 0.01 3\n", "expected"), ("a b\n", "not numbers"), ("", "no rows"),
    ("0 0.0001\n", "below one sample")])
def test_bad_traces_are_refused_with_the_reason(tmp_path: Path, content: str, message: str) -> None:
    trace = tmp_path / "bad.txt"
    trace.write_text(content)
    with pytest.raises(ValueError, match=message):
        DelayProfile("trace", 0.017, H, trace_file=trace)


def test_loss_rate_and_the_two_policies() -> None:
    loss = SampleLoss(0.1, 3, "hold", H)
    lost = [k for k in range(1, 20001) if loss.lost(k)]
    assert len(lost) == pytest.approx(2000, abs=150)
    k = lost[0]
    for policy, expected in (("hold", (1.0, 0.0, 0.0)), ("extrapolate", (1.0 + H * 2.0 + 0.5 * H * H * 3.0,
                                                                           2.0 + H * 3.0, 3.0))):
        model = SampleLoss(0.1, 3, policy, H)
        model.pass_values(k - 1, 1.0, 2.0, 3.0)
        assert model.pass_values(k, 9.0, 9.0, 9.0) == pytest.approx(expected)
        assert model.dropped == 1
    assert not SampleLoss(0.5, 3, "hold", H).lost(0)  # sample 0 is never lost
    with pytest.raises(ValueError, match="missing_sample"):
        SampleLoss(0.1, 3, "guess", H)


def _section5(delay: float) -> EquationParameters:
    params = load_parameters(CONFIG / "paper_section5.yaml")
    assert isinstance(params, EquationParameters)
    return dataclasses.replace(params, delay=delay)


def test_small_jitter_stays_close_to_the_constant_delay_loop_and_zero_jitter_is_the_same() -> None:
    """At tau = 0.2 (stable): jitter of +-1 sample changes the response by much less than its amplitude; a
    jitter of 0 (the jitter code path) is the constant-delay loop bit for bit."""
    loop = build_loop(_section5(0.2), H)
    plain = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 20000)
    for jitter, bound in ((0.0, 0.0), (0.001, 0.05)):
        line = DelayLine(0.2, H, extra_history_samples=8)
        profile = DelayProfile("jitter", 0.2, H, jitter_s=jitter, seed=1)
        run = run_closed_loop(loop.msd, line, loop.beam, 20000, delay_profile=profile)
        difference = float(np.max(np.abs(run.displacement_m - plain.displacement_m)))
        print(f"jitter {jitter}: max difference {difference:.3e} of amplitude {np.abs(plain.displacement_m).max():.3f}")
        if bound == 0.0:
            assert difference == 0.0
        else:
            assert 0.0 < difference < bound * float(np.abs(plain.displacement_m).max())


def test_lost_samples_change_the_run_and_are_counted() -> None:
    loop = build_loop(_section5(0.2), H)
    plain = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 5000)
    for policy in ("hold", "extrapolate"):
        loss = SampleLoss(0.01, 5, policy, H)
        run = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 5000, loss=loss)
        expected = sum(loss.lost(k) for k in range(1, 5001))
        assert loss.dropped == expected > 20
        assert not np.array_equal(run.displacement_m, plain.displacement_m)
        assert math.isfinite(float(np.abs(run.displacement_m).max()))


def test_a_delay_line_too_short_for_the_profile_is_refused() -> None:
    loop = build_loop(_section5(0.2), H)
    with pytest.raises(ValueError, match="extra_history_samples"):
        run_closed_loop(loop.msd, DelayLine(0.2, H), loop.beam, 100,
                        delay_profile=DelayProfile("jitter", 0.2, H, jitter_s=0.1))


def test_actuator_limits_pass_inside_clip_outside_and_count() -> None:
    from rtds_core.compensation import ActuatorLimits

    limits = ActuatorLimits(stroke_m=0.01, velocity_m_per_s=0.5, acceleration_m_per_s2=20.0)
    assert limits.apply_values(0.005, -0.3, 10.0) == (0.005, -0.3, 10.0)
    assert limits.apply_values(-0.02, -0.3, 10.0) == (-0.01, 0.0, 0.0)  # at the end stop
    assert limits.apply_values(0.0, 0.7, -30.0) == (0.0, 0.5, -20.0)
    assert (limits.stroke_hits, limits.velocity_hits, limits.acceleration_hits) == (1, 1, 1)
    limits.reset()
    assert limits.stroke_hits == 0
    assert ActuatorLimits().apply_values(1e9, 1e9, 1e9) == (1e9, 1e9, 1e9)  # 0 = no limit


def test_a_stroke_limit_bounds_an_unstable_loop_at_the_end_stop() -> None:
    from rtds_core.compensation import ActuatorLimits

    loop = build_loop(_section5(0.9), H)
    limits = ActuatorLimits(stroke_m=0.5)
    run = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 20000, limits=limits)
    assert np.abs(run.delayed_displacement_m).max() == 0.5
    assert limits.stroke_hits > 100
    unlimited = run_closed_loop(loop.msd, loop.delay_line, loop.beam, 20000)
    assert np.abs(unlimited.delayed_displacement_m).max() > 5.0


def test_reordering_swaps_neighbours_at_the_seeded_rate_and_loses_nothing() -> None:
    reordering: SampleReordering[int] = SampleReordering(0.1, 7)
    delivered = [index for k in range(20_000) for index, _ in reordering.deliver(k, k)] + \
        [index for index, _ in reordering.flush()]
    assert sorted(delivered) == list(range(20_000))  # every command, once
    swaps = [i for i in range(1, len(delivered)) if delivered[i] < delivered[i - 1]]
    assert len(swaps) == reordering.swapped
    for i in swaps:  # each a swap of neighbours: k + 1 delivered just before k
        assert delivered[i - 1] == delivered[i] + 1
    # a swap at k (u_k < p) blocks one at k + 1: the rate is p / (1 + p) per command, ~9.1 % here
    assert reordering.swapped / 20_000 == pytest.approx(0.1 / 1.1, rel=0.1)
    again: SampleReordering[int] = SampleReordering(0.1, 7)
    repeated = [index for k in range(20_000) for index, _ in again.deliver(k, k)] + [i for i, _ in again.flush()]
    assert repeated == delivered  # the same seed: the same order
    assert not reordering.held_back(0)  # sample 0 (the run's start) is never held back


def test_resequencer_restores_the_order_and_refuses_old_or_far_ahead_commands() -> None:
    resequencer: Resequencer[str] = Resequencer(depth=2)
    assert resequencer.accept(0, "a") == [(0, "a")]
    assert resequencer.accept(2, "c") == []  # ahead of 1: kept
    assert resequencer.waiting == 1
    assert resequencer.accept(2, "c'") is None  # a second one for a kept sample
    assert resequencer.accept(4, "e") is None  # beyond the depth (next 1 + 2 = 3)
    assert resequencer.accept(1, "b") == [(1, "b"), (2, "c")]
    assert resequencer.resequenced == 1 and resequencer.next_index == 3 and resequencer.waiting == 0
    assert resequencer.accept(1, "b") is None and resequencer.accept(0, "a") is None  # repeated or older
    with pytest.raises(ValueError, match="depth"):
        Resequencer(-1)


def test_a_reordered_stream_resequenced_is_the_original_stream() -> None:
    reordering: SampleReordering[int] = SampleReordering(0.3, 3)
    resequencer: Resequencer[int] = Resequencer(depth=1)
    out: list[int] = []
    for k in range(5000):
        for index, item in reordering.deliver(k, k):
            ready = resequencer.accept(index, item)
            assert ready is not None
            out += [i for i, _ in ready]
    for index, item in reordering.flush():
        out += [i for i, _ in resequencer.accept(index, item) or []]
    assert out == list(range(5000)) and resequencer.resequenced == reordering.swapped > 0
