"""A reader of a loop topic that the run does not count (a plotting tool, ``ros2 topic echo``) is named before the
run: each node compares its outputs' readers with the loop's and the declared observers', says so in its log, and
reports them in its final status (``extra_readers``), which a failed run's outcome quotes."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from test_graph_stepped import CONFIG, INSTALL, PYTHON, run_isolated

EXPERIMENT = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_experiment"
HERE = Path(__file__).resolve().parent
#: a full-rate observer of actuator_command, as a plotting tool would be: it reads until the run is over
OBSERVER = (f"import sys; sys.path.insert(0, {str(HERE)!r}); import rclpy; from peer_exit import wait_for_samples; "
            "rclpy.init(); node = rclpy.create_node('plotter'); "
            "print(wait_for_samples(node, 'actuator_command', 1000, 60.0) >= 1000, flush=True)")


def test_an_undeclared_reader_of_the_actuator_command_is_named(tmp_path: Path, ros_domain_id: int) -> None:
    out = tmp_path / "run"
    experiment = [str(EXPERIMENT), "--preset", str(CONFIG / "paper_experiment.yaml"), "--mode", "stepped",
                  "--duration", "2", "--domain-id", str(ros_domain_id), "--out", str(out), "--json"]
    script = (f"export ROS_DOMAIN_ID={ros_domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
              f"{shlex.join([str(PYTHON), '-c', OBSERVER])} > {shlex.quote(str(tmp_path / 'observer.txt'))} & "
              f"sleep 2; {shlex.join(experiment)}; code=$?; wait; exit $code")
    result = run_isolated(["bash", "-c", script], 150.0, listing=tmp_path / "shm_after.txt")
    assert not result.leftovers, result.leftovers
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"], summary["stop_reason"]  # a stepped run does not suffer from it; it is named all the same
    assert (tmp_path / "observer.txt").read_text().split() == ["True"]  # it saw the run
    transfer = summary["nodes"]["transfer_node"]
    assert transfer["extra_readers"] == "/actuator_command (3 readers for 2: /beam_node, /plotter, " \
        "/rtds_experiment_recorder)", transfer.get("extra_readers")
    assert "extra_readers" not in summary["nodes"]["beam_node"]  # nobody else reads its outputs
    log = (out / "transfer_node.log").read_text()
    assert "more readers than the loop and its observers on /actuator_command" in log
