"""Faults injected by the transfer node's test options: reordered commands and a clock step in real time.

* ``loss.reorder_probability``: the transfer node's input delivers command k after command k + 1 (seeded). With
  a resequencer (``loss.resequence_depth`` > 0) they are put back in order: the stepped run equals the reference
  loop sample for sample and every swap is counted. Without one (the default, strict) the first command that
  arrives ahead is rejected and counted, nothing after the gap is integrated, and the test stops safely.
* ``fault.clock_jump_s``: the transfer node's wall clock steps forward mid-run (an NTP step). The graph measures its
  clock's offset to the MSD's during the run (clock_sync): the step is seen at the next exchange and the releases
  follow the MSD's clock again, the loop delay stays the injected one (measured). Without that correction
  (``realtime.clock_correction: false``, each node on its own clock) a step within the delay's margin is survived:
  the overdue ticks are counted as overruns, and the effective loop delay shrinks by the step (measured). A step
  beyond it makes every later sample late: the late-sample budget (safety.max_late_fraction within
  safety.late_window_s) stops the test, the actuator ramps to rest.
"""

from __future__ import annotations

import numpy as np
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import compare_with_reference, envelope_residual, reference, run_experiment

from rtds_analysis.bag import recorded_samples
from rtds_core.transfer_models import SampleReordering

H_NS = 1_000_000
SEED = 5
WATCHDOG = f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"
UNCORRECTED = "realtime.clock_correction:=false"  # each node on its own clock (what a clock step does without it)
#: samples a VM stall may add (the stalls of up to 100 ms measured here, test_faults.py)
STALL_ALLOWANCE_SAMPLES = 150


def _swaps(probability: float, seed: int, samples: int) -> int:
    """How many swaps the injection makes over the MSD's commands 0..samples (rtds_core, without ROS)."""
    reordering: SampleReordering[int] = SampleReordering(probability, seed + 1)
    for k in range(samples + 1):
        reordering.deliver(k, k)
    reordering.flush()
    return reordering.swapped


def test_reordered_commands_are_resequenced_and_the_run_equals_the_reference(tmp_path, ros_domain_id) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 5.0,
                         ros_params=["loss.reorder_probability:=0.05", f"loss.seed:={SEED}",
                                     "loss.resequence_depth:=4"])
    run.check_completed()
    residuals = compare_with_reference(run, "paper_experiment", 0.017, "single_mode")
    assert max(residuals.values()) <= 1e-9, residuals
    transfer = run.summary["nodes"]["transfer_node"]
    swaps = _swaps(0.05, SEED, int(run.summary["samples"]))
    assert swaps > 100
    assert int(transfer["reordered"]) == int(transfer["resequenced"]) == swaps, transfer
    assert int(transfer["rejected"]) == 0


def test_reordered_commands_without_a_resequencer_are_rejected_and_stop_the_test(tmp_path, ros_domain_id) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 5.0,
                         ros_params=["loss.reorder_probability:=0.05", f"loss.seed:={SEED}", "idle_timeout_s:=1.0"])
    assert run.process.returncode == 1 and not run.process.leftovers
    transfer = run.summary["nodes"]["transfer_node"]
    # the loop stalls at the gap: whichever idle timeout comes first (the transfer node's own, or the MSD's, whose
    # abort marker then stops the transfer node) stops the test
    assert transfer["level"] == "2" and transfer["safety.stopped"] == "True", transfer
    assert "no input within idle_timeout_s" in transfer["message"] or "msd_node aborted the run" in \
        transfer["message"], transfer
    assert int(transfer["rejected.ahead of the sequence"]) >= 1 and int(transfer["missing"]) >= 1, transfer
    samples = recorded_samples(run.summary["bag"], H_NS)
    commands, actuator = samples["/interface_command"], samples["/actuator_command"]
    assert commands.contiguous() and actuator.contiguous()
    # the first swap: command k + 1 arrived before k and was rejected; nothing from k + 1 on went to the actuator
    first = SampleReordering(0.05, SEED + 1)
    k = next(i for i in range(1, 10_000) if first.held_back(i))
    forwarded = actuator.frame.index("rtds/safe_stop")
    assert actuator.index[forwarded - 1] == k + 17  # what commands up to k allow (tau = 17 samples)
    ref = reference("paper_experiment", 0.017, commands.index[-1])
    assert envelope_residual(np.asarray(commands.value), ref.displacement_m) <= 1e-9  # the reference up to there
    assert actuator.value[-1] == 0.0  # ramped to the safe position


def test_a_small_clock_step_is_measured_and_the_loop_delay_stays(tmp_path, ros_domain_id) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 4.0, mode="realtime",
                         ros_params=["fault.clock_jump_s:=0.005", "fault.clock_jump_at_s:=1.0", WATCHDOG])
    run.check_completed()
    transfer = run.summary["nodes"]["transfer_node"]
    assert int(transfer["clock_steps.msd_node"]) >= 1, transfer  # the exchanges after the step contradict those before
    assert abs(float(transfer["clock_offset_s.msd_node"]) - 0.005) <= float(
        transfer["clock_offset_uncertainty_s.msd_node"]) + 1e-9, transfer
    # the samples after the step are released on the MSD's clock again: the actuator executes at stamp + delay
    print(f"clock step 5 ms, corrected: measured loop delay {run.summary['measured_loop_delay'] * 1e3:.3f} ms, "
          f"{transfer['clock_steps.msd_node']} step(s) seen, overruns {transfer['overruns']}")
    assert abs(run.summary["measured_loop_delay"] - 0.017) < H_NS / 1e9, run.summary["measured_loop_delay"]


def test_a_small_clock_step_uncorrected_is_counted_and_shortens_the_loop_delay(tmp_path, ros_domain_id) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 4.0, mode="realtime",
                         ros_params=["fault.clock_jump_s:=0.005", "fault.clock_jump_at_s:=1.0", WATCHDOG,
                                     UNCORRECTED])
    run.check_completed()
    transfer = run.summary["nodes"]["transfer_node"]
    assert float(transfer["clock_jump_s"]) == 0.005
    assert int(transfer["overruns"]) >= 4, transfer  # the ticks the step made overdue (lateness 5, 4, 3, 2 ms)
    # three quarters of the run after the step: the actuator executes 5 ms earlier against the MSD's clock
    assert run.summary["measured_loop_delay"] < 0.017 - 0.003, run.summary["measured_loop_delay"]


def test_a_clock_step_beyond_the_delay_uncorrected_stops_the_test_on_the_late_budget(tmp_path, ros_domain_id) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 4.0, mode="realtime",
                         ros_params=["fault.clock_jump_s:=0.1", "fault.clock_jump_at_s:=1.0", WATCHDOG, UNCORRECTED])
    assert run.process.returncode == 1 and not run.process.leftovers
    transfer = run.summary["nodes"]["transfer_node"]
    message = transfer["message"]
    assert transfer["level"] == "2" and "late samples within 1000 samples" in message, transfer
    trip = int(transfer["safety.trip_sample"])
    # 200 late samples are allowed in a window of 1000 (max_late_fraction 0.2): the 201st after the step trips
    assert 1000 + 200 <= trip <= 1000 + 200 + STALL_ALLOWANCE_SAMPLES, trip
    samples = recorded_samples(run.summary["bag"], H_NS)
    actuator = samples["/actuator_command"]
    assert actuator.contiguous() and actuator.value[-1] == 0.0
    assert set(actuator.frame[actuator.frame.index("rtds/safe_stop"):]) == {"rtds/safe_stop"}
    assert run.summary["nodes"]["msd_node"]["level"] == "2"
