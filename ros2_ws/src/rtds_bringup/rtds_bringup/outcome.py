"""The outcome of a run, from its summary (rtds_experiment's summary.json): ok or not, why it stopped, what
to do next, and how many of the planned samples the test ran. No ROS: a pure function of the summary, so
that every failure path is tested on summaries and the terminal's last line says the same as ``--json``.

The reason is the cause, not its consequences: a killed node before the other nodes' watchdogs, the
transfer node's emergency stop before the MSD's "stopped by the transfer node's emergency stop".
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

ERROR_LEVEL = "2"  # diagnostic_msgs/DiagnosticStatus.ERROR, as the summary holds status levels (strings)


@dataclass(frozen=True)
class Outcome:
    """``ok``; ``stop_reason``: one line, None for a complete run; ``next_step``: one line or None;
    ``samples_done``: samples the loop ran before it stopped (the emergency stop's sample when the transfer
    node tripped, else the MSD's count); ``samples_planned``: duration / sample period (None: not known,
    e.g. an attached graph whose MSD did not report)."""

    ok: bool
    stop_reason: str | None
    next_step: str | None
    samples_done: int
    samples_planned: int | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _last_words(path: str | None) -> str | None:
    """What a node that ended badly said last in its log: its own one-line refusal (``<node>: error: ...``),
    else the interpreter's fatal error (``Fatal Python error: Segmentation fault``), else the last line of a
    Python traceback (``ValueError: ...``); None without a log or any of these."""
    if not path or not Path(path).is_file():
        return None
    lines = [line.rstrip() for line in Path(path).read_text(errors="replace").splitlines()]
    refusals = [line for line in lines if ": error: " in line]
    if refusals:
        return refusals[-1].split(": error: ", 1)[1].strip()
    fatal = [line.strip() for line in lines if line.startswith("Fatal Python error:")]
    if fatal:
        return fatal[-1]
    starts = [i for i, line in enumerate(lines) if line.startswith("Traceback (most recent call last):")]
    if starts:
        raised = [line.strip() for line in lines[starts[-1] + 1:] if line and not line[0].isspace()]
        if raised:
            return raised[-1]
    return None


def _planned(summary: dict[str, Any], nodes: dict[str, dict[str, str]]) -> int | None:
    """The MSD's own planned count (it knows the duration it runs), else the summary's."""
    try:
        return int(nodes["msd_node"]["samples_planned"])
    except (KeyError, ValueError):
        planned = summary.get("samples_planned")
        return int(planned) if planned is not None else None


#: the MSD node's failure (StartHandshake.start_handshake) when a forwarding node ended the ring before sample 0, e.g. a
#: refused clock offset: a consequence, never the cause
PEER_ENDED_BEFORE_START = "a peer ended the run before its start"
CLOCK_STEP = ("synchronise the hosts' clocks (PTP or chrony; chronyc tracking), or raise "
              "realtime.max_clock_uncertainty_fraction (--ros-param realtime.max_clock_uncertainty_fraction:=...)")
INTRUDER_STEP = ("another process published on a loop topic: stop it, or run on a ROS_DOMAIN_ID of your own, "
                 "and start again")


def _next_step_for_trip(reason: str) -> str:
    if "intruder" in reason:
        return INTRUDER_STEP
    if "late samples" in reason:
        return ("the host did not keep the loop on time (see the nodes' on_time_fraction): give the nodes "
                "realtime.sched_priority (--rt-priority), a quieter host, or a longer sample period")
    if "instability" in reason:
        return ("the loop went unstable at this delay; for an instability study run again with --no-safety "
                "(emulated beam only), or lower the delay / add compensation")
    if "watchdog" in reason:
        return ("a peer fell silent: read its log; on a host that stalls, raise watchdog_timeout_s "
                "(--ros-param watchdog_timeout_s:=0.25)")
    if "limit" in reason:
        return "the motion passed a safety limit: check the preset, or raise safety.limit_factor if it is safe"
    return "read the transfer node's log and safety_status; call safety_reset once the rig is checked"


def run_outcome(summary: dict[str, Any], samples_planned: int | None = None) -> Outcome:
    """The outcome of one run's ``summary`` (see module doc); ``samples_planned`` defaults to the summary's."""
    nodes: dict[str, dict[str, str]] = summary.get("nodes", {})
    planned = samples_planned if samples_planned is not None else _planned(summary, nodes)
    logs: dict[str, str] = summary.get("logs", {})
    exit_codes: dict[str, int | None] = summary.get("exit_codes", {})
    transfer = nodes.get("transfer_node", {})
    tripped = transfer.get("safety.stopped") == "True" or transfer.get("message", "").startswith("emergency stop")
    samples = int(summary.get("samples", 0))
    done = samples
    if tripped:
        with contextlib.suppress(KeyError, ValueError):
            done = min(samples, int(transfer["safety.trip_sample"]))

    crowded = "; ".join(f"{name}: {status['extra_readers']}" for name, status in nodes.items()
                        if status.get("extra_readers"))

    def result(reason: str | None, next_step: str | None) -> Outcome:
        if reason is not None and crowded:  # a full-rate observer may have cost the run its margin
            reason += f" (observers beyond the declared ones: {crowded})"
        return Outcome(reason is None and bool(summary.get("ok")), reason, next_step, done, planned)

    def log_of(name: str) -> str:
        return f"its log: {logs[name]}" if name in logs else "its log is on its host"

    refused = summary.get("refused_to_start")
    if refused:
        detail = "; ".join(f"{name}: {_last_words(logs.get(name)) or 'see ' + logs.get(name, 'its log')}"
                           for name in refused)
        return result(f"refused to start: {detail}", "correct that parameter (or preset) and run again")
    lifecycle = summary.get("lifecycle_refused")
    if lifecycle:
        why = "; ".join(f"{name}: {nodes[name]['message']}" for name in lifecycle["nodes"] if name in nodes)
        return result(f"lifecycle {lifecycle['transition']} refused by {', '.join(lifecycle['nodes'])}"
                      + (f" ({why})" if why else ""), "read the reason above; a latched stop needs safety_reset")
    if summary.get("attach_found_nothing_s") is not None:
        return result(f"no rtds loop node found within {summary['attach_found_nothing_s']:g} s "
                      f"on ROS_DOMAIN_ID={summary.get('domain_id', '?')}",
                      "start the three nodes first (same ROS_DOMAIN_ID and discovery settings on every host), "
                      "or give --timeout")
    killed = summary.get("injected_kill")
    if killed:
        consequence = f"; transfer_node: {transfer['message']}" if tripped else ""
        return result(f"{killed['node']} killed {killed['after_s']:g} s into the loop (--inject-kill){consequence}",
                      None)
    silent = list(summary.get("missing_statuses", []))
    if silent:
        ends = "; ".join(f"{name} exit {exit_codes.get(name, '?')}: " + (
            f"its log ends with {words}" if (words := _last_words(logs.get(name))) else
            "crashed, killed or cut off from this recorder") for name in silent)
        return result(f"no final status from {', '.join(silent)} ({ends})", "; ".join(log_of(name) for name in silent))
    if tripped:
        reason = transfer.get("message", "emergency stop")
        named = f" (named at the end of the run: {transfer['intruders']})" if "intruders" in transfer else ""
        return result(f"transfer_node's {reason}{named}", _next_step_for_trip(reason))
    failed = [name for name, status in nodes.items() if status.get("level") == ERROR_LEVEL]
    failed.sort(key=lambda name: PEER_ENDED_BEFORE_START in nodes[name].get("message", ""))  # causes first
    if failed:
        name = failed[0]
        message = nodes[name].get("message", "")
        if "intruder" in message:
            hint = INTRUDER_STEP
        elif "realtime.max_clock_uncertainty_fraction" in message:
            hint = CLOCK_STEP
        elif "not matched" in message or "did not come back" in message:
            hint = "the peers were not found: same ROS_DOMAIN_ID and discovery settings on every host"
        else:
            hint = log_of(name)
        return result(f"{name}: {message}", hint)
    crashed = [name for name, code in exit_codes.items() if code not in (0, None)]
    if crashed:
        return result(", ".join(f"{name} exited with status {exit_codes[name]}" + (
            f" ({words})" if (words := _last_words(logs.get(name))) else "") for name in crashed),
                      "; ".join(log_of(name) for name in crashed))
    recording = summary.get("recording", {})
    if not recording.get("complete", False):
        lost = {key.removeprefix("missing_"): value for key, value in recording.items()
                if key.startswith("missing") and value}
        if not lost and not samples:
            return result("nothing was recorded", "check that the nodes run on this ROS_DOMAIN_ID")
        return result(f"recording incomplete: it lacks {', '.join(f'{v} {k}' for k, v in lost.items())} of "
                      f"{recording.get('expected_samples', '?')} samples (the recorder could not keep up)",
                      "run again; in real time give the recorder a higher --rt-priority, or fewer topics (--no-bag)")
    unfinished = [f"{name}: {status.get('message', '?')}" for name, status in nodes.items()
                  if status.get("message") != "finished"]
    if unfinished:
        return result("; ".join(unfinished), None)
    if planned is not None and done < planned:
        return result(f"the loop ran {done} of {planned} planned samples", "read the nodes' logs")
    if not summary.get("ok"):
        return result("the run did not finish cleanly (see summary.json)", None)
    return result(None, None)


def outcome_line(program: str, outcome: Outcome) -> str:
    """The terminal's last line: the outcome, the reason and the next step."""
    planned = "?" if outcome.samples_planned is None else str(outcome.samples_planned)
    if outcome.ok:
        return f"{program}: ok: {outcome.samples_done} of {planned} samples"
    line = f"{program}: FAILED after {outcome.samples_done} of {planned} samples: {outcome.stop_reason}"
    return line + (f"; next: {outcome.next_step}" if outcome.next_step else "")
