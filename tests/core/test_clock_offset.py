"""The clock-offset estimator (rtds_core.clock_offset) on synthetic exchanges with a known offset and jitter."""

from __future__ import annotations

import numpy as np
import pytest

from rtds_core.clock_offset import ClockOffsetFilter, exchange_interval

US = 1_000


def exchange(true_send_ns: int, offset_ns: int, request_ns: int, turnaround_ns: int,
             reply_ns: int) -> tuple[int, int, int, int]:
    """t1..t4 of one exchange: the requester's clock reads true time + offset_ns, the responder's true time."""
    t1 = true_send_ns + offset_ns
    t2 = true_send_ns + request_ns
    t3 = t2 + turnaround_ns
    t4 = t3 + reply_ns + offset_ns
    return t1, t2, t3, t4


def test_a_symmetric_exchange_gives_the_offset_and_half_the_round_trip_less_the_turnaround() -> None:
    interval = exchange_interval(*exchange(10**18, 5_000 * US, 80 * US, 300 * US, 80 * US))
    assert interval is not None
    assert interval.offset_ns == 5_000 * US
    assert interval.uncertainty_ns == 80 * US  # (80 + 80) / 2: the 300 us turnaround does not count


def test_an_asymmetric_exchange_is_off_by_half_the_asymmetry_and_still_within_its_bound() -> None:
    interval = exchange_interval(*exchange(10**18, -5_000 * US, 30 * US, 10 * US, 230 * US))
    assert interval is not None
    assert interval.offset_ns == -5_000 * US + 100 * US  # offset + (reply - request) / 2
    assert interval.uncertainty_ns == 130 * US
    assert interval.low_ns <= -5_000 * US <= interval.high_ns


def test_impossible_times_are_rejected() -> None:
    t1, t2, t3, t4 = exchange(10**18, 0, 50 * US, 500 * US, 50 * US)
    assert exchange_interval(t1, t2, t3, t1 + 100 * US) is None  # the turnaround is longer than the round trip
    assert exchange_interval(t1, t3, t2, t4) is None  # replied before it was received
    clock = ClockOffsetFilter()
    assert clock.add(t1, t2, t3, t1 + 100 * US) is None
    assert clock.rejected == 1 and clock.exchanges == 0


@pytest.mark.parametrize("offset_ns", [5_000 * US, -5_000 * US, 0, 123_456_789])
def test_jittered_exchanges_bound_the_offset_and_the_bound_narrows(offset_ns: int) -> None:
    rng = np.random.default_rng(7)
    clock = ClockOffsetFilter(window=16)
    single_best = np.inf
    t = 1_700_000_000 * 10**9
    for i in range(200):
        # one-way delays: 40 us floor + exponential jitter (mean 150 us), independent each way; turnaround 0-2 ms
        request, reply = (int(40 * US + rng.exponential(150 * US)) for _ in range(2))
        turnaround = int(rng.uniform(0, 2_000 * US))
        times = exchange(t + i * 100_000 * US, offset_ns, request, turnaround, reply)
        estimate = clock.add(*times)
        assert estimate is not None
        single = exchange_interval(*times)
        assert single is not None
        single_best = min(single_best, single.uncertainty_ns)
        # the offset is always inside the bound
        assert abs(estimate.offset_ns - offset_ns) <= estimate.uncertainty_ns
    assert clock.steps == 0 and clock.exchanges == 200
    final = clock.estimate
    assert final is not None and final.exchanges == 16
    assert final.uncertainty_ns >= 40 * US  # the floor: half the two one-way delays' 80 us
    assert final.uncertainty_ns < 100 * US  # the filter takes the least disturbed of its 16 exchanges
    print(f"offset {offset_ns} ns: estimate error {final.offset_ns - offset_ns:.0f} ns, "
          f"uncertainty {final.uncertainty_ns:.0f} ns (best single exchange {single_best:.0f} ns)")


def test_a_step_of_the_offset_is_followed_at_the_first_exchange_that_contradicts_the_old_one() -> None:
    clock = ClockOffsetFilter(window=16)
    t = 10**18
    for i in range(20):
        clock.add(*exchange(t + i * 100_000 * US, 0, 60 * US, 20 * US, 70 * US))
    before = clock.estimate
    assert before is not None and abs(before.offset_ns) <= before.uncertainty_ns
    after = clock.add(*exchange(t + 20 * 100_000 * US, 5_000 * US, 60 * US, 20 * US, 70 * US))
    assert after is not None and clock.steps == 1 and after.exchanges == 1
    assert abs(after.offset_ns - 5_000 * US) <= after.uncertainty_ns


def test_a_drift_beyond_the_bounds_is_followed_too() -> None:
    clock = ClockOffsetFilter(window=4)
    t = 10**18
    for i in range(100):  # 12 us per exchange: beyond the +-5 us of each exchange
        offset = 12 * US * i
        estimate = clock.add(*exchange(t + i * 100_000 * US, offset, 5 * US, 1 * US, 5 * US))
        assert estimate is not None and abs(estimate.offset_ns - offset) <= estimate.uncertainty_ns
    assert clock.steps == 99


def test_the_window_must_hold_an_exchange() -> None:
    with pytest.raises(ValueError, match="window"):
        ClockOffsetFilter(window=0)
