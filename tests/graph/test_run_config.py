"""rtds_bringup.graph_runner.RunConfig, run_graph's one argument: a run asked for wrongly is refused when the
configuration is made, in one line naming the field, and a valid one describes the graph describe_graph does."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
from harness import CONFIG

from rtds_bringup.graph import UsageError, describe_graph
from rtds_bringup.graph_runner import RunConfig
from rtds_core.validation import ParameterError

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
    with pytest.raises(ParameterError, match=r"^RunConfig\.duration "):
        RunConfig(PRESET, 0.017, duration=0.0)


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
