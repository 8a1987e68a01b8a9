"""Faults in a real-time run: each node SIGKILLed mid-run; the survivors detect it and stop safely.

The run is ``rtds_experiment --inject-kill NODE:2.5`` (the section-6 rig, 17 ms, 1 kHz, recorded to a bag) on the
test's domain: the runner SIGKILLs the node 2.5 s after the loop started. The survivors must detect it within
the watchdog (``watchdog_timeout_s``: the tests' 0.25 s, conftest.py; the allowance below adds this VM's
measured stalls), say on /diagnostics which peer is gone, the transfer node must ramp the actuator to the safe
position (when it survives), and the bag must hold every message of every topic up to the fault: no gap in any
sample sequence.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import numpy as np
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, EXPERIMENT, run_isolated

from rtds_analysis.bag import RecordedSamples, recorded_samples
from rtds_common.loop_node import COMMON_SPECS

H_NS = 1_000_000
WATCHDOG_SAMPLES = round(TEST_WATCHDOG_TIMEOUT_S * 1e9 / H_NS)
#: samples a VM stall may add to the detection (measured here: stalls of up to 100 ms hit every process)
STALL_ALLOWANCE_SAMPLES = 150
#: the victim is killed this long after the loop started (s)
KILL_AT_S = 2.5


def _run_and_kill(victim: str, tmp_path: Path, domain: int) -> tuple[dict[str, Any], dict[str, RecordedSamples]]:
    """``rtds_experiment --inject-kill VICTIM:2.5`` (the runner SIGKILLs it 2.5 s after the loop started)."""
    out = tmp_path / "run"
    argv = [str(EXPERIMENT), "--preset", str(CONFIG / "paper_experiment.yaml"), "--mode", "realtime",
            "--duration", "12", "--domain-id", str(domain), "--out", str(out), "--json",
            "--inject-kill", f"{victim}:{KILL_AT_S!r}",
            "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"]
    result = run_isolated(argv, 150.0, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers and not result.shm_left, (result.leftovers, result.shm_left)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["injected_kill"]["node"] == victim, summary.get("injected_kill")
    assert summary["exit_codes"][victim] == -signal.SIGKILL, (summary["exit_codes"], result.stderr[-2000:])
    assert all(code is not None for code in summary["exit_codes"].values()), summary["exit_codes"]
    # the terminal's last line says what happened: the kill first, then what the transfer node did
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"rtds_experiment: FAILED after {summary['samples_done']} of 12000 samples: {victim} "
                           "killed 2.5 s into the loop (--inject-kill)"), last
    assert summary["stop_reason"] in last and summary["samples_planned"] == 12000 and not summary["ok"]
    return summary, recorded_samples(summary["bag"], H_NS)


def _ramp_check(samples: dict[str, RecordedSamples], summary: dict[str, Any]) -> tuple[int, int]:
    """The actuator stream: forwarded samples, then the safe ramp right after them, ending at rest at 0.
    Returns (first ramp sample, last forwarded sample)."""
    actuator = samples["/actuator_command"]
    assert actuator.contiguous(), "a gap in the recorded actuator commands"
    frames = actuator.frame
    first_ramp = frames.index("rtds/safe_stop")
    assert set(frames[:first_ramp]) == {""} and set(frames[first_ramp:]) == {"rtds/safe_stop"}
    assert actuator.value[-1] == 0.0  # at the safe position
    limit = float(summary["nodes"]["transfer_node"]["safety.displacement_limit"])
    assert np.abs(actuator.value).max() <= limit
    return actuator.index[first_ramp], actuator.index[first_ramp - 1]


def test_killed_msd_node_the_transfer_node_ramps_the_actuator_to_safety(tmp_path: Path, ros_domain_id: int) -> None:
    summary, samples = _run_and_kill("msd_node", tmp_path, ros_domain_id)
    transfer, beam = summary["nodes"]["transfer_node"], summary["nodes"]["beam_node"]
    assert transfer["level"] == "2" and "watchdog: no message from msd_node (interface_command)" in \
        transfer["message"], transfer
    assert transfer["safety.stopped"] == "True"
    commands = samples["/interface_command"]
    assert commands.contiguous()
    first_ramp, _ = _ramp_check(samples, summary)
    detection = first_ramp - commands.index[-1]  # ticks from the last command to the stop
    assert WATCHDOG_SAMPLES <= detection <= WATCHDOG_SAMPLES + STALL_ALLOWANCE_SAMPLES, detection
    assert beam["safe_stop_seen"] == "True" and beam["level"] == "0", beam  # it followed the ramp, then the end
    # nothing more can come from an MSD the watchdog declared gone: the transfer node ends after the ramp, without
    # waiting idle_timeout_s for it (and the beam ends at the transfer node's end marker)
    idle_timeout_s = next(float(spec.default) for spec in COMMON_SPECS if spec.name == "idle_timeout_s")
    assert float(transfer["wall_time_s"]) < KILL_AT_S + idle_timeout_s, transfer["wall_time_s"]
    assert samples["/interface_force"].contiguous()
    assert len(samples["/load_cell"].index) == int(beam["applied"]) and samples["/load_cell"].contiguous()


def test_killed_beam_node_stops_the_test_and_the_msd(tmp_path: Path, ros_domain_id: int) -> None:
    summary, samples = _run_and_kill("beam_node", tmp_path, ros_domain_id)
    transfer, msd = summary["nodes"]["transfer_node"], summary["nodes"]["msd_node"]
    assert transfer["level"] == "2" and "watchdog: no message from beam_node (interface_force)" in \
        transfer["message"], transfer
    assert msd["level"] == "2" and "watchdog: no interface_force" in msd["message"], msd
    first_ramp, _ = _ramp_check(samples, summary)
    forces = samples["/interface_force"]
    assert forces.contiguous() and samples["/load_cell"].contiguous()
    assert WATCHDOG_SAMPLES <= first_ramp - forces.index[-1] <= WATCHDOG_SAMPLES + STALL_ALLOWANCE_SAMPLES
    assert samples["/interface_command"].contiguous()


def test_killed_transfer_node_the_msd_and_the_beam_stop(tmp_path: Path, ros_domain_id: int) -> None:
    summary, samples = _run_and_kill("transfer_node", tmp_path, ros_domain_id)
    msd, beam = summary["nodes"]["msd_node"], summary["nodes"]["beam_node"]
    assert msd["level"] == "2" and "watchdog: no interface_force" in msd["message"], msd
    assert beam["level"] == "2" and "watchdog: no message from transfer_node (actuator_command)" in beam["message"]
    for topic in ("/interface_command", "/actuator_command", "/interface_force"):
        assert samples[topic].contiguous(), topic
    assert len(samples["/load_cell"].index) == int(beam["applied"]) and samples["/load_cell"].contiguous()
    # the MSD stopped within the watchdog (plus stalls) of the last force it got
    stopped_after = samples["/interface_command"].index[-1] - samples["/interface_force"].index[-1]
    assert stopped_after <= WATCHDOG_SAMPLES + STALL_ALLOWANCE_SAMPLES, stopped_after
