"""The figures of an analysed run (time series, phase portrait, spectrum, synchronisation subspace) and the
plot reductions that keep long runs drawable (min/max envelopes, group maxima, the last stretch).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.signals import amplitude_spectrum

FloatArray = npt.NDArray[np.float64]


#: a figure draws at most this many points per line. Longer runs: the time series becomes a min/max
#: envelope per bin (a stride would alias the oscillation), the spectrum keeps each bin group's maximum
#: (the peaks), and the portraits show the last MAX_PLOT_POINTS samples (a contiguous stretch of the orbit).
MAX_PLOT_POINTS = 20000


def envelope_bins(x: FloatArray, y: FloatArray, bins: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(group start of x, min of y, max of y) over at most ``bins`` groups of equal size (the last one may be
    shorter), consecutive and covering all of x; y finite. No copy of y (long runs)."""
    size = -(-x.size // bins)
    whole = y.size // size
    grouped = y[:whole * size].reshape(whole, size)
    low, high = grouped.min(axis=1), grouped.max(axis=1)
    if whole * size < y.size:
        low, high = np.append(low, y[whole * size:].min()), np.append(high, y[whole * size:].max())
    return x[::size], low, high


#: the spectrum figure zero-pads the spectrum window to this many times its length (a Hann main lobe, 4 bins
#: wide, is drawn with 32 points), up to MAX_PADDED_SAMPLES (memory of long runs: two arrays of that size).
SPECTRUM_PADDING = 8
MAX_PADDED_SAMPLES = 2**22


def analysis_figures(result: dict[str, Any], time_unit: str, run: str = "") -> dict[str, Any]:
    """The four figures of an analysed run (matplotlib Figures by file stem): time series, phase portrait,
    spectrum with its peaks labelled, synchronisation subspace. Units: s, mm, Hz for SI runs (``time_unit``
    "s"), the equation's units otherwise; every title names ``run`` (bag or preset), the loop delay and the
    mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from rtds_core.plots import legend_outside, plot_units, run_title

    units = plot_units(time_unit == "s")
    scale = units.length_per_unit
    arrays = result["_arrays"]
    t, u, y = arrays["t"], arrays["u"], arrays["y"]
    delay, mode = result["loop_delay"], result.get("mode")
    figures: dict[str, Any] = {}
    fig, ax = plt.subplots(figsize=(10, 3.8))
    if t.size <= MAX_PLOT_POINTS:
        ax.plot(t, scale * u, lw=0.8, label="commanded\n(interface_command)")
        ax.plot(t, scale * y, lw=0.8, ls="--", label="measured (tip)")
        subject = f"time series: {result['regime']}"
    else:
        bins = MAX_PLOT_POINTS // 10
        start, low, high = envelope_bins(t, u, bins)
        ax.fill_between(start, scale * low, scale * high, color="C0", alpha=0.6, lw=0,
                        label="commanded\n(interface_command)")
        start, low, high = envelope_bins(t, y, bins)
        ax.plot(start, scale * high, "C1--", lw=0.6, label="measured (tip)")
        ax.plot(start, scale * low, "C1--", lw=0.6)
        subject = f"time series: {result['regime']} (min/max envelope, {bins} bins)"
    ax.set_xlabel(f"time t ({units.time})")
    ax.set_ylabel(f"displacement ({units.length})")
    ax.set_title(run_title(subject, run, delay, units, mode))
    legend_outside(ax)
    figures["time_series"] = fig

    lag = max(1, round(delay / (t[1] - t[0])))
    last = slice(max(0, t.size - MAX_PLOT_POINTS), t.size)  # the portraits: the last stretch of the run
    note = "" if last.start == 0 else f" (last {t[-1] - t[last.start]:.4g} {units.time})"
    fig, ax = plt.subplots(figsize=(6, 5.5))
    ax.plot(scale * u[lag:][last], scale * u[:-lag][last], lw=0.5)
    ax.set_xlabel(f"u(t) ({units.length})")
    ax.set_ylabel(f"u(t - tau) ({units.length})")
    ax.set_title(run_title(f"phase portrait{note}, tau = loop delay", run, delay, units, mode), fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    figures["phase_portrait"] = fig

    fig, ax = plt.subplots(figsize=(8, 3.8))
    f, a = _padded_spectrum(result)
    top = 4.0 * max([p["frequency"] for p in result["peaks"]] + [result["forcing_frequency"] or 0.0,
                                                                  arrays["frequencies"][1] * 10])
    keep = f <= top
    shown_f, shown_a = f[keep], scale * a[keep]
    if shown_f.size > MAX_PLOT_POINTS:  # each group's maximum: a peak is never dropped
        shown_f, _, shown_a = envelope_bins(shown_f, shown_a, MAX_PLOT_POINTS)
    ax.semilogy(shown_f, np.maximum(shown_a, 1e-16), lw=0.8)
    ax.set_ylim(top=10.0 * max(float(np.max(shown_a)), 1e-16))  # headroom for the peak labels
    for peak in result["peaks"][:5]:
        ax.annotate(f"{peak['frequency']:.3g} {units.frequency}", (peak["frequency"], scale * peak["amplitude"]),
                    textcoords="offset points", xytext=(4, 2), fontsize=8)
    ax.set_xlabel(f"frequency ({units.frequency})")
    ax.set_ylabel(f"amplitude ({units.length})")
    window = result["windows"]["spectrum"]
    ax.set_title(run_title(f"amplitude spectrum of u, t = {window[0]:.4g}-{window[1]:.4g} {units.time} "
                           "(zero-padded)", run, delay, units, mode))
    figures["spectrum"] = fig

    fig, ax = plt.subplots(figsize=(7, 5.5))
    ax.plot(scale * u[last], scale * y[last], lw=0.5, label="run")
    lim = scale * float(np.max(np.abs(u[last]))) or 1.0
    ax.plot([-lim, lim], [-lim, lim], "k:", lw=0.8, label="perfect\ntracking")
    ax.set_xlabel(f"commanded ({units.length})")
    ax.set_ylabel(f"measured ({units.length})")
    ax.set_title(run_title("synchronisation subspace" + note, run, delay, units, mode), fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    legend_outside(ax)
    figures["synchronisation"] = fig
    return figures


def _padded_spectrum(result: dict[str, Any]) -> tuple[FloatArray, FloatArray]:
    """The amplitude spectrum of the spectrum window, zero-padded SPECTRUM_PADDING times (for the figure:
    the peaks and numbers of the analysis come from the unpadded spectrum)."""
    t, u = result["_arrays"]["t"], result["_arrays"]["u"]
    first, last = result["windows"]["spectrum"]
    window = u[int(np.searchsorted(t, first, "left")):int(np.searchsorted(t, last, "right"))]  # a view
    padded = max(window.size, min(SPECTRUM_PADDING * window.size, MAX_PADDED_SAMPLES))
    return amplitude_spectrum(window, 1.0 / (t[1] - t[0]), padded_length=padded)


def write_figures(result: dict[str, Any], out: Path, time_unit: str, run: str = "") -> list[Path]:
    """analysis_figures saved as PNGs into ``out``; the paths."""
    from rtds_core.plots import save_figure

    return [save_figure(fig, out / f"{name}.png", dpi=110)
            for name, fig in analysis_figures(result, time_unit, run).items()]
