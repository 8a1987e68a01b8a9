"""``rtds_experiment --attach`` records a graph started elsewhere as it ran: the mode from msd_node's status and the
parameters from the running nodes' parameter services, not from its own preset and options."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, EXPERIMENT, INSTALL, run_isolated

from rtds_analysis.bag import custom_data

NODES = (("rtds_msd_model", "msd_node"), ("rtds_transfer", "transfer_node"), ("rtds_beam_emulator", "beam_node"))
PRESET = CONFIG / "paper_experiment.yaml"  # transfer.delay_s 0.017, forcing 2 Hz
NODE_DELAY_S = 0.02
NODE_FORCING_HZ = 1.5


def test_attach_records_the_mode_and_parameters_the_nodes_ran_with(tmp_path: Path, ros_domain_id: int) -> None:
    out = tmp_path / "run"
    overrides = ["-p", "mode:=realtime", "-p", "duration_s:=3.0", "-p", f"transfer.delay_s:={NODE_DELAY_S!r}",
                 "-p", f"forcing.frequency_hz:={NODE_FORCING_HZ!r}", "-p", "observers:=1", "-p", "sensor.observers:=1",
                 "-p", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"]
    nodes = [shlex.join([str(INSTALL / package / "lib" / package / name), "--ros-args", "--params-file", str(PRESET),
                         *overrides]) + f" > {shlex.quote(str(tmp_path / name))}.log 2>&1 &" for package, name in NODES]
    attach = [str(EXPERIMENT), "--attach", "--preset", str(PRESET), "--out", str(out), "--json", "--timeout", "90"]
    script = (f"export ROS_DOMAIN_ID={ros_domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
              f"{shlex.join(attach)} > {shlex.quote(str(tmp_path / 'attach.json'))} & attach=$!; sleep 1; "
              + " ".join(nodes) + " wait $attach; code=$?; wait; exit $code")
    result = run_isolated(["bash", "-c", script], 150.0, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers, result.leftovers
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"], (summary.get("stop_reason"), result.stderr[-2000:])
    assert summary["mode"] == "realtime" and summary["parameters_from"] == "the running nodes"
    assert summary["delay"] == NODE_DELAY_S and summary["samples_done"] == 3000, summary
    recorded = custom_data(Path(summary["bag"]))
    assert recorded["rtds.mode"] == "realtime"
    parameters = json.loads(recorded["rtds.parameters"])
    assert parameters["transfer.delay_s"] == NODE_DELAY_S and parameters["forcing.frequency_hz"] == NODE_FORCING_HZ
    assert parameters["msd.mass_kg"] == 5.0  # the preset's, as the nodes hold it
