"""analysis_node online, next to the graph in real time (``rtds_experiment --online-analysis``).

Its statuses and ``tip_spectrum`` messages are recorded in the run's bag. Checked: the final status has
the forcing peak at 2 Hz with the amplitude of rtds_core's exact forced response at the delay it measured
(within 1 %; not compared, with the figures, when the MSD used a force more than 50 samples older than
the loop delay: not the constant-delay loop of the theory), the regime, a plausible loop delay; the
spectrum messages have the documented layout and their peak is the forcing frequency. A window too short
for the forcing frequency is refused in one line.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S, skip_under_load
from harness import CONFIG, EXPERIMENT, INSTALL, run_isolated
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from rtds_analysis.theory_comparison import theory
from rtds_core.parameters import load_parameters

SAMPLE_PERIOD_S = 0.002
MAX_AGE_SAMPLES = 50
ANALYSIS_NODE = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "analysis_node"


def test_online_analysis_of_a_realtime_run(tmp_path: Path, ros_domain_id: int) -> None:
    """At 500 Hz: five Python processes at 1 kHz (three loop nodes, the analysis node, the recorder)
    saturate a 2-core machine (measured here: 93 % of ticks on time, beam lag p99 0.94 s, the online peak
    off by 0.03 Hz). The 1 kHz loop is tested without the observer in test_graph_realtime.py and
    benchmarked in BENCHMARKS.md."""
    out = tmp_path / "run"
    argv = [str(EXPERIMENT), "--preset", "paper_experiment", "--mode", "realtime", "--duration", "12",
            "--sample-period", repr(SAMPLE_PERIOD_S), "--online-analysis", "--domain-id", str(ros_domain_id),
            "--out", str(out), "--json", "--timeout", "90",
            "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"]
    result = run_isolated(argv, 150.0, listing=tmp_path / "shm_after.txt")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    status = summary["nodes"]["analysis_node"]
    assert status["message"] == "finished" and summary["exit_codes"]["analysis_node"] == 0
    assert float(status["forcing_frequency"]) == 2.0
    assert float(status["tip_peak_0.frequency"]) == pytest.approx(2.0, abs=0.01)
    delay = float(status["loop_delay"])
    assert 0.017 <= delay < 0.03, delay
    # stable at every delay: the start-up transient (and what a stall excites) decays, it is no Hopf frequency
    assert status["theory_stable"] == "True" and status["regime"] == "periodic", status
    assert status["hopf_frequency"] == "none", status
    assert int(status["statuses_published"]) >= 5
    spectra = count_spectra(Path(summary["bag"]))
    assert spectra >= 5
    # The amplitude against the theory: only when the loop was the constant-delay loop the theory
    # describes. The rig's lightly damped mode keeps a stall's disturbance in the window (1-7 % seen,
    # like test_graph_realtime.py): when the MSD used a force older than delay + 50 samples, say so and stop.
    oldest_s = float(summary["nodes"]["msd_node"]["information_age_s.max"])
    if oldest_s > delay + MAX_AGE_SAMPLES * SAMPLE_PERIOD_S:
        skip_under_load(f"not a constant-delay loop: the MSD used a force {oldest_s * 1e3:.0f} ms old (loop "
                        f"delay {delay * 1e3:.1f} ms); online amplitude {status['tip_peak_0.amplitude']} not compared")
    expected = theory(load_parameters(CONFIG / "paper_experiment.yaml"), delay)
    assert float(status["tip_peak_0.amplitude"]) == pytest.approx(expected["steady_amplitude"], rel=0.01)


def count_spectra(bag: Path) -> int:
    """The bag's tip_spectrum messages, each checked for the documented layout and (once the window holds
    more than 4 s) a peak at the forcing frequency."""
    spectra = 0
    with next(bag.glob("*.mcap")).open("rb") as stream:
        for _, channel, _, message in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic != "/tip_spectrum":
                continue
            spectra += 1
            labels = [d.label for d in message.layout.dim]
            n = message.layout.dim[1].size
            assert labels == ["frequency_then_amplitude", "bin"] and len(message.data) == 2 * n
            frequencies, amplitudes = np.asarray(message.data[:n]), np.asarray(message.data[n:])
            assert frequencies[0] == 0.0 and np.all(np.diff(frequencies) > 0)
            if n > 1000:  # once the window holds more than 2000 samples (4 s at 500 Hz)
                assert frequencies[np.argmax(amplitudes)] == pytest.approx(2.0, abs=0.2)
    return spectra


def test_a_window_too_short_for_the_forcing_frequency_is_refused(ros_domain_id: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = run_isolated([str(ANALYSIS_NODE), "--ros-args", "--params-file", str(CONFIG / "paper_experiment.yaml"),
                           "-p", "window_s:=0.5"], 60.0, env=env)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "window_s" in lines[0] and "too short" in lines[0], lines
