"""rtds_experiment's summary of a run: the recorded samples on the sample grid, and a recording that lacks
samples is a failed run (``ok`` false), never a short or shifted table.

The recordings are built here from encoded loop messages (what the recorder receives), with samples left
out as a recorder that cannot keep up loses them; the final statuses are the nodes' documented values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rtds_bringup.graph_runner import Recording, _summarise
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

PERIOD_NS = 1_000_000
DELAY_NS = 3 * PERIOD_NS
EPOCH_NS = 1_797_000_000_000_000_000  # a wall-clock epoch (real-time run)
LAST = 10  # samples 0..LAST


def command(k: int) -> bytes:
    one = np.array([float(k)])
    return encode_trajectory(EPOCH_NS + k * PERIOD_NS, np.zeros(1, np.int64), JOINT_NAME,
                             positions=one, velocities=one + 0.5, accelerations=one + 0.25)


def actuator(k: int) -> bytes:  # stamped at its source sample, executed delay later (at sample k)
    one = np.array([float(k - 3)])
    return encode_trajectory(EPOCH_NS + k * PERIOD_NS - DELAY_NS, np.array([DELAY_NS]), JOINT_NAME,
                             positions=one, velocities=one, accelerations=one)


def force(k: int) -> bytes:
    return encode_trajectory(EPOCH_NS + k * PERIOD_NS - DELAY_NS, np.array([DELAY_NS]), JOINT_NAME,
                             positions=np.array([k * 1e-3]), effort=np.array([-2.0 * k]))


def finished(msd: dict[str, str] | None = None) -> dict[str, dict[str, str]]:
    statuses = {name: {"level": "0", "message": "finished"} for name in ("msd_node", "transfer_node", "beam_node")}
    statuses["msd_node"].update(msd if msd is not None else {
        "samples": str(LAST), "epoch_ns": str(EPOCH_NS), "sample_period_ns": str(PERIOD_NS)})
    return statuses


def recording(lost_commands: frozenset[int] = frozenset(), lost_actuator: frozenset[int] = frozenset(),
              lost_forces: frozenset[int] = frozenset(), msd: dict[str, str] | None = None) -> Recording:
    return Recording(commands=[command(k) for k in range(LAST + 1) if k not in lost_commands],
                     actuator=[actuator(k) for k in range(1, LAST + 1) if k not in lost_actuator],
                     forces=[force(k) for k in range(1, LAST + 1) if k not in lost_forces],
                     statuses=finished(msd))


def summarise(tmp_path: Path, rec: Recording) -> tuple[dict[str, object], np.ndarray]:
    summary = _summarise(rec, {}, {}, tmp_path, "realtime", 0.003, False)
    table = np.genfromtxt(tmp_path / "trajectory.csv", delimiter=",", names=True)
    return summary, table


def test_a_complete_recording_is_ok_and_on_the_sample_grid(tmp_path: Path) -> None:
    summary, table = summarise(tmp_path, recording())
    assert summary["ok"] is True and summary["samples"] == LAST
    assert summary["recording"] == {"expected_samples": LAST, "missing_commands": 0, "missing_actuator_commands": 0,
                                    "missing_forces": 0, "complete": True, "scheduling": "other"}
    np.testing.assert_array_equal(table["sample"], np.arange(LAST + 1))
    np.testing.assert_allclose(table["time_s"], np.arange(LAST + 1) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(table["displacement"], np.arange(LAST + 1))
    np.testing.assert_array_equal(table["actuator_displacement"][1:], np.arange(1, LAST + 1) - 3.0)
    np.testing.assert_array_equal(table["force"], -2.0 * np.arange(LAST + 1))


@pytest.mark.parametrize("lost", [{"lost_commands": {0}}, {"lost_commands": {1, 4}}, {"lost_commands": {LAST}},
                                  {"lost_actuator": {7}}, {"lost_forces": {1}}, {"lost_forces": {LAST}}])
def test_a_recording_that_lacks_samples_is_a_failed_run_with_the_rows_in_place(
        tmp_path: Path, lost: dict[str, set[int]]) -> None:
    summary, table = summarise(tmp_path, recording(**lost))
    counts = summary["recording"]
    assert isinstance(counts, dict)
    assert summary["ok"] is False and counts["complete"] is False
    assert summary["samples"] == LAST and table.size == LAST + 1  # the run's length, from msd_node's status
    for key, count, column in (("lost_commands", "missing_commands", "displacement"),
                               ("lost_actuator", "missing_actuator_commands", "actuator_displacement"),
                               ("lost_forces", "missing_forces", "force")):
        gone = lost.get(key, set())
        assert counts[count] == len(gone)
        for k in range(1, LAST + 1):
            assert np.isnan(table[column][k]) == (k in gone), (column, k)
    kept = sorted(set(range(LAST + 1)) - lost.get("lost_commands", set()))
    np.testing.assert_array_equal(table["displacement"][kept], kept)  # not shifted by the loss


def test_without_the_msd_status_the_grid_comes_from_the_recorded_stamps(tmp_path: Path) -> None:
    summary, table = summarise(tmp_path, recording(lost_commands={5}, msd={}))
    counts = summary["recording"]
    assert isinstance(counts, dict)
    assert summary["samples"] == LAST and counts["missing_commands"] == 1 and summary["ok"] is False
    assert np.isnan(table["displacement"][5]) and table["displacement"][6] == 6.0


def test_nothing_recorded_is_a_failed_run(tmp_path: Path) -> None:
    summary = _summarise(Recording(statuses=finished()), {}, {}, tmp_path, "realtime", 0.003, False)
    assert summary["ok"] is False and summary["recording"]["missing_commands"] == LAST + 1  # type: ignore[index]


def test_a_started_node_without_its_final_status_fails_the_run(tmp_path: Path) -> None:
    class Exited:  # a process that ended with exit status 0
        returncode = 0

    rec = recording()
    summary = _summarise(rec, {"analysis_node": Exited()}, {}, tmp_path, "realtime", 0.003, False)
    assert summary["ok"] is False and summary["missing_statuses"] == ["analysis_node"]
    rec.statuses["analysis_node"] = {"level": "0", "message": "finished"}
    summary = _summarise(rec, {"analysis_node": Exited()}, {}, tmp_path, "realtime", 0.003, False)
    assert summary["ok"] is True and summary["missing_statuses"] == []
    del rec.statuses["beam_node"]
    summary = _summarise(rec, {}, {}, tmp_path, "realtime", 0.003, False)
    assert summary["ok"] is False and summary["missing_statuses"] == ["beam_node"]
