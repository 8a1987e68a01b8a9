"""rtds_bringup.graph.describe_graph: the one description of a run's nodes (what rtds_experiment starts and what
rtds.launch.py launches): the node set in start order, executables that exist in the installed workspace, a
preset's parameters and units, and the very commands and environment run_graph starts its processes with."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest
from harness import CONFIG, INSTALL, PYTHON, run_isolated, summary_from

from rtds_bringup.graph import (
    ANALYSIS_NICE,
    FASTDDS_PROFILE_VARIABLE,
    NodeDescription,
    describe_graph,
    fastdds_profile,
    package_share,
)

LOOP = [("rtds_msd_model", "msd_node"), ("rtds_transfer", "transfer_node"), ("rtds_beam_emulator", "beam_node")]


def _assignments(node: NodeDescription) -> dict[str, str]:
    """The node's ``-p name:=value`` overrides as {name: value} (a later one wins, as in rcl)."""
    overrides = list(node.overrides)
    assert overrides[::2] == ["-p"] * (len(overrides) // 2), overrides
    return dict(item.split(":=", 1) for item in overrides[1::2])


@pytest.mark.unit
@pytest.mark.parametrize("online_analysis", [False, True])
def test_the_loop_nodes_in_start_order_and_analysis_node_first(online_analysis: bool) -> None:
    nodes = describe_graph(CONFIG / "paper_experiment.yaml", "stepped", 2.0, "single_mode",
                           online_analysis=online_analysis)
    expected = ([("rtds_analysis", "analysis_node")] if online_analysis else []) + LOOP
    assert [(node.package, node.executable) for node in nodes] == expected
    assert [node.name for node in nodes] == [name for _, name in expected]
    assert [node.nice for node in nodes] == [ANALYSIS_NICE] * online_analysis + [0, 0, 0]


@pytest.mark.unit
def test_every_executable_exists_in_the_installed_workspace() -> None:
    for node in describe_graph(CONFIG / "paper_experiment.yaml", "stepped", 2.0, "fe", online_analysis=True):
        command = node.command(INSTALL)
        path = Path(command[0])
        assert path == INSTALL / node.package / "lib" / node.package / node.executable
        assert path.is_file() and path.stat().st_mode & stat.S_IXUSR, path
        assert command[1:4] == ["--ros-args", "--params-file", str(CONFIG / "paper_experiment.yaml")]


@pytest.mark.unit
def test_an_si_preset_gets_the_run_s_overrides_in_seconds() -> None:
    nodes = describe_graph(CONFIG / "paper_experiment.yaml", "realtime", 3.5, "fe", delay=0.02,
                           sample_period_s=0.002, rt_priority=30,
                           parameters={"forcing.frequency_hz": 2, "safety.enabled": False,
                                       "actuator.time_constant_s": 1},
                           extra=["-p", "delay.model:=jitter"])
    for node in nodes:
        assert node.parameter_file == CONFIG / "paper_experiment.yaml"
        assigned = _assignments(node)
        assert {key: assigned[key] for key in ("mode", "duration_s", "beam_model", "transfer.delay_s",
                                               "sample_period_s", "realtime.sched_priority", "forcing.frequency_hz",
                                               "safety.enabled", "delay.model")} == {
            "mode": "realtime", "duration_s": "3.5", "beam_model": "fe", "transfer.delay_s": "0.02",
            "sample_period_s": "0.002", "realtime.sched_priority": "30", "forcing.frequency_hz": "2",
            "safety.enabled": "False", "delay.model": "jitter"}
        assert "units" not in assigned and "equation.delay" not in assigned and "autostart" not in assigned


@pytest.mark.unit
def test_an_equation_preset_gets_equation_units_and_its_delay() -> None:
    for node in describe_graph(CONFIG / "paper_section5.yaml", "stepped", 40.0, "single_mode", delay=0.9,
                               rt_priority=30, managed=True):
        assigned = _assignments(node)
        assert assigned["units"] == "equation" and assigned["equation.delay"] == "0.9"
        assert "transfer.delay_s" not in assigned
        assert "realtime.sched_priority" not in assigned  # stepped: no real-time scheduling
        assert assigned["autostart"] == "false"  # managed: a lifecycle manager drives them


@pytest.mark.unit
@pytest.mark.parametrize(("recorded", "bag", "online_analysis"),
                         [(True, True, False), (True, False, True), (False, True, False)])
def test_observers_only_where_a_recorder_or_analysis_node_reads(recorded: bool, bag: bool,
                                                                 online_analysis: bool) -> None:
    nodes = {node.name: _assignments(node) for node in describe_graph(
        CONFIG / "paper_experiment.yaml", "stepped", 2.0, "single_mode", recorded=recorded, bag=bag,
        online_analysis=online_analysis)}
    analysed = int(online_analysis)
    if recorded:
        assert nodes["msd_node"]["observers"] == str(1 + analysed)
        assert nodes["transfer_node"]["observers"] == "1"
        assert nodes["beam_node"]["sensor.observers"] == str(int(bag) + analysed)
        assert nodes["msd_node"]["state_observers"] == str(int(bag))
    else:  # the launch file: nothing observes the graph, the loop does not wait
        assert not any("observers" in key for assigned in nodes.values() for key in assigned)
    assert "observers" not in nodes.get("analysis_node", {})


@pytest.mark.unit
def test_the_fast_dds_profile_unless_the_caller_chose_one(monkeypatch: pytest.MonkeyPatch) -> None:
    profile = fastdds_profile(package_share(INSTALL))
    assert profile.is_file()
    monkeypatch.delenv(FASTDDS_PROFILE_VARIABLE, raising=False)
    node = describe_graph(CONFIG / "paper_experiment.yaml", "stepped", 2.0, "single_mode", profile=profile)[0]
    assert node.environment == {"OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1",
                                FASTDDS_PROFILE_VARIABLE: str(profile)}
    monkeypatch.setenv(FASTDDS_PROFILE_VARIABLE, "/elsewhere/profile.xml")
    node = describe_graph(CONFIG / "paper_experiment.yaml", "stepped", 2.0, "single_mode", profile=profile)[0]
    assert FASTDDS_PROFILE_VARIABLE not in node.environment


#: run_graph with subprocess.Popen replaced: each "node" is recorded (command, environment, niceness) and exits 2
#: at once (refused to start), so run_graph ends its run without a loop. The caller's environment lacks what the
#: description adds (no Fast DDS profile chosen, other values), so that only the description can put it there.
_CAPTURE_CODE = """
import json, os, subprocess, sys
os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
os.environ.update(OPENBLAS_NUM_THREADS="4", PYTHONUNBUFFERED="")
from pathlib import Path
from rtds_bringup.graph_runner import run_graph
from rtds_bringup.run_config import RunConfig
started = []
class Refused:
    returncode = 2
    def __init__(self, argv, env=None, preexec_fn=None, **_):
        started.append({"argv": argv, "env": env, "nice": getattr(preexec_fn, "args", [0])[0]})
        self.pid = 0
    def poll(self): return 2
    def wait(self, timeout=None): return 2
    def send_signal(self, signal): pass
    def kill(self): pass
subprocess.Popen = Refused
a = json.loads(sys.argv[1])
summary = run_graph(RunConfig(Path(a["preset"]), 0.9, "stepped", 4.0, "fe", Path(a["out"]), domain_id=a["domain_id"],
                              timeout_s=30.0, online_analysis=True, parameters={"forcing.frequency_hz": 2.5},
                              extra=("-p", "delay.model:=jitter")))
summary["started"] = started
print(json.dumps(summary))
"""


def test_run_graph_starts_the_described_nodes(tmp_path: Path, ros_domain_id: int,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The commands and environment run_graph starts its processes with are describe_graph's, node for node."""
    preset = CONFIG / "paper_section5.yaml"
    arguments = {"preset": str(preset), "out": str(tmp_path / "run"), "domain_id": ros_domain_id}
    result = run_isolated([str(PYTHON), "-c", _CAPTURE_CODE, json.dumps(arguments)], 90.0,
                          listing=tmp_path / "shm_after.txt")
    started = summary_from(result, tmp_path / "run")["started"]
    monkeypatch.delenv(FASTDDS_PROFILE_VARIABLE, raising=False)  # as in the child: the profile is the description's
    described = describe_graph(preset, "stepped", 4.0, "fe", delay=0.9, online_analysis=True,
                               parameters={"forcing.frequency_hz": 2.5}, extra=["-p", "delay.model:=jitter"],
                               profile=fastdds_profile(package_share(INSTALL)))
    assert [entry["argv"] for entry in started] == [node.command(INSTALL) for node in described]
    for entry, node in zip(started, described, strict=True):
        assert node.environment[FASTDDS_PROFILE_VARIABLE] == str(fastdds_profile(package_share(INSTALL)))
        expected = {"ROS_DOMAIN_ID": str(ros_domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                    **node.environment}
        assert {key: entry["env"].get(key) for key in expected} == expected
        assert entry["nice"] == node.nice
