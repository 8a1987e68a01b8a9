"""Signal analysis of a run (no ROS): spectrum and peaks, Hopf frequency, envelope growth, regime, the
identified dominant root (matrix pencil) and the RTHS-benchmark tracking criteria J1-J3.

Conventions: signals are 1-D float arrays sampled uniformly at ``sample_rate`` (samples per time unit: Hz
for dimensional runs); frequencies are in cycles per time unit, growth rates and root real parts in 1/time
unit, root imaginary parts in rad/time unit.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def classify_regime(growth_rate: float, duration: float, hopf: Peak | None,
                    free_growth_rate: float | None = None) -> str:
    """'growing' when the envelope grows by more than 20 % over the window; else 'quasi-periodic' when a
    Hopf peak is present and the free (non-forced) part of the response is sustained, i.e. does not decay
    to less than half over the window (``free_growth_rate``: envelope growth of the response minus its
    forced sinusoid; None = not known, taken as sustained); else 'periodic' (also when the only
    non-harmonic content is a transient still dying out)."""
    if growth_rate * duration > np.log(1.2):
        return "growing"
    if hopf is None:
        return "periodic"
    decaying = free_growth_rate is not None and free_growth_rate * duration < -np.log(2.0)
    return "periodic" if decaying else "quasi-periodic"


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


def matrix_pencil_poles(x: npt.ArrayLike, sample_period: float, order: int) -> tuple[npt.NDArray[np.complex128],
                                                                                   npt.NDArray[np.complex128]]:
    """Matrix pencil (Hua & Sarkar 1990): poles s_i (1/time unit, complex) and complex amplitudes of the
    model x_k = sum_i r_i exp(s_i k dt), ``order`` poles, from uniformly sampled data (n >= 3 order)."""
    data = _checked(x, "signal", minimum=3 * order)
    n = data.size
    pencil = n // 3
    hankel = np.lib.stride_tricks.sliding_window_view(data, pencil + 1)  # (n - pencil, pencil + 1)
    _, _, vh = np.linalg.svd(hankel, full_matrices=False)
    v = vh[:order].conj().T  # (pencil + 1, order): the signal subspace
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:])
    vandermonde = z[np.newaxis, :] ** np.arange(n)[:, np.newaxis]
    residues, *_ = np.linalg.lstsq(vandermonde, data.astype(np.complex128), rcond=None)
    return (np.asarray(np.log(z.astype(np.complex128)) / sample_period, dtype=np.complex128),
            np.asarray(residues, dtype=np.complex128))


def dominant_root(t: FloatArray, x: FloatArray, forcing_frequency: float, sample_rate: float,
                  order: int = 6, max_samples: int = 1500, max_frequency: float | None = None) -> complex | None:
    """The identified dominant free root (real part 1/time unit, imaginary part rad/time unit, >= 0): the
    forced sinusoid is fitted and removed; the remainder is decimated by a step that keeps 4 samples per
    period of ``max_frequency`` (cycles per time unit; default: no decimation limit) and cut to
    ``max_samples`` after decimation: its first part when the remainder decays, its last when it grows
    (where the free motion is largest); that is fitted by a matrix pencil of ``order`` poles, and the pole
    with the largest contribution (|residue| x the RMS of exp(s t) over the fit) is returned. None when
    nothing is left above the noise."""
    _, remainder = forced_component(t, x, forcing_frequency)
    np.subtract(x, remainder, out=remainder)  # x - fit, in the fit's memory (long runs)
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
    poles, residues = matrix_pencil_poles(decimated, step / sample_rate, order)
    span = decimated.size * step / sample_rate
    weights = []
    for s, r in zip(poles, residues, strict=True):
        growth = 2.0 * s.real * span
        mean_square = (np.expm1(growth) / growth) if abs(growth) > 1e-12 else 1.0
        weights.append(abs(r) * np.sqrt(max(mean_square, 0.0)))
    best = int(np.argmax(weights))
    root = complex(poles[best])
    return complex(root.real, abs(root.imag))


@dataclass(frozen=True)
class Tracking:
    """RTHS benchmark tracking criteria (Silva et al. 2020): J1 delay (time units; ms for SI runs in the
    report), J2 normalised RMS error (%), J3 peak error (%), measured against commanded displacement."""

    delay: float
    rms_error_percent: float
    peak_error_percent: float


TRACKING_BLOCK = 1 << 16  # samples per block of the J1 correlation and the J2/J3 sums (bounds the memory)


def tracking_criteria(commanded: npt.ArrayLike, measured: npt.ArrayLike, sample_rate: float,
                      max_lag_s: float | None = None, block: int = TRACKING_BLOCK) -> Tracking:
    """J1: the lag (>= 0) maximising the cross-correlation of measured with commanded, refined by a parabola
    (sub-sample); J2 = RMS(measured - commanded) / RMS(commanded) x 100; J3 = max|measured - commanded| /
    max|commanded| x 100 (no delay compensation: the error the substructure sees).

    The correlation at lag l is sum_i (m[l + i] - mean m) (c[i] - mean c) w[i]^2, i < n - max_lag (the same
    number of products at every lag: no bias towards small lags), w a symmetric Hann window (no edge
    terms). It is summed over blocks of ``block`` samples, each by FFT, so the working memory is
    O(block + max_lag) whatever the length of the run (the inputs excepted)."""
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
    square_error = square_commanded = 0.0
    peak_error = peak_commanded = 0.0
    for lo in range(0, c.size, block):
        hi = min(lo + block, c.size)
        if lo < length:
            top = min(hi, length)
            hann = 0.5 - 0.5 * np.cos((2.0 * np.pi / (length - 1)) * np.arange(lo, top))
            weighted = (c[lo:top] - c_mean) * hann ** 2
            # correlation[lag] += sum_i (m[lag + i] - mean) weighted[i], i in lo..top-1
            correlation += sps.correlate(m[lo:top + max_lag] - m_mean, weighted, mode="valid", method="fft")
        error = m[lo:hi] - c[lo:hi]
        square_error += float(np.dot(error, error))
        square_commanded += float(np.dot(c[lo:hi], c[lo:hi]))
        peak_error = max(peak_error, float(np.max(np.abs(error))))
        peak_commanded = max(peak_commanded, float(np.max(np.abs(c[lo:hi]))))
    best = int(np.argmax(correlation))
    shift = 0.0
    if 0 < best < correlation.size - 1:
        a, b, d = correlation[best - 1:best + 2]
        denominator = a - 2.0 * b + d
        shift = 0.5 * (a - d) / denominator if denominator != 0.0 else 0.0
    return Tracking(delay=float((best + shift) / sample_rate),
                    rms_error_percent=float(100.0 * np.sqrt(square_error / square_commanded)),
                    peak_error_percent=float(100.0 * peak_error / peak_commanded))
