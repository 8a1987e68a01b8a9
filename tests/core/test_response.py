"""Forced response: exact linear steady state and corrected multiple scales, against direct simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtds_core.characteristic import BETA_1_POW4, SingleModeLoop
from rtds_core.dde import simulate_neutral_dde
from rtds_core.response import (
    exact_steady_response,
    multiple_scales_extreme_amplitudes,
    multiple_scales_growth_rate,
    multiple_scales_response,
    multiple_scales_slow_flow,
)
from rtds_core.stability import rightmost_roots

KAPPA = 5.4


def _scaled_loop(epsilon: float) -> SingleModeLoop:
    """Small damping, weak feedback: zeta, mu*, v = O(epsilon) (section 3's assumptions)."""
    return SingleModeLoop(zeta=0.5 * epsilon, kappa=KAPPA, mu_star=0.6 * epsilon, v=0.6 * epsilon * BETA_1_POW4)


def _fitted_amplitude_and_lag(time: np.ndarray, q: np.ndarray, omega: float) -> tuple[float, float]:
    """Least-squares fit q = a sin(omega t - theta) over the given samples."""
    basis = np.column_stack([np.sin(omega * time), np.cos(omega * time)])
    (c_sin, c_cos), *_ = np.linalg.lstsq(basis, q, rcond=None)
    # a sin(wt - th) = a cos(th) sin(wt) - a sin(th) cos(wt)
    return float(math.hypot(c_sin, c_cos)), float(math.atan2(-c_cos, c_sin))


@pytest.mark.parametrize("delay", [0.2, 0.35])
def test_simulated_steady_amplitude_equals_exact_linear_response(delay: float) -> None:
    """Section 5 (zeta=0.003, kappa=5.4, mu*=0.6, alpha*=1, omega=5): from rest, the simulated
    steady state has the exact amplitude alpha*/|h(i omega)| and phase arg h(i omega)."""
    loop = SingleModeLoop(0.003, KAPPA, 0.6)
    decay = -rightmost_roots(loop, delay, 1).roots[0].real
    assert decay > 0.1
    duration = 40.0 / decay
    solution = simulate_neutral_dde(loop, delay, 1.0, 5.0, duration, max_step=0.005)
    tail = solution.time > duration - 20.0
    amplitude, lag = _fitted_amplitude_and_lag(solution.time[tail], solution.displacement[tail], 5.0)
    exact = exact_steady_response(loop, 1.0, 5.0, delay)
    assert amplitude == pytest.approx(float(exact.amplitude), rel=1e-7)
    assert np.angle(np.exp(1j * (lag - float(exact.phase_lag_rad)))) == pytest.approx(0.0, abs=1e-7)


def test_multiple_scales_error_shrinks_with_epsilon_against_simulation() -> None:
    """Simulated amplitudes of the epsilon-scaled problem approach the corrected (3.9) as epsilon -> 0,
    at first order; the exact formula matches the simulation at every epsilon."""
    delay, detuning = 0.2, 0.4
    errors_ms = []
    for epsilon in (0.2, 0.1, 0.05):
        loop = _scaled_loop(epsilon)
        omega = KAPPA + epsilon * detuning
        alpha = epsilon
        decay = -rightmost_roots(loop, delay, 1).roots[0].real
        duration = 30.0 / decay
        solution = simulate_neutral_dde(loop, delay, alpha, omega, duration, max_step=0.01)
        tail = solution.time > duration - 40.0
        simulated, lag = _fitted_amplitude_and_lag(solution.time[tail], solution.displacement[tail], omega)
        exact = float(exact_steady_response(loop, alpha, omega, delay).amplitude)
        ms = multiple_scales_response(loop, alpha, omega, delay)
        assert simulated == pytest.approx(exact, rel=1e-6)
        errors_ms.append(abs(float(ms.amplitude) - simulated) / simulated)
        assert np.angle(np.exp(1j * (lag - float(ms.phase_lag_rad)))) == pytest.approx(0.0, abs=4 * epsilon)
    assert errors_ms[0] > errors_ms[1] > errors_ms[2]
    orders = np.log2(np.array(errors_ms[:-1]) / np.array(errors_ms[1:]))
    assert np.all(orders > 0.7), orders


def test_paper_printed_3_9_phase_term_disagrees_with_exact_response() -> None:
    """The printed (3.9) denominator (sigma kappa^2 + c cos) misses the exact amplitude where ours matches."""
    epsilon, delay, detuning = 0.02, 0.6, 0.4  # kappa tau near pi: the quadrature term dominates
    loop = _scaled_loop(epsilon)
    omega, alpha = KAPPA + epsilon * detuning, epsilon
    assert rightmost_roots(loop, delay, 1).unstable_count == 0
    c = loop.v - loop.mu_star * KAPPA**2
    sigma = omega - KAPPA
    printed = alpha / math.hypot(c * math.sin(KAPPA * delay) - 2 * KAPPA * loop.zeta,
                                 sigma * KAPPA**2 + c * math.cos(KAPPA * delay))
    exact = float(exact_steady_response(loop, alpha, omega, delay).amplitude)
    corrected = float(multiple_scales_response(loop, alpha, omega, delay).amplitude)
    assert abs(corrected - exact) / exact < 0.05
    assert abs(printed - exact) / exact > 0.3


def test_slow_flow_fixed_point_is_the_steady_response() -> None:
    loop = _scaled_loop(0.05)
    omega, alpha, delay = KAPPA + 0.02, 0.05, 0.3
    steady = multiple_scales_response(loop, alpha, omega, delay)
    # q ~ a cos(omega t - phi) = a sin(omega t - theta) with theta = phi - pi/2
    phi = float(steady.phase_lag_rad) + math.pi / 2
    da, dphi = multiple_scales_slow_flow(loop, alpha, omega, delay, float(steady.amplitude), phi)
    assert abs(da) < 1e-12 and abs(dphi) < 1e-12


def test_multiple_scales_growth_rate_approximates_the_rightmost_root() -> None:
    for epsilon in (0.05, 0.01):
        loop = _scaled_loop(epsilon)
        for delay in (0.2, 0.9):
            root = rightmost_roots(loop, delay, 1).roots[0]
            rate = float(multiple_scales_growth_rate(loop, delay))
            assert abs(rate - root.real) < 2.0 * epsilon**2 * 10


def test_extreme_amplitudes_are_the_extremes_over_delay() -> None:
    loop = _scaled_loop(0.05)
    omega, alpha = KAPPA + 0.05 * 0.4, 0.05
    largest, smallest, taus = multiple_scales_extreme_amplitudes(loop, alpha, omega)
    delays = np.linspace(0.0, 2 * 2 * math.pi / KAPPA, 200001)
    amplitude = multiple_scales_response(loop, alpha, omega, delays).amplitude
    assert amplitude.max() == pytest.approx(largest, rel=1e-8)
    assert amplitude.min() == pytest.approx(smallest, rel=1e-8)
    at = multiple_scales_response(loop, alpha, omega, taus[:2]).amplitude
    np.testing.assert_allclose(at, largest, rtol=1e-10)


def test_exact_response_broadcasts_over_frequency_and_delay() -> None:
    loop = SingleModeLoop(0.003, KAPPA, 0.6)
    omega = np.linspace(3, 8, 7)[:, None]
    delay = np.array([0.1, 0.2, 0.3])[None, :]
    response = exact_steady_response(loop, 1.0, omega, delay)
    assert response.amplitude.shape == (7, 3)
    direct = 1.0 / abs(complex(loop.characteristic(1j * float(omega[2, 0]), 0.3)))
    assert response.amplitude[2, 2] == pytest.approx(direct, rel=1e-14)
