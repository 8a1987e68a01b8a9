"""A rig-side nonlinearity (beam_node ``nonlinearity.cubic_stiffness``): past the linear stability boundary the
graph shows the paper's bounded quasi-periodic motion, the analysis classifies it, and its second frequency is
the Hopf frequency the describing-function theory predicts (``rtds_core.stability.cubic_hopf``)."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID_RANGE
from harness import (
    EXPERIMENT,
    SAMPLE_PERIOD,
    STEPPED_TIMEOUT_S,
    GraphRun,
    envelope_residual,
    preset_parameters,
    run_isolated,
    single_mode_loop,
    summary_from,
)

from rtds_analysis.signals import spectral_summary
from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.parameters import EquationParameters
from rtds_core.stability import cubic_hopf, rightmost_roots
from rtds_core.steppers import SingleModeBeamStepper

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

DELAY = 0.9
CUBIC = 10.0
DURATION = 150.0


@pytest.fixture(scope="module")
def nonlinear_run(tmp_path_factory: pytest.TempPathFactory) -> GraphRun:
    out = tmp_path_factory.mktemp("nonlinear")
    domain = random.randint(*DOMAIN_ID_RANGE)  # module scope: the per-test ros_domain_id fixture cannot serve
    argv = [str(EXPERIMENT), "--preset", "paper_section5", "--delay", repr(DELAY), "--duration", repr(DURATION),
            "--mode", "stepped", "--domain-id", str(domain), "--out", str(out), "--json", "--no-bag",
            "--timeout", repr(STEPPED_TIMEOUT_S - 30.0), "--ros-param", f"nonlinearity.cubic_stiffness:={CUBIC!r}",
            "--no-safety"]  # the study of the Hopf limit cycle itself: it grows to 5x the linear steady amplitude
    result = run_isolated(argv, STEPPED_TIMEOUT_S, listing=out / "shm_after.txt")
    run = GraphRun(summary_from(result, out), result, out)
    run.check_completed()
    return run


def test_cubic_tip_spring_gives_a_bounded_quasi_periodic_response_at_the_predicted_hopf_frequency(
        nonlinear_run: GraphRun) -> None:
    params = preset_parameters("paper_section5", DELAY)
    assert isinstance(params, EquationParameters)
    loop = single_mode_loop(params)
    linear = rightmost_roots(loop, DELAY, 1).roots[0]
    assert linear.real > 0.5  # the linear loop grows (e^(0.52 t): 1e34 over the run)
    predicted = cubic_hopf(loop, DELAY, CUBIC)
    t, x = nonlinear_run.table["time_s"], nonlinear_run.table["displacement"]
    assert t[-1] == pytest.approx(DURATION)
    early = np.abs(x[(t >= 50) & (t < 100)]).max()
    late = np.abs(x[t >= 100]).max()
    assert late < 1.1 * early < 10.0  # bounded: no growth over the last 100 time units
    window = t >= 50.0
    summary = spectral_summary(t[window] - t[window][0], x[window], 1.0 / SAMPLE_PERIOD,
                               params.omega / (2 * math.pi))
    hopf = summary["hopf"]
    assert hopf is not None
    measured = 2 * math.pi * hopf.frequency
    print(f"regime {summary['regime']}; Hopf peak {measured:.4f} rad/unit, amplitude {hopf.amplitude:.4f}; "
          f"describing function {predicted.angular_frequency:.4f} rad/unit, amplitude {predicted.amplitude:.4f} "
          f"(v* = {predicted.effective_stiffness:.4f}); linear rightmost root {linear.imag:.4f}")
    assert summary["regime"] == "quasi-periodic"
    assert measured == pytest.approx(predicted.angular_frequency, rel=0.03)
    assert abs(measured - predicted.angular_frequency) < abs(measured - linear.imag)


def test_nonlinear_graph_equals_the_reference(nonlinear_run: GraphRun) -> None:
    params = preset_parameters("paper_section5", DELAY)
    loop = build_loop(params, SAMPLE_PERIOD)  # type: ignore[arg-type]
    beam = SingleModeBeamStepper(loop.beam.tip_mass_kg, loop.beam.tip_stiffness_n_per_m, 0.0, CUBIC)  # type: ignore[attr-defined]
    samples = int(nonlinear_run.summary["samples"])
    ref = run_closed_loop(loop.msd, loop.delay_line, beam, samples)
    residual = envelope_residual(nonlinear_run.table["displacement"], ref.displacement_m)
    print(f"nonlinear: {samples} samples, residual {residual:.2e}")
    assert residual <= 1e-9


def test_cubic_stiffness_with_the_fe_beam_is_refused(tmp_path: Path, ros_domain_id: int) -> None:
    argv = [str(EXPERIMENT), "--preset", "paper_section5", "--beam", "fe", "--duration", "1", "--domain-id",
            str(ros_domain_id), "--out", str(tmp_path / "run"), "--json", "--no-bag", "--timeout", "60",
            "--ros-param", "nonlinearity.cubic_stiffness:=1.0"]
    result = run_isolated(argv, 120.0, listing=tmp_path / "shm.txt")
    assert result.returncode != 0
    logs = list((tmp_path / "run").rglob("beam_node*.log"))
    text = "".join(p.read_text() for p in logs) + result.stderr
    assert "nonlinearity.cubic_stiffness needs beam_model single_mode" in text, text[-1000:]
