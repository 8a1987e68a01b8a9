"""PNG figures (matplotlib, Agg backend): stability chart, amplitude response, root map, time series.

Pure functions of already computed data: each takes arrays and a path, writes one PNG, returns it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_stability_chart(
    delays: FloatArray,
    mu_stars: FloatArray,
    stable: npt.NDArray[np.bool_],
    path: Path,
    title: str,
    delay_label: str = "delay tau",
    marker: tuple[float, float] | None = None,
) -> Path:
    """Figure 3 style: the stable region of the (delay, mu*) plane filled; ``stable[i, j]`` for mu*[i], delay[j]."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.contourf(delays, mu_stars, stable.astype(float), levels=[0.5, 1.5], colors=["#7fb3d5"])
    ax.contour(delays, mu_stars, stable.astype(float), levels=[0.5], colors="k", linewidths=0.8)
    if marker is not None:
        ax.plot(*marker, "r*", markersize=12, label="this test")
        ax.legend(loc="upper right")
    ax.set_xlabel(delay_label)
    ax.set_ylabel("mu*")
    ax.set_title(title)
    return _save(fig, path)


def plot_amplitude_response(
    omega: FloatArray,
    curves: Sequence[tuple[str, FloatArray, str]],
    path: Path,
    title: str,
    x_label: str = "forcing frequency omega",
    y_label: str = "amplitude",
    points: tuple[FloatArray, FloatArray] | None = None,
) -> Path:
    """Figure 2/8 style: amplitude against forcing frequency; curves are (label, amplitude, line style)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, amplitude, style in curves:
        ax.plot(omega, amplitude, style, label=label, linewidth=1.2)
    if points is not None:
        ax.plot(points[0], points[1], "k*", label="simulated", markersize=8)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_root_map(
    roots_by_delay: Sequence[tuple[float, npt.NDArray[np.complex128], float]], path: Path, title: str
) -> Path:
    """Rightmost characteristic roots in the complex plane, one marker set per delay, with the
    neutral asymptote Re s = ln|mu*|/tau as a dashed line of the same colour."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for delay, roots, asymptote in roots_by_delay:
        (line,) = ax.plot(roots.real, roots.imag, "o", markersize=4, label=f"tau = {delay:g}")
        if np.isfinite(asymptote):
            ax.axvline(asymptote, color=line.get_color(), linestyle="--", linewidth=0.8)
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("Re s")
    ax.set_ylabel("Im s")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_rightmost_real_part(delays: FloatArray, real_parts: FloatArray, crossing_delays: Sequence[float],
                             path: Path, title: str, delay_label: str = "delay tau") -> Path:
    """Real part of the rightmost root against delay, with the critical delays marked."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(delays, real_parts, "b-", linewidth=1.2)
    for delay in crossing_delays:
        ax.axvline(delay, color="r", linestyle=":", linewidth=0.8)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel(delay_label)
    ax.set_ylabel("max Re s")
    ax.set_title(title)
    return _save(fig, path)


def plot_time_series_and_phase(
    time: FloatArray, displacement: FloatArray, delay_samples: int, path: Path, title: str,
    y_label: str = "q(t)", time_label: str = "t",
) -> Path:
    """Figures 4-6 style: q(t) and the phase portrait (q(t), q(t - tau))."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [2, 1]})
    left.plot(time, displacement, "b-", linewidth=0.6)
    left.set_xlabel(time_label)
    left.set_ylabel(y_label)
    right.plot(displacement[delay_samples:], displacement[:-delay_samples], "b-", linewidth=0.4)
    right.set_xlabel(y_label)
    right.set_ylabel(f"{y_label} delayed by tau")
    fig.suptitle(title)
    return _save(fig, path)
