"""The rtds node graph as data: which executables run, with which parameters and environment.

``describe_graph`` is the one description of a run's nodes: ``rtds_experiment`` starts each as a process
(``NodeDescription.command``), and ``launch/rtds.launch.py`` turns each into a launch_ros ``Node`` (package,
executable, parameter file, the same ``-p`` overrides as ROS arguments, the same environment). Nothing here
imports rclpy or launch: the description can be built and checked without a ROS graph.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rtds_core.parameters import EquationParameters, load_experiment

PACKAGE = "rtds_bringup"
#: the loop nodes (package, executable = node name), in the order they are started
NODES = (("rtds_msd_model", "msd_node"), ("rtds_transfer", "transfer_node"), ("rtds_beam_emulator", "beam_node"))
ANALYSIS_NODE = ("rtds_analysis", "analysis_node")
PRESETS = ("paper_section5", "paper_experiment", "three_storey_frame")
#: the loop nodes whose outputs analysis_node reads (msd_node: interface_command; beam_node: interface_force,
#: load_cell, encoder; not transfer_node's actuator_command). The recorder reads them all.
ANALYSED_NODES = frozenset({"msd_node", "beam_node"})
ANALYSIS_NICE = 10  # niceness of analysis_node started by --online-analysis
FASTDDS_PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


class UsageError(Exception):
    """A run that cannot be described or started as asked (a one-line reason)."""


def install_root() -> Path:
    """The colcon install folder holding this package (…/install/rtds_bringup/lib/python3.X/site-packages/…)."""
    env = os.environ.get("RTDS_INSTALL")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / PACKAGE / "share" / PACKAGE).is_dir():
            return parent
    raise UsageError("cannot find the colcon install folder (set RTDS_INSTALL)")


def package_share(root: Path) -> Path:
    """rtds_bringup's share folder in the colcon install folder ``root`` (its presets and profile)."""
    return root / PACKAGE / "share" / PACKAGE


def executable(root: Path, package: str, name: str) -> Path:
    """The installed executable ``ros2 run package name`` would start."""
    path = root / package / "lib" / package / name
    if not path.exists():
        raise UsageError(f"{path} not found: build the workspace (scripts/setup.sh)")
    return path


def fastdds_profile(share: Path) -> Path:
    """The rtds Fast DDS profile (config/fastdds_profile.xml: a 100 ms reliable heartbeat)."""
    return share / "config" / "fastdds_profile.xml"


def resolve_preset(share: Path, preset: str) -> Path:
    """A preset's YAML file: one of PRESETS (in ``share``/config) or the path of a file."""
    if preset in PRESETS:
        return share / "config" / f"{preset}.yaml"
    path = Path(preset)
    if not path.is_file():
        raise UsageError(f"preset {preset!r} is neither {' nor '.join(PRESETS)} nor a file")
    return path


def parameter_value(value: float | int | bool) -> float | int | bool:
    """A parameter override's value as it is written: an int or bool stays one, anything else is a float."""
    return value if isinstance(value, (int, bool)) else float(value)


def observer_overrides(name: str, online_analysis: bool, bag: bool) -> list[str]:
    """The ``observers`` (and beam_node's ``sensor.observers``, msd_node's ``state_observers``) overrides of a node
    started by rtds_experiment: its recorder (the sensors and the numerical model's DOFs only with a bag), plus
    analysis_node where it reads the node's outputs. The loop
    starts only once they have matched: an observer matched late misses the first samples (measured without it:
    analysis_node's first encoder sample was 7787 of a 12 000-sample stepped run). Analysis_node itself gets none."""
    if name not in {node for _, node in NODES}:
        return []
    analysed = int(online_analysis and name in ANALYSED_NODES)
    overrides = ["-p", f"observers:={1 + analysed}"]
    if name == "beam_node":
        overrides += ["-p", f"sensor.observers:={int(bag) + analysed}"]
    if name == "msd_node":
        overrides += ["-p", f"state_observers:={int(bag)}"]
    return overrides


@dataclass(frozen=True)
class NodeDescription:
    """One node of the graph: what ``ros2 run PACKAGE EXECUTABLE --ros-args --params-file FILE OVERRIDES``
    starts, with ``environment`` added to the caller's and, for an observer, a niceness."""

    package: str
    executable: str
    name: str
    parameter_file: Path
    overrides: tuple[str, ...]  # ROS arguments after the parameter file: "-p", "name:=value", ...
    environment: Mapping[str, str] = field(default_factory=dict)
    nice: int = 0

    def ros_arguments(self) -> list[str]:
        """The node's arguments after ``--ros-args``."""
        return ["--params-file", str(self.parameter_file), *self.overrides]

    def command(self, root: Path) -> list[str]:
        """The command line of the installed executable in the colcon install folder ``root``."""
        return [str(executable(root, self.package, self.executable)), "--ros-args", *self.ros_arguments()]


def describe_graph(preset: Path, mode: str, duration_s: float, beam: str, *, delay: float | None = None,
                   sample_period_s: float | None = None, rt_priority: int = 0,
                   parameters: Mapping[str, float | int | bool] | None = None, extra: Sequence[str] = (),
                   online_analysis: bool = False, recorded: bool = True, bag: bool = True, managed: bool = False,
                   profile: Path | None = None) -> list[NodeDescription]:
    """The nodes of one run, in start order (analysis_node first with ``online_analysis``: the loop waits for it).

    Every node gets the preset and the overrides of the run: ``mode``, ``duration_s``, ``beam`` (beam_model), the
    preset's units, ``delay`` (transfer.delay_s, or equation.delay for an equation preset), ``sample_period_s``,
    the realtime SCHED_FIFO ``rt_priority`` (0: none), ``parameters`` (flat names; an int stays an integer) and
    ``extra`` (further ROS arguments, e.g. ``["-p", "name:=value"]``). ``recorded``: a recorder that must see every
    sample observes the loop (rtds_experiment; with ``bag`` also the sensors): the loop nodes wait for it.
    ``managed``: the loop nodes start unconfigured (``autostart:=false``) for a lifecycle manager. ``profile``:
    the Fast DDS profile file given to every node unless the caller's environment names one already."""
    units_equation = isinstance(load_experiment(preset), EquationParameters)
    overrides = ["-p", f"mode:={mode}", "-p", f"duration_s:={duration_s!r}", "-p", f"beam_model:={beam}"]
    if units_equation:
        overrides += ["-p", "units:=equation"]
    if delay is not None:
        overrides += ["-p", f"{'equation.delay' if units_equation else 'transfer.delay_s'}:={float(delay)!r}"]
    if sample_period_s is not None:
        overrides += ["-p", f"sample_period_s:={float(sample_period_s)!r}"]
    if mode == "realtime" and rt_priority:
        overrides += ["-p", f"realtime.sched_priority:={int(rt_priority)}"]
    for key, value in (parameters or {}).items():
        overrides += ["-p", f"{key}:={parameter_value(value)!r}"]
    overrides += extra
    environment = {"OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    if profile is not None and profile.is_file() and FASTDDS_PROFILE_VARIABLE not in os.environ:
        environment[FASTDDS_PROFILE_VARIABLE] = str(profile)
    started = ((ANALYSIS_NODE,) if online_analysis else ()) + NODES
    nodes = []
    for package, name in started:
        loop_node = (package, name) != ANALYSIS_NODE
        nodes.append(NodeDescription(
            package, name, name, preset,
            (*overrides, *(observer_overrides(name, online_analysis, bag) if recorded else ()),
             *(["-p", "autostart:=false"] if managed and loop_node else [])),
            environment, 0 if loop_node else ANALYSIS_NICE))
    return nodes
