"""``analyse``: every quantity of a recorded run (rtds_analysis.analyze's module doc lists them) as one
JSON-ready dict, from the run on its sample grid (run_data.RunData) and its parameters.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from rtds_analysis.run_data import RunData
from rtds_analysis.signals import AnalysisError, RootFit, spectral_summary, tracking_criteria
from rtds_analysis.theory_comparison import (
    fit_quality,
    forcing_frequency,
    identified_roots,
    root_json,
    run_tip,
    theory_at_loop_delay,
)
from rtds_core.parameters import AnyParameters


def _finite_span(data: RunData, start: float | None, end: float | None) -> slice:
    finite = np.isfinite(data.commanded) & np.isfinite(data.measured)
    first = int(np.argmax(finite)) if finite.any() else 0
    last = int(data.time.size - np.argmax(finite[::-1])) if finite.any() else 0
    lo = max(first, int(np.searchsorted(data.time, start)) if start is not None else 0)
    hi = min(last, int(np.searchsorted(data.time, end)) if end is not None else data.time.size)
    if hi - lo < 64:
        raise AnalysisError(f"the selected time slice has only {max(hi - lo, 0)} samples")
    return slice(lo, hi)


def analyse(data: RunData, params: AnyParameters | None, start: float | None = None,
            end: float | None = None) -> dict[str, Any]:
    """Every quantity of the module doc, as one JSON-ready dict (plus arrays under "_arrays")."""
    span = _finite_span(data, start, end)
    t, u, y = data.time[span], data.commanded[span], data.measured[span]
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        gaps = int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(y)))
        raise AnalysisError(f"{gaps} samples missing inside the selected slice")
    rate = 1.0 / data.sample_period
    half = slice(t.size // 2 if start is None else 0, t.size)
    ts, us = t[half], u[half]
    window = spectral_summary(ts, us, rate, forcing_frequency(params), fit_window=(t, u))
    forcing, peaks, hopf = window["forcing_frequency"], window["peaks_list"], window["hopf"]
    frequencies, amplitudes = window["frequencies"], window["amplitudes"]
    growth, free_growth, regime, steady = (window["growth_rate"], window["free_growth_rate"], window["regime"],
                                           window["steady_amplitude"])
    tracking = tracking_criteria(u, y, rate, max_lag_s=min(0.5 * (t[-1] - t[0]), 1.0))
    injected = _float(data.statuses.get("transfer_node", {}).get("injected_delay_s"))
    lag = _float(data.statuses.get("beam_node", {}).get("execution_lag_s.p50"))
    mode = data.custom.get("rtds.mode") or data.statuses.get("msd_node", {}).get("mode")
    if injected is not None:
        loop_delay, delay_source = injected + (lag if (mode == "realtime" and lag is not None) else 0.0), \
            "diagnostics (injected delay + median execution lag)"
    else:
        loop_delay, delay_source = tracking.delay, "J1 (no diagnostics in the bag)"
    beam_model = data.custom.get("rtds.beam_model")
    tip = run_tip(params, beam_model, json.loads(data.custom.get("rtds.parameters") or "{}"))
    predicted, theory_note = theory_at_loop_delay(params, loop_delay, tip) if params is not None else (None, None)
    fit: RootFit | None = window["root_fit"]
    identified = identified_roots(fit, predicted["roots"] if predicted else [])
    free = window["free_oscillation"]
    return {
        "regime": regime,
        "forcing_frequency": forcing,
        "hopf_frequency": hopf.frequency if hopf is not None else None,
        "hopf_frequency_source": window["hopf_source"],
        "free_oscillation": None if free is None else {
            "frequency": free.frequency, "growth_rate": free.growth_rate, "amplitude": free.amplitude,
            "state": free.state, "source": free.source},
        "growth_rate": growth,
        "free_growth_rate": free_growth,
        "steady_amplitude": steady,
        "loop_delay": loop_delay,
        "loop_delay_source": delay_source,
        "identified_root": ({"real": identified[0]["real"], "imag": identified[0]["imag"]} if identified else None),
        "identified_roots": identified,
        "fit_quality": fit_quality(fit),
        "theory_root": root_json(predicted["root"]) if predicted else None,
        "theory_roots": [root_json(r) for r in predicted["roots"]] if predicted else None,
        "theory_stable": predicted["stable"] if predicted else None,
        "theory_steady_amplitude": predicted["steady_amplitude"] if predicted else None,
        "theory_note": theory_note,
        "theory_beam": "fe" if tip is not None else "single_mode",
        "tracking": {"J1_ms": tracking.delay * 1e3, "J2_percent": tracking.rms_error_percent,
                     "J3_percent": tracking.peak_error_percent},
        "peaks": [{"frequency": p.frequency, "amplitude": p.amplitude} for p in peaks],
        "samples": int(t.size),
        "windows": {"analysis": [float(t[0]), float(t[-1])], "spectrum": [float(ts[0]), float(ts[-1])]},
        "mode": mode,
        "_arrays": {"t": t, "u": u, "y": y, "frequencies": frequencies, "amplitudes": amplitudes},
        "_tip": tip,
    }


def _float(value: str | None) -> float | None:
    try:
        result = float(value) if value is not None else None
    except ValueError:
        return None
    return result if result is not None and math.isfinite(result) else None
