"""Real-time tick scheduling of the loop nodes: deadline-driven ticks on the node's wall clock, and their statistics.

Ticks fall at t0 + k h on ``LoopNode.wall_ns`` (no drift accumulates); between deadlines the timer serves the node's
subscriptions, so a node waiting for its next tick still takes its input.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rtds_common.clock_sync import NS

if TYPE_CHECKING:
    from rtds_common.loop_node import LoopNode


def percentiles(values: Sequence[float] | np.ndarray, scale: float = 1.0) -> dict[str, float]:
    """p50/p99/max of a sample (empty -> NaNs), multiplied by scale."""
    data = np.asarray(values, dtype=np.float64) * scale
    if data.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(data, 50)), "p99": float(np.percentile(data, 99)), "max": float(data.max())}


class TickTimer:
    """Deadline-driven ticks t0 + k h on the node's wall clock (``LoopNode.wall_ns``): no drift accumulates.

    ``wait(k)`` serves the node's subscriptions until the deadline of tick k, then returns the lateness
    (ns). Statistics: lateness of every tick, |period - h| between consecutive ticks, overruns (ticks
    that started more than one period late).
    """

    def __init__(self, node: LoopNode, epoch_ns: int) -> None:
        self.node = node
        self.epoch_ns = epoch_ns
        self.period_ns = node.sample_period_ns
        #: the last part of each wait is a busy poll of the subscriptions (parameter realtime.busy_poll_s)
        self.busy_tail_ns = round(float(node.options["realtime.busy_poll_s"]) * NS)
        #: the node's clock minus the clock the epoch is on (the transfer node: its offset to the MSD's clock),
        #: added to every deadline
        self.offset_ns = 0
        self.lateness_ns: list[int] = []
        self.periods_ns: list[int] = []
        self.overruns = 0
        self._previous: int | None = None
        self._jump_tick: int | None = None  # fault injection: at this tick the node's clock steps by _jump_ns
        self._jump_ns = 0

    def step_clock(self, at_tick: int, jump_ns: int) -> None:
        """Fault injection: at tick ``at_tick`` the node's wall clock steps ``jump_ns`` ahead (an NTP step of this
        host's clock: every deadline from then on looks that much nearer, every stamp and time measured is that
        much later)."""
        self._jump_tick, self._jump_ns = at_tick, jump_ns

    def _now(self, k: int) -> int:
        if self._jump_tick is not None and k >= self._jump_tick:
            self.node.clock_error_ns += self._jump_ns
            self._jump_tick = None
        return self.node.wall_ns()

    def deadline(self, k: int) -> int:
        return self.epoch_ns + k * self.period_ns + self.offset_ns

    def wait(self, k: int) -> int | None:
        """Block until tick k's deadline (serving messages); None if shut down meanwhile."""
        deadline = self.deadline(k)
        if deadline - self._now(k) <= 0 and not self.node.loop.spin_once(0.0):
            return None  # late: still take what has arrived (a late node must not ignore its input)
        while True:
            remaining = deadline - self._now(k)
            if remaining <= 0:
                break
            timeout = (remaining - self.busy_tail_ns) / NS if remaining > self.busy_tail_ns else 0.0
            if not self.node.loop.spin_once(timeout):
                return None
        now = self._now(k)
        lateness = now - deadline
        self.lateness_ns.append(lateness)
        if lateness > self.period_ns:
            self.overruns += 1
        if self._previous is not None:
            self.periods_ns.append(now - self._previous)
        self._previous = now
        return lateness

    def summary(self) -> dict[str, float]:
        lateness = np.asarray(self.lateness_ns, dtype=np.float64)
        values: dict[str, float] = {
            "ticks": float(lateness.size),
            "on_time_fraction": float(np.mean(lateness <= self.period_ns)) if lateness.size else float("nan"),
            "overruns": float(self.overruns),
        }
        jitter = np.abs(np.asarray(self.periods_ns, dtype=np.float64) - self.period_ns)
        for key, stats in (("period_jitter_ms", percentiles(jitter, 1e-6)),
                           ("lateness_ms", percentiles(lateness, 1e-6))):
            for name, value in stats.items():
                values[f"{key}.{name}"] = value
        return values
