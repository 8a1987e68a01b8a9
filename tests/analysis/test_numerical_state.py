"""rtds_analysis.numerical_state and rtds_analyze's figures of every DOF, on synthetic bags whose motion is known.

The bags hold the three-storey frame (three_storey_frame.yaml) at a stable 5 ms: every DOF moves as the theory's
forced response plus a decaying transient, written as sensor_msgs/JointState CDR by rosbags' typestore (an
encoder independent of msd_node's), one joint ``dof_<j>`` per DOF. No ROS.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from synthetic import FORCING_HZ, FRAME_DELAY_S, STATE_EVERY, frame_parameters, write_n_dof_bag

from rtds_analysis.analyze import main
from rtds_analysis.numerical_state import NumericalStateError, read_numerical_state
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.parameters import LinearExperiment, experiment_from_mapping


def frame_theory() -> np.ndarray:
    """The theory's complex amplitudes (m) of the frame's three DOFs at FRAME_DELAY_S."""
    params = experiment_from_mapping(frame_parameters())
    assert isinstance(params, LinearExperiment)
    loop = LinearLoop.from_experiment(params.model, params.beam)
    return forced_response_m(loop, FORCING_HZ, FRAME_DELAY_S, params.forcing_amplitude_n)


def test_state_arrays_equal_the_written_messages(tmp_path: Path) -> None:
    expected = write_n_dof_bag(tmp_path / "bag", frame_theory(), seconds=3.0)
    states = read_numerical_state(tmp_path / "bag")
    assert states is not None
    assert states.names == ("dof_0", "dof_1", "dof_2")
    np.testing.assert_allclose(states.time, expected["time"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(states.position, expected["x"])
    assert states.velocity is not None
    np.testing.assert_array_equal(states.velocity, expected["v"])


def test_rtds_analyze_compares_every_dof_with_the_theory(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         saved_figures: dict[str, Any], figure_check: Any) -> None:
    theory = frame_theory()
    assert len(set(np.round(np.abs(theory), 6))) == 3  # three different amplitudes: the order is checked
    write_n_dof_bag(tmp_path / "bag_frame", theory)
    assert main([str(tmp_path / "bag_frame"), "--json", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    state = summary["numerical_state"]
    assert (state["samples"], state["dofs"], state["interface_dof"]) == (12000 // STATE_EVERY, 3, 2)
    assert summary["regime"] == "periodic" and summary["theory_stable"] is True
    # the theory at the loop delay the analysis found (5 ms from the diagnostics) is the bag's motion
    np.testing.assert_allclose(state["theory_steady_amplitudes_m"], np.abs(theory), rtol=1e-12)
    # ... and the forced sinusoid fitted to each DOF over the second half (the transient has decayed to < 1e-5)
    np.testing.assert_allclose(state["steady_amplitudes_m"], np.abs(theory), rtol=2e-3)
    assert [Path(p).name for p in summary["figures"]][-2:] == ["numerical_state.png", "dof_amplitudes.png"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "![dof_amplitudes](dof_amplitudes.png)" in report and "steady amplitude of every DOF (mm)" in report
    for name in ("numerical_state", "dof_amplitudes"):
        assert figure_check.problems(saved_figures[name]) == [], name
        assert "bag_frame" in figure_check.titles(saved_figures[name]) and "5 ms" in figure_check.titles(
            saved_figures[name])
    drawn = saved_figures["dof_amplitudes"].axes[0].lines
    np.testing.assert_allclose(drawn[0].get_ydata(), 1e3 * np.abs(theory), rtol=1e-12)  # mm


def test_a_growing_run_has_no_steady_amplitudes_but_its_motion(tmp_path: Path, saved_figures: dict[str, Any],
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Every DOF (the interface too) grows like a 3.3 Hz root at +0.3 /s: no steady amplitude to compare, so no
    amplitude figure; the time series of every DOF is still drawn."""
    write_n_dof_bag(tmp_path / "bag", frame_theory(), transient_rate_per_s=0.3)
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["regime"] == "growing"
    state = summary["numerical_state"]
    assert state["samples"] == 1200 and state["steady_amplitudes_m"] is None
    assert state["theory_steady_amplitudes_m"] is None
    assert "numerical_state" in saved_figures and "dof_amplitudes" not in saved_figures
    assert not (tmp_path / "out" / "dof_amplitudes.png").exists()


def renamed(row: int, names: list[str], x: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    return ["storey_0", *names[1:]], x, v


def fewer(row: int, names: list[str], x: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    return names, (x[:-1] if row == 4 else x), v


def no_velocity(row: int, names: list[str], x: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray,
                                                                                   np.ndarray]:
    return names, x, np.zeros(0)


@pytest.mark.parametrize(("mutate", "reason"), [
    (renamed, "joints ['storey_0', 'dof_1', 'dof_2']... are not dof_0 .. dof_<n-1>"),
    (fewer, "message 4: 2 positions for 3 names"),
    (no_velocity, "messages without velocities"),
])
def test_bad_layout_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Any,
                                     reason: str) -> None:
    write_n_dof_bag(tmp_path / "bag", frame_theory(), seconds=3.0, mutate=mutate)
    with pytest.raises(NumericalStateError, match=re.escape(reason)):
        read_numerical_state(tmp_path / "bag")
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rtds_analyze: error:") and reason in err[0]


def test_dofs_that_are_not_the_models_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_n_dof_bag(tmp_path / "bag", np.append(frame_theory(), 1e-4), seconds=3.0)  # 4 DOFs for the 3-DOF frame
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "numerical_state has 4 DOFs, the run's model 3" in err[0], err
