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
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from synthetic import FORCING_HZ, ROOT, one_line_error, run_cli, synthetic_bag

from rtds_analysis.analyze import main
from rtds_analysis.bag import BagWriter
from rtds_analysis.run_analysis import analyse
from rtds_analysis.run_data import read_run, run_parameters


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


def test_identified_roots_matched_to_the_theory_and_the_decaying_transient(tmp_path: Path) -> None:
    synthetic_bag(tmp_path / "bag")
    data = read_run(tmp_path / "bag", progress=False)
    result = analyse(data, run_parameters(data, None))
    quality = result["fit_quality"]
    assert quality["trustworthy"] is True and quality["reason"] is None
    assert quality["residual_ratio"] <= quality["residual_ratio_max"] == 0.2
    assert quality["pole_shift"] <= quality["pole_shift_max"] == 0.02
    roots = result["identified_roots"]
    assert len(roots) == 1  # one free root in the data: nothing else stays put when the order grows
    first = roots[0]
    assert result["identified_root"] == {"real": first["real"], "imag": first["imag"]}
    assert complex(first["real"], first["imag"]) == pytest.approx(ROOT, abs=1e-6)
    # its amplitude: the sinusoid with the same mean square over the 30 s fit, 4e-4 sqrt((1 - e^(-24)) / 24)
    decay = -2 * ROOT.real * 30
    assert first["amplitude"] == pytest.approx(4e-4 * math.sqrt(-math.expm1(-decay) / decay), rel=1e-3)
    theory = [complex(r["real"], r["imag"]) for r in result["theory_roots"]]
    nearest = min(theory, key=lambda r: abs(ROOT - r))
    assert first["theory_match"] == {"real": nearest.real, "imag": nearest.imag}
    assert first["relative_error"] == pytest.approx(abs(ROOT - nearest) / abs(nearest), rel=1e-6)
    # the transient decays: reported as a free oscillation, not as a Hopf frequency
    free = result["free_oscillation"]
    assert free["state"] == "decaying" and free["frequency"] == pytest.approx(ROOT.imag / (2 * math.pi), rel=1e-6)
    assert free["growth_rate"] == pytest.approx(ROOT.real, rel=1e-6)
    assert result["hopf_frequency"] is None and result["regime"] == "periodic"


def test_an_untrustworthy_root_fit_prints_no_root(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_bag(tmp_path / "bag", seconds=12.0, noise=2e-4)  # noise RMS 2e-4, the transient's ~1e-4
    assert main([str(tmp_path / "bag"), "--out", str(tmp_path / "out")]) == 0
    line = capsys.readouterr().out
    assert "identified roots: not trustworthy" in line and "1/s" in line  # rates
    assert re.search(r"forcing [0-9.]+ Hz, ", line), line  # frequencies in Hz for an SI run
    summary = json.loads((tmp_path / "out" / "analysis.json").read_text())
    assert summary["identified_roots"] is None and summary["identified_root"] is None
    assert summary["fit_quality"]["trustworthy"] is False and "unexplained" in summary["fit_quality"]["reason"]
    assert summary["free_oscillation"] is None and summary["hopf_frequency"] is None
    report = (tmp_path / "out" / "report.md").read_text()
    assert "| identified roots | not trustworthy: the model leaves" in report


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






@pytest.mark.graph  # starts a child process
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
    cut = tmp_path / "cut"
    one_line_error(run_cli(str(cut)), f"{cut}: truncated bag (cut.mcap ends after {mcap.stat().st_size} bytes "
                   f"without the MCAP end magic; a killed recorder leaves it so): run rtds_bag_recover {cut} and")


def test_the_library_modules_and_the_online_node_do_not_import_the_command_line() -> None:
    """analyze.py is rtds_analyze's command line only: neither the modules it drives (the sweep among them,
    which it imports) nor the online analysis_node import it."""
    modules = ["run_data", "run_analysis", "theory_comparison", "figures", "report", "sweep", "analysis_node"]
    probe = ("import importlib, sys\n"
             "for name in sys.argv[1:]:\n"
             "    importlib.import_module('rtds_analysis.' + name)\n"
             "    assert 'rtds_analysis.analyze' not in sys.modules, name\n"
             "importlib.import_module('rtds_analysis.analyze')\n"
             "assert 'rtds_analysis.analyze' in sys.modules\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    result = subprocess.run([sys.executable, "-c", probe, *modules], capture_output=True, text=True, env=env,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
