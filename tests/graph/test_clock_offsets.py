"""Host clocks that are off: a constant error injected into one loop node's clock in real time.

``fault.clock_offset_s`` on one node makes it read its wall clock that much ahead (a host clock that is off: its
stamps, deadlines and measured delays all move). The graph measures the offset between each pair of loop nodes
(clock_sync exchanges, README) and the transfer node releases sample k at the MSD's stamp + delay on the MSD's clock.

What is checked, in a real-time run of paper_experiment at 17 ms and 500 Hz (as test_graph_realtime.py):
* the delay the beam sees, measured on one clock: the recorder's (an unmodified clock), from the times it received
  the MSD's commands and the actuator commands against their stamps (``delay_on_the_recorders_clock``). It must be
  the injected delay within one sample period;
  with ``realtime.clock_correction: false`` the same injection must show the delay off by the offset (which is what
  the graph did before it measured the offsets);
* ``measured_loop_delay`` (the injected delay + the beam's execution lag, which the beam measures against the
  MSD's clock) within one sample period of the injected delay too;
* every node's reported offset to each peer (``clock_offset_s.<peer>``: this node's clock minus the peer's) is the
  injected difference within the reported uncertainty (``clock_offset_uncertainty_s.<peer>``): the bound of a
  two-way exchange holds whatever the paths' asymmetry, so this is exact, not a tolerance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import GraphRun, run_experiment, skip_if_starved

from rtds_analysis.bag import iter_raw_mcap
from rtds_common.trajectory_codec import decode_trajectory
from rtds_msd_model.msd_node import SPECS as MSD_SPECS

DELAY_S = 0.017
DURATION_S = 4.0
SAMPLE_PERIOD_S = 0.002
H_NS = round(SAMPLE_PERIOD_S * 1e9)
NODES = ("msd_node", "transfer_node", "beam_node")
WATCHDOG = f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"
FORCE_WAIT_FRACTION = next(float(s.default) for s in MSD_SPECS if s.name == "realtime.force_wait_fraction")


def _run(tmp_path, ros_domain_id: int, node: str, offset_s: float, *extra: str) -> GraphRun:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", DELAY_S, DURATION_S, mode="realtime",
                         timeout_s=120.0, sample_period=SAMPLE_PERIOD_S,
                         ros_params=[f"{node}:fault.clock_offset_s:={offset_s!r}", WATCHDOG, *extra])
    skip_if_starved(run)
    run.check_completed()
    return run


def delay_on_the_recorders_clock(run: GraphRun) -> float:
    """The delay from an MSD sample to the actuator's execution of it, on the recorder's clock (module doc), in s.

    The MSD publishes command k (stamp t_k, its clock) f h after t_k: median(log - stamp) of the commands less f h
    is the MSD's clock against the recorder's (plus the MSD's lateness and the transport). An actuator command's
    stamp is its source sample's MSD time: median(log - stamp) of the actuator commands, less that, is the delay
    on the recorder's clock (plus the transfer's lateness and the transport)."""
    received: dict[str, list[int]] = {"/interface_command": [], "/actuator_command": []}
    (bag,) = sorted(Path(run.summary["bag"]).glob("*.mcap"))
    for message in iter_raw_mcap(bag):
        if message.topic in received:
            batch = decode_trajectory(message.data)
            if batch.size == 1:
                received[message.topic].append(message.timestamp_ns - int(batch.stamp_ns))
    commands, actuator = received["/interface_command"], received["/actuator_command"]
    assert min(len(commands), len(actuator)) > 0.9 * DURATION_S / SAMPLE_PERIOD_S, (len(commands), len(actuator))
    msd_clock_behind_recorder_ns = float(np.median(commands)) - FORCE_WAIT_FRACTION * H_NS
    return (float(np.median(actuator)) - msd_clock_behind_recorder_ns) / 1e9


def check_reported_offsets(run: GraphRun, errors_s: dict[str, float]) -> None:
    nodes = run.summary["nodes"]
    for node in NODES:
        for peer in NODES:
            if peer == node:
                continue
            offset = float(nodes[node][f"clock_offset_s.{peer}"])
            uncertainty = float(nodes[node][f"clock_offset_uncertainty_s.{peer}"])
            expected = errors_s.get(node, 0.0) - errors_s.get(peer, 0.0)
            print(f"{node} - {peer}: {offset * 1e3:+.4f} +- {uncertainty * 1e3:.4f} ms "
                  f"(injected {expected * 1e3:+.1f})")
            assert abs(offset - expected) <= uncertainty + 1e-9, (node, peer, offset, uncertainty, expected)


@pytest.mark.parametrize(("node", "offset_s"), [("transfer_node", 0.005), ("transfer_node", -0.005),
                                                 ("msd_node", 0.005)])
def test_a_constant_clock_offset_leaves_the_loop_delay_at_the_injected_delay(tmp_path, ros_domain_id, node,
                                                                              offset_s) -> None:
    run = _run(tmp_path, ros_domain_id, node, offset_s)
    seen = delay_on_the_recorders_clock(run)
    measured = float(run.summary["measured_loop_delay"])
    print(f"{node} clock {offset_s * 1e3:+.0f} ms: delay on the recorder's clock {seen * 1e3:.3f} ms, "
          f"measured_loop_delay {measured * 1e3:.3f} ms (injected {DELAY_S * 1e3:.0f} ms)")
    assert abs(seen - DELAY_S) < SAMPLE_PERIOD_S
    assert abs(measured - DELAY_S) < SAMPLE_PERIOD_S
    check_reported_offsets(run, {node: offset_s})


def test_without_the_correction_the_offset_changes_the_delay_the_beam_sees(tmp_path, ros_domain_id) -> None:
    run = _run(tmp_path, ros_domain_id, "transfer_node", 0.005, "realtime.clock_correction:=false")
    seen = delay_on_the_recorders_clock(run)
    print(f"uncorrected, transfer clock +5 ms: delay on the recorder's clock {seen * 1e3:.3f} ms")
    assert abs(seen - (DELAY_S - 0.005)) < SAMPLE_PERIOD_S  # released 5 ms early: the transfer's clock is ahead


def test_a_run_whose_clock_offset_is_too_uncertain_is_refused(tmp_path, ros_domain_id) -> None:
    # a bound of 1e-4 sample periods (0.2 us) that no exchange through the middleware can meet
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", DELAY_S, DURATION_S, mode="realtime",
                         timeout_s=120.0, sample_period=SAMPLE_PERIOD_S,
                         ros_params=[WATCHDOG, "realtime.max_clock_uncertainty_fraction:=0.0001"])
    assert run.process.returncode == 1 and not run.process.leftovers
    nodes = run.summary["nodes"]
    refusals = {n: s["message"] for n, s in nodes.items() if "realtime.max_clock_uncertainty_fraction" in s["message"]}
    print(refusals, run.summary.get("stop_reason"))
    assert set(refusals) & {"transfer_node", "beam_node"}, {n: s["message"] for n, s in nodes.items()}
    assert all(m.startswith("clock offset to msd_node uncertain by ") for m in refusals.values()), refusals
    assert int(run.summary["samples"]) == 0  # refused before sample 0
    assert run.summary["stop_reason"].split(": ", 1)[1].startswith("clock offset to msd_node uncertain by ")
