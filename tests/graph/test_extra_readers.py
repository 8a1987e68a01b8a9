"""A reader of a loop topic that the run does not count (a plotting tool, ``ros2 topic echo``) is named: each node
compares its outputs' readers with the loop's and the declared observers' before the run (and, for one that
matched after the start, at its end), says so in its log, and reports them in its final status
(``extra_readers``), which a failed run's outcome quotes."""

from __future__ import annotations

from pathlib import Path

from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import CONFIG, run_beside_observer

HERE = Path(__file__).resolve().parent
#: a full-rate observer of actuator_command, as a plotting tool would be: it reads until it is stopped (after the run)
OBSERVER = (f"import sys; sys.path.insert(0, {str(HERE)!r}); import rclpy; from peer_exit import wait_for_samples; "
            "rclpy.init(); node = rclpy.create_node('plotter'); print('ready', flush=True); "
            "wait_for_samples(node, 'actuator_command', 10**9, 120.0)")


def test_an_undeclared_reader_of_the_actuator_command_is_named(tmp_path: Path, ros_domain_id: int) -> None:
    out = tmp_path / "run"
    summary, lines = run_beside_observer(
        tmp_path, ros_domain_id, OBSERVER,
        ["--preset", str(CONFIG / "paper_experiment.yaml"), "--mode", "realtime", "--duration", "3", "--no-bag",
         "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"])
    # a full-rate observer can cost the run its margin (docs/observing.md measures it): then the stop quotes it
    assert summary["ok"] or "(observers beyond the declared ones: transfer_node: /actuator_command" in \
        summary["stop_reason"], summary["stop_reason"]
    assert lines == ["ready"]  # it was there before the run (it may match after the start)
    transfer = summary["nodes"]["transfer_node"]
    assert transfer["extra_readers"] == "/actuator_command (2 observers for 1: /plotter, /rtds_experiment_recorder)", \
        transfer.get("extra_readers")
    assert "extra_readers" not in summary["nodes"]["beam_node"]  # nobody else reads its outputs
    log = (out / "transfer_node.log").read_text()
    assert "more readers than the loop and its observers on /actuator_command" in log
