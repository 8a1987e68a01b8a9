"""The MISS rule of the benchmark verdicts, in one place (pure functions, no ROS, no processes).

A benchmark figure is a PASS only when its goal is met **and** every run it describes finished cleanly. A run
stopped early (a watchdog, the safety monitor, a timeout), one with a nonzero exit status, a missing final
status or an incomplete recording gives a figure of a part of a run, which cannot show that the goal holds for
a whole one: its row is a MISS, and the summary row names why (``incomplete_reason``, ``with_reasons``).
Where runs were tried at more than one watchdog setting, the row says how many finished at each
(``completion_by_watchdog``), so that a host that cannot keep the default watchdog shows as such.

bench_graph.py's renderer uses these; tests/bench/test_verdicts.py checks them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

PASS, MISS = "PASS", "MISS"


def incomplete_reason(run: Mapping[str, Any]) -> str | None:
    """Why one run did not finish cleanly, as one line; None when it did.

    ``run`` is what a bench script keeps of a run: an ``rtds_experiment`` summary, a bench_graph ``run_nodes``
    result, or the figures taken from either (keys ``ok``, and when not ok any of ``error``, ``stop_reason``,
    ``exit_codes``, ``recording``, ``missing_statuses``). A run without ``ok: true`` is never complete."""
    if run.get("ok") is True and not run.get("error") and not run.get("stop_reason"):
        return None
    reasons: list[str] = []
    for key in ("error", "stop_reason"):
        if run.get(key):
            reasons.append(str(run[key]))
    exits = [f"{name} exit {code}" for name, code in (run.get("exit_codes") or {}).items() if code not in (0, None)]
    if exits:
        reasons.append("nonzero exit: " + ", ".join(exits))
    recording = run.get("recording") or {}
    missing = {key: value for key, value in recording.items() if key.startswith("missing") and value}
    if missing or recording.get("complete") is False:
        reasons.append("incomplete recording" + (": " + ", ".join(f"{k} {v}" for k, v in missing.items())
                                                 if missing else ""))
    if run.get("missing_statuses"):
        reasons.append("no final status from " + ", ".join(map(str, run["missing_statuses"])))
    return "; ".join(dict.fromkeys(reasons)) or "did not finish cleanly"


def status(goal_met: bool, runs: Iterable[Mapping[str, Any]]) -> str:
    """PASS when the goal is met and every run is complete (``incomplete_reason`` None), else MISS. A figure that
    is not a number (NaN) does not meet a goal: the caller's comparison is False for it."""
    return PASS if goal_met and all(incomplete_reason(run) is None for run in runs) else MISS


def with_reasons(measured: str, runs: Sequence[Mapping[str, Any]], label: str = "") -> str:
    """``measured`` followed by the runs that did not finish cleanly and why (distinct reasons, counted), for the
    summary row; ``measured`` unchanged when every run is complete."""
    reasons: dict[str, int] = {}
    for run in runs:
        reason = incomplete_reason(run)
        if reason is not None:
            reasons[reason] = reasons.get(reason, 0) + 1
    if not reasons:
        return measured
    incomplete = sum(reasons.values())
    listed = "; ".join(f"{reason}" + (f" (x{count})" if count > 1 else "") for reason, count in reasons.items())
    return (f"{measured}; MISS: {label + ' ' if label else ''}{incomplete} of {len(runs)} runs did not finish "
            f"cleanly ({listed})")


def watchdog_label(watchdog_s: float | None) -> str:
    """"10 ms" for 0.01 s; "the nodes' default" when not known."""
    if watchdog_s is None or not math.isfinite(watchdog_s):
        return "the nodes' default"
    return f"{watchdog_s * 1e3:g} ms"


def completion_by_watchdog(runs: Sequence[Mapping[str, Any]]) -> str:
    """How many of ``runs`` finished cleanly at each watchdog setting tried (each run's ``watchdog_s``), in the
    order the settings were first tried: "watchdog 10 ms: 0 of 2 complete, 250 ms: 1 of 1"."""
    counts: dict[str, list[int]] = {}
    for run in runs:
        cell = counts.setdefault(watchdog_label(run.get("watchdog_s")), [0, 0])
        cell[0] += int(incomplete_reason(run) is None)
        cell[1] += 1
    return "watchdog " + ", ".join(f"{label}: {done} of {total} complete" for label, (done, total) in counts.items())
