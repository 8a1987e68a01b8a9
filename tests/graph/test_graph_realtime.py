"""The node graph in real time (500 Hz wall-clock deadlines): paper_experiment at 17 ms for 8 s.

Why 500 Hz: this checks what the real-time graph computes and that nothing is lost, not how fast it is
(the 1 kHz figures are benchmarks, BENCHMARKS.md section 6). At 1 kHz the four processes (three nodes and
the recorder, which takes five topics) need most of this 2-core machine, whose speed varies 3.5-4x from
day to day: on a slow day 20 s runs at 1 kHz lost 5-37 % of the samples in the recorder, 8 s runs at 1 kHz
were complete earlier the same day. Half the rate is the margin. 17 ms is then 8.5 samples (the transfer
interpolates).

What is checked, and why these comparisons:

* the run completes: ``ok``, every node exit code 0, no process left, 4000 samples with none missing
  (every command and force finite, an actuator command for every sample k >= 1, transfer ``missing``
  = 0), ``on_time_fraction`` reported by the two deadline-driven nodes;
* ``measured_loop_delay`` (injected delay + the beam's median execution lag) is in [17 ms, 37 ms);
* every node computes exactly what rtds_core computes, whatever the timing. beam_node is event driven:
  each recorded force is the beam stepper applied to the recorded actuator command, bit for bit.
  transfer_node releases the delay line's value except at the samples it reports ``late`` (it holds the
  previous output): the recorded actuator commands equal ``DelayLine(17 ms)`` of the recorded MSD
  commands at all but ``late`` samples. msd_node advances at each deadline with the newest force that has
  arrived (F_k when on time, an older one when stale, a newer one after its own overrun): the recorded
  trajectory is reproduced bit for bit by ``MsdStepper`` fed, at every sample, with one of the recorded
  forces, their sample indices never decreasing. That reconstruction is the real-time loop's timing
  (printed: how old the force used was); the realised loop is therefore the reference loop's steppers
  with that timing, and nothing else.
* the response against the linear theory at the measured delay. The rig's rightmost root decays at only
  ~0.1/s (-0.0995 + 26.44i rad/s), so the start-up transient does not decay in 8 s and a plain sinusoid
  fitted to the last seconds would not give the steady amplitude; nor can the whole trajectory be held
  to the stepped reference, since on a loaded 2-core machine stalls and held forces shift the lightly
  damped transient's amplitude and phase (1-7% of the amplitude seen here, up to 30% when the beam
  started late), and that shift persists. So the fit over t >= 4 s has the forcing frequency (2 Hz)
  AND the rightmost root's damped oscillation exp(Re s t) (sin, cos)(Im s t) (s from ``rightmost_roots``
  at the measured delay; all other roots decay faster than 130/s, i.e. are gone). Its 2 Hz amplitude is
  compared with ``exact_steady_response`` of ``ExperimentParameters.to_equation()`` at the measured
  delay, in tip units: the equation's q is x / u_1(1) (and alpha* = alpha / u_1(1)), so the tip
  amplitude is u_1(1) = 2 times the q amplitude. Tolerance 1%: the same fit of the stepped reference loop
  recovers the exact amplitude to ~2e-6, the exact amplitude changes by only 0.3% between 17 and 37 ms,
  and the runs here land within 0.04%; a missing u_1(1) factor (100%), beam force (9%) or forcing would
  not. The fit's residual must be < 5% of that amplitude (the motion is the theory's two components).
The real-time figures themselves (lateness, jitter, stale forces) are not asserted beyond their presence.
A run that failed while every node reported and the MSD's own deadline loop stalled for > 200 ms (the
machine, not the graph, could not keep 500 Hz) is skipped with its figures; any other failure fails. The
theory comparison alone is skipped when, inside its window, the MSD used a force more than 50 samples
away from F_k (the replay above measures this exactly): the loop was then not a constant-delay loop.
"""

from __future__ import annotations

import copy
import itertools
import os

import numpy as np
import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S, skip_under_load
from harness import (
    GraphRun,
    preset_parameters,
    reference,
    run_experiment,
    single_mode_loop,
    skip_if_starved,
)

from rtds_core.closed_loop import build_loop
from rtds_core.parameters import TIP_VALUE_1, ExperimentParameters
from rtds_core.response import exact_steady_response
from rtds_core.stability import rightmost_roots
from rtds_core.steppers import Command

DELAY_S = 0.017
DURATION_S = 8.0
SAMPLE_PERIOD_S = 0.002  # 500 Hz: see the module docstring
SAMPLES = 4000
REALTIME_TIMEOUT_S = 120.0
SEARCH_SAMPLES = 3000  # how far from k the force used at sample k is looked for
MAX_AGE_SAMPLES = 50  # response test: larger timing excursions in the fit window void the comparison


class _OneRun:
    run: GraphRun | None = None


@pytest.fixture(scope="module")
def _holder() -> _OneRun:
    return _OneRun()


@pytest.fixture
def realtime_run(_holder: _OneRun, ros_domain_id: int, tmp_path_factory: pytest.TempPathFactory) -> GraphRun:
    """One real-time run per module, made by the first test that needs it (on that test's domain id)."""
    if _holder.run is None:
        _holder.run = run_experiment(tmp_path_factory.mktemp("realtime") / "run", ros_domain_id, "paper_experiment",
                                     DELAY_S, DURATION_S, mode="realtime", timeout_s=REALTIME_TIMEOUT_S,
                                     sample_period=SAMPLE_PERIOD_S,
                                     ros_params=[f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"])
    run = _holder.run
    skip_if_starved(run)
    run.check_completed()
    return run


def test_realtime_run_completes_with_every_sample(realtime_run: GraphRun) -> None:
    summary = realtime_run.summary
    assert summary["mode"] == "realtime"
    assert summary["samples"] == SAMPLES
    assert summary["delay"] == DELAY_S
    table = realtime_run.table
    np.testing.assert_array_equal(table["sample"], np.arange(SAMPLES + 1))
    for column in ("displacement", "velocity", "acceleration", "force", "actuator_displacement",
                   "actuator_velocity", "actuator_acceleration"):
        values = table[column] if not column.startswith("actuator") else table[column][1:]
        absent = np.flatnonzero(~np.isfinite(values))
        assert absent.size == 0, (
            f"{column}: {absent.size} samples missing (first {absent[:5].tolist()}, last {absent[-3:].tolist()}); "
            f"beam_node applied {summary['nodes']['beam_node'].get('applied')} of "
            f"{summary['nodes']['transfer_node'].get('released')} released commands")
    assert summary["transfer"]["missing"] == "0"
    assert summary["transfer"]["out_of_order"] == "0"
    for node in ("msd_node", "transfer_node"):
        fraction = float(summary["nodes"][node]["on_time_fraction"])
        assert 0.0 <= fraction <= 1.0, (node, fraction)
    # rtds_experiment asks for SCHED_FIFO 20 in real time; as root (CI) it is granted to every node
    expected = "fifo 20" if os.geteuid() == 0 else "other"
    assert {n: summary["nodes"][n].get("scheduling") for n in ("msd_node", "transfer_node", "beam_node")} == {
        n: expected for n in ("msd_node", "transfer_node", "beam_node")}
    print("on_time_fraction", {n: summary["nodes"][n]["on_time_fraction"] for n in ("msd_node", "transfer_node")},
          "stale forces", summary["nodes"]["msd_node"].get("stale_forces"), "late", summary["transfer"]["late"])


def test_realtime_measured_loop_delay_is_reported_and_plausible(realtime_run: GraphRun) -> None:
    measured = realtime_run.summary["measured_loop_delay"]
    print(f"measured loop delay {measured * 1e3:.3f} ms")
    assert isinstance(measured, float)
    assert DELAY_S <= measured < DELAY_S + 0.02


def test_realtime_beam_and_transfer_compute_exactly_the_reference_steppers(realtime_run: GraphRun) -> None:
    table = realtime_run.table
    loop = build_loop(preset_parameters("paper_experiment", DELAY_S), SAMPLE_PERIOD_S)  # type: ignore[arg-type]
    applied = np.flatnonzero(np.isfinite(table["force"]))[1:]  # missing samples: the completeness test's concern
    expected_force = np.array([loop.beam.step(table["actuator_displacement"][k], table["actuator_velocity"][k],
                                              table["actuator_acceleration"][k]) for k in applied])
    assert applied.size > SAMPLES // 2
    np.testing.assert_array_equal(table["force"][applied], expected_force)
    line = loop.delay_line
    line.reset()
    mismatches = 0
    for k in range(SAMPLES + 1):
        line.push(Command(k * SAMPLE_PERIOD_S, table["displacement"][k], table["velocity"][k],
                          table["acceleration"][k]))
        j = k + line.whole_samples  # 17 ms = 8.5 samples: from commands up to k, sample j is interpolated
        if j <= SAMPLES and np.isfinite(table["actuator_displacement"][j]):  # released (else: not compared)
            mismatches += int(line.delayed_at(j).displacement_m != table["actuator_displacement"][j])
    late = int(realtime_run.summary["transfer"]["late"])
    print(f"transfer: {mismatches} samples differ from the delay line, {late} reported late")
    assert mismatches <= late


_FORCES_USED: dict[str, np.ndarray] = {}


def forces_used(run: GraphRun) -> np.ndarray:
    """Index j of the recorded force F_j with which msd_node advanced to each sample k (j[0] = 0).

    Found by replaying ``MsdStepper``: at each k the candidate forces F_j (j not below the previous one,
    F_k first, then outwards) are tried until one reproduces the recorded command (x, v, a) bit for bit.
    Fails the test if no recorded force does."""
    key = str(run.out)
    if key not in _FORCES_USED:
        table = run.table
        forces = table["force"]  # F_0 = 0 is also the force the MSD holds before any has arrived
        msd = build_loop(preset_parameters("paper_experiment", DELAY_S), SAMPLE_PERIOD_S).msd  # type: ignore[arg-type]
        msd.start(0.0)
        used = np.zeros(SAMPLES + 1, dtype=np.int64)
        previous = 0
        for k in range(1, SAMPLES + 1):
            target = (table["displacement"][k], table["velocity"][k], table["acceleration"][k])
            candidates = itertools.chain((k,), (j for d in range(1, SEARCH_SAMPLES) for j in (k - d, k + d)))
            for j in candidates:
                if j < previous or j > SAMPLES or not np.isfinite(forces[j]):
                    continue
                trial = copy.copy(msd)
                command = trial.advance(float(forces[j]))
                if (command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2) == target:
                    msd, used[k], previous = trial, j, j
                    break
            else:
                pytest.fail(f"sample {k}: no recorded force F_j (j >= {previous}) reproduces the MSD command")
        _FORCES_USED[key] = used
    return _FORCES_USED[key]


def test_realtime_msd_integrates_exactly_the_recorded_forces(realtime_run: GraphRun) -> None:
    used = forces_used(realtime_run)
    age = np.arange(1, SAMPLES + 1) - used[1:]
    assert np.all(np.diff(used) >= 0)
    print(f"force used at sample k is F_(k - age): age 0 at {np.mean(age == 0):.1%} of samples, "
          f"age > 0 (stale) {np.mean(age > 0):.1%}, age < 0 (after an overrun) {np.mean(age < 0):.1%}, "
          f"max age {age.max()} samples")


def test_realtime_response_matches_rtds_core_at_measured_delay(realtime_run: GraphRun) -> None:
    measured = float(realtime_run.summary["measured_loop_delay"])
    params = preset_parameters("paper_experiment", measured)
    assert isinstance(params, ExperimentParameters)
    equation = params.to_equation()
    loop = single_mode_loop(equation)
    omega0 = 1.0 / params.time_unit_s
    roots = rightmost_roots(loop, equation.delay, count=2).roots * omega0  # 1/s, rad/s
    # the rightmost root is the slow transient; the next one (-136/s at 17 ms, -77/s at 30 ms) is gone by 4 s
    assert -0.2 < roots[0].real < 0.0 and roots[1].real < -10.0
    table = realtime_run.table
    t, x = table["time_s"], table["displacement"]
    ref = reference("paper_experiment", measured, SAMPLES, sample_period=SAMPLE_PERIOD_S).displacement_m

    window = t >= 4.0
    # The theory is for a constant delay: when the force used inside the window was, somewhere, more than
    # MAX_AGE_SAMPLES older or newer than F_k (a stall of this machine), the realised loop was not that loop.
    age = np.abs(np.arange(SAMPLES + 1) - forces_used(realtime_run))[window]
    if age.max() > MAX_AGE_SAMPLES:
        skip_under_load(f"real time not kept in the fit window: forces up to {age.max()} samples old were used "
                        f"({np.mean(age > MAX_AGE_SAMPLES):.1%} of its samples beyond {MAX_AGE_SAMPLES})")
    forcing = 2.0 * np.pi * params.forcing_frequency_hz
    s1 = roots[0]

    def forced_amplitude(y: np.ndarray) -> tuple[float, float]:
        tw = t[window]
        decay = np.exp(s1.real * tw)
        basis = np.column_stack([np.sin(forcing * tw), np.cos(forcing * tw), decay * np.sin(s1.imag * tw),
                                 decay * np.cos(s1.imag * tw), np.ones_like(tw)])
        coefficients, *_ = np.linalg.lstsq(basis, y[window], rcond=None)
        rms = float(np.sqrt(np.mean((y[window] - basis @ coefficients) ** 2)))
        return float(np.hypot(coefficients[0], coefficients[1])), rms

    assert pytest.approx(2.0) == TIP_VALUE_1
    exact = TIP_VALUE_1 * float(exact_steady_response(loop, equation.alpha_star, equation.omega,
                                                      equation.delay).amplitude)
    amplitude, rms = forced_amplitude(x)
    reference_amplitude, _ = forced_amplitude(ref)
    reference_error = abs(reference_amplitude - exact) / exact
    error = abs(amplitude - exact) / exact
    trajectory = float(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))
    print(f"measured delay {measured * 1e3:.3f} ms: 2 Hz amplitude {amplitude:.6e} m, exact {exact:.6e} m "
          f"(error {error:.2e}; reference loop {reference_error:.1e}); fit residual {rms / exact:.1e}; "
          f"max |x - x_ref| / max |x_ref| = {trajectory:.2e} (not asserted)")
    assert reference_error < 1e-4  # the fit itself is sound
    assert rms < 0.05 * exact
    assert error < 0.01
