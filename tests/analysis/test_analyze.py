"""rtds_analyze on synthetic bags whose content is known exactly, and on bad input.

The synthetic run: commanded u(t) = forced sinusoid + a decaying free oscillation with a chosen root,
measured y(t) = u(t - tau) (tau a whole number of samples), both as loop messages (our codec: the same
bytes the nodes publish), plus /diagnostics final statuses and the rtds custom data, written with
rtds_analysis.bag.BagWriter. Independent answers: the chosen root, tau, the closed-form J2/J3 of a delayed
sinusoid are not what the analysis is built from.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from rtds_analysis.analyze import analyse, main, read_run, run_parameters
from rtds_analysis.bag import BagWriter
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

TYPES = get_typestore(Stores.ROS2_JAZZY)
H_NS = 1_000_000  # 1 ms
FORCING_HZ = 2.0
ROOT = complex(-0.4, 2 * math.pi * 4.59)
DELAY_SAMPLES = 17
PARAMETERS = {  # the section-6 rig of paper_experiment.yaml, 17 ms
    "units": "SI", "sample_period_s": 0.001, "beam.youngs_modulus_pa": 2.1e11, "beam.density_kg_per_m3": 7850.0,
    "beam.length_m": 1.0, "beam.width_m": 0.05, "beam.thickness_m": 0.005, "msd.mass_kg": 5.0,
    "msd.damping_n_s_per_m": 1.0, "msd.stiffness_n_per_m": 3500.0, "forcing.amplitude_n": 6.0,
    "forcing.frequency_hz": FORCING_HZ, "transfer.delay_s": 0.017}


def diagnostics_bytes(statuses: dict[str, dict[str, str]]) -> bytes:
    T = TYPES.types
    array = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""),
        status=[T["diagnostic_msgs/msg/DiagnosticStatus"](
            level=0, name=f"/{name}", message="finished", hardware_id=name,
            values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()])
            for name, values in statuses.items()])
    return bytes(TYPES.serialize_cdr(array, "diagnostic_msgs/msg/DiagnosticArray"))


def synthetic_bag(path: Path, seconds: float = 30.0, with_diagnostics: bool = True) -> tuple[np.ndarray, np.ndarray]:
    n = round(seconds * 1000)
    t = np.arange(n + DELAY_SAMPLES) * 1e-3 - DELAY_SAMPLES * 1e-3
    u_all = 1e-3 * np.sin(2 * np.pi * FORCING_HZ * t + 0.3) + np.where(
        t >= 0, 4e-4 * np.exp(ROOT.real * t) * np.cos(ROOT.imag * t + 0.7), 0.0)
    u, y = u_all[DELAY_SAMPLES:], u_all[:n]  # y_k = u_{k - d}
    bag = BagWriter(path)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/interface_force", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    bag.set_custom_data("rtds.parameters", json.dumps(PARAMETERS))
    bag.set_custom_data("rtds.mode", "stepped")
    one = np.zeros(1, np.int64)
    for k in range(n):
        bag.write("/interface_command", k, encode_trajectory(k * H_NS, one, JOINT_NAME, positions=u[k:k + 1],
                                                             velocities=u[k:k + 1], accelerations=u[k:k + 1]))
        bag.write("/interface_force", k, encode_trajectory(k * H_NS - 17 * H_NS, one + 17 * H_NS, JOINT_NAME,
                                                           positions=y[k:k + 1], effort=y[k:k + 1]))
    if with_diagnostics:
        bag.write("/diagnostics", n, diagnostics_bytes({"transfer_node": {"injected_delay_s": "0.017"},
                                                         "beam_node": {"execution_lag_s.p50": "nan"}}))
    bag.close()
    return u, y


def test_analysis_of_a_known_run(tmp_path: Path) -> None:
    u, _ = synthetic_bag(tmp_path / "bag")
    data = read_run(tmp_path / "bag", progress=False)
    np.testing.assert_array_equal(data.commanded, u)
    result = analyse(data, run_parameters(data, None))
    assert result["regime"] == "periodic" and result["hopf_frequency"] is None  # the transient is gone by 15 s
    assert result["forcing_frequency"] == FORCING_HZ
    # the transient left in the spectrum window (15-30 s) is <= 4e-4 exp(-0.4 x 15) = 1e-6 at 4.59 Hz, nearly
    # orthogonal to the 2 Hz fit: the forced amplitude comes out within a few 1e-6 of 1e-3
    assert result["steady_amplitude"] == pytest.approx(1e-3, rel=1e-5)
    assert abs(result["growth_rate"]) < 0.01
    assert result["loop_delay"] == 0.017 and result["loop_delay_source"].startswith("diagnostics")
    root = result["identified_root"]
    assert root["real"] == pytest.approx(ROOT.real, abs=2e-3) and root["imag"] == pytest.approx(ROOT.imag, abs=2e-3)
    assert result["tracking"]["J1_ms"] == pytest.approx(17.0, abs=0.05)
    # the section-6 rig is stable at 17 ms (rtds_core); the theory is reported next to the data
    assert result["theory_stable"] is True and result["theory_root"]["real"] < 0


def test_cli_json_report_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_bag(tmp_path / "bag", seconds=12.0, with_diagnostics=False)
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("regime", "forcing_frequency", "hopf_frequency", "growth_rate", "steady_amplitude", "loop_delay",
                "identified_root", "theory_root", "tracking"):
        assert key in summary, key
    assert set(summary["tracking"]) == {"J1_ms", "J2_percent", "J3_percent"}
    assert summary["loop_delay_source"].startswith("J1")
    assert summary["loop_delay"] == pytest.approx(0.017, abs=5e-5)
    for name in ("time_series", "phase_portrait", "spectrum", "synchronisation"):
        png = tmp_path / "out" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| regime |" in (tmp_path / "out" / "report.md").read_text()


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from rtds_analysis.analyze import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)


def one_line_error(result: subprocess.CompletedProcess[str], needle: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtds_analyze: error:") and needle in lines[0], lines


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    one_line_error(run_cli(str(tmp_path / "missing")), "no such bag")
    (tmp_path / "text.txt").write_text("hello")
    one_line_error(run_cli(str(tmp_path / "text.txt")), "text.txt")
    # a bag without the loop topics
    bag = BagWriter(tmp_path / "other")
    bag.add_topic("/chatter", "std_msgs/msg/String")
    bag.close()
    one_line_error(run_cli(str(tmp_path / "other")), "interface_command missing")
    # an empty bag with the topics
    bag = BagWriter(tmp_path / "empty")
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/interface_force", "trajectory_msgs/msg/JointTrajectory")
    bag.close()
    one_line_error(run_cli(str(tmp_path / "empty")), "only 0 interface_command samples")
    # a truncated storage file
    synthetic_bag(tmp_path / "cut", seconds=5.0)
    mcap = next((tmp_path / "cut").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    one_line_error(run_cli(str(tmp_path / "cut")), "cannot read")
