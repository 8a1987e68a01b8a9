"""rtds_analysis.signals against signals whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from rtds_analysis.signals import (
    AnalysisError,
    amplitude_spectrum,
    classify_regime,
    dominant_root,
    envelope_growth_rate,
    forced_component,
    hopf_peak,
    matrix_pencil_poles,
    spectral_peaks,
    tracking_criteria,
)

FS = 1000.0  # samples per second


def test_a_sinusoid_on_a_bin_shows_its_amplitude() -> None:
    t = np.arange(10000) / FS  # 10 s: 0.1 Hz bins, 2 Hz on a bin
    f, a = amplitude_spectrum(1.5 * np.sin(2 * np.pi * 2.0 * t) + 0.3, FS)
    i = int(np.argmax(a))
    assert f[i] == pytest.approx(2.0) and a[i] == pytest.approx(1.5, rel=1e-12)


def test_a_zero_padded_spectrum_is_the_same_spectrum_sampled_more_densely() -> None:
    t = np.arange(3000) / FS  # 3 s: 1/3 Hz bins, 2.5 Hz halfway between two
    x = np.sin(2 * np.pi * 2.5 * t)
    f, a = amplitude_spectrum(x, FS)
    fp, ap = amplitude_spectrum(x, FS, padded_length=8 * x.size)
    assert fp[1] == pytest.approx(f[1] / 8) and fp.size == 4 * x.size + 1
    np.testing.assert_allclose(ap[::8], a, rtol=1e-9, atol=1e-15)  # every 8th padded bin is an original bin
    # between the bins the padded spectrum finds the top of the peak (Hann scalloping loss 15 % on the bins)
    assert ap.max() == pytest.approx(1.0, abs=2e-3) and a.max() < 0.9
    with pytest.raises(ValueError, match="padded_length 10 is shorter than the signal"):
        amplitude_spectrum(x, FS, padded_length=10)


def test_peaks_between_bins_are_refined_and_the_hopf_peak_is_not_a_harmonic() -> None:
    t = np.arange(8000) / FS  # 0.125 Hz bins; 4.59 Hz falls between two
    x = 1.0 * np.sin(2 * np.pi * 2.0 * t) + 0.2 * np.sin(2 * np.pi * 4.0 * t) + 0.4 * np.sin(2 * np.pi * 4.59 * t + 1)
    peaks = spectral_peaks(*amplitude_spectrum(x, FS))
    assert [round(p.frequency, 2) for p in peaks[:3]] == [2.0, 4.59, 4.0]
    assert abs(peaks[1].frequency - 4.59) < 0.01 and peaks[1].amplitude == pytest.approx(0.4, rel=0.03)
    hopf = hopf_peak(peaks, 2.0, tolerance=0.25)
    assert hopf is not None and abs(hopf.frequency - 4.59) < 0.01  # 4.0 Hz is the 2nd harmonic: skipped
    assert hopf_peak(spectral_peaks(*amplitude_spectrum(np.sin(2 * np.pi * 2.0 * t), FS)), 2.0, 0.25) is None


@pytest.mark.parametrize("rate", [-0.8, 0.0, 0.35])
def test_envelope_growth_rate_and_regime(rate: float) -> None:
    t = np.arange(20000) / FS
    x = np.exp(rate * t) * np.sin(2 * np.pi * 3.3 * t)
    measured = envelope_growth_rate(x, FS)
    assert measured == pytest.approx(rate, abs=0.005)
    regime = classify_regime(measured, t[-1], None)
    assert regime == ("growing" if rate > 0 else "periodic")


def test_matrix_pencil_finds_the_poles_of_a_sum_of_damped_sinusoids() -> None:
    dt = 0.01
    k = np.arange(600)
    s1, s2 = complex(-0.3, 2 * np.pi * 1.7), complex(0.05, 2 * np.pi * 0.4)
    x = (2.0 * np.exp(s1 * k * dt) + 0.7j * np.exp(s2 * k * dt)).real
    poles, _ = matrix_pencil_poles(x, dt, 4)
    upper = sorted((p for p in poles if p.imag > 0), key=lambda p: p.imag)
    np.testing.assert_allclose(upper, [s2, s1], rtol=1e-8)


def test_dominant_root_of_a_forced_response_with_a_transient() -> None:
    t = np.arange(30000) / FS
    root = complex(-0.12, 2 * np.pi * 4.59)
    x = 1e-3 * np.sin(2 * np.pi * 2.0 * t + 0.4) + 3e-4 * np.exp(root.real * t) * np.cos(root.imag * t + 1.0)
    found = dominant_root(t, x, 2.0, FS)
    assert found is not None
    assert abs(found.real - root.real) < 1e-3 and abs(found.imag - root.imag) < 1e-3


def test_tracking_criteria_of_a_delayed_sinusoid() -> None:
    t = np.arange(20000) / FS
    w, delay = 2 * np.pi * 2.0, 0.0175  # 17.5 samples
    commanded = np.sin(w * t)
    measured = np.sin(w * (t - delay))
    j = tracking_criteria(commanded, measured, FS, max_lag_s=0.1)
    assert j.delay == pytest.approx(delay, abs=2e-5)
    exact = 100.0 * 2.0 * np.sin(w * delay / 2.0)  # |e^{-i w tau} - 1| for a unit sinusoid
    assert j.rms_error_percent == pytest.approx(exact, rel=1e-3)
    assert j.peak_error_percent == pytest.approx(exact, rel=1e-3)


def _tracking_by_definition(commanded: np.ndarray, measured: np.ndarray, max_lag: int) -> tuple[float, float, float]:
    """J1 (samples), J2, J3 straight from their definitions: one dot product per lag, whole arrays."""
    length = commanded.size - max_lag
    weighted = (commanded[:length] - commanded.mean()) * np.hanning(length) ** 2
    centred = measured - measured.mean()
    correlation = np.array([np.dot(centred[lag:lag + length], weighted) for lag in range(max_lag + 1)])
    best = int(np.argmax(correlation))
    a, b, d = correlation[best - 1:best + 2]
    error = measured - commanded
    return (best + 0.5 * (a - d) / (a - 2 * b + d), 100 * np.sqrt(np.mean(error ** 2) / np.mean(commanded ** 2)),
            100 * np.max(np.abs(error)) / np.max(np.abs(commanded)))


@pytest.mark.parametrize("block", [1000, 4096, 7919, 1 << 20])
def test_tracking_criteria_in_blocks_equal_the_definition(block: int) -> None:
    rng = np.random.default_rng(7)
    t = np.arange(30011) / FS
    commanded = np.sin(2 * np.pi * 2.0 * t) + 0.3 * np.sin(2 * np.pi * 4.59 * t) + 0.05 * rng.standard_normal(t.size)
    measured = np.interp(t - 0.0231, t, commanded) + 0.05 * rng.standard_normal(t.size) + 0.01
    j = tracking_criteria(commanded, measured, FS, max_lag_s=0.2, block=block)
    lag, rms, peak = _tracking_by_definition(commanded, measured, 200)
    assert j.delay * FS == pytest.approx(lag, abs=1e-9)
    assert j.rms_error_percent == pytest.approx(rms, rel=1e-12)
    assert j.peak_error_percent == pytest.approx(peak, rel=1e-12)


@pytest.mark.parametrize(("periods", "block"), [(2.0, 997), (2.0, 1 << 20), (37.3, 4096)])
def test_forced_component_in_blocks_equals_least_squares_on_the_whole_basis(periods: float, block: int) -> None:
    rng = np.random.default_rng(3)
    t = np.arange(20003) / FS
    f = periods / t[-1]
    x = 0.7 * np.sin(2 * np.pi * f * t + 0.3) + 0.2 + 0.4 * np.sin(2 * np.pi * 4.59 * t) + rng.standard_normal(t.size)
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    reference, *_ = np.linalg.lstsq(basis, x, rcond=None)
    amplitude, fit = forced_component(t, x, f, block=block)
    assert amplitude == pytest.approx(np.hypot(reference[0], reference[1]), rel=1e-12)
    np.testing.assert_allclose(fit, basis @ reference, rtol=0, atol=1e-12)


def test_bad_signals_are_refused_with_a_reason() -> None:
    with pytest.raises(AnalysisError, match="at least"):
        amplitude_spectrum(np.zeros(3), FS)
    with pytest.raises(AnalysisError, match="not finite"):
        envelope_growth_rate(np.r_[np.zeros(100), np.nan], FS)
    with pytest.raises(AnalysisError, match="differ in length"):
        tracking_criteria(np.zeros(100), np.zeros(99), FS)


def test_regime_sustained_versus_dying_non_harmonic_content() -> None:
    t = np.arange(10000) / FS
    forced = np.sin(2 * np.pi * 2.0 * t)
    for rate, expected in ((0.0, "quasi-periodic"), (-0.15, "periodic")):  # -0.15: down to 22 % in 10 s
        free = 0.3 * np.exp(rate * t) * np.sin(2 * np.pi * 4.59 * t)
        x = forced + free
        hopf = hopf_peak(spectral_peaks(*amplitude_spectrum(x, FS)), 2.0, tolerance=0.1)
        assert hopf is not None and abs(hopf.frequency - 4.59) < 0.02
        free_rate = envelope_growth_rate(free, FS, 1 / 4.59)
        assert free_rate == pytest.approx(rate, abs=0.01)
        assert classify_regime(envelope_growth_rate(x, FS, 0.5), t[-1], hopf, free_rate) == expected


def test_dominant_root_of_a_long_run_is_not_aliased_by_the_decimation() -> None:
    # 360 s at 1 kHz: decimating to 1500 samples would sample every 0.24 s, far below the Nyquist rate of a
    # 26.4 rad/s transient; the decimation keeps 4 samples per period of max_frequency instead
    t = np.arange(360_000) / FS
    x = 2e-3 * np.sin(2 * np.pi * 2.0 * t) + 2e-4 * np.exp(-0.1 * t) * np.sin(26.4 * t)
    found = dominant_root(t, x, 2.0, FS, max_frequency=1.5 * 26.4 / (2 * np.pi))
    assert found is not None
    assert abs(found.real + 0.1) < 1e-6 and abs(found.imag - 26.4) < 1e-6
