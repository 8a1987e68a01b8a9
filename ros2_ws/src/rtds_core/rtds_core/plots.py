"""PNG figures (matplotlib, Agg backend): stability chart, amplitude response, root map, time series, and
the conventions every figure of the project follows.

Each ``figure_*`` builds and returns the matplotlib Figure (so its labels, title and layout can be checked),
each ``plot_*`` saves that figure as a PNG and returns the path. Pure functions of already computed data.

The conventions, shared with rtds_analysis, rtds_bringup and the evidence scripts:

* ``PlotUnits``: the axis units of a run: the SI rig (s, mm, N, Hz) or the equation's own dimensionless
  units, labelled as such ("t (equation time units)");
* ``run_title``: every title names the run: preset (or bag), delay with its unit, mode;
* ``legend_outside``: the legend sits right of the axes, so it covers no data;
* ``save_figure``: tight layout, PNG, figure released.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class PlotUnits:
    """Axis units of one run's figures. ``length_per_unit`` converts the run's displacement unit (m for the
    SI rig, the equation's unit otherwise) to the plotted one (mm, or unchanged)."""

    time: str
    length: str
    length_per_unit: float
    frequency: str
    angular_frequency: str
    rate: str
    force: str
    si: bool


SI_UNITS = PlotUnits("s", "mm", 1e3, "Hz", "rad/s", "1/s", "N", True)
EQUATION_UNITS = PlotUnits("equation time units", "equation units", 1.0, "cycles per equation time unit",
                           "rad per equation time unit", "1 per equation time unit", "equation units", False)


def plot_units(si: bool) -> PlotUnits:
    """SI_UNITS for a physical (SI) run, EQUATION_UNITS for a run in the equation's dimensionless units."""
    return SI_UNITS if si else EQUATION_UNITS


def format_delay(delay: float, units: PlotUnits) -> str:
    """A delay with its unit: in ms below one second for SI runs ("17 ms"), else in the equation's unit."""
    if units.si and abs(delay) < 1.0:
        return f"{delay * 1e3:.4g} ms"
    return f"{delay:.4g} {units.time}"


def run_title(subject: str, run: str, delay: float | None, units: PlotUnits, mode: str | None) -> str:
    """Two-line title: what the figure shows, then the run (preset or bag name, delay with unit, mode)."""
    parts = [run or "unnamed run"]
    if delay is not None:
        parts.append(f"delay {format_delay(delay, units)}")
    if mode:
        parts.append(mode)
    return f"{subject}\n{', '.join(parts)}"


def legend_outside(ax: Axes, handles: Sequence[Artist] | None = None, labels: Sequence[str] | None = None,
                   **kwargs: object) -> None:
    """A legend right of the axes (it covers no data); save_figure's tight layout makes room for it.
    Default entries: the labelled artists of ``ax``."""
    if handles is None or labels is None:
        handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  fontsize=8, **kwargs)


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Lay out, write the PNG (folders created) and release the figure; returns ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def figure_stability_chart(
    delays: FloatArray,
    mu_stars: FloatArray,
    stable: npt.NDArray[np.bool_],
    title: str,
    delay_label: str = "delay tau (equation time units)",
    marker: tuple[float, float] | None = None,
    value_label: str = "mu*, mass ratio (dimensionless)",
) -> Figure:
    """Figure 3 style: the stable region of the (delay, mu*) plane filled; ``stable[i, j]`` for mu*[i], delay[j]
    (``value_label`` names another parameter on the vertical axis)."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.contourf(delays, mu_stars, stable.astype(float), levels=[0.5, 1.5], colors=["#7fb3d5"])
    ax.contour(delays, mu_stars, stable.astype(float), levels=[0.5], colors="k", linewidths=0.8)
    ax.plot([], [], "s", color="#7fb3d5", markersize=10, label="stable")
    if marker is not None:
        ax.plot(*marker, "r*", markersize=12, label="preset")
    ax.set_xlabel(delay_label)
    ax.set_ylabel(value_label)
    ax.set_title(title)
    legend_outside(ax)
    return fig


def plot_stability_chart(
    delays: FloatArray,
    mu_stars: FloatArray,
    stable: npt.NDArray[np.bool_],
    path: Path,
    title: str,
    delay_label: str = "delay tau (equation time units)",
    marker: tuple[float, float] | None = None,
    value_label: str = "mu*, mass ratio (dimensionless)",
) -> Path:
    """figure_stability_chart saved as a PNG."""
    return save_figure(figure_stability_chart(delays, mu_stars, stable, title, delay_label, marker, value_label), path)


def figure_amplitude_response(
    frequency: FloatArray,
    curves: Sequence[tuple[str, FloatArray, str]],
    title: str,
    x_label: str,
    y_label: str,
    points: tuple[FloatArray, FloatArray] | None = None,
) -> Figure:
    """Figure 2/8 style: amplitude against forcing frequency; curves are (label, amplitude, line style).
    Consecutive curves of the same label suffix after the first comma (the same delay) share a colour."""
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    colours: dict[str, str] = {}
    for label, amplitude, style in curves:
        key = label.split(",", 1)[-1]
        colour = colours.setdefault(key, f"C{len(colours) % 10}")
        ax.plot(frequency, amplitude, style, color=colour, label=label, linewidth=1.2)
    if points is not None:
        ax.plot(points[0], points[1], "k*", label="simulated", markersize=8)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title)
    legend_outside(ax)
    return fig


def plot_amplitude_response(
    frequency: FloatArray,
    curves: Sequence[tuple[str, FloatArray, str]],
    path: Path,
    title: str,
    x_label: str,
    y_label: str,
    points: tuple[FloatArray, FloatArray] | None = None,
) -> Path:
    """figure_amplitude_response saved as a PNG."""
    return save_figure(figure_amplitude_response(frequency, curves, title, x_label, y_label, points), path)


def figure_root_map(roots_by_delay: Sequence[tuple[float, npt.NDArray[np.complex128], float]], title: str,
                    units: PlotUnits) -> Figure:
    """Rightmost characteristic roots in the complex plane, one marker set per delay (in ``units``), with the
    neutral asymptote Re s = ln|mu*|/tau as a dashed line of the same colour."""
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    for delay, roots, asymptote in roots_by_delay:
        (line,) = ax.plot(roots.real, roots.imag, "o", markersize=4, label=f"delay {format_delay(delay, units)}")
        if np.isfinite(asymptote):
            ax.axvline(asymptote, color=line.get_color(), linestyle="--", linewidth=0.8)
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel(f"Re s ({units.rate})")
    ax.set_ylabel(f"Im s ({units.angular_frequency})")
    ax.set_title(title)
    legend_outside(ax)
    return fig


def plot_root_map(roots_by_delay: Sequence[tuple[float, npt.NDArray[np.complex128], float]], path: Path,
                  title: str, units: PlotUnits = EQUATION_UNITS) -> Path:
    """figure_root_map saved as a PNG."""
    return save_figure(figure_root_map(roots_by_delay, title, units), path)


def figure_rightmost_real_part(delays: FloatArray, real_parts: FloatArray, crossing_delays: Sequence[float],
                               title: str, units: PlotUnits) -> Figure:
    """Real part of the rightmost root against delay (both in ``units``), with the critical delays marked."""
    fig, ax = plt.subplots(figsize=(8.5, 3.8))
    ax.plot(delays, real_parts, "b-", linewidth=1.2, label="rightmost root")
    for k, delay in enumerate(crossing_delays):
        ax.axvline(delay, color="r", linestyle=":", linewidth=0.8, label="crossing" if k == 0 else None)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel(f"delay tau ({units.time})")
    ax.set_ylabel(f"max Re s ({units.rate})")
    ax.set_title(title)
    legend_outside(ax)
    return fig


def plot_rightmost_real_part(delays: FloatArray, real_parts: FloatArray, crossing_delays: Sequence[float],
                             path: Path, title: str, units: PlotUnits = EQUATION_UNITS) -> Path:
    """figure_rightmost_real_part saved as a PNG."""
    return save_figure(figure_rightmost_real_part(delays, real_parts, crossing_delays, title, units), path)


def figure_time_series_and_phase(time: FloatArray, displacement: FloatArray, delay_samples: int, title: str,
                                 y_label: str, time_label: str) -> Figure:
    """Figures 4-6 style: a displacement against time and its phase portrait (x(t), x(t - tau)); ``y_label``
    is the displacement's name and unit, e.g. "u (mm)"."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.0), gridspec_kw={"width_ratios": [2, 1]})
    left.plot(time, displacement, "b-", linewidth=0.6)
    left.set_xlabel(time_label)
    left.set_ylabel(y_label)
    right.plot(displacement[delay_samples:], displacement[:-delay_samples], "b-", linewidth=0.4)
    name, _, unit = y_label.partition(" (")
    right.set_xlabel(f"{name}(t) ({unit}")
    right.set_ylabel(f"{name}(t - tau) ({unit}")
    right.xaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(title)
    return fig


def plot_time_series_and_phase(time: FloatArray, displacement: FloatArray, delay_samples: int, path: Path,
                               title: str, y_label: str, time_label: str) -> Path:
    """figure_time_series_and_phase saved as a PNG."""
    return save_figure(
        figure_time_series_and_phase(time, displacement, delay_samples, title, y_label, time_label), path)
