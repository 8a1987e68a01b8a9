"""rtds_analyze's figures are readable: units on every axis (s, mm, Hz for the SI rig), titles naming the
bag, the loop delay and the mode, legends off the data, tick labels apart, spectrum peaks labelled with
their unit and drawn with enough points across the main lobe (zero-padded)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from synthetic import FORCING_HZ, synthetic_bag, synthetic_sweep, write_bag

from rtds_analysis.analyze import main
from rtds_analysis.figures import MAX_PLOT_POINTS, envelope_bins, write_figures
from rtds_analysis.run_analysis import analyse
from rtds_analysis.run_data import RunData
from rtds_core.parameters import load_parameters

CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"

SECONDS = 12.0  # the spectrum window: the second half, 6 s (0.17 Hz bins)


@pytest.mark.parametrize("seconds", [SECONDS, 25.0])  # 25 s: more than MAX_PLOT_POINTS samples (envelopes)
def test_analysis_figures_are_readable_and_name_the_run(tmp_path: Path, saved_figures: dict[str, Any],
                                                        figure_check: Any, seconds: float) -> None:
    synthetic_bag(tmp_path / "bag_demo", seconds=seconds)
    assert main([str(tmp_path / "bag_demo"), "--json", "--out", str(tmp_path / "out")]) == 0
    assert set(saved_figures) == {"time_series", "phase_portrait", "spectrum", "synchronisation"}
    for name, fig in saved_figures.items():
        assert figure_check.problems(fig) == [], name
        titles = figure_check.titles(fig)
        assert "bag_demo" in titles and "stepped" in titles, (name, titles)
        assert "17 ms" in titles, (name, titles)
    series = saved_figures["time_series"].axes[0]
    assert (series.get_xlabel(), series.get_ylabel()) == ("time t (s)", "displacement (mm)")
    # the synthetic run's 1 mm forcing amplitude is drawn in mm
    assert 1.0 < np.max(np.abs(series.lines[0].get_ydata())) < 1.5
    assert ("min/max envelope" in series.get_title()) == (seconds * 1000 > MAX_PLOT_POINTS)


def test_spectrum_peaks_are_labelled_in_hz_and_not_triangles(tmp_path: Path, saved_figures: dict[str, Any]) -> None:
    synthetic_bag(tmp_path / "bag", seconds=SECONDS)
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 0
    ax = saved_figures["spectrum"].axes[0]
    assert ax.get_xlabel() == "frequency (Hz)" and ax.get_ylabel() == "amplitude (mm)"
    labels = [text.get_text() for text in ax.texts]
    assert labels and all(label.endswith(" Hz") for label in labels), labels
    assert f"{FORCING_HZ:.3g} Hz" in labels
    frequency, amplitude = (np.asarray(v, dtype=float) for v in ax.lines[0].get_data())
    # a Hann window of T = 6 s has a main lobe of +-2/T around the 2 Hz forcing peak
    lobe = np.abs(frequency - FORCING_HZ) < 2.0 / (SECONDS / 2)
    assert np.count_nonzero(lobe) >= 16
    # zero-padding samples the same spectrum more densely: the forcing amplitude (1 mm) is kept
    assert abs(amplitude[lobe].max() - 1.0) < 0.01


def test_sweep_figure_is_readable_and_names_the_sweep(tmp_path: Path, saved_figures: dict[str, Any],
                                                      figure_check: Any) -> None:
    synthetic_sweep(tmp_path / "sweep_demo", [1.8, 2.2])
    assert main([str(tmp_path / "sweep_demo"), "--json"]) == 0
    fig = saved_figures["amplitude_response"]
    assert figure_check.problems(fig) == []
    titles = figure_check.titles(fig)
    assert "sweep_demo" in titles and "delay 17 ms" in titles and "stepped" in titles, titles
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("forcing frequency (Hz)", "steady amplitude of u (mm)")


def test_beam_profile_figures_are_readable_and_name_the_run(tmp_path: Path, saved_figures: dict[str, Any],
                                                            figure_check: Any) -> None:
    write_bag(tmp_path / "bag_fe", seconds=6.0)
    assert main([str(tmp_path / "bag_fe"), "--json", "--out", str(tmp_path / "out")]) == 0
    for name in ("space_time", "profile_snapshots"):
        fig = saved_figures[name]
        assert figure_check.problems(fig) == [], name
        titles = figure_check.titles(fig)
        assert "bag_fe" in titles and "realtime" in titles and "17 ms" in titles, (name, titles)
    snapshots = saved_figures["profile_snapshots"].axes[0]
    assert all(text.get_text().endswith(" s") for text in snapshots.get_legend().get_texts())


def test_equation_unit_figures_of_a_long_run_keep_their_titles_inside(tmp_path: Path, saved_figures: dict[str, Any],
                                                                      figure_check: Any) -> None:
    """Section 5 (equation units) over 30 time units at h = 1e-3: the longest labels and titles."""
    params = load_parameters(CONFIG / "paper_section5.yaml")
    t = np.arange(30000) * 1e-3
    u = 0.15 * np.sin(5.0 * t)
    y = np.concatenate([np.zeros(200), u[:-200]])  # the tip: the command 0.2 time units later
    data = RunData(t, u, y, 1e-3, {"transfer_node": {"injected_delay_s": "0.2"}}, {"rtds.mode": "stepped"}, 0, {})
    write_figures(analyse(data, params), tmp_path, "time unit", run="paper_section5 (s5_tau0.2)")
    assert set(saved_figures) == {"time_series", "phase_portrait", "spectrum", "synchronisation"}
    for name, fig in saved_figures.items():
        assert figure_check.problems(fig) == [], name
        titles = figure_check.titles(fig)
        assert "paper_section5" in titles and "0.2 equation time units" in titles and "stepped" in titles, titles
    assert saved_figures["time_series"].axes[0].get_xlabel() == "time t (equation time units)"


def test_envelope_bins_keep_every_extreme() -> None:
    """Long runs are drawn as a min/max envelope (and the spectrum as group maxima): nothing is aliased away."""
    x = np.arange(10.0)
    y = np.array([3.0, -1.0, 2.0, 0.0, 5.0, 4.0, -7.0, 1.0, 9.0, 8.0])
    start, low, high = envelope_bins(x, y, 3)  # groups of 4: [0..3], [4..7], [8, 9]
    np.testing.assert_array_equal(start, [0.0, 4.0, 8.0])
    np.testing.assert_array_equal(low, [-1.0, -7.0, 8.0])
    np.testing.assert_array_equal(high, [3.0, 5.0, 9.0])
    rng = np.random.default_rng(3)
    spectrum = rng.random(1_000_003) * 1e-6
    spectrum[654_321] = 1.0  # one sharp peak
    _, _, maxima = envelope_bins(np.arange(spectrum.size, dtype=float), spectrum, 20000)
    assert maxima.max() == 1.0 and 19000 < maxima.size <= 20000 and np.all(np.isfinite(maxima))
