"""RunConfig: one graph run as asked (rtds_bringup.graph_runner.run_graph's argument), checked once, when made.

The checks name the fields they refuse. ``RunConfigError.named`` says the same sentence with other names for
the fields: rtds_experiment shows its options' (``--runs needs --managed``), so that the command line and the
Python API refuse the same runs by the same rules.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from rtds_bringup.graph import NODES, NodeDescription, UsageError, describe_graph
from rtds_common.monitor import DEFAULT_MONITOR_RATE_HZ
from rtds_core.validation import ParameterError, run_sample_count

MODES = ("stepped", "realtime")
BEAMS = ("single_mode", "fe")


class RunConfigError(UsageError):
    """A refused RunConfig. ``fields`` are the fields the sentence names, ``explain`` builds it from their names;
    str() names them ``RunConfig.<field>``, ``named(name)`` as ``name(field)`` gives."""

    def __init__(self, fields: tuple[str, ...], explain: Callable[..., str]) -> None:
        self.fields = fields
        self._explain = explain
        super().__init__(self.named(lambda name: f"RunConfig.{name}"))

    def named(self, name: Callable[[str], str]) -> str:
        """The sentence with each field called ``name(field)``."""
        return self._explain(*(name(f) for f in self.fields))


@dataclass(frozen=True)
class RunConfig:
    """One graph run as asked, checked when made: each error one line naming the field (RunConfigError).

    ``preset``: its YAML file. ``delay``: the transfer delay (s for an SI preset, equation time units for an
    equation one; None: the preset's). ``mode``, ``duration`` (same unit as ``delay``), ``beam``: the run.
    ``out``: its folder. ``domain_id``: its ROS_DOMAIN_ID (None: random in 120-220). ``sample_period_s``: overrides
    the preset's. ``extra``: further ROS arguments for every node (``-p name:=value``). ``timeout_s``: give up after
    this long (wall clock; None: 60 s plus 3 x ``duration`` in real time, 660 s stepped).
    ``rt_priority``: real time: the nodes' SCHED_FIFO priority (0: normal scheduling). ``bag``: record a bag.
    ``online_analysis``: also start analysis_node (its spectra go into the bag).
    ``attach``: start nothing; record a graph started elsewhere (e.g. one node per host with ``ros2 run``)
    on the current ROS_DOMAIN_ID and discovery settings, until every node has reported its final status.
    ``parameters``: further ROS parameter overrides (flat names, e.g. ``forcing.frequency_hz``; an int stays an
    integer parameter), given to every node and recorded in the bag with the preset.
    ``inject_kill``: (node, seconds): a fault test: SIGKILL that node this long after its first loop sample was
    recorded (the summary's ``injected_kill`` says when, as the sample index the MSD had reached).
    ``managed``: the loop nodes start unconfigured (``autostart:=false``) and this process drives their lifecycle
    (rtds_bringup.lifecycle): configure and activate (beam, transfer, msd), and after the run deactivate and
    shutdown; ``runs`` > 1: that many runs in the same processes (each re-activated: a new run from rest), each
    recorded in ``out/run_NN``, the list in ``out/runs.json``. ``deactivate`` (managed): (node, seconds):
    deactivate that node this long after the loop started (the transfer node: the safe stop of a lifecycle
    deactivate; the beam: a stopped rig), and with ``restart_after`` activate it again that much later (the loop
    must not resume by itself).
    ``reset_between_runs`` (managed): call the transfer node's safety_reset before each later run (what an
    operator does after an emergency stop, once the rig is checked); without it a latched stop refuses the next run.
    ``monitor_rate_hz``: republish each recorded topic at most this often on ``monitor/<topic>`` (rtds_common.monitor;
    0: no monitor topics).
    """

    preset: Path
    delay: float | None = None
    mode: str = "stepped"
    duration: float = 10.0
    beam: str = "single_mode"
    out: Path = Path("out/experiment")
    domain_id: int | None = None
    sample_period_s: float | None = None
    extra: tuple[str, ...] = ()
    timeout_s: float | None = None
    attach: bool = False
    rt_priority: int = 0
    bag: bool = True
    online_analysis: bool = False
    parameters: Mapping[str, float | int | bool] = field(default_factory=dict)
    inject_kill: tuple[str, float] | None = None
    managed: bool = False
    runs: int = 1
    deactivate: tuple[str, float] | None = None
    restart_after: float | None = None
    reset_between_runs: bool = False
    monitor_rate_hz: float = DEFAULT_MONITOR_RATE_HZ

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise RunConfigError(("mode",), lambda mode: f"{mode} must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.beam not in BEAMS:
            raise RunConfigError(("beam",), lambda beam: f"{beam} must be one of {', '.join(BEAMS)}, got {self.beam!r}")
        try:
            run_sample_count(self.duration, name="duration")
        except ParameterError as error:
            detail = str(error).splitlines()[0].removeprefix("duration")
            raise RunConfigError(("duration",), lambda duration: duration + detail) from None
        for name in ("delay", "sample_period_s", "timeout_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise RunConfigError((name,), lambda named, value=value: f"{named} must be a finite number > 0, "
                                                                           f"got {value!r}")
        if not 0 <= self.rt_priority <= 98:
            raise RunConfigError(("rt_priority",), lambda rt: f"{rt} must be in 0..98, got {self.rt_priority!r}")
        if not 0 <= self.monitor_rate_hz <= 1e6:
            raise RunConfigError(("monitor_rate_hz",),
                                 lambda rate: f"{rate} must be in 0..1e6 Hz, got {self.monitor_rate_hz!r}")
        if self.runs < 1:
            raise RunConfigError(("runs",), lambda runs: f"{runs} must be >= 1, got {self.runs!r}")
        loop_nodes = sorted(name for _, name in NODES)
        for name in ("inject_kill", "deactivate"):
            chosen = getattr(self, name)
            if chosen is not None and (chosen[0] not in loop_nodes or not chosen[1] >= 0):
                raise RunConfigError((name,), lambda named, chosen=chosen: (
                    f"{named} must be (one of {', '.join(loop_nodes)}, seconds >= 0), got {chosen!r}"))
        if self.inject_kill is not None and self.attach:
            raise RunConfigError(("inject_kill", "attach"), lambda kill, attach: f"{kill} needs a graph started here "
                                                                                 f"(not {attach})")
        for name, asked in (("runs", self.runs != 1), ("deactivate", self.deactivate is not None),
                            ("reset_between_runs", self.reset_between_runs)):
            if asked and not self.managed:
                raise RunConfigError((name, "managed"), lambda named, managed: f"{named} needs {managed}")
        if self.restart_after is not None and (self.deactivate is None or not self.restart_after >= 0):
            raise RunConfigError(("restart_after", "deactivate"), lambda restart, deactivate: (
                f"{restart} needs {deactivate} and must be >= 0, got {self.restart_after!r}"))
        if self.managed and self.attach:
            raise RunConfigError(("managed", "attach"),
                                 lambda managed, attach: f"{managed} starts the graph here: not with {attach}")

    def graph(self, profile: Path | None) -> list[NodeDescription]:
        """The nodes this run starts (rtds_bringup.graph.describe_graph), with Fast DDS ``profile``."""
        return describe_graph(self.preset, self.mode, self.duration, self.beam, delay=self.delay,
                              sample_period_s=self.sample_period_s, rt_priority=self.rt_priority,
                              parameters=self.parameters, extra=self.extra, online_analysis=self.online_analysis,
                              bag=self.bag, managed=self.managed, profile=profile)
