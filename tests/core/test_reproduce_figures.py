"""rtds_reproduce's own figures (figure 3, figure 8, variant V-1) are readable, from theory data alone (the
graph runs are replaced by their outcomes): units on every axis, titles naming preset, delay and mode,
legends off the data, tick labels apart."""

from __future__ import annotations

from typing import Any

import numpy as np

from rtds_bringup.reproduce import figure3_figure, figure8_figure, tip_mass_figure
from rtds_core.stability import stability_chart


def test_figure3_is_readable(figure_check: Any) -> None:
    delays, mu_stars = np.linspace(0.01, 3.0, 60), np.linspace(0.0, 0.99, 30)
    panels = [(panel, kappa, zeta, stability_chart(zeta, kappa, delays, mu_stars).stable, [(0.2, True), (0.9, False)])
              for panel, kappa, zeta in (("a", 5.4, 0.003), ("b", 8.0, 0.003), ("c", 5.4, 0.153))]
    fig = figure3_figure(delays, mu_stars, panels)
    assert figure_check.problems(fig) == []
    titles = figure_check.titles(fig)
    assert "paper_section5" in titles and "stepped" in titles
    assert fig.axes[0].get_xlabel() == "delay tau (equation time units)"
    legend = fig.axes[-1].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["stable (theory)", "graph run: stable", "graph run: growing"]


def test_figure8_is_readable(figure_check: Any) -> None:
    curve = np.linspace(0.5, 5.5, 200)
    resonance = 1e-3 / np.abs(4.2**2 - curve**2 + 0.1j * curve)
    fig = figure8_figure(curve, {0.017: (resonance, 0.9 * resonance), 0.095: (1.1 * resonance, resonance)},
                         [1.0, 2.0, 3.0], [1e-4, 2e-4, 5e-4])
    assert figure_check.problems(fig) == []
    titles = figure_check.titles(fig)
    assert "paper_experiment" in titles and "delay 17 ms" in titles and "stepped" in titles


def test_tip_mass_variant_is_readable(figure_check: Any) -> None:
    masses = np.linspace(0.0, 2.0, 41)
    fig = tip_mass_figure(masses, 0.2 - 0.05 * masses, 4.2 + 0.2 * masses)
    assert figure_check.problems(fig) == []
    assert "paper_experiment" in figure_check.titles(fig) and "theory" in figure_check.titles(fig)
