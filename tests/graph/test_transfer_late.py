"""transfer_node in real time when it runs late: nothing due is dropped, also at the end of the run.

``transfer_ends_peer.py`` plays the MSD and the beam around a lone transfer_node: after the start
handshake it sends N commands in one message, stamped as if the run had started 3 s ago, and the end
marker right after it. Every deadline has passed, so the transfer node typically has the commands *and*
the end marker before it releases anything (a transfer node that stopped at the end marker released
almost nothing here). It must still release every sample 1..N-1 (the MSD's last sample is N-1) before
it stops, and none is late (the commands were there): each is the delayed command, with x(t) = v t the
position v (k h - tau) for k h >= tau (the quintic Hermite interpolation is exact for a linear motion).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from harness import CONFIG, INSTALL, PYTHON, run_isolated

HERE = Path(__file__).resolve().parent
TRANSFER_NODE = INSTALL / "rtds_transfer" / "lib" / "rtds_transfer" / "transfer_node"
COUNT = 900  # < the 1 s (1000 samples) of extra history the delay line keeps for a late node
DELAY_S = 0.0175  # 17.5 samples: interpolated between two commands
VELOCITY_M_PER_S = 0.5  # as in transfer_ends_peer.py


def test_late_transfer_releases_every_sample_due_before_it_stops(tmp_path: Path, ros_domain_id: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [str(PYTHON), str(HERE / "transfer_ends_peer.py"), "--transfer", str(TRANSFER_NODE),
            "--preset", str(CONFIG / "paper_experiment.yaml"), "--delay-s", repr(DELAY_S), "--count", str(COUNT),
            "--lag-s", "3.0"]
    result = run_isolated(argv, 90.0, env=env, listing=tmp_path / "shm_after.txt")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert not result.leftovers
    assert not result.shm_left, result.shm_left
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["end_seen"] and report["transfer_exit"] == 0, (report["transfer_status"], report["transfer_log"])
    index = np.asarray(report["released_index"])
    position = np.asarray(report["released_position"])
    np.testing.assert_array_equal(index, np.arange(1, COUNT))
    status = report["transfer_status"][-1]
    assert status["message"] == "finished" and status["late"] == "0" and status["missing"] == "0", status
    due = index * 1e-3 >= DELAY_S
    np.testing.assert_allclose(position[due], VELOCITY_M_PER_S * (index[due] * 1e-3 - DELAY_S), rtol=0, atol=1e-15)
