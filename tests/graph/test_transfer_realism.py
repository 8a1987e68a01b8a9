"""transfer_node with a changing delay (seeded jitter, a trace file) and injected sample loss: the graph must
still equal the reference loop of rtds_core sample for sample, and count every loss."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from harness import (
    EXPERIMENT,
    SAMPLE_PERIOD,
    STEPPED_TIMEOUT_S,
    GraphRun,
    envelope_residual,
    preset_parameters,
    run_isolated,
    summary_from,
)

from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.compensation import ActuatorLimits
from rtds_core.steppers import DelayLine
from rtds_core.transfer_models import DelayProfile, SampleLoss

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)


def run_with(tmp_path: Path, domain_id: int, parameters: list[str], duration: float = 8.0) -> GraphRun:
    out = tmp_path / "run"
    argv = [str(EXPERIMENT), "--preset", "paper_experiment", "--delay", "0.017", "--duration", repr(duration),
            "--mode", "stepped", "--domain-id", str(domain_id), "--out", str(out), "--json",
            "--timeout", repr(STEPPED_TIMEOUT_S - 30.0)]
    for assignment in parameters:
        argv += ["--ros-param", assignment]
    result = run_isolated(argv, STEPPED_TIMEOUT_S, listing=out / "shm_after.txt")
    run = GraphRun(summary_from(result, out), result, out)
    run.check_completed()
    return run


def compare(run: GraphRun, profile: DelayProfile | None, loss: SampleLoss | None,
            limits: ActuatorLimits | None = None) -> dict[str, float]:
    loop = build_loop(preset_parameters("paper_experiment", 0.017), SAMPLE_PERIOD)  # type: ignore[arg-type]
    longest = 0.017 if profile is None else profile.max_delay_s
    line = DelayLine(0.017, SAMPLE_PERIOD, extra_history_samples=round((1.0 + longest - 0.017) / SAMPLE_PERIOD))
    samples = int(run.summary["samples"])
    ref = run_closed_loop(loop.msd, line, loop.beam, samples, delay_profile=profile, loss=loss, limits=limits)
    table = run.table
    residuals = {"displacement": envelope_residual(table["displacement"], ref.displacement_m),
                 "force": envelope_residual(table["force"], ref.force_n),
                 "actuator_displacement": envelope_residual(table["actuator_displacement"][1:],
                                                            ref.delayed_displacement_m[1:])}
    print(f"{samples} samples, residuals {residuals}")
    return residuals


def test_jitter_and_loss_equal_the_reference_and_every_loss_is_counted(tmp_path: Path, ros_domain_id: int) -> None:
    run = run_with(tmp_path, ros_domain_id, ["delay.model:=jitter", "delay.jitter_s:=0.003", "delay.seed:=4",
                                             "loss.drop_probability:=0.01", "loss.seed:=9",
                                             "loss.missing_sample:=extrapolate"])
    profile = DelayProfile("jitter", 0.017, SAMPLE_PERIOD, jitter_s=0.003, seed=4)
    loss = SampleLoss(0.01, 9, "extrapolate", SAMPLE_PERIOD)
    residuals = compare(run, profile, loss)
    assert max(residuals.values()) <= 1e-9, residuals
    transfer = run.summary["nodes"]["transfer_node"]
    assert int(float(transfer["dropped"])) == loss.dropped > 40
    assert float(transfer["delay_min_s"]) == pytest.approx(0.014)
    assert transfer["delay_model"] == "jitter"


def test_a_delay_trace_equals_the_reference(tmp_path: Path, ros_domain_id: int) -> None:
    trace = tmp_path / "trace.txt"
    trace.write_text("0 0.012\n4 0.022\n6 0.015\n")
    run = run_with(tmp_path, ros_domain_id, ["delay.model:=trace", f"delay.trace_file:={trace}"])
    residuals = compare(run, DelayProfile("trace", 0.017, SAMPLE_PERIOD, trace_file=trace), None)
    assert max(residuals.values()) <= 1e-9, residuals
    # and the trace did act: the constant 17 ms loop is another trajectory
    assert compare(run, None, None)["displacement"] > 1e-3


def test_actuator_limits_equal_the_reference_and_are_counted(tmp_path: Path, ros_domain_id: int) -> None:
    """The rig's forced motion (2 mm, 25 mm/s at 2 Hz) against a 1.8 mm stroke and a 20 mm/s velocity limit."""
    run = run_with(tmp_path, ros_domain_id, ["actuator.stroke_limit_m:=0.0018",
                                             "actuator.velocity_limit_m_per_s:=0.02"])
    limits = ActuatorLimits(stroke_m=0.0018, velocity_m_per_s=0.02)
    residuals = compare(run, None, None, limits)
    assert max(residuals.values()) <= 1e-9, residuals
    transfer = run.summary["nodes"]["transfer_node"]
    assert int(float(transfer["stroke_limit_hits"])) == limits.stroke_hits > 100
    assert int(float(transfer["velocity_limit_hits"])) == limits.velocity_hits > 100
    assert abs(run.table["actuator_displacement"][1:]).max() <= 0.0018  # (sample 0 has no actuator command)


def test_bad_delay_or_loss_parameters_refuse_to_start_in_one_line(tmp_path: Path, ros_domain_id: int) -> None:
    for parameters, word in ((["delay.jitter_s:=0.001"], "delay.model"),
                             (["delay.model:=trace"], "trace file"),
                             (["loss.missing_sample:=guess", "loss.drop_probability:=0.1"], "missing_sample")):
        out = tmp_path / word.replace(" ", "_")
        argv = [str(EXPERIMENT), "--preset", "paper_experiment", "--duration", "1", "--domain-id",
                str(ros_domain_id), "--out", str(out), "--json", "--timeout", "60"]
        for assignment in parameters:
            argv += ["--ros-param", assignment]
        result = run_isolated(argv, 120.0, listing=tmp_path / "shm.txt")
        assert result.returncode != 0
        summary = json.loads(result.stdout.strip().splitlines()[-1]) if result.stdout.strip().startswith("{") \
            else {}
        log = Path(summary.get("logs", {}).get("transfer_node", "/nonexistent"))
        text = log.read_text() if log.exists() else result.stderr
        assert word in text, (parameters, text[-800:])
