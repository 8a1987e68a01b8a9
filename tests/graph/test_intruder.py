"""The actuator obeys one writer: a process on the same domain that starts publishing well-formed commands on
``interface_command`` mid-run (what any process on a shared lab network can do: these wheels have no DDS
security) moves nothing, and the run names it.

Each loop node pins each input to the writer of its first message (rtds_common.runtime.LeanLoop.pin_writers).
A reader only receives from writers it has matched and counts them, so the transfer node sees the second
writer before it could take any of its messages: it refuses that input from then on and stops the test safely
(the emergency stop's ramp), naming the intruder's node.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, EXPERIMENT, PYTHON, run_isolated

from rtds_analysis.bag import recorded_samples

INTRUDER = Path(__file__).resolve().parent / "intruder.py"
INTRUDER_POSITION_M = 0.0015  # inside every safety limit: only the writer check can stop it
H_NS = 1_000_000


def test_a_second_writer_on_interface_command_moves_nothing_and_is_named(tmp_path: Path, ros_domain_id: int) -> None:
    out = tmp_path / "run"
    experiment = [str(EXPERIMENT), "--preset", str(CONFIG / "paper_experiment.yaml"), "--mode", "realtime",
                  "--duration", "8", "--domain-id", str(ros_domain_id), "--out", str(out), "--json",
                  "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"]
    intruder = [str(PYTHON), str(INTRUDER), "--topic", "interface_command", "--after-samples", "1000",
                "--position-m", repr(INTRUDER_POSITION_M), "--duration-s", "3"]
    script = (f"export ROS_DOMAIN_ID={ros_domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
              f"{shlex.join(intruder)} > {shlex.quote(str(tmp_path / 'intruder.json'))} & "
              f"{shlex.join(experiment)}; code=$?; wait; exit $code")
    result = run_isolated(["bash", "-c", script], 150.0, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers, result.leftovers
    summary = json.loads((out / "summary.json").read_text())
    intruded = json.loads((tmp_path / "intruder.json").read_text().strip().splitlines()[-1])
    assert intruded["published"] > 100, (intruded, summary["stop_reason"])  # it did publish, mid-run
    transfer = summary["nodes"]["transfer_node"]
    assert transfer["level"] == "2" and transfer["safety.stopped"] == "True", transfer
    # at the stop the intruder's node name may not have reached the graph yet (its gid has): the final status
    # names it as the graph knows it then
    assert "intruder: another writer on /interface_command during the run: " in transfer["message"], transfer
    assert transfer["intruders"].startswith("/interface_command: node /intruder (DDS gid "), transfer
    assert summary["stop_reason"].startswith("transfer_node's emergency stop at sample ") and \
        "node /intruder" in summary["stop_reason"], summary["stop_reason"]
    assert "another process published on a loop topic" in summary["next_step"]
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("rtds_experiment: FAILED after ") and "node /intruder" in last, last
    # nothing the intruder sent reached the actuator: every actuator command before the safe ramp is one of
    # the MSD's commands (delayed, or held at rest), none is the intruder's position
    samples = recorded_samples(summary["bag"], H_NS)
    actuator = samples["/actuator_command"]
    first_ramp = actuator.frame.index("rtds/safe_stop")
    moved = np.asarray(actuator.value[:first_ramp])
    assert moved.size >= 1000 - 17, moved.size  # the intruder appeared after 1000 commands (17 ms delay)
    assert not np.any(moved == INTRUDER_POSITION_M)
    msd_values = np.asarray(samples["/interface_command"].value)
    assert np.all(np.isin(moved, msd_values[msd_values != INTRUDER_POSITION_M]))
    assert actuator.value[-1] == 0.0  # the ramp ended at the safe position
