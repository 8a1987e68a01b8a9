"""Malformed input at each loop node, and the transfer node's latched stop and its reset (ring_peer.py).

Each node runs alone (stepped) with ``ring_peer.py`` playing the rest of the ring; 10 000 malformed messages
(every kind of ``ring_peer.FUZZ_KINDS``) are interleaved with the valid ones. The node must keep running, count
every one of them as rejected, and give exactly the output it gives without them (computed here from
rtds_core), never beyond the limits.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from harness import CONFIG, INSTALL, PYTHON, run_isolated
from ring_peer import FORCE_PER_M, FUZZ_KINDS, motion

from rtds_core.closed_loop import build_loop
from rtds_core.parameters import load_parameters
from rtds_core.steppers import Command, DelayLine

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

HERE = Path(__file__).resolve().parent
EXE = {"transfer": INSTALL / "rtds_transfer" / "lib" / "rtds_transfer" / "transfer_node",
       "beam": INSTALL / "rtds_beam_emulator" / "lib" / "rtds_beam_emulator" / "beam_node",
       "msd": INSTALL / "rtds_msd_model" / "lib" / "rtds_msd_model" / "msd_node"}
SAMPLES = 2000
FUZZ = 10_000
H = 1e-3


def ring_peer(node: str, tmp_path: Path, domain: int, *extra: str) -> dict[str, Any]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [str(PYTHON), str(HERE / "ring_peer.py"), "--node", node, "--exe", str(EXE[node]),
            "--preset", str(CONFIG / "paper_experiment.yaml"), "--samples", str(SAMPLES), *extra]
    result = run_isolated(argv, 240.0, env=env, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers
    assert not result.shm_left, result.shm_left
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    report: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
    return report


@pytest.mark.parametrize("node", ["transfer", "beam", "msd"])
def test_ten_thousand_malformed_messages_are_rejected_counted_and_change_nothing(
        node: str, tmp_path: Path, ros_domain_id: int) -> None:
    report = ring_peer(node, tmp_path, ros_domain_id, "--fuzz", str(FUZZ), "--seed", "7")
    status = report["status"]
    assert report["exit"] == 0 and status["message"] == "finished", (status, report["log"])
    assert sum(report["fuzz_sent"].values()) == FUZZ
    assert all(report["fuzz_sent"][kind] > 0 for kind in FUZZ_KINDS), report["fuzz_sent"]
    assert int(status["rejected"]) == FUZZ, status  # every one counted (by reason: rejected.*)
    assert sum(int(v) for k, v in status.items() if k.startswith("rejected.")) == FUZZ
    index, value = np.asarray(report["index"]), np.asarray(report["value"])
    params = load_parameters(CONFIG / "paper_experiment.yaml")
    if node == "transfer":  # the delay line of the valid commands 0..N-1, released up to N-1+17
        line = DelayLine(0.017, H)
        x, v, a = motion(np.arange(SAMPLES), H)
        released: list[float] = []
        for k in range(SAMPLES):  # as the node runs it: sample j is released once command j - 17 is in
            line.push(Command(k * H, float(x[k]), float(v[k]), float(a[k])))
            released.extend(line.delayed_at(j).displacement_m for j in range(len(released) + 1, k + 18))
        expected = np.array(released)
        np.testing.assert_array_equal(index, np.arange(1, SAMPLES + 17))
        np.testing.assert_array_equal(value, expected)
        assert int(status["safety.trips"]) == 0 and status["safety.stopped"] == "False"
        # the force each valid command carries (the MSD's F_k) is checked, once; a rejected message's never
        assert int(status["safety.forces_checked"]) == SAMPLES, status
        assert np.abs(value).max() <= float(status["safety.displacement_limit"])
    elif node == "beam":  # the emulated single-mode beam driven by the valid commands 1..N
        beam = build_loop(params, H).beam
        beam.reset()
        x, v, a = motion(np.arange(1, SAMPLES + 1), H)
        expected = np.array([beam.step(float(x[i]), float(v[i]), float(a[i])) for i in range(SAMPLES)])
        np.testing.assert_array_equal(index, np.arange(1, SAMPLES + 1))
        np.testing.assert_array_equal(value, expected)
    else:  # the MSD integrating the forces -k_f x_k the harness answered with, F_{k+1} for command k
        msd = build_loop(params, H).msd
        commands = [msd.start(0.0)]
        for _ in range(1, SAMPLES):
            commands.append(msd.advance(-FORCE_PER_M * commands[-1].displacement_m))
        np.testing.assert_array_equal(index, np.arange(SAMPLES))
        np.testing.assert_array_equal(value, [c.displacement_m for c in commands])


def test_a_command_beyond_the_limit_latches_a_stop_that_a_reset_clears_only_once_inside(
        tmp_path: Path, ros_domain_id: int) -> None:
    trip_at = 500
    report = ring_peer("transfer", tmp_path, ros_domain_id, "--limit-trip", str(trip_at))
    status = report["status"]
    assert report["exit"] == 1 and status["level"] == "2", status
    assert status["message"] == "emergency stop at sample 500: displacement 1 beyond the limit 0.0202335", status
    index, value, frames = np.asarray(report["index"]), np.asarray(report["value"]), report["frames"]
    limit = float(status["safety.displacement_limit"])
    assert np.abs(value).max() <= limit  # the 1 m command never reached the actuator
    forwarded = [f == "" for f in frames]
    last_forwarded = int(index[np.flatnonzero(forwarded)[-1]])
    assert last_forwarded == trip_at - 1 + 17  # everything before the bad command had been released
    ramp = np.flatnonzero(np.logical_not(forwarded))
    np.testing.assert_array_equal(index[ramp], np.arange(last_forwarded + 1, last_forwarded + 1 + ramp.size))
    assert all(frames[i] == "rtds/safe_stop" for i in ramp)
    assert value[ramp[-1]] == 0.0 and ramp.size == int(np.ceil(2.0 / 26.457513110645905 / 1e-3 - 1e-9))
    assert np.all(np.abs(np.diff(value[ramp])) < 1e-3 * 0.54), "the ramp moves below the velocity limit"
    first, second = report["resets"]
    assert not first["success"] and "displacement 1 is still beyond 0.0202335" in first["message"], first
    assert second["success"] and "reset accepted" in second["message"], second
    # a monitor that subscribes after all that still gets the latest state (latched)
    assert report["safety_status"] and report["safety_status"][-1]["message"].startswith("reset: armed"), \
        report["safety_status"]
