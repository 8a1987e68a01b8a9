"""The offset between two hosts' clocks from two-way time-stamp exchanges (NTP's on-wire calculation).

One exchange between a requester A and a responder B: t1 = A sends the request (A's clock), t2 = B receives
it (B's clock), t3 = B sends the reply (B's clock), t4 = A receives the reply (A's clock). With the request
taking a >= 0 and the reply b >= 0 (true time), and o = A's clock minus B's clock:

    t2 - t1 = a - o,   t4 - t3 = b + o   =>   o = ((t1 - t2) + (t4 - t3)) / 2 - (b - a) / 2.

So the offset estimate theta = ((t1 - t2) + (t4 - t3)) / 2 is within delta / 2 of the true offset, where
delta = a + b = (t4 - t1) - (t3 - t2) is the round trip less B's turnaround; this holds whatever the asymmetry
of the two paths (|b - a| <= a + b). Every exchange thus gives an interval [theta - delta/2, theta + delta/2]
that contains the offset.

``ClockOffsetFilter`` keeps the intervals of the last ``window`` exchanges and takes the narrowest one (the
newest of equals) as the estimate, half its width as the uncertainty: NTP's clock filter, the exchange least
disturbed by queueing. An exchange whose interval does not meet the estimate's proves that the offset changed (a
clock step, or a drift beyond the bounds): the older exchanges are dropped and it is counted as a step. With a
drift within the bounds the estimate is that of an exchange up to one window old: at 1 ppm, 16 exchanges 0.1 s
apart, 1.6 us. (The intersection of the window's intervals would be narrower, but it is only valid for an offset
that did not move at all within the window; under a drift it claims a certainty it does not have.)
Times are integer ns of each host's wall clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

DEFAULT_WINDOW = 16


@dataclass(frozen=True)
class OffsetInterval:
    """What one exchange proves: the offset (requester's clock minus responder's, ns) lies in [low_ns, high_ns]."""

    low_ns: int
    high_ns: int

    @property
    def offset_ns(self) -> float:
        return (self.low_ns + self.high_ns) / 2

    @property
    def uncertainty_ns(self) -> float:
        return (self.high_ns - self.low_ns) / 2


def exchange_interval(t1_ns: int, t2_ns: int, t3_ns: int, t4_ns: int) -> OffsetInterval | None:
    """The interval of one exchange (module doc); None when its times are impossible (the turnaround longer than
    the round trip: a clock changed during the exchange, or the times do not belong together)."""
    delta = (t4_ns - t1_ns) - (t3_ns - t2_ns)
    if delta < 0 or t3_ns < t2_ns:
        return None
    twice_theta = (t1_ns - t2_ns) + (t4_ns - t3_ns)
    return OffsetInterval((twice_theta - delta) // 2, -((-(twice_theta + delta)) // 2))  # rounded outwards


@dataclass(frozen=True)
class OffsetEstimate:
    """The requester's clock minus the responder's (ns), its uncertainty (the offset lies within +- of it), and
    how many exchanges the window holds."""

    offset_ns: float
    uncertainty_ns: float
    exchanges: int


class ClockOffsetFilter:
    """Offset estimate from the last ``window`` exchanges with one peer (module doc)."""

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._intervals: deque[OffsetInterval] = deque(maxlen=window)
        self.exchanges = 0  # exchanges accepted in all
        self.rejected = 0  # ... with impossible times
        self.steps = 0  # times an exchange contradicted the ones before (the offset changed)
        self._best: OffsetInterval | None = None
        self._estimate: OffsetEstimate | None = None

    def add(self, t1_ns: int, t2_ns: int, t3_ns: int, t4_ns: int) -> OffsetEstimate | None:
        """One exchange; returns the new estimate (None only while no exchange was accepted)."""
        interval = exchange_interval(t1_ns, t2_ns, t3_ns, t4_ns)
        if interval is None:
            self.rejected += 1
            return self._estimate
        self.exchanges += 1
        best = self._best
        if best is not None and (interval.high_ns < best.low_ns or interval.low_ns > best.high_ns):
            self._intervals.clear()  # disjoint: the offset is no longer what it was
            self.steps += 1
        self._intervals.append(interval)
        self._best = min(reversed(self._intervals), key=lambda i: i.high_ns - i.low_ns)  # the newest of equals
        self._estimate = OffsetEstimate(self._best.offset_ns, self._best.uncertainty_ns, len(self._intervals))
        return self._estimate

    @property
    def estimate(self) -> OffsetEstimate | None:
        return self._estimate
