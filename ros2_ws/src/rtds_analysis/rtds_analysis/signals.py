"""Signal analysis of a run (no ROS): spectrum and peaks, envelope growth, the roots of the free response
(matrix pencil with model-order selection and a fit quality) and the free oscillation, regime, Hopf
frequency (``spectral_summary``, shared by rtds_analyze and analysis_node), the RTHS-benchmark tracking
criteria J1-J3 and a delay estimate that states its period ambiguity.

Conventions: signals are 1-D float arrays sampled uniformly at ``sample_rate`` (samples per time unit: Hz
for dimensional runs); frequencies are in cycles per time unit, growth rates and root real parts in 1/time
unit, root imaginary parts in rad/time unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import signal as sps

FloatArray = npt.NDArray[np.float64]


class AnalysisError(ValueError):
    """Input that cannot be analysed (too short, not finite, ...), with a one-line reason."""


@dataclass(frozen=True)
class Peak:
    frequency: float  # cycles per time unit
    amplitude: float  # amplitude of the sinusoid (same unit as the signal)


def _checked(x: npt.ArrayLike, name: str, minimum: int = 16) -> FloatArray:
    data = np.asarray(x, dtype=np.float64)
    if data.ndim != 1 or data.size < minimum:
        raise AnalysisError(f"{name}: need a 1-D signal of at least {minimum} samples, got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise AnalysisError(f"{name}: {int(np.sum(~np.isfinite(data)))} samples are not finite")
    return data


def amplitude_spectrum(x: npt.ArrayLike, sample_rate: float, window: str = "hann",
                       padded_length: int | None = None) -> tuple[FloatArray, FloatArray]:
    """Single-sided amplitude spectrum: (frequencies, amplitudes), shapes (m//2+1,), m = ``padded_length``
    (default: the signal's length n).

    The mean is removed and the window's coherent gain divided out, so a sinusoid of amplitude A on a bin
    shows a peak of A. A ``padded_length`` above n zero-pads the windowed signal: the same spectrum sampled
    m/n times more densely (a figure then draws a peak's main lobe, not a triangle); no finer resolution."""
    data = _checked(x, "signal")
    size = data.size if padded_length is None else int(padded_length)
    if size < data.size:
        raise ValueError(f"padded_length {size} is shorter than the signal ({data.size} samples)")
    windowed = sps.get_window(window, data.size, fftbins=True)
    gain = float(windowed.sum())
    windowed *= data - data.mean()  # in place: one signal-sized temporary less (long runs)
    spectrum = np.fft.rfft(windowed, n=size)
    del windowed
    amplitudes = np.abs(spectrum)
    del spectrum
    amplitudes *= 2.0 / gain
    return np.asarray(np.fft.rfftfreq(size, 1.0 / sample_rate), dtype=np.float64), amplitudes


def spectral_peaks(frequencies: FloatArray, amplitudes: FloatArray, relative_threshold: float = 0.02,
                   count: int = 8) -> list[Peak]:
    """The ``count`` largest local maxima above ``relative_threshold`` x the largest, refined by a parabola
    through the log amplitudes of the three bins around each (frequency and amplitude), strongest first."""
    if amplitudes.size < 3 or amplitudes.max() <= 0.0:
        return []
    indices, _ = sps.find_peaks(amplitudes, height=relative_threshold * amplitudes.max())
    peaks = []
    step = frequencies[1] - frequencies[0]
    for i in indices:
        a, b, c = np.log(np.maximum(amplitudes[i - 1:i + 2], 1e-300))
        denominator = a - 2.0 * b + c
        shift = 0.5 * (a - c) / denominator if denominator != 0.0 else 0.0
        peaks.append(Peak(float(frequencies[i] + shift * step), float(np.exp(b - 0.25 * (a - c) * shift))))
    peaks.sort(key=lambda p: -p.amplitude)
    return peaks[:count]


def is_harmonic(frequency: float, forcing_frequency: float, tolerance: float) -> bool:
    """Whether ``frequency`` is within ``tolerance`` of k x forcing_frequency for some k >= 1."""
    if forcing_frequency <= 0.0:
        return False
    k = max(1, round(frequency / forcing_frequency))
    return abs(frequency - k * forcing_frequency) <= tolerance


def hopf_peak(peaks: list[Peak], forcing_frequency: float, tolerance: float, relative_to_strongest: float = 0.05
              ) -> Peak | None:
    """The strongest peak that is not the forcing frequency or one of its harmonics (None if there is none
    above ``relative_to_strongest`` of the strongest peak)."""
    if not peaks:
        return None
    strongest = max(p.amplitude for p in peaks)
    for peak in peaks:
        if peak.frequency > tolerance and not is_harmonic(peak.frequency, forcing_frequency, tolerance) \
                and peak.amplitude >= relative_to_strongest * strongest:
            return peak
    return None


def envelope_growth_rate(x: npt.ArrayLike, sample_rate: float, longest_period: float | None = None) -> float:
    """Growth rate (1/time unit) of the envelope of a signal oscillating about zero: least-squares line
    through log(height) of the crests of |x| against their times, weighted by sqrt(height / highest) (low
    crests carry the noise). Crests lower than 1e-6 of the highest are left out; with ``longest_period``
    (the slowest oscillation) crests closer than 0.4 of it are merged (the higher kept; |x| has two crests
    per period). No mean is removed: the mean of a growing oscillation over a window is not its offset.
    Exact for A exp(rate t) sin(w t + phi) up to the sampling of the crests."""
    data = _checked(x, "signal", minimum=16)
    centred = np.abs(data)
    distance = max(1, int(0.4 * longest_period * sample_rate)) if longest_period else 1
    crests, _ = sps.find_peaks(centred, distance=distance)
    if crests.size < 3:
        return 0.0
    heights = centred[crests]
    keep = heights >= 1e-6 * heights.max()
    crests, heights = crests[keep], heights[keep]
    if crests.size < 3:
        return 0.0
    slope, _ = np.polyfit(crests / sample_rate, np.log(heights), 1, w=np.sqrt(heights / heights.max()))
    return float(slope)


def forced_component(t: FloatArray, x: FloatArray, forcing_frequency: float,
                     block: int = 1 << 16) -> tuple[float, FloatArray]:
    """Least-squares fit of A sin(2 pi f t) + B cos(2 pi f t) + c: (amplitude sqrt(A^2+B^2), the fit).

    By the normal equations, summed over blocks of ``block`` samples: the working memory is the fit plus
    O(block), whatever the length. The three columns are nearly orthogonal over the windows analysed (at
    least two forcing periods, see spectral_summary), so the normal equations lose nothing that matters."""
    if t.shape != x.shape or t.ndim != 1 or t.size < 3:
        raise AnalysisError(f"forced_component: t and x must be 1-D of one length >= 3, got {t.shape}, {x.shape}")
    w = 2.0 * np.pi * forcing_frequency
    gram = np.zeros((3, 3))
    moments = np.zeros(3)
    for lo in range(0, t.size, block):
        phase = w * t[lo:lo + block]
        basis = np.stack([np.sin(phase), np.cos(phase), np.ones_like(phase)])
        gram += basis @ basis.T
        moments += basis @ x[lo:lo + block]
    coefficients = np.linalg.lstsq(gram, moments, rcond=None)[0]
    fit = np.empty_like(x, dtype=np.float64)
    for lo in range(0, t.size, block):
        phase = w * t[lo:lo + block]
        fit[lo:lo + block] = coefficients[0] * np.sin(phase) + coefficients[1] * np.cos(phase) + coefficients[2]
    return float(np.hypot(coefficients[0], coefficients[1])), fit


#: a root fit is trustworthy when the model leaves at most this fraction of the free response's RMS unexplained
FIT_RESIDUAL_MAX = 0.2
#: ... and its strongest root moves by at most this fraction of |s| when the model order grows by 2
FIT_POLE_SHIFT_MAX = 0.02
#: identified roots weaker than this fraction of the strongest are not reported
ROOT_REPORT_FRACTION = 0.01


@dataclass(frozen=True)
class IdentifiedRoot:
    """A root s of the free response (real part 1/time unit, imaginary part rad/time unit, >= 0) and its
    amplitude: that of the sinusoid with the same mean square over the fit window (signal unit)."""

    root: complex
    amplitude: float


@dataclass(frozen=True)
class RootFit:
    """The roots of a free response (strongest first, only those stable under a change of model order) and
    the fit's quality: ``residual_ratio`` = RMS(free response - model) / RMS(free response), ``pole_shift`` =
    |s(order) - s(order + 2)| / |s| of the strongest root, ``trustworthy`` when residual_ratio <=
    FIT_RESIDUAL_MAX and pole_shift <= FIT_POLE_SHIFT_MAX (``reason`` says why not), ``span`` the fit
    window (time units)."""

    roots: list[IdentifiedRoot]
    order: int
    residual_ratio: float
    pole_shift: float
    trustworthy: bool
    reason: str | None
    span: float


def _pencil_signal_subspace(data: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(singular values, right singular vectors as rows) of the Hankel matrix of the matrix pencil."""
    pencil = data.size // 3
    hankel = np.lib.stride_tricks.sliding_window_view(data, pencil + 1)  # (n - pencil, pencil + 1)
    _, singular, vh = np.linalg.svd(hankel, full_matrices=False)
    return singular, vh


def _pencil_fit(data: FloatArray, vh: FloatArray, order: int, sample_period: float
                ) -> tuple[npt.NDArray[np.complex128], npt.NDArray[np.complex128], npt.NDArray[np.complex128]]:
    """(poles s_i, complex amplitudes r_i, the model sum_i r_i z_i^k) of ``order`` poles."""
    v = vh[:order].conj().T
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:]).astype(np.complex128)
    vandermonde = z[np.newaxis, :] ** np.arange(data.size)[:, np.newaxis]
    residues, *_ = np.linalg.lstsq(vandermonde, data.astype(np.complex128), rcond=None)
    return (np.asarray(np.log(z) / sample_period, dtype=np.complex128), np.asarray(residues, dtype=np.complex128),
            np.asarray(vandermonde @ residues, dtype=np.complex128))


def matrix_pencil_poles(x: npt.ArrayLike, sample_period: float, order: int) -> tuple[npt.NDArray[np.complex128],
                                                                                   npt.NDArray[np.complex128]]:
    """Matrix pencil (Hua & Sarkar 1990): poles s_i (1/time unit, complex) and complex amplitudes of the
    model x_k = sum_i r_i exp(s_i k dt), ``order`` poles, from uniformly sampled data (n >= 3 order)."""
    data = _checked(x, "signal", minimum=3 * order)
    _, vh = _pencil_signal_subspace(data)
    poles, residues, _ = _pencil_fit(data, vh, order, sample_period)
    return poles, residues


def pencil_order(singular_values: FloatArray, max_order: int) -> int:
    """Model order: the number of the first ``max_order`` singular values of the Hankel matrix above 10 x
    the noise floor (the median of the singular values past ``max_order``, which only noise fills) and above
    1e-9 x the largest (rounding); at least 1."""
    head = singular_values[:max_order]
    tail = singular_values[max_order:]
    floor = float(np.median(tail)) if tail.size else 0.0
    threshold = max(10.0 * floor, 1e-9 * float(singular_values[0]))
    return max(1, int(np.sum(head > threshold)))


def free_response(t: FloatArray, x: FloatArray, forcing_frequency: float | None) -> FloatArray:
    """The response minus its forced part (the least-squares sinusoid at the forcing frequency and the
    mean; the mean only without a forcing frequency): what the free roots make."""
    if forcing_frequency is None:
        return np.asarray(x - x.mean(), dtype=np.float64)
    _, remainder = forced_component(t, x, forcing_frequency)
    np.subtract(x, remainder, out=remainder)  # x - fit, in the fit's memory (long runs)
    return remainder


def identify_roots(t: FloatArray, x: FloatArray, forcing_frequency: float | None, sample_rate: float,
                   max_samples: int = 1500, max_frequency: float | None = None, max_order: int = 16
                   ) -> RootFit | None:
    """The roots of the free response (``free_response``) by a matrix pencil with model-order selection
    (``pencil_order``), each conjugate pair once (Im >= 0), strongest first, with the fit's quality (RootFit).

    The free response is decimated by a step that keeps 4 samples per period of ``max_frequency`` (cycles
    per time unit; default: no limit) and cut to ``max_samples`` after decimation: its first part when it
    decays, its last when it grows (where the free motion is largest). Roots are reported when at least
    ROOT_REPORT_FRACTION of the strongest and stable under a change of model order (they move by at most
    FIT_POLE_SHIFT_MAX x |s| from order M to M + 2: noise poles move), and not sustained (``oscillation_state``
    over the fit) at a harmonic k >= 1 of the forcing within half a bin (what the forced fit leaves of the
    forced response is not a free root). None when nothing is left above the rounding of the signal."""
    remainder = free_response(t, x, forcing_frequency)
    if np.sqrt(np.dot(remainder, remainder)) <= 1e-9 * max(np.sqrt(np.dot(x, x)), 1e-300):
        return None
    step = max(1, int(np.ceil(remainder.size / max_samples)))
    if max_frequency is not None and max_frequency > 0:
        step = max(1, min(step, int(sample_rate / (4.0 * max_frequency))))
    decimated = remainder[::step]
    if decimated.size > max_samples:
        half = decimated.size // 2
        growing = np.sum(decimated[half:] ** 2) > np.sum(decimated[:half] ** 2)
        decimated = decimated[-max_samples:] if growing else decimated[:max_samples]
    data = _checked(decimated, "free response", minimum=3 * (max_order + 2))
    dt = step / sample_rate
    span = data.size * dt
    singular, vh = _pencil_signal_subspace(data)
    order = pencil_order(singular, max_order)
    poles, residues, model = _pencil_fit(data, vh, order, dt)
    wider, _, _ = _pencil_fit(data, vh, order + 2, dt)
    energy = float(np.dot(data, data))
    residual = data - model.real
    residual_ratio = float(np.sqrt(np.dot(residual, residual) / energy))
    found = []
    for s, r in zip(poles, residues, strict=True):
        if s.imag < -1e-9 * max(abs(s), 1e-300):
            continue  # the conjugate of a pair, counted with it
        if forcing_frequency and oscillation_state(s.real, span) == "sustained" and \
                is_harmonic(abs(s.imag) / (2.0 * math.pi), forcing_frequency, 0.5 / span):
            continue  # what the forced fit left of the forced response (its harmonics, a drifting amplitude)
        growth = 2.0 * s.real * span
        mean_square = (np.expm1(growth) / growth) if abs(growth) > 1e-12 else 1.0
        amplitude = (2.0 if s.imag > 1e-9 * abs(s) else 1.0) * abs(r) * np.sqrt(max(float(mean_square), 0.0))
        shift = float(np.min(np.abs(wider - s))) / max(abs(s), 1e-300)
        found.append((float(amplitude), complex(s.real, abs(s.imag)), shift))
    found.sort(key=lambda item: -item[0])
    strongest_shift = found[0][2] if found else math.inf
    roots = [IdentifiedRoot(s, a) for a, s, shift in found
             if a >= ROOT_REPORT_FRACTION * found[0][0] and shift <= FIT_POLE_SHIFT_MAX]
    reasons = []
    if residual_ratio > FIT_RESIDUAL_MAX:
        reasons.append(f"the model leaves {100 * residual_ratio:.3g} % of the free response's RMS unexplained "
                       f"(trusted up to {100 * FIT_RESIDUAL_MAX:g} %)")
    if strongest_shift > FIT_POLE_SHIFT_MAX:
        reasons.append(f"the strongest root moves by {100 * strongest_shift:.3g} % when the model order grows "
                       f"from {order} to {order + 2} (trusted up to {100 * FIT_POLE_SHIFT_MAX:g} %)")
    return RootFit(roots, order, residual_ratio, strongest_shift, not reasons, "; ".join(reasons) or None, span)


def dominant_root(t: FloatArray, x: FloatArray, forcing_frequency: float, sample_rate: float,
                  max_samples: int = 1500, max_frequency: float | None = None) -> complex | None:
    """The strongest trustworthy root of ``identify_roots`` (Im >= 0), None when there is none."""
    fit = identify_roots(t, x, forcing_frequency, sample_rate, max_samples, max_frequency)
    if fit is None or not fit.trustworthy or not fit.roots:
        return None
    return fit.roots[0].root


def match_roots(identified: list[complex], theory: list[complex]) -> list[tuple[complex | None, float | None]]:
    """For each identified root the nearest theory root (Im >= 0 both) and the relative error
    |s_identified - s_theory| / |s_theory| ((None, None) without theory roots)."""
    matches: list[tuple[complex | None, float | None]] = []
    for s in identified:
        if not theory:
            matches.append((None, None))
            continue
        nearest = min(theory, key=lambda r: abs(s - r))
        matches.append((nearest, abs(s - nearest) / abs(nearest) if nearest != 0 else math.inf))
    return matches


@dataclass(frozen=True)
class FreeOscillation:
    """The strongest free oscillation of a response: frequency (cycles per time unit), growth rate (1/time
    unit), amplitude (signal unit) and state over a window of duration T: 'growing' (grows by more than
    20 %), 'sustained' (does not halve) or 'decaying' (halves or less); ``source``: 'identified root' (the
    strongest oscillating root of a trustworthy RootFit, ``free_oscillation``) or 'spectrum' (a non-harmonic
    peak, ``spectral_free_oscillation``)."""

    frequency: float
    growth_rate: float
    amplitude: float
    state: str
    source: str


def oscillation_state(growth_rate: float, duration: float) -> str:
    """'growing' when exp(rate T) > 1.2, 'decaying' when exp(rate T) < 0.5, else 'sustained'."""
    if growth_rate * duration > math.log(1.2):
        return "growing"
    return "decaying" if growth_rate * duration < -math.log(2.0) else "sustained"


def free_oscillation(fit: RootFit | None, duration: float) -> FreeOscillation | None:
    """The FreeOscillation of ``fit``'s strongest oscillating root over a window of ``duration`` (None without
    a trustworthy fit or an oscillating root)."""
    if fit is None or not fit.trustworthy:
        return None
    for candidate in fit.roots:
        frequency = candidate.root.imag / (2.0 * math.pi)
        if frequency > 0.0:
            return FreeOscillation(frequency, candidate.root.real, candidate.amplitude,
                                   oscillation_state(candidate.root.real, duration), "identified root")
    return None


def spectral_free_oscillation(t: FloatArray, x: FloatArray, forcing_frequency: float, peak: Peak
                              ) -> FreeOscillation:
    """The free oscillation at a non-harmonic spectral ``peak`` when no trustworthy root fit is at hand (e.g. a
    bounded quasi-periodic orbit with many combination tones): its growth rate from its amplitude at the
    peak's frequency (least-squares sinusoid) in the first and the second half of the free response,
    2 ln(A_2 / A_1) / T. Narrow-band: broadband noise, which does not decay, does not hold it up."""
    free = free_response(t, x, forcing_frequency)
    half = t.size // 2
    early = forced_component(t[:half], free[:half], peak.frequency)[0]
    late = forced_component(t[half:], free[half:], peak.frequency)[0]
    duration = float(t[-1] - t[0])
    rate = 2.0 * math.log(max(late, 1e-300) / max(early, 1e-300)) / duration
    return FreeOscillation(peak.frequency, rate, peak.amplitude, oscillation_state(rate, duration), "spectrum")


#: a free oscillation makes the regime quasi-periodic (or names the Hopf frequency) only when its amplitude is
#: at least this fraction of the strongest spectral peak's
FREE_OSCILLATION_MIN_FRACTION = 0.05


def classify_regime(growth_rate: float, duration: float, free: FreeOscillation | None) -> str:
    """'growing' when the envelope grows by more than 20 % over the window; else 'quasi-periodic' when a
    free oscillation (of at least FREE_OSCILLATION_MIN_FRACTION of the strongest peak: the caller's check) is
    sustained or growing; else 'periodic' (also when the only free oscillation is a decaying transient)."""
    if growth_rate * duration > math.log(1.2):
        return "growing"
    return "quasi-periodic" if free is not None and free.state != "decaying" else "periodic"


def spectral_summary(t: FloatArray, x: FloatArray, rate: float, forcing: float | None, window: str = "hann",
                     relative_threshold: float = 0.02, count: int = 8,
                     fit_window: tuple[FloatArray, FloatArray] | None = None) -> dict[str, Any]:
    """The window quantities shared by rtds_analyze and analysis_node (frequencies in cycles per time unit):

    spectrum and peaks; forcing (the strongest peak when not given); envelope growth; the roots of the free
    response (``identify_roots`` over ``fit_window`` = (t, x), default the window itself) and the strongest
    free oscillation (``free_oscillation``; without a trustworthy fit, ``spectral_free_oscillation`` at the
    strongest non-harmonic peak); the regime (``classify_regime``); the Hopf frequency: that of a growing or
    sustained free oscillation when the regime is 'growing' or 'quasi-periodic', from the spectrum's
    non-harmonic peak where it resolves it (within 2 bins) and from the identified root where it does not (a
    free oscillation next to the forcing), None for a decaying one; the steady forced amplitude (None when
    growing).
    AnalysisError when the window cannot resolve the forcing frequency."""
    frequencies, amplitudes = amplitude_spectrum(x, rate, window)
    resolution = float(frequencies[1])
    peaks = spectral_peaks(frequencies, amplitudes, relative_threshold, count)
    if forcing is None and peaks:
        forcing = peaks[0].frequency
    if forcing is not None and forcing < 2.0 * resolution:
        raise AnalysisError(f"spectrum window {t[-1] - t[0]:.3g} too short to resolve the forcing frequency "
                            f"{forcing:.3g} (resolution {resolution:.3g})")
    tolerance = resolution  # peaks are refined to a fraction of a bin; a Hann main lobe is +-2 bins
    spectral = hopf_peak(peaks, forcing or 0.0, tolerance)
    candidates = [p.frequency for p in peaks if p.frequency > resolution] + ([forcing] if forcing else [])
    slowest = min(candidates, default=0.0)
    duration = float(t[-1] - t[0])
    growth = envelope_growth_rate(x, rate, 1.0 / slowest if slowest > 0 else None)
    fit_t, fit_x = fit_window if fit_window is not None else (t, x)
    # the highest frequency present (a transient may be gone from the spectrum window): the decimation limit
    weak = spectral_peaks(*amplitude_spectrum(fit_x, rate), relative_threshold=1e-3) if fit_window is not None \
        else spectral_peaks(frequencies, amplitudes, relative_threshold=1e-3)
    highest = max([p.frequency for p in weak] + ([forcing] if forcing else []), default=0.0)
    try:
        fit = identify_roots(fit_t, fit_x, forcing, rate, max_frequency=1.5 * highest if highest > 0 else None)
    except AnalysisError:
        fit = None  # too short for a root fit
    free = free_oscillation(fit, duration)
    if free is None and spectral is not None and forcing is not None:
        free = spectral_free_oscillation(t, x, forcing, spectral)
    strongest = peaks[0].amplitude if peaks else 0.0
    significant = free if free is not None and free.amplitude >= FREE_OSCILLATION_MIN_FRACTION * strongest else None
    regime = classify_regime(growth, duration, significant)
    hopf: Peak | None = None
    source = None
    if regime != "periodic" and significant is not None and significant.state != "decaying":
        if spectral is not None and abs(spectral.frequency - significant.frequency) <= 2.0 * resolution:
            hopf, source = spectral, "spectrum"
        else:
            hopf, source = Peak(significant.frequency, significant.amplitude), "identified root"
    steady = forced_component(t, x, forcing)[0] if (forcing is not None and regime != "growing") else None
    return {"frequencies": frequencies, "amplitudes": amplitudes, "peaks_list": peaks, "forcing_frequency": forcing,
            "hopf": hopf, "hopf_source": source, "growth_rate": growth, "root_fit": fit, "free_oscillation": free,
            "free_growth_rate": free.growth_rate if free is not None else None, "regime": regime,
            "steady_amplitude": steady, "resolution": resolution}


@dataclass(frozen=True)
class Tracking:
    """RTHS benchmark tracking criteria (Silva et al. 2020): J1 delay (time units; ms for SI runs in the
    report), J2 normalised RMS error (%), J3 peak error (%), measured against commanded displacement."""

    delay: float
    rms_error_percent: float
    peak_error_percent: float
    correlation: FloatArray  # at lags 0, 1, ... samples (the J1 search)
    normalised_correlation: FloatArray | None  # with ``normalised``: at the same lags, in [-1, 1]


TRACKING_BLOCK = 1 << 16  # samples per block of the J1 correlation and the J2/J3 sums (bounds the memory)


def tracking_criteria(commanded: npt.ArrayLike, measured: npt.ArrayLike, sample_rate: float,
                      max_lag_s: float | None = None, block: int = TRACKING_BLOCK, normalised: bool = False
                      ) -> Tracking:
    """J1: the lag (>= 0) maximising the cross-correlation of measured with commanded, refined by a parabola
    (sub-sample); J2 = RMS(measured - commanded) / RMS(commanded) x 100; J3 = max|measured - commanded| /
    max|commanded| x 100 (no delay compensation: the error the substructure sees).

    The correlation at lag l is sum_i (m[l + i] - mean m) (c[i] - mean c) w[i]^2, i < n - max_lag (the same
    number of products at every lag: no bias towards small lags), w a symmetric Hann window (no edge
    terms). It is summed over blocks of ``block`` samples, each by FFT, so the working memory is
    O(block + max_lag) whatever the length of the run (the inputs excepted).

    ``normalised`` also gives the weighted correlation coefficient at each lag: sum_i (m[l + i] - mu_l)
    (c[i] - mu_c) w[i]^2 over the square roots of the two weighted energies, mu the w^2-weighted means over
    the samples taken. By Cauchy-Schwarz it is 1 exactly at the delay of a delayed copy, also when the signals
    grow (where the raw correlation, weighted by the later, larger samples, peaks late by about rate /
    omega^2). Two more correlations per block."""
    c = _checked(commanded, "commanded")
    m = _checked(measured, "measured")
    if c.size != m.size:
        raise AnalysisError(f"commanded and measured differ in length ({c.size} vs {m.size})")
    if block < 1:
        raise AnalysisError(f"block must be >= 1 sample, got {block}")
    max_lag = c.size // 4 if max_lag_s is None else min(c.size - 2, max(2, round(max_lag_s * sample_rate)))
    c_mean, m_mean = float(c.mean()), float(m.mean())
    length = c.size - max_lag
    correlation = np.zeros(max_lag + 1)
    # for ``normalised``: sums over i of m'[l + i] w^2 and m'[l + i]^2 w^2 (m' = m - mean m), of c w^2 and w^2
    first, second = np.zeros(max_lag + 1), np.zeros(max_lag + 1)
    weighted_commanded = weight_sum = 0.0
    square_error = square_commanded = 0.0
    peak_error = peak_commanded = 0.0
    for lo in range(0, c.size, block):
        hi = min(lo + block, c.size)
        if lo < length:
            top = min(hi, length)
            hann = 0.5 - 0.5 * np.cos((2.0 * np.pi / (length - 1)) * np.arange(lo, top))
            weighted = (c[lo:top] - c_mean) * hann ** 2
            # correlation[lag] += sum_i (m[lag + i] - mean) weighted[i], i in lo..top-1
            centred = m[lo:top + max_lag] - m_mean
            correlation += sps.correlate(centred, weighted, mode="valid", method="fft")
            if normalised:
                square = hann ** 2
                first += sps.correlate(centred, square, mode="valid", method="fft")
                second += sps.correlate(centred ** 2, square, mode="valid", method="fft")
                weighted_commanded += float(np.dot(c[lo:top], square))
                weight_sum += float(square.sum())
        error = m[lo:hi] - c[lo:hi]
        square_error += float(np.dot(error, error))
        square_commanded += float(np.dot(c[lo:hi], c[lo:hi]))
        peak_error = max(peak_error, float(np.max(np.abs(error))))
        peak_commanded = max(peak_commanded, float(np.max(np.abs(c[lo:hi]))))
    coefficient = None
    if normalised:
        c_weighted_mean = weighted_commanded / weight_sum
        # sum_i m'[l + i] (c[i] - mu_c) w^2: the raw sum with c's weighted mean in place of its mean
        numerator = correlation + (c_mean - c_weighted_mean) * first
        commanded_energy = 0.0
        for lo in range(0, length, block):
            top = min(lo + block, length)
            hann = 0.5 - 0.5 * np.cos((2.0 * np.pi / (length - 1)) * np.arange(lo, top))
            commanded_energy += float(np.dot((c[lo:top] - c_weighted_mean) ** 2, hann ** 2))
        measured_energy = np.maximum(second - first ** 2 / weight_sum, 0.0)
        coefficient = numerator / np.sqrt(np.maximum(measured_energy * commanded_energy, 1e-300))
    return Tracking(delay=_refined_lag(correlation, int(np.argmax(correlation))) / sample_rate,
                    rms_error_percent=float(100.0 * np.sqrt(square_error / square_commanded)),
                    peak_error_percent=float(100.0 * peak_error / peak_commanded), correlation=correlation,
                    normalised_correlation=coefficient)


def _refined_lag(correlation: FloatArray, best: int) -> float:
    """Lag ``best`` (samples) refined by a parabola through its neighbours (not at the ends)."""
    shift = 0.0
    if 0 < best < correlation.size - 1:
        a, b, d = correlation[best - 1:best + 2]
        denominator = a - 2.0 * b + d
        shift = 0.5 * (a - d) / denominator if denominator != 0.0 else 0.0
    return float(best + shift)


#: correlation maxima at least this fraction of the highest one are candidates for the delay
DELAY_AMBIGUITY_RATIO = 0.9


@dataclass(frozen=True)
class DelayEstimate:
    """A delay identified from a J1 correlation (time units), or None with the reason; ``candidates``: the
    lags of the correlation maxima that compete (within DELAY_AMBIGUITY_RATIO of the highest), ``note``: how
    the pick was made when there were several."""

    delay: float | None
    reason: str | None
    candidates: list[float]
    note: str | None


def delay_estimate(tracking: Tracking, sample_rate: float, prior: float | None = None,
                   period: float | None = None) -> DelayEstimate:
    """The delay from ``tracking``'s normalised correlation (``tracking_criteria(..., normalised=True)``: exact
    also when the signals grow): a maximum inside the lags searched (a maximum at an end is not one: the delay
    lies outside, or nothing correlates). Under a forcing of ``period`` (time units) the
    correlation of sinusoids repeats every period, so several maxima can compete: then the one nearest
    ``prior`` (e.g. the injected delay) is taken, or, without a prior, none (None, the reason names them)."""
    if tracking.normalised_correlation is None:
        raise AnalysisError("delay_estimate needs tracking_criteria(..., normalised=True)")
    c = tracking.normalised_correlation
    longest = (c.size - 1) / sample_rate
    inner = np.flatnonzero((c[1:-1] > c[:-2]) & (c[1:-1] >= c[2:]) & (c[1:-1] > 0.0)) + 1
    if inner.size == 0:
        return DelayEstimate(None, f"no correlation maximum inside the lags searched (0 to {longest:.4g}): the "
                             "delay is longer or the signals do not correlate; set delay_estimation.max_lag_s",
                             [], None)
    heights = c[inner]
    competing = inner[heights >= DELAY_AMBIGUITY_RATIO * heights.max()]
    lags = [_refined_lag(c, int(i)) / sample_rate for i in competing]
    if len(lags) == 1:
        return DelayEstimate(lags[0], None, lags, None)
    listed = ", ".join(f"{lag:.4g}" for lag in lags)
    spacing = f" (the forcing period {period:.4g} apart)" if period else ""
    if prior is None:
        return DelayEstimate(None, f"ambiguous: correlation maxima of similar height at lags {listed}{spacing}; "
                             "give the injected delay as a prior", lags, None)
    nearest = min(lags, key=lambda lag: abs(lag - prior))
    return DelayEstimate(nearest, None, lags, f"maxima at lags {listed}{spacing}: the one nearest the injected "
                         f"delay {prior:.4g}")
