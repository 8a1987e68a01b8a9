"""Each loop node on its own (virtual) host, started as ``ros2 run`` would start it, with nothing but
ROS_DOMAIN_ID, the DDS transport/discovery settings of the harness and the parameter file.

Four network namespaces on one bridge (``netns.VirtualHosts``): h0 msd_node, h1 transfer_node,
h2 beam_node, h3 the recorder (``rtds_experiment --attach``). Only UDPv4 is enabled, so every sample
between hosts crosses the bridge; the tests check that it did (eth0 byte counters, no SHM port).
The namespaces have no route out of the machine, so no DDS traffic leaves it.

Both once exposed real defects (an end marker or final status lost when a node exited right after
publishing it; a real-time transfer node crashing after a CPU stall): the nodes now wait for the
acknowledgement of their last messages and hold instead of crashing. ``GraphRun.check_completed``
names a missing final status if that ever comes back.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import shlex
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, INSTALL, REPO
from netns import VirtualHosts, shm_files

from rtds_core.closed_loop import build_loop, run_closed_loop
from rtds_core.parameters import load_parameters, read_ros_parameter_file

VHFactory = Callable[..., VirtualHosts]

RECORDER = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_experiment"
NODES = (("rtds_msd_model", "msd_node"), ("rtds_transfer", "transfer_node"), ("rtds_beam_emulator", "beam_node"))
RECORDER_HOST = 3
# Hard limits (everything on the four hosts is SIGKILLed after them). A healthy run takes ~3-6 s (stepped)
# and ~9-12 s (realtime), mostly start-up; the limits leave room for a loaded 2-core machine.
STEPPED_TIMEOUT_S = 40.0
REALTIME_TIMEOUT_S = 40.0
BYTES_PER_SAMPLE = 3 * 8  # interface_command / actuator_command: x, v, a as float64 (lower bound of the CDR)


def executable(package: str, name: str) -> Path:
    path = INSTALL / package / "lib" / package / name
    if not path.exists():
        pytest.fail(f"{path} not found: build the workspace first (bash scripts/setup.sh)")
    return path


def domain_shm(names: set[str], domain_id: int) -> set[str]:
    """Fast DDS SHM-transport files (fastrtps_port<N>*, sem.fastrtps_port<N>_mutex) of one domain's ports."""
    base = 7400 + 250 * domain_id
    out = set()
    for name in names:
        stem = name.removeprefix("sem.")
        if stem.startswith("fastrtps_port"):
            digits = "".join(c for c in stem.removeprefix("fastrtps_port") if c.isdigit())
            if digits and base <= int(digits) < base + 250:
                out.add(name)
    return out


def _kill_group(proc: subprocess.Popen[str]) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


@dataclass
class GraphRun:
    summary: dict[str, Any]
    exit_codes: dict[str, int | None]
    recorder_exit: int | None
    stats_before: list[dict[str, int]]
    stats_after: list[dict[str, int]]
    new_shm: set[str]
    wall_s: float
    logs: dict[str, str]

    def tx(self, host: int) -> int:
        return self.stats_after[host]["tx_bytes"] - self.stats_before[host]["tx_bytes"]

    def rx(self, host: int) -> int:
        return self.stats_after[host]["rx_bytes"] - self.stats_before[host]["rx_bytes"]

    def explain(self) -> str:
        parts = [
            f"exit codes {self.exit_codes}, recorder {self.recorder_exit}, wall {self.wall_s:.1f} s",
            f"summary {json.dumps(self.summary)[:2000]}",
        ]
        parts += [f"--- {name} ---\n{text[-3000:]}" for name, text in self.logs.items()]
        return "\n".join(parts)

    def check_completed(self) -> None:
        """Every node exited 0 and its final 'finished' status reached the recorder."""
        statuses = self.summary.get("nodes", {})
        lost = [name for _, name in NODES if self.exit_codes.get(name) == 0 and name not in statuses]
        assert not lost, (
            f"{lost} exited 0 but their final /diagnostics status never reached the recorder: the last "
            "sample a node publishes before it exits is lost intermittently (see the module docstring)\n"
            + self.explain()
        )
        hung = [name for _, name in NODES if self.exit_codes.get(name) is None or self.exit_codes[name] < 0]
        assert not hung, f"{hung} did not exit by themselves (killed at the deadline)\n" + self.explain()
        assert self.exit_codes == {name: 0 for _, name in NODES}, self.explain()
        assert self.recorder_exit == 0, self.explain()
        assert self.summary["ok"], self.explain()
        assert {s.get("message") for s in statuses.values()} == {"finished"}, self.explain()


WALKTHROUGH = REPO / "docs" / "separate_hosts.md"
WALKTHROUGH_MARK = "<!-- separate-hosts-walkthrough"
#: the walkthrough's host sections, by the virtual host they run on (recorder last: RECORDER_HOST)
WALKTHROUGH_HOSTS = {"msd host": 0, "transfer host": 1, "beam host": 2, "recorder host": RECORDER_HOST}


def walkthrough_commands(path: Path = WALKTHROUGH) -> dict[int, str]:
    """The bash command line of each virtual host, from the fenced block after WALKTHROUGH_MARK in ``path``:
    the ``# every host`` lines, then that host's own lines (a ``# NAME host`` comment opens a section)."""
    block = path.read_text().split(WALKTHROUGH_MARK, 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    sections: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in block.splitlines():
        if line.startswith("# "):
            current = sections.setdefault(line[2:].split(" (", 1)[0].strip(), [])
        elif line.strip():
            assert current is not None, f"{path}: a command before the first '# ... host' line: {line}"
            current.append(line)
    common = sections.pop("every host")
    assert set(sections) == set(WALKTHROUGH_HOSTS), sorted(sections)
    return {WALKTHROUGH_HOSTS[name]: "\n".join([*common, *lines]) for name, lines in sections.items()}


def graph_commands(preset: Path, node_overrides: Sequence[str], recorder_args: Sequence[str], out: Path,
                   timeout_s: float) -> dict[int, str]:
    """Recorder on h3, msd/transfer/beam on h0/h1/h2: ``<exe> --ros-args --params-file <preset> <overrides>``."""
    commands = {host: shlex.join([str(executable(package, name)), "--ros-args", "--params-file", str(preset),
                                  *node_overrides]) for host, (package, name) in enumerate(NODES)}
    commands[RECORDER_HOST] = shlex.join([str(RECORDER), "--attach", "--preset", str(preset), "--out", str(out),
                                          "--json", "--timeout", f"{timeout_s - 5.0:g}", *recorder_args])
    return commands


def run_on_separate_hosts(vh: VirtualHosts, commands: dict[int, str], timeout_s: float,
                          cwd: Path | None = None) -> GraphRun:
    """The recorder's command on h3, then the nodes' on h0/h1/h2 (each ``bash -c`` of its lines, in ``cwd``),
    with the harness' environment only. Everything is SIGKILLed after ``timeout_s``."""
    assert vh.n == 4
    shm_before = shm_files()
    stats_before = [vh.link_stats(i) for i in range(vh.n)]
    started = time.monotonic()
    deadline = started + timeout_s
    recorder = vh.popen(RECORDER_HOST, ["bash", "-c", commands[RECORDER_HOST]], cwd=cwd)
    nodes: dict[str, subprocess.Popen[str]] = {}
    for host, (_, name) in enumerate(NODES):
        nodes[name] = vh.popen(host, ["bash", "-c", commands[host]], stdout=subprocess.DEVNULL, cwd=cwd)
    recorder_out = ""
    try:
        recorder_out, _ = recorder.communicate(timeout=max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        _kill_group(recorder)
        with contextlib.suppress(subprocess.TimeoutExpired):
            recorder_out, _ = recorder.communicate(timeout=5)
    for proc in nodes.values():
        try:
            proc.wait(timeout=max(0.5, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=5)
    wall = time.monotonic() - started
    stats_after = [vh.link_stats(i) for i in range(vh.n)]
    summary: dict[str, Any] = {}
    lines = [line for line in recorder_out.splitlines() if line.lstrip().startswith("{")]
    if lines:
        summary = json.loads(lines[-1])
    logs = {name: vh.log(proc) for name, proc in nodes.items()}
    logs["recorder"] = recorder_out[-2000:] + vh.log(recorder)
    return GraphRun(
        summary,
        {name: p.returncode for name, p in nodes.items()},
        recorder.returncode,
        stats_before,
        stats_after,
        shm_files() - shm_before,
        wall,
        logs,
    )


def check_traffic_crossed_the_bridge(run: GraphRun, samples: int, domain_id: int) -> None:
    """Every loop sample went over UDP through the hosts' eth0, not through shared memory."""
    payload = samples * BYTES_PER_SAMPLE
    # msd -> transfer and msd -> recorder (one unicast datagram stream per remote reader)
    assert run.tx(0) >= 2 * payload, (run.tx(0), payload)
    # transfer -> beam and transfer -> recorder
    assert run.tx(1) >= 2 * payload, (run.tx(1), payload)
    # beam -> msd and beam -> recorder (effort + encoder position: 2 doubles per sample)
    assert run.tx(2) >= 2 * samples * 2 * 8, (run.tx(2), samples)
    # the recorder got all three loop topics
    assert run.rx(RECORDER_HOST) >= 2 * payload + samples * 2 * 8, (run.rx(RECORDER_HOST), payload)
    assert domain_shm(run.new_shm, domain_id) == set(), run.new_shm


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    with path.open(encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: table[:, i] for i, name in enumerate(header)}


def test_nodes_on_separate_hosts_stepped_equals_reference(
    virtual_hosts: VHFactory, ros_domain_id: int, tmp_path: Path, record_property: Any
) -> None:
    """paper_section5 (delay 0.2 from the file, stepped mode by default), 20000 samples, one node per host.

    ``-p observers:=1 -p sensor.observers:=1`` (the README's way) are the only overrides besides
    ``duration_s``. They are needed for the recorder: without them a node starts as soon as its downstream
    node is matched, and the recorder, a volatile subscriber that may be matched later, would miss the first
    samples. With them each node waits until its output topic is matched by its downstream node *and* the
    recorder, and beam_node until the recorder reads its load_cell and encoder: the bag has every sensor
    sample. The recorded trajectory must equal ``run_closed_loop`` of the same parameters (<= 1e-9 of each
    signal's amplitude).
    """
    preset = CONFIG / "paper_section5.yaml"
    samples = 20000
    sample_period = float(read_ros_parameter_file(preset)["sample_period_s"])
    duration = samples * sample_period
    vh = virtual_hosts(4)
    commands = graph_commands(preset, ["-p", "observers:=1", "-p", "sensor.observers:=1",
                                       "-p", f"duration_s:={duration!r}"], ["--duration", f"{duration!r}"],
                              tmp_path / "stepped", STEPPED_TIMEOUT_S)
    run = run_on_separate_hosts(vh, commands, STEPPED_TIMEOUT_S)
    record_property("wall_s", round(run.wall_s, 2))
    print(
        f"\nstepped, separate hosts: {samples} samples in {run.wall_s:.1f} s wall (incl. start-up); "
        f"eth0 tx bytes msd/transfer/beam {run.tx(0)}/{run.tx(1)}/{run.tx(2)}, recorder rx {run.rx(3)}"
    )
    assert run.summary, "the recorder wrote no summary\n" + run.explain()
    assert run.summary["mode"] == "stepped"
    assert run.summary["delay"] == pytest.approx(0.2)
    assert run.summary["samples"] == samples, run.explain()
    applied = int(run.summary["nodes"]["beam_node"]["applied"])
    assert run.summary["bag_counts"]["/encoder"] == run.summary["bag_counts"]["/load_cell"] == applied, run.explain()
    check_traffic_crossed_the_bridge(run, samples, ros_domain_id)

    # The loop itself: the recorded samples against the reference, whatever happened at shutdown.
    recorded = read_trajectory(Path(run.summary["csv"]))
    parts = build_loop(load_parameters(preset), sample_period)
    reference = run_closed_loop(parts.msd, parts.delay_line, parts.beam, samples)
    assert recorded["sample"].size == samples + 1
    np.testing.assert_array_equal(recorded["sample"], np.arange(samples + 1))
    np.testing.assert_allclose(recorded["time_s"], reference.time_s, rtol=0, atol=1e-9 * reference.time_s[-1])
    pairs = {
        "displacement": reference.displacement_m,
        "velocity": reference.velocity_m_per_s,
        "acceleration": reference.acceleration_m_per_s2,
        "actuator_displacement": reference.delayed_displacement_m,
        "actuator_velocity": reference.delayed_velocity_m_per_s,
        "actuator_acceleration": reference.delayed_acceleration_m_per_s2,
        "force": reference.force_n,
    }
    worst: dict[str, float] = {}
    for column, expected in pairs.items():
        got = recorded[column]
        first = 1 if column.startswith("actuator_") else 0  # sample 0 has no actuator sample
        missing = np.flatnonzero(~np.isfinite(got[first:])) + first
        assert missing.size == 0, (
            f"{column}: {missing.size} samples missing in the recording, first {missing[:3].tolist()}, "
            f"last {missing[-3:].tolist()}\n" + run.explain())
        amplitude = float(np.max(np.abs(expected)))
        assert amplitude > 0.0, column
        worst[column] = float(np.max(np.abs(got[first:] - expected[first:]))) / amplitude
        assert worst[column] <= 1e-9, (column, worst[column])
    print(f"max |recorded - run_closed_loop| / amplitude: {json.dumps(worst)}")

    run.check_completed()
    assert run.summary["nodes"]["msd_node"]["samples"] == str(samples)


def test_nodes_on_separate_hosts_realtime_completes(
    virtual_hosts: VHFactory, ros_domain_id: int, tmp_path: Path, record_property: Any
) -> None:
    """The walkthrough of docs/separate_hosts.md, its exact lines on each virtual host: paper_experiment (SI, delay
    17 ms from the file) in real time for 5 s at 500 Hz, the nodes at SCHED_FIFO 20, the recorder started first.

    500 Hz, as in test_graph_realtime.py: at the preset's 1 kHz, with normal scheduling and UDP over the bridge, a
    slow day's CI run had the beam 1 s behind (input queue overflowed: 289 commands never applied); that the
    recording is complete is asserted, so the rate must leave this machine a margin. The virtual hosts share this
    machine's clock: every clock offset the nodes measured between them (clock_sync, over the bridge) must be 0
    within its uncertainty.
    """
    commands = walkthrough_commands()
    assert "-p watchdog_timeout_s:=0.25" in commands[0] and TEST_WATCHDOG_TIMEOUT_S == 0.25
    sample_period, samples = 0.002, 2500  # the walkthrough's sample_period_s and duration_s
    assert f"-p sample_period_s:={sample_period} " in commands[0] and "-p duration_s:=5.0 " in commands[0]
    workdir = tmp_path / "hosts"  # the walkthrough's relative paths (ros2_ws/..., out/...) from here
    workdir.mkdir()
    (workdir / "ros2_ws").symlink_to(REPO / "ros2_ws")
    vh = virtual_hosts(4)
    run = run_on_separate_hosts(vh, commands, REALTIME_TIMEOUT_S, cwd=workdir)
    record_property("wall_s", round(run.wall_s, 2))
    summary = run.summary
    assert summary, "the recorder wrote no summary\n" + run.explain()
    msd = summary.get("nodes", {}).get("msd_node", {})
    transfer = summary.get("nodes", {}).get("transfer_node", {})
    print(
        f"\nrealtime, separate hosts: {summary.get('samples')} samples in {run.wall_s:.1f} s wall; measured "
        f"loop delay {summary.get('measured_loop_delay')} s; msd on-time {msd.get('on_time_fraction')}, stale "
        f"forces {msd.get('stale_forces')}; transfer late {transfer.get('late')}, middleware p50 "
        f"{transfer.get('middleware_delay_s.p50')} s"
    )
    assert summary["mode"] == "realtime"
    assert summary["samples"] == samples, run.explain()
    check_traffic_crossed_the_bridge(run, samples, int(re.search(r"ROS_DOMAIN_ID=(\d+)", commands[0]).group(1)))
    run.check_completed()
    assert summary["delay"] == pytest.approx(0.017)
    measured = summary["measured_loop_delay"]
    assert isinstance(measured, float) and np.isfinite(measured), run.explain()
    assert measured >= summary["delay"]  # injected delay + how late the actuator executed (p50 >= 0)
    assert msd["samples"] == str(samples)
    assert transfer["missing"] == "0"
    offsets = summary["clock_offsets"]
    print(f"clock offsets (s): {offsets}")
    assert {node: sorted(peers) for node, peers in offsets.items()} == {
        "msd_node": ["beam_node", "transfer_node"], "transfer_node": ["beam_node", "msd_node"],
        "beam_node": ["msd_node", "transfer_node"]}
    for node, peers in offsets.items():
        for peer, figures in peers.items():
            assert abs(figures["offset_s"]) <= figures["uncertainty_s"] + 1e-9, (node, peer, figures)
