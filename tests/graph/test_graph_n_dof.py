"""The node graph with an n-DOF numerical substructure (``numerical.*``, rtds_core.linear_model) in msd_node.

Each run is the installed ``rtds_experiment --json``; its ``trajectory.csv`` must equal ``run_closed_loop`` of the
same steppers (``build_loop`` of the preset: rtds_core.linear_stepper.LinearModelStepper) sample for sample, for the
example preset (a three-storey frame, unstable at the rig's 17 ms) and for a 20-storey frame, with the single-mode
and the FE beam; a real-time run of the 20-storey frame at 1 kHz completes with every sample. The bag holds every
DOF (numerical_state), equal to the model's states under the run's forces, and rtds_analyze compares each DOF's
steady amplitude with the theory's.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, INSTALL, compare_with_reference, run_experiment, skip_if_starved

from rtds_analysis.numerical_state import read_numerical_state
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.linear_model import shear_frame
from rtds_core.linear_stepper import LinearModelStepper
from rtds_core.parameters import LinearExperiment, load_experiment, write_preset_with_model
from rtds_core.stability import rightmost_roots
from rtds_core.tip_substructure import TipSubstructure

FRAME = "three_storey_frame"
#: the graph must reproduce the reference to this fraction of the running amplitude (it is bit-identical)
RESIDUAL_BOUND = 1e-9


def _storeys_preset(path: Path, floors: int) -> Path:
    """The example preset with a ``floors``-storey shear frame (rtds_core.linear_model.shear_frame) instead."""
    return write_preset_with_model(CONFIG / f"{FRAME}.yaml", shear_frame(floors), path)


def _check_equal(run, preset: str, delay: float, beam: str) -> None:  # type: ignore[no-untyped-def]
    run.check_completed()
    residuals = compare_with_reference(run, preset, delay, beam)
    assert max(residuals.values()) < RESIDUAL_BOUND, residuals


@pytest.mark.parametrize("delay", [0.005, 0.017])
def test_the_three_storey_frame_in_the_graph_equals_the_reference(tmp_path: Path, ros_domain_id: int,
                                                                  delay: float) -> None:
    params = load_experiment(CONFIG / f"{FRAME}.yaml")
    assert isinstance(params, LinearExperiment) and params.model.size == 3
    loop = LinearLoop.from_experiment(params.model, params.beam)
    unstable = rightmost_roots(loop, delay / loop.time_unit_s, 1).unstable_count
    assert unstable == (2 if delay > 0.0118 else 0)  # the example's theory: unstable past 11.8 ms
    run = run_experiment(tmp_path / "run", ros_domain_id, FRAME, delay, 4.0, safety=False)
    _check_equal(run, FRAME, delay, "single_mode")


def test_every_dof_is_in_the_bag_and_compared_with_the_fe_theory(tmp_path: Path, ros_domain_id: int) -> None:
    """A stable 12 s run of the frame at 5 ms with beam_node's FE beam (10 elements, every tip-held mode damped
    at 5 %: less and its second mode grows, docs/theory.md section 12). numerical_state at msd_node's default
    50 Hz: every 20th sample's DOFs, equal to the model stepped with the run's forces. rtds_analyze compares with
    the FE theory (the run's beam_model and its --ros-param damping, from the bag): its rightmost root, the
    identified decaying 3.3 Hz root within 2 %, and each DOF's steady amplitude within 3 % (the floors' 2.0, 3.3
    and 3.8 mm differ by more, so a DOF in the wrong place fails)."""
    run = run_experiment(tmp_path / "run", ros_domain_id, FRAME, 0.005, 12.0, beam="fe",
                         ros_params=["fe.modal_damping_ratio:=0.05"])
    run.check_completed()
    bag = Path(run.summary["bag"])
    states = read_numerical_state(bag)
    assert states is not None and states.names == ("dof_0", "dof_1", "dof_2")
    assert np.array_equal(states.stamps_ns, np.arange(0, 12001, 20) * 1_000_000)  # stepped: k h, k = 0, 20, ...
    params = load_experiment(CONFIG / f"{FRAME}.yaml")
    assert isinstance(params, LinearExperiment)
    stepper = LinearModelStepper(params.model, params.forcing_amplitude_n, params.forcing_frequency_hz, 0.001)
    forces = run.table["force"]
    stepper.start(forces[0])
    expected = [np.concatenate([stepper.displacements_m, stepper.velocities_m_per_s])]
    for k in range(1, forces.size):
        stepper.advance(forces[k])
        if k % 20 == 0:
            expected.append(np.concatenate([stepper.displacements_m, stepper.velocities_m_per_s]))
    assert states.velocity is not None
    np.testing.assert_allclose(np.hstack([states.position, states.velocity]), np.array(expected), rtol=1e-12,
                               atol=1e-15)
    analysis = subprocess.run([str(INSTALL / "rtds_analysis/lib/rtds_analysis/rtds_analyze"), str(bag), "--json",
                               "--out", str(tmp_path / "analysis")], capture_output=True, text=True, timeout=300)
    assert analysis.returncode == 0, analysis.stderr[-2000:]
    summary = json.loads(analysis.stdout.strip().splitlines()[-1])
    loop = LinearLoop.from_experiment(params.model, params.beam, TipSubstructure.finite_element(params.beam, 10, 0.05))
    unit = loop.time_unit_s
    roots = rightmost_roots(loop, 0.005 / unit, 6).roots / unit
    assert summary["theory_beam"] == "fe" and summary["theory_stable"] is True
    assert summary["theory_root"] == pytest.approx({"real": roots[0].real, "imag": roots[0].imag}, rel=1e-9)
    identified = summary["identified_roots"][0]
    print("identified", identified, "theory", roots[:3])
    assert identified["theory_match"] == pytest.approx({"real": roots[0].real, "imag": roots[0].imag}, rel=1e-9)
    assert identified["relative_error"] < 0.02
    state = summary["numerical_state"]
    theory = np.abs(forced_response_m(loop, params.forcing_frequency_hz, 0.005, params.forcing_amplitude_n))
    print("steady amplitudes (mm)", 1e3 * np.array(state["steady_amplitudes_m"]), "theory", 1e3 * theory)
    np.testing.assert_allclose(state["theory_steady_amplitudes_m"], theory, rtol=1e-9)
    np.testing.assert_allclose(state["steady_amplitudes_m"], theory, rtol=0.03)
    assert (tmp_path / "analysis" / "dof_amplitudes.png").is_file()


@pytest.mark.parametrize("beam", ["single_mode", "fe"])
def test_a_twenty_storey_frame_in_the_graph_equals_the_reference(tmp_path: Path, ros_domain_id: int,
                                                                 beam: str) -> None:
    preset = str(_storeys_preset(tmp_path / "twenty_storeys.yaml", 20))
    # 100 samples of delay (the batched path), unstable there (6 roots in the right half-plane): safety off
    run = run_experiment(tmp_path / "run", ros_domain_id, preset, 0.1, 4.0, beam=beam, safety=False)
    _check_equal(run, preset, 0.1, beam)


def test_a_twenty_storey_frame_runs_in_real_time_with_every_sample(tmp_path: Path, ros_domain_id: int) -> None:
    preset = str(_storeys_preset(tmp_path / "twenty_storeys.yaml", 20))
    run = run_experiment(tmp_path / "run", ros_domain_id, preset, 0.017, 5.0, mode="realtime",
                         ros_params=[f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"])
    skip_if_starved(run)
    run.check_completed()
    assert int(run.summary["samples"]) == 5000
    table = run.table
    for column in ("displacement", "velocity", "acceleration", "force"):
        assert np.all(np.isfinite(table[column])), column  # every sample went round the loop
    assert run.summary["transfer"]["missing"] == "0" and run.summary["transfer"]["out_of_order"] == "0"
    print("on_time_fraction", {n: run.summary["nodes"][n]["on_time_fraction"] for n in ("msd_node", "transfer_node")})


@pytest.mark.parametrize(("override", "message"), [
    # (a bad numerical.* value is refused by the same validation: tests/core/test_linear_model.py)
    ("msd.mass_kg:=5.0", "_node: parameters: give either msd.* or numerical.* parameters, not both (found "
                         "msd.mass_kg and numerical.mass_matrix_kg)"),
])
def test_a_bad_n_dof_configuration_is_refused_in_the_last_line(tmp_path: Path, ros_domain_id: int, override: str,
                                                                message: str) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, FRAME, 0.017, 2.0, ros_params=[override])
    assert run.process.returncode == 1 and not run.process.leftovers
    last = run.process.stderr.strip().splitlines()[-1]
    assert last.startswith("rtds_experiment: FAILED after 0 of 2000 samples: refused to start: "), last
    assert message in last, last  # (whichever loop node refused first: each of them refuses)
