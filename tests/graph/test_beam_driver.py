"""beam_node with a lab driver plugin (``-p driver:=package.module:Class``) instead of the emulated beam.

The plugin is tests/graph/fake_driver.py:SpringDriver (F = k x, every call logged exactly), imported by
the beam_node process through PYTHONPATH. The graph runs stepped with ``run_graph(extra=[-p ...])``
(paper_experiment, fractional delay 12.5 ms so the transfer node interpolates); checked against
independent computations:

* every recorded force is k times the recorded actuator displacement of that sample (bit for bit);
* the driver log: ``init`` with the node's sample period and k, one ``reset`` before anything else, one
  ``apply`` per released sample in sample order whose (x, v, a) equal ``DelayLine(12.5 ms)`` of the
  recorded MSD commands (the first N of them are the recorded actuator commands), one ``stop``, last;
* the recorded MSD trajectory equals ``run_closed_loop`` with the same spring as beam stepper.
An unknown or incomplete driver makes beam_node refuse to start (exit 2, one stderr line naming it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from harness import CONFIG, INSTALL, preset_parameters, run_graph_subprocess, run_isolated

from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.steppers import Command

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

HERE = Path(__file__).resolve().parent
PRESET = CONFIG / "paper_experiment.yaml"
DELAY_S = 0.0125
DURATION_S = 5.0
SAMPLES = 5000
STIFFNESS = 1500.0
BEAM_NODE = INSTALL / "rtds_beam_emulator" / "lib" / "rtds_beam_emulator" / "beam_node"


def plugin_env() -> dict[str, str]:
    path = os.environ.get("PYTHONPATH", "")
    return dict(os.environ, PYTHONPATH=str(HERE) + (os.pathsep + path if path else ""))


class Spring:
    """The same spring as a BeamStepper for the reference loop."""

    def step(self, x: float, v: float, a: float) -> float:
        return STIFFNESS * x

    def reset(self) -> None:
        pass


def test_driver_plugin_gets_every_sample_in_order_and_its_forces_close_the_loop(tmp_path: Path,
                                                                                ros_domain_id: int) -> None:
    log = tmp_path / "driver.log"
    extra = ["-p", "driver:=fake_driver:SpringDriver", "-p", f"driver_parameters.stiffness_n_per_m:={STIFFNESS!r}",
             "-p", f"driver_parameters.log_path:={log}",
             # the MSD on a 1500 N/m spring 12.5 ms late grows (root 1.69 + 31.2i /s: the delayed stiffness is a
             # negative damping k tau = 18.75 N s/m > C); the instability guard stops it at 1.2 s (it did), and
             # this test of the driver interface wants the whole run
             "-p", "safety.enabled:=false"]
    run = run_graph_subprocess(tmp_path / "run", ros_domain_id, PRESET, DELAY_S, DURATION_S, extra=extra,
                               env=plugin_env())
    run.check_completed()
    summary = run.summary
    assert summary["samples"] == SAMPLES
    assert summary["nodes"]["beam_node"]["driver"] == "fake_driver:SpringDriver"
    table = run.table

    # forces: F = k x of the actuator command, every sample
    np.testing.assert_array_equal(table["force"][1:], STIFFNESS * table["actuator_displacement"][1:])
    assert np.all(np.isfinite(table["force"]))

    # the call sequence
    lines = [line.split() for line in log.read_text().splitlines()]
    kinds = [line[0] for line in lines]
    assert kinds[0] == "init" and float.fromhex(lines[0][1]) == 1e-3 and float.fromhex(lines[0][2]) == STIFFNESS
    assert kinds[1] == "reset" and kinds.count("reset") == 1
    assert kinds[-1] == "stop" and kinds.count("stop") == 1, kinds[-5:]
    assert kinds.count("init") == 1
    applies = np.array([[float.fromhex(v) for v in line[1:]] for line in lines if line[0] == "apply"])
    assert kinds[2:-1] == ["apply"] * len(applies)
    released = int(summary["nodes"]["transfer_node"]["released"])
    assert len(applies) == int(summary["nodes"]["beam_node"]["applied"]) == released
    np.testing.assert_array_equal(applies[:, 3], STIFFNESS * applies[:, 0])

    # one apply per sample, in sample order: the delay line of the recorded commands, samples 1..released
    line = build_loop(preset_parameters("paper_experiment", DELAY_S), 1e-3).delay_line  # type: ignore[arg-type]
    line.reset()
    delayed = []
    for k in range(SAMPLES + 1):
        line.push(Command(k * 1e-3, table["displacement"][k], table["velocity"][k], table["acceleration"][k]))
        # command k completes the samples up to k + floor(tau / h) (what the transfer node releases)
        delayed += [line.delayed_at(j)[1:] for j in range(len(delayed) + 1, k + line.whole_samples + 1)]
    assert released == SAMPLES + line.whole_samples  # the stepped look-ahead past the end of the run
    expected = np.array(delayed)
    np.testing.assert_array_equal(applies[:, :3], expected)
    np.testing.assert_array_equal(applies[:SAMPLES, 0], table["actuator_displacement"][1:])

    # the loop the graph closed through the driver is the reference loop with that spring
    components = build_loop(preset_parameters("paper_experiment", DELAY_S), 1e-3)  # type: ignore[arg-type]
    reference = run_closed_loop(components.msd, components.delay_line, Spring(), SAMPLES)
    np.testing.assert_array_equal(table["displacement"], reference.displacement_m)
    np.testing.assert_array_equal(table["force"], reference.force_n)


@pytest.mark.parametrize(("spec", "named"), [
    ("fake_driver:NoSuchDriver", "NoSuchDriver"),
    ("no_such_lab_module:Driver", "no_such_lab_module"),
    ("fake_driver:NotADriver", "apply"),
    ("fake_driver", "fake_driver"),
])
def test_beam_node_refuses_an_unknown_driver(tmp_path: Path, ros_domain_id: int, spec: str, named: str) -> None:
    env = dict(plugin_env(), ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = run_isolated([str(BEAM_NODE), "--ros-args", "--params-file", str(PRESET), "-p", f"driver:={spec}",
                           "-p", "startup_timeout_s:=1.0"], 90.0, env=env, listing=tmp_path / "shm.txt")
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, (result.returncode, lines[:10])
    assert len(lines) == 1, lines[:10]
    assert lines[0].startswith("beam_node: error: parameter driver"), lines[0]
    assert named in lines[0], lines[0]
    assert not result.leftovers
