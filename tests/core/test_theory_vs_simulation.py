"""Direct integration of eq. (2.6) against the theory: growth rate and frequency of the rightmost root."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import find_peaks

from rtds_core.characteristic import SingleModeLoop
from rtds_core.dde import simulate_neutral_dde
from rtds_core.response import exact_steady_state
from rtds_core.stability import rightmost_roots

SECTION5 = SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=0.6)


def _free_part(delay: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Simulate from rest with the section-5 forcing and remove the exact periodic part."""
    solution = simulate_neutral_dde(SECTION5, delay, 1.0, 5.0, duration, max_step=0.005)
    periodic, _, _ = exact_steady_state(SECTION5, 1.0, 5.0, delay, solution.time)
    return solution.time, solution.displacement - periodic


@pytest.mark.parametrize("delay", [0.9, 1.2])
def test_simulated_growth_rate_and_frequency_equal_rightmost_root(delay: float) -> None:
    """Peaks of the free part grow like exp(Re s t) and are spaced 2 pi / Im s (s: rightmost root)."""
    root = rightmost_roots(SECTION5, delay, 2).roots
    gap = root[0].real - root[1].real
    start = 25.0 / gap  # the second root has decayed by exp(-25) relative to the first
    duration = start + 30.0
    time, free = _free_part(delay, duration)
    late = time > start
    peaks, _ = find_peaks(free[late])
    peak_times, peak_values = time[late][peaks], free[late][peaks]
    slope, _ = np.polyfit(peak_times, np.log(peak_values), 1)
    assert slope == pytest.approx(root[0].real, rel=1e-4)
    period = np.median(np.diff(peak_times))
    assert 2 * math.pi / period == pytest.approx(root[0].imag, rel=1e-3)


def test_stable_delay_free_part_decays_at_the_rightmost_rate() -> None:
    delay = 0.2
    root = rightmost_roots(SECTION5, delay, 2).roots
    time, free = _free_part(delay, 30.0)
    window = (time > 5.0) & (time < 25.0)
    peaks, _ = find_peaks(np.abs(free[window]))
    slope, _ = np.polyfit(time[window][peaks], np.log(np.abs(free[window][peaks])), 1)
    assert slope == pytest.approx(root[0].real, rel=2e-3)
