"""Stability theory checked against independent computations (residuals, argument principle, brute force)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rtds_core.characteristic import BETA_1_POW4, MultiModeLoop, SingleModeLoop
from rtds_core.stability import (
    argument_principle_count,
    crossing_frequencies,
    crossings,
    generator_eigenvalues,
    neutral_spectrum_asymptote,
    right_half_plane_root_bound,
    rightmost_roots,
    single_mode_crossing_frequencies,
    stability_chart,
)

SECTION5 = SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=0.6)


def _brute_force_crossing_frequencies(loop: SingleModeLoop) -> list[float]:
    """Roots of |P(i psi)| - |Z(i psi)| by dense sampling and bisection: independent of the closed form."""
    def mismatch(psi: float) -> float:
        p = complex(loop.kappa**2 - psi**2, 2 * loop.zeta * psi)
        return abs(p) - abs(loop.v - loop.mu_star * psi**2)

    grid = np.linspace(1e-6, 60.0, 600001)
    values = np.array([mismatch(p) for p in grid[::100]])
    coarse = grid[::100]
    return [brentq(mismatch, a, b, xtol=1e-14) for a, b, fa, fb in zip(coarse[:-1], coarse[1:], values[:-1], values[1:],
                                                                       strict=True) if fa * fb < 0]


@pytest.mark.parametrize(
    "loop",
    [SECTION5, SingleModeLoop(0.003, 8.0, 0.6), SingleModeLoop(0.153, 5.4, 0.6), SingleModeLoop(0.0134, 3.544, 0.098)],
)
def test_crossing_frequencies_equal_brute_force_modulus_condition(loop: SingleModeLoop) -> None:
    closed_form = single_mode_crossing_frequencies(loop)
    brute = _brute_force_crossing_frequencies(loop)
    assert len(closed_form) == len(brute)
    np.testing.assert_allclose(closed_form, brute, rtol=1e-10)


def test_paper_formula_4_1_is_not_the_crossing_frequency() -> None:
    """The printed (4.1) (psi for psi^2, kappa for kappa^2, flipped sign) gives no root of h on the axis."""
    z, k, m, v = SECTION5.zeta, SECTION5.kappa, SECTION5.mu_star, SECTION5.v
    b = 2 * z**2 - k + m * v
    printed = [(b + sign * math.sqrt(b * b - (k**4 - v**2) * (1 - m * m))) / (1 - m * m) for sign in (1, -1)
               if b * b - (k**4 - v**2) * (1 - m * m) >= 0]
    correct = single_mode_crossing_frequencies(SECTION5)
    for psi in printed:
        if psi > 0:
            assert np.min(np.abs(correct - psi)) > 0.1


@pytest.mark.parametrize("loop", [SECTION5, SingleModeLoop(0.003, 8.0, 0.6), SingleModeLoop(0.153, 5.4, 0.3)])
def test_every_crossing_is_a_root_on_the_imaginary_axis(loop: SingleModeLoop) -> None:
    found = crossings(loop, max_delay=20.0)
    assert found, "section-5-like loops cross the axis below tau = 20"
    for crossing in found:
        residual = abs(complex(loop.characteristic(1j * crossing.angular_frequency, crossing.delay)))
        assert residual <= 1e-11 * (1 + crossing.angular_frequency**2)
    delays = [c.delay for c in found]
    assert delays == sorted(delays)


def test_crossings_include_the_n0_branch_below_the_paper_formula_delays() -> None:
    """The first destabilising delay of section 5 is on the n = 0 branch, which the printed formula omits."""
    first = crossings(SECTION5, max_delay=3.0)[0]
    assert first.branch == 0
    assert first.direction == "destabilising"
    # Independent: the loop is stable just below and unstable just above this delay.
    assert rightmost_roots(SECTION5, first.delay * 0.99).unstable_count == 0
    assert rightmost_roots(SECTION5, first.delay * 1.01).unstable_count == 2


def test_crossing_direction_agrees_with_root_count_change() -> None:
    """Each crossing changes the right-half-plane count by +2 (destabilising) or -2 (stabilising)."""
    for crossing in crossings(SECTION5, max_delay=6.0):
        before = rightmost_roots(SECTION5, crossing.delay - 1e-4).unstable_count
        after = rightmost_roots(SECTION5, crossing.delay + 1e-4).unstable_count
        assert after - before == (2 if crossing.direction == "destabilising" else -2)


@pytest.mark.parametrize("delay", [0.05, 0.2, 0.43, 0.9, 1.2, 1.31, 2.0, 3.7, 6.0])
def test_rightmost_roots_are_roots_and_match_argument_principle(delay: float) -> None:
    report = rightmost_roots(SECTION5, delay, count=6)
    residuals = np.abs(SECTION5.characteristic(report.roots, delay))
    scale = 1 + np.abs(report.roots) ** 2
    assert np.all(residuals <= 1e-11 * scale)
    assert np.all(np.diff(report.roots.real) <= 0)
    assert np.all(report.roots.imag >= 0)
    assert report.unstable_count == argument_principle_count(SECTION5, delay)


def test_rightmost_root_is_really_rightmost_on_a_grid_search() -> None:
    """No zero of h lies right of the reported rightmost root: winding number in the strip to its right."""
    for delay in (0.2, 0.9, 1.2):
        report = rightmost_roots(SECTION5, delay, count=3)
        offset = report.roots[0].real + 1e-6
        assert argument_principle_count(SECTION5, delay, real_offset=offset, radius=60.0) == 0
        # and the two rightmost roots (with conjugates) are found left of that offset
        assert argument_principle_count(SECTION5, delay, real_offset=report.roots[1].real + 1e-6, radius=60.0) == 2


def test_random_parameters_unstable_count_matches_argument_principle() -> None:
    rng = np.random.default_rng(7)
    for _ in range(40):
        loop = SingleModeLoop(zeta=rng.uniform(0, 0.3), kappa=rng.uniform(1, 9), mu_star=rng.uniform(0, 0.95))
        delay = rng.uniform(0.02, 4.0)
        assert rightmost_roots(loop, delay).unstable_count == argument_principle_count(loop, delay, points=40000)


def test_roots_converge_with_collocation_degree() -> None:
    """The collocation eigenvalue nearest the rightmost root converges to it as the degree grows."""
    root = rightmost_roots(SECTION5, 0.9).roots[0]
    errors = [np.min(np.abs(generator_eigenvalues(SECTION5, 0.9, degree=n) - root)) for n in (8, 12, 16, 24)]
    assert errors[-1] < 1e-10
    assert errors[0] > errors[1] > errors[2]


def test_right_half_plane_bound_holds_on_random_roots() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        loop = SingleModeLoop(zeta=rng.uniform(0, 0.3), kappa=rng.uniform(1, 9), mu_star=rng.uniform(0, 0.9))
        delay = rng.uniform(0.1, 3.0)
        report = rightmost_roots(loop, delay, count=20)
        radius = right_half_plane_root_bound(loop)
        assert np.all(np.abs(report.roots[report.roots.real >= 0]) <= radius)


def test_neutral_root_chain_approaches_the_asymptote() -> None:
    """High-frequency roots approach Re s = ln(mu*)/tau near Im s = (2k+1) pi / tau (mu* > 0)."""
    delay = 0.9
    asymptote = neutral_spectrum_asymptote(SECTION5, delay)
    assert asymptote == pytest.approx(math.log(0.6) / delay)
    far = rightmost_roots(SECTION5, delay, count=40, degree=140).roots
    high = far[np.abs(far.imag) > 60]
    assert high.size >= 3
    assert np.all(np.abs(high.real - asymptote) < 0.02)
    phases = np.mod(high.imag * delay, 2 * math.pi)
    np.testing.assert_allclose(phases, math.pi, atol=0.05)


def test_mu_star_at_least_one_is_refused_with_a_named_parameter() -> None:
    with pytest.raises(ValueError, match="mu_star"):
        rightmost_roots(SingleModeLoop(0.003, 5.4, 1.0), 0.5)
    with pytest.raises(ValueError, match="mu_star"):
        crossings(SingleModeLoop(0.003, 5.4, -1.2), 2.0)


def test_stability_chart_matches_root_counts_at_random_grid_points() -> None:
    delays = np.linspace(0.01, 3.0, 120)
    mus = np.linspace(0.0, 0.99, 100)
    chart = stability_chart(0.003, 5.4, delays, mus)
    rng = np.random.default_rng(11)
    for _ in range(150):
        i, j = rng.integers(0, mus.size), rng.integers(0, delays.size)
        loop = SingleModeLoop(0.003, 5.4, float(mus[i]), float(mus[i]) * BETA_1_POW4)
        assert chart.unstable_count[i, j] == rightmost_roots(loop, float(delays[j])).unstable_count


def test_stability_chart_marks_mu_star_beyond_one_unstable() -> None:
    chart = stability_chart(0.003, 5.4, np.array([0.5, 1.0]), np.array([0.5, 1.0, 1.5]))
    assert not chart.stable[1:].any()


def test_stability_chart_section5_column_matches_crossing_list() -> None:
    """Along mu* = 0.6 the chart switches exactly at the listed crossing delays."""
    delays = np.linspace(0.01, 3.0, 3000)
    chart = stability_chart(0.003, 5.4, delays, np.array([0.6]))
    switches = delays[1:][np.diff(chart.unstable_count[0]) != 0]
    expected = [c.delay for c in crossings(SECTION5, 3.0)]
    assert len(switches) == len(expected)
    np.testing.assert_allclose(switches, expected, atol=delays[1] - delays[0])


# --- multi-mode ------------------------------------------------------------------------------


def test_multimode_with_one_mode_is_the_single_mode_equation() -> None:
    one = MultiModeLoop(zeta=0.003, kappa=5.4, mu=0.6 * 4.0, mode_count=1)
    for delay in (0.2, 0.9):
        np.testing.assert_allclose(rightmost_roots(one, delay, 4).roots, rightmost_roots(SECTION5, delay, 4).roots,
                                   rtol=1e-10)
    np.testing.assert_allclose(crossing_frequencies(one), single_mode_crossing_frequencies(SECTION5), rtol=1e-10)


def test_multimode_state_space_determinant_equals_characteristic_zeros() -> None:
    """det(s(I - D e) - A0 - A1 e) vanishes at the roots found from the scalar characteristic function."""
    for modes in (2, 3):
        loop = MultiModeLoop(zeta=0.003, kappa=5.4, mu=2.4, mode_count=modes)
        d, a0, a1 = loop.state_space()
        for root in rightmost_roots(loop, 0.9, 4).roots:
            e = np.exp(-root * 0.9)
            matrix = root * (np.eye(d.shape[0]) - d * e) - a0 - a1 * e
            singular_values = np.linalg.svd(matrix, compute_uv=False)
            assert singular_values[-1] / singular_values[0] < 1e-10


@pytest.mark.parametrize("modes", [2, 3])
def test_multimode_roots_match_argument_principle_and_crossings(modes: int) -> None:
    loop = MultiModeLoop(zeta=0.003, kappa=5.4, mu=2.4, mode_count=modes)
    for delay in (0.2, 0.9, 1.2):
        report = rightmost_roots(loop, delay, 4)
        assert np.all(np.abs(loop.characteristic(report.roots, delay)) < 1e-9 * (1 + np.abs(report.roots) ** 2))
        assert report.unstable_count == argument_principle_count(loop, delay, points=80000)
    for crossing in crossings(loop, max_delay=3.0):
        assert abs(complex(loop.characteristic(1j * crossing.angular_frequency, crossing.delay))) < 1e-9
