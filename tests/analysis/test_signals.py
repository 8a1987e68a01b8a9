"""rtds_analysis.signals against signals whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from rtds_analysis.signals import (
    FIT_POLE_SHIFT_MAX,
    FIT_RESIDUAL_MAX,
    AnalysisError,
    amplitude_spectrum,
    classify_regime,
    delay_estimate,
    dominant_root,
    envelope_growth_rate,
    forced_component,
    free_oscillation,
    hopf_peak,
    identify_roots,
    match_roots,
    matrix_pencil_poles,
    spectral_peaks,
    spectral_summary,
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


def _coefficient_by_definition(commanded: np.ndarray, measured: np.ndarray, max_lag: int) -> np.ndarray:
    """The w^2-weighted correlation coefficient of measured[l:l + length] with commanded[:length] per lag."""
    length = commanded.size - max_lag
    weights = np.hanning(length) ** 2
    c = commanded[:length] - np.average(commanded[:length], weights=weights)
    out = []
    for lag in range(max_lag + 1):
        m = measured[lag:lag + length] - np.average(measured[lag:lag + length], weights=weights)
        out.append(np.sum(m * c * weights) / np.sqrt(np.sum(m * m * weights) * np.sum(c * c * weights)))
    return np.array(out)


@pytest.mark.parametrize("block", [1000, 4096, 7919, 1 << 20])
def test_tracking_criteria_in_blocks_equal_the_definition(block: int) -> None:
    rng = np.random.default_rng(7)
    t = np.arange(30011) / FS
    commanded = np.sin(2 * np.pi * 2.0 * t) + 0.3 * np.sin(2 * np.pi * 4.59 * t) + 0.05 * rng.standard_normal(t.size)
    measured = np.interp(t - 0.0231, t, commanded) + 0.05 * rng.standard_normal(t.size) + 0.01
    j = tracking_criteria(commanded, measured, FS, max_lag_s=0.2, block=block, normalised=True)
    lag, rms, peak = _tracking_by_definition(commanded, measured, 200)
    assert j.delay * FS == pytest.approx(lag, abs=1e-9)
    assert j.normalised_correlation is not None
    np.testing.assert_allclose(j.normalised_correlation, _coefficient_by_definition(commanded, measured, 200),
                               rtol=0, atol=1e-10)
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
        x = forced + 0.3 * np.exp(rate * t) * np.sin(2 * np.pi * 4.59 * t)
        summary = spectral_summary(t, x, FS, 2.0)
        assert summary["regime"] == expected
        free = summary["free_oscillation"]
        assert free is not None and free.frequency == pytest.approx(4.59, rel=1e-6)
        assert free.growth_rate == pytest.approx(rate, abs=1e-6)
        if rate == 0.0:  # sustained: the Hopf frequency, from the spectrum, which resolves it
            assert free.state == "sustained" and summary["hopf_source"] == "spectrum"
            assert summary["hopf"].frequency == pytest.approx(4.59, abs=0.02)
        else:  # decaying: reported as such, no Hopf frequency
            assert free.state == "decaying" and summary["hopf"] is None


def test_a_decaying_transient_in_noise_is_not_quasi_periodic() -> None:
    """A real-time run of the stable rig: the start-up transient (4.2 Hz, decaying at 0.3/s) sinks into the
    measurement noise within the window; the envelope of the noise does not decay, the transient does."""
    rng = np.random.default_rng(11)
    t = np.arange(10000) / FS
    x = (2e-3 * np.sin(2 * np.pi * 2.0 * t) + 4e-4 * np.exp(-0.3 * t) * np.sin(2 * np.pi * 4.2 * t)
         + 2e-6 * rng.standard_normal(t.size))
    summary = spectral_summary(t, x, FS, 2.0)
    assert summary["regime"] == "periodic" and summary["hopf"] is None
    free = summary["free_oscillation"]
    assert free is not None and free.state == "decaying"
    assert free.frequency == pytest.approx(4.2, rel=1e-3) and free.growth_rate == pytest.approx(-0.3, rel=0.02)


@pytest.mark.parametrize(("rate", "frequency", "noise", "state"), [(-0.3, 4.2, 0.05, "decaying"),
                                                                   (0.0, 4.59, 0.3, "sustained")])
def test_without_a_trustworthy_fit_the_spectral_peak_decides_narrow_band(rate: float, frequency: float,
                                                                         noise: float, state: str) -> None:
    """Noise too strong for the root fit (or a quasi-periodic orbit with many combination tones): the free
    oscillation at the non-harmonic peak, its rate from its amplitude there in the two halves of the window."""
    rng = np.random.default_rng(11)
    t = np.arange(10000) / FS
    x = (np.sin(2 * np.pi * 2.0 * t) + 0.3 * np.exp(rate * t) * np.sin(2 * np.pi * frequency * t)
         + noise * rng.standard_normal(t.size))
    summary = spectral_summary(t, x, FS, 2.0)
    assert summary["root_fit"] is not None and not summary["root_fit"].trustworthy
    free = summary["free_oscillation"]
    assert free is not None and free.source == "spectrum" and free.state == state
    assert free.frequency == pytest.approx(frequency, abs=0.01) and free.growth_rate == pytest.approx(rate, abs=0.02)
    if state == "decaying":
        assert summary["regime"] == "periodic" and summary["hopf"] is None
    else:
        assert summary["regime"] == "quasi-periodic" and summary["hopf_source"] == "spectrum"
        assert summary["hopf"].frequency == pytest.approx(frequency, abs=0.01)


def test_the_hopf_frequency_next_to_the_forcing_comes_from_the_identified_root() -> None:
    """Section 5 at delay 0.9: the growing Hopf mode 0.5248 + 5.2339i (0.833 cycles/unit) next to the
    forcing 0.796 in a 7.5-unit window (bins of 0.133): one spectral peak; the root fit separates them."""
    rate = 100.0
    t = np.arange(750) / rate
    root = complex(0.5248, 5.2339)
    x = 0.1 * np.sin(5.0 * t + 0.2) + 3.0 * np.exp(root.real * t) * np.cos(root.imag * t + 0.5)
    summary = spectral_summary(t, x, rate, 5.0 / (2 * np.pi))
    assert summary["regime"] == "growing"
    assert summary["hopf_source"] == "identified root"
    assert summary["hopf"].frequency == pytest.approx(root.imag / (2 * np.pi), rel=1e-6)
    assert summary["free_oscillation"].state == "growing"


TWO_MODES = (complex(-0.10, 2 * np.pi * 4.18), complex(-0.12, 2 * np.pi * 4.21))  # 0.03 Hz apart


def two_close_modes(noise: float, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(30000) / FS
    s1, s2 = TWO_MODES
    x = (np.sin(2 * np.pi * 2.0 * t) + 0.4 * np.exp(s1.real * t) * np.cos(s1.imag * t)
         + 0.3 * np.exp(s2.real * t) * np.cos(s2.imag * t + 1.0))
    return t, x + noise * np.random.default_rng(seed).standard_normal(t.size)


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_two_close_modes_of_similar_decay_are_both_identified(noise: float) -> None:
    t, x = two_close_modes(noise)
    fit = identify_roots(t, x, 2.0, FS)
    assert fit is not None and fit.trustworthy and fit.reason is None
    assert fit.residual_ratio <= FIT_RESIDUAL_MAX and fit.pole_shift <= FIT_POLE_SHIFT_MAX
    found = [r.root for r in fit.roots]
    assert len(found) == 2  # nothing else above ROOT_REPORT_FRACTION that stays put when the order grows
    matches = match_roots(found, list(TWO_MODES))
    assert [m for m, _ in matches] == list(TWO_MODES)  # strongest (0.4) first, each to its own mode
    for _, error in matches:
        assert error is not None and error < (1e-9 if noise == 0.0 else 1e-3)
    # each root's real part too, the quantity a single-root fit of two close modes gets wrong
    for s, mode in zip(found, TWO_MODES, strict=True):
        assert s.real == pytest.approx(mode.real, rel=1e-9 if noise == 0.0 else 0.08)
    assert dominant_root(t, x, 2.0, FS) == found[0]


def test_a_fit_drowned_in_noise_is_not_trustworthy() -> None:
    t, x = two_close_modes(0.3)  # noise RMS 0.3 against a free response of RMS ~0.05
    fit = identify_roots(t, x, 2.0, FS)
    assert fit is not None and not fit.trustworthy
    assert fit.residual_ratio > FIT_RESIDUAL_MAX and fit.reason is not None and "unexplained" in fit.reason
    assert dominant_root(t, x, 2.0, FS) is None
    assert free_oscillation(fit, 30.0) is None


def test_match_roots_takes_the_nearest_theory_root() -> None:
    theory = [complex(-0.1, 26.4), complex(-136.5, 184.8)]
    matches = match_roots([complex(-0.11, 26.5), complex(-130.0, 180.0)], theory)
    assert matches[0] == (theory[0], pytest.approx(abs(complex(-0.01, 0.1)) / abs(theory[0])))
    assert matches[1][0] == theory[1]
    assert match_roots([complex(1.0, 1.0)], []) == [(None, None)]


def test_dominant_root_of_a_long_run_is_not_aliased_by_the_decimation() -> None:
    # 360 s at 1 kHz: decimating to 1500 samples would sample every 0.24 s, far below the Nyquist rate of a
    # 26.4 rad/s transient; the decimation keeps 4 samples per period of max_frequency instead
    t = np.arange(360_000) / FS
    x = 2e-3 * np.sin(2 * np.pi * 2.0 * t) + 2e-4 * np.exp(-0.1 * t) * np.sin(26.4 * t)
    found = dominant_root(t, x, 2.0, FS, max_frequency=1.5 * 26.4 / (2 * np.pi))
    assert found is not None
    assert abs(found.real + 0.1) < 1e-6 and abs(found.imag - 26.4) < 1e-6


def _delayed(x: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(commanded, measured) with measured_k = commanded_{k - samples}."""
    return x[samples:], x[:-samples]


def test_delay_estimate_of_a_growing_response_is_unbiased() -> None:
    """Section 5 at delay 0.9 (1000 samples per unit): the raw J1 correlation of a signal growing at 0.52 per
    unit peaks about rate / omega^2 = 0.019 late; the normalised one at the delay."""
    rate, delay_samples = 1000.0, 900
    t = np.arange(10000 + delay_samples) / rate
    x = 0.1 * np.sin(5.0 * t) + 3.0 * np.exp(0.5248 * t) * np.cos(5.2339 * t + 0.5)
    commanded, measured = _delayed(x, delay_samples)
    period = 2 * np.pi / 5.0
    tracking = tracking_criteria(commanded, measured, rate, max_lag_s=0.9 + 0.5 * period, normalised=True)
    estimate = delay_estimate(tracking, rate, prior=0.9, period=period)
    assert estimate.delay == pytest.approx(0.9, abs=0.1 / rate) and estimate.reason is None
    assert tracking.delay > 0.9 + 10 / rate  # the raw correlation's bias this removes


def test_delay_estimate_states_the_period_ambiguity_and_uses_the_prior() -> None:
    t = np.arange(20000 + 30) / FS
    commanded, measured = _delayed(np.sin(2 * np.pi * 2.0 * t), 30)  # 30 ms; the period is 500 ms
    # maxima at 0.03, 0.53 and 1.03 s
    tracking = tracking_criteria(commanded, measured, FS, max_lag_s=1.2, normalised=True)
    alone = delay_estimate(tracking, FS, prior=None, period=0.5)
    assert alone.delay is None and alone.reason is not None and "ambiguous" in alone.reason
    assert alone.candidates == pytest.approx([0.03, 0.53, 1.03], abs=2e-3)
    with_prior = delay_estimate(tracking, FS, prior=0.5, period=0.5)
    assert with_prior.delay == pytest.approx(0.53, abs=1e-4) and with_prior.note is not None


def test_a_delay_beyond_the_search_is_none_with_the_reason() -> None:
    t = np.arange(10000 + 900) / FS
    x = np.sin(2 * np.pi * 0.8 * t) + 0.5 * np.sin(2 * np.pi * 0.83 * t)
    commanded, measured = _delayed(x, 900)  # 0.9 s, the search stops at 0.565 s
    tracking = tracking_criteria(commanded, measured, FS, max_lag_s=0.565, normalised=True)
    estimate = delay_estimate(tracking, FS, prior=None, period=1.25)
    assert estimate.delay is None and estimate.reason is not None and "no correlation maximum inside" in estimate.reason
