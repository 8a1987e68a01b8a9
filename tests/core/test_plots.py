"""The theory figures (rtds_theory report, chart, response) are readable: units on every axis (the
section-5 preset in equation units, the rig in s, mm, Hz), a title naming preset, delay and mode, legends
off the data, tick labels apart."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rtds_core.cli import main
from rtds_core.parameters import TIP_VALUE_1, load_parameters
from rtds_core.report import write_stability_report

CONFIG = Path(__file__).resolve().parents[2] / "ros2_ws" / "src" / "rtds_bringup" / "config"


def _report(preset: str, out: Path) -> None:
    loaded: Any = load_parameters(CONFIG / f"{preset}.yaml")
    si = hasattr(loaded, "to_equation")
    equation = loaded.to_equation() if si else loaded
    write_stability_report(equation, loaded.time_unit_s if si else None, out, source=str(CONFIG / f"{preset}.yaml"))


def test_section5_report_figures_are_readable_in_equation_units(tmp_path: Path, saved_figures: dict[str, Any],
                                                                figure_check: Any) -> None:
    _report("paper_section5", tmp_path)
    assert set(saved_figures) == {"rightmost_real_part", "stability_chart", "time_series_delay_0p2", "root_map",
                                  "amplitude_response"}
    for name, fig in saved_figures.items():
        assert figure_check.problems(fig) == [], name
        titles = figure_check.titles(fig)
        assert "paper_section5" in titles and "theory" in titles, (name, titles)
        labels = " ".join(ax.get_xlabel() + " " + ax.get_ylabel() for ax in fig.axes)
        assert "equation" in labels, (name, labels)
    for name in ("stability_chart", "time_series_delay_0p2"):
        assert "delay 0.2 equation time units" in figure_check.titles(saved_figures[name]), name


def test_rig_report_figures_are_readable_in_si_units(tmp_path: Path, saved_figures: dict[str, Any],
                                                     figure_check: Any) -> None:
    _report("paper_experiment", tmp_path)
    for name, fig in saved_figures.items():
        assert figure_check.problems(fig) == [], name
        assert "paper_experiment" in figure_check.titles(fig), name
    series = saved_figures["time_series_delay_0p017"]
    assert "delay 17 ms" in figure_check.titles(series)
    assert series.axes[0].get_xlabel() == "t (s)"
    assert series.axes[0].get_ylabel() == "u (mm)"
    response = saved_figures["amplitude_response"].axes[0]
    assert response.get_xlabel() == "forcing frequency (Hz)" and response.get_ylabel() == "amplitude of u (mm)"
    # the rig's resonance (~4.2 Hz, Hopf frequency of section 6) is inside the plotted band in Hz
    low, high = response.get_xlim()
    assert low < 4.2 < high < 10.0


def test_theory_chart_and_response_figures_are_readable(tmp_path: Path, saved_figures: dict[str, Any],
                                                        figure_check: Any) -> None:
    preset = str(CONFIG / "paper_section5.yaml")
    assert main(["chart", "--params", preset, "--delay-range", "0.01:3:60", "--mu-star-range", "0:0.99:40",
                 "--out", str(tmp_path / "chart")]) == 0
    assert main(["response", "--params", preset, "--delays", "0.2", "0.3", "--out", str(tmp_path / "response")]) == 0
    for name in ("stability_chart", "amplitude_response"):
        fig = saved_figures[name]
        assert figure_check.problems(fig) == [], name
        assert "paper_section5" in figure_check.titles(fig) and "theory" in figure_check.titles(fig), name
    assert "delay 0.2 equation time units" in figure_check.titles(saved_figures["stability_chart"])


def test_the_figure_check_finds_each_kind_of_problem(figure_check: Any) -> None:
    """The check the figure tests rely on flags a unitless label, a legend over data, crowded tick labels
    and a title cut off at the edge (and nothing on a clean figure)."""
    import matplotlib.pyplot as plt
    import numpy as np

    from rtds_core.plots import legend_outside

    t = np.linspace(0.0, 1.0, 200)
    fig, ax = plt.subplots(figsize=(3, 3))
    ax.plot(t, np.ones_like(t), label="a line right under its legend")
    ax.legend(loc="center")
    ax.set_xticks(t[::10], [f"{v:.6f}" for v in t[::10]])
    ax.set_xlabel("u(t)")
    ax.set_ylabel("force (N)")
    ax.set_title("a title far too long for a figure three inches wide, so it runs off both edges")
    problems = " / ".join(figure_check.problems(fig))
    for needle in ("x label 'u(t)' names no unit", "the legend covers", "x tick labels overlap", "runs off"):
        assert needle in problems, (needle, problems)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(t, np.sin(t), label="clean")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("displacement (mm)")
    ax.set_title("clean")
    legend_outside(ax)
    fig.tight_layout()
    assert figure_check.problems(fig) == []
    plt.close(fig)


def test_report_tables_name_their_units(tmp_path: Path) -> None:
    _report("paper_experiment", tmp_path)
    text = (tmp_path / "report.md").read_text()
    assert "| delay (s) | RHP roots | rightmost root (1/s, rad/s) | simulated growth (1/s) | steady amplitude of " \
           "u (mm): exact / MS / simulated |" in text
    summary = json.loads((tmp_path / "report.json").read_text())
    row = summary["delays"][0]
    # the table's u in mm is u_1(1) x the JSON's modal amplitude q in m
    assert f"| {1e3 * TIP_VALUE_1 * row['steady_amplitude_exact']:.6g} / " in text
    assert summary["units"]["steady_amplitude"].startswith("m (modal coordinate q")
