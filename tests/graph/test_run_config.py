"""rtds_bringup.graph_runner.RunConfig, run_graph's one argument: a run asked for wrongly is refused when the
configuration is made, in one line naming the field, and a valid one describes the graph describe_graph does."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from harness import CONFIG, INSTALL

from rtds_bringup.graph import UsageError, describe_graph
from rtds_bringup.run_config import RunConfig

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)

PRESET = CONFIG / "paper_experiment.yaml"


@pytest.mark.parametrize(("changes", "field"), [
    ({"mode": "fast"}, "mode"),
    ({"beam": "plate"}, "beam"),
    ({"delay": 0.0}, "delay"),
    ({"delay": float("nan")}, "delay"),
    ({"sample_period_s": -1e-3}, "sample_period_s"),
    ({"timeout_s": 0.0}, "timeout_s"),
    ({"rt_priority": 99}, "rt_priority"),
    ({"monitor_rate_hz": -1.0}, "monitor_rate_hz"),
    ({"managed": True, "runs": 0}, "runs"),
    ({"runs": 2}, "runs"),
    ({"deactivate": ("transfer_node", 1.0)}, "deactivate"),
    ({"reset_between_runs": True}, "reset_between_runs"),
    ({"managed": True, "deactivate": ("recorder", 1.0)}, "deactivate"),
    ({"inject_kill": ("msd_node", -1.0)}, "inject_kill"),
    ({"inject_kill": ("msd_node", 1.0), "attach": True}, "inject_kill"),
    ({"managed": True, "restart_after": 1.0}, "restart_after"),
    ({"managed": True, "attach": True}, "managed"),
])
def test_a_wrong_field_is_refused_in_one_line_naming_it(changes: dict[str, Any], field: str) -> None:
    with pytest.raises(UsageError) as refused:
        RunConfig(PRESET, **{"delay": 0.017, **changes})
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"RunConfig.{field} "), message


def test_a_duration_without_a_sample_is_refused_naming_the_field() -> None:
    with pytest.raises(UsageError, match=r"^RunConfig\.duration must be > 0, got 0"):
        RunConfig(PRESET, 0.017, duration=0.0)


@pytest.mark.parametrize(("arguments", "message"), [
    (["--delay", "0"], "--delay must be a finite number > 0, got 0.0"),
    (["--duration", "nan"], "--duration must be finite"),
    (["--sample-period=-1e-3"], "--sample-period must be a finite number > 0"),
    (["--rt-priority", "99"], "--rt-priority must be in 0..98, got 99"),
    (["--monitor-rate=-1"], "--monitor-rate must be in 0..1e6 Hz"),
    (["--runs", "2"], "--runs needs --managed"),
    (["--managed", "--runs", "0"], "--runs must be >= 1, got 0"),
    (["--reset-between-runs"], "--reset-between-runs needs --managed"),
    (["--managed", "--deactivate", "recorder:1"], "--deactivate must be (one of beam_node, msd_node, transfer_node"),
    (["--managed", "--deactivate", "beam_node:1", "--restart-after=-1"], "--restart-after needs --deactivate and"),
    (["--inject-kill", "msd_node:1", "--attach"], "--inject-kill needs a graph started here (not --attach)"),
    (["--managed", "--attach"], "--managed starts the graph here: not with --attach"),
    (["--inject-kill", "msd_node"], "--inject-kill expects NODE:SECONDS, got 'msd_node'"),
    (["--managed", "--sweep-delay", "0.01:0.02:2"], "--managed is one run: not with a sweep"),
    (["--compensation-adaptation-gain", "2", "--compensation-order", "1"],
     "--compensation-adaptation-gain: parameter compensation.adaptation_gain = 2.0 is outside [0, 1]"),
    (["--actuator-lag", "inf"], "--actuator-lag: parameter actuator.time_constant_s must be finite, got inf"),
    (["--compensation-spacing-samples", "0", "--compensation-order", "1"],
     "--compensation-spacing-samples: parameter compensation.point_spacing_samples = 0 is outside [1, 100000]"),
    (["--compensation-horizon", "0.01"], "--compensation-horizon/-spacing-samples/-adaptation-gain need "
                                         "--compensation-order"),
])
def test_rtds_experiment_refuses_what_runconfig_refuses_naming_its_options(
        arguments: list[str], message: str, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The command line makes a RunConfig and shows its refusal with the options' names (one set of checks)."""
    from rtds_bringup.cli import main

    monkeypatch.setenv("RTDS_INSTALL", str(INSTALL))
    assert main(["--preset", "paper_experiment", *arguments]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"rtds_experiment: error: {message}"), last


def test_a_valid_configuration_is_frozen_and_describes_the_graph_of_its_fields(tmp_path: Path) -> None:
    config = RunConfig(PRESET, 0.02, "realtime", 3.0, "fe", tmp_path, sample_period_s=0.002, rt_priority=30,
                       online_analysis=True, bag=False, parameters={"forcing.frequency_hz": 1.5},
                       extra=("-p", "delay.model:=jitter"), managed=True, runs=2,
                       deactivate=("beam_node", 1.0), restart_after=0.5, reset_between_runs=True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.runs = 3  # type: ignore[misc]
    assert config.graph(None) == describe_graph(
        PRESET, "realtime", 3.0, "fe", delay=0.02, sample_period_s=0.002, rt_priority=30,
        parameters={"forcing.frequency_hz": 1.5}, extra=("-p", "delay.model:=jitter"), online_analysis=True,
        bag=False, managed=True)
    assert dataclasses.replace(config, delay=0.03).graph(None) != config.graph(None)


def test_the_runner_loads_no_numerics_before_it_starts_the_nodes() -> None:
    """rtds_experiment's own modules (command line, runner, recorder, bag writer, lifecycle client) import neither
    numba nor scipy: a run starts its nodes after these imports, and the nodes load the numerics themselves."""
    probe = ("import sys\n"
             "import rtds_bringup.cli, rtds_bringup.graph_runner, rtds_bringup.lifecycle\n"
             "import rtds_analysis.bag, rtds_analysis.recorder\n"
             "loaded = [name for name in ('numba', 'scipy', 'matplotlib') if name in sys.modules]\n"
             "assert not loaded, loaded\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]


def test_the_bags_parameters_hold_the_runs_ros_param_assignments() -> None:
    """What rtds_experiment writes into the bag (rtds.parameters) is what the nodes ran with: its --ros-param
    assignments too, typed as a node reads them (YAML)."""
    from rtds_bringup.graph_runner import _assignments

    assert _assignments(("-p", "fe.modal_damping_ratio:=0.05", "-p", "driver:=emulated", "--log-level", "warn",
                         "-p", "load_vector:=[1.0, 2]", "-p", "publish_sensor_topics:=false")) == {
        "fe.modal_damping_ratio": 0.05, "driver": "emulated", "load_vector": [1.0, 2], "publish_sensor_topics": False}
