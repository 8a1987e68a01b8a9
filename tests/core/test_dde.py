"""Independent checks of the method-of-steps integrator of eq. (2.6) (rtds_core.dde).

The references are exact solutions built here from the characteristic function h(s) only:

* forced steady state q_p(t) = Im(alpha* exp(i omega t) / h(i omega));
* free solutions Re(exp(lambda t)) with h(lambda) = 0 (lambda found here by Newton's method);
* the jump rule of a neutral equation: a jump J of q'' at t = 0 reappears as (-mu*)^k J at t = k tau.

Where the loop is unstable (rightmost root sigma > 0), every perturbation, rounding included, grows like
exp(sigma t); no float64 integrator can stay within 1e-9 of the (unstable) periodic orbit for t up to 100
(exp(0.52 * 100) ~ 1e22 at tau = 0.9). There the periodic check runs over [0, min(100, 8 / sigma)], i.e. with
an amplification of at most exp(8) ~ 3e3.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import pytest

from rtds_core import dde
from rtds_core.characteristic import SingleModeLoop
from rtds_core.dde import DdeSolution, simulate_neutral_dde

FloatArray = npt.NDArray[np.float64]
History = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]

# Section 5 of the paper: zeta = 0.003, kappa = 5.4, mu* = 0.6, v = mu* beta_1^4 (default), alpha* = 1, omega = 5.
LOOP = SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=0.6)
ALPHA = 1.0
OMEGA = 5.0


def newton_root(loop: SingleModeLoop, delay: float, start: complex, iterations: int = 60) -> complex:
    """A root of h(s) = 0 by Newton's method from ``start``, checked to be a root."""
    s = complex(start)
    for _ in range(iterations):
        s -= complex(loop.characteristic(s, delay)) / complex(loop.characteristic_derivative(s, delay))
    assert abs(complex(loop.characteristic(s, delay))) < 1e-10 * (1.0 + abs(s) ** 2)
    return s


def rightmost_real_part(loop: SingleModeLoop, delay: float) -> float:
    """Largest Re(lambda) among roots reached by Newton from a grid of starts in [-4, 2] x [0, 60] i."""
    x, y = np.meshgrid(np.linspace(-4.0, 2.0, 13), np.linspace(0.05, 60.0, 120))
    s = (x + 1j * y).ravel()
    with np.errstate(all="ignore"):
        for _ in range(60):
            s = s - loop.characteristic(s, delay) / loop.characteristic_derivative(s, delay)
        residual = np.abs(loop.characteristic(s, delay))
    converged = np.isfinite(s) & (residual < 1e-9 * (1.0 + np.abs(s) ** 2))
    assert np.count_nonzero(converged) > 10
    return float(np.max(s[converged].real))


def periodic_history(delay: float) -> tuple[complex, History]:
    """Complex amplitude c = alpha*/h(i omega) and the history (q_p, q_p', q_p'') on [-tau, 0]."""
    amplitude = ALPHA / complex(LOOP.characteristic(1j * OMEGA, delay))

    def history(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        z = amplitude * np.exp(1j * OMEGA * t)
        return z.imag, (1j * OMEGA * z).imag, (-(OMEGA**2) * z).imag

    return amplitude, history


def exponential_history(root: complex) -> History:
    def history(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        z = np.exp(root * t)
        return z.real, (root * z).real, (root * root * z).real

    return history


def constant_history(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """q = 1, q' = q'' = 0 for t <= 0: q'' jumps at t = 0 by -(kappa^2 + v)."""
    return np.ones_like(t), np.zeros_like(t), np.zeros_like(t)


@pytest.mark.parametrize(
    ("delay", "max_step", "order"),
    [(0.2, 0.01, 5), (0.9, 0.0025, 5), (1.2, 0.0025, 5), (0.9, 0.005, 7), (1.2, 0.01, 7)],
)
def test_periodic_steady_state_is_reproduced(delay: float, max_step: float, order: int) -> None:
    amplitude, history = periodic_history(delay)
    sigma = rightmost_real_part(LOOP, delay)
    duration = 100.0 if sigma <= 0.0 else min(100.0, 8.0 / sigma)
    solution = simulate_neutral_dde(
        LOOP, delay, ALPHA, OMEGA, duration, max_step=max_step, history=history, order=order
    )
    exact = amplitude * np.exp(1j * OMEGA * solution.time)
    scale = abs(amplitude)
    assert solution.time[-1] >= duration - 1e-12
    assert np.max(np.abs(solution.displacement - exact.imag)) <= 1e-9 * scale
    assert np.max(np.abs(solution.velocity - (1j * OMEGA * exact).imag)) <= 1e-9 * scale * OMEGA
    assert np.max(np.abs(solution.acceleration + OMEGA**2 * exact.imag)) <= 1e-9 * scale * OMEGA**2


def test_stable_delay_is_checked_over_full_window() -> None:
    """tau = 0.2 is asymptotically stable, so its periodic check above covers the whole of [0, 100]."""
    assert rightmost_real_part(LOOP, 0.2) < 0.0
    assert rightmost_real_part(LOOP, 0.9) > 0.0
    assert rightmost_real_part(LOOP, 1.2) > 0.0


@pytest.mark.parametrize("delay", [0.2, 0.9, 1.2])
def test_free_solution_is_characteristic_exponential(delay: float) -> None:
    root = newton_root(LOOP, delay, 5.4j)
    # The root must dominate, or rounding would excite a faster-growing mode and the check would be moot.
    assert root.real >= rightmost_real_part(LOOP, delay) - 1e-9
    solution = simulate_neutral_dde(LOOP, delay, 0.0, OMEGA, 100.0, max_step=0.005, history=exponential_history(root))
    z = np.exp(root * solution.time)
    envelope = np.exp(root.real * solution.time)
    assert np.max(np.abs(solution.displacement - z.real) / envelope) <= 1e-9
    assert np.max(np.abs(solution.velocity - (root * z).real) / envelope) <= 1e-9 * abs(root)
    assert np.max(np.abs(solution.acceleration - (root * root * z).real) / envelope) <= 1e-9 * abs(root) ** 2


def test_growing_and_decaying_cases_are_covered() -> None:
    assert newton_root(LOOP, 0.2, 5.4j).real < 0.0
    assert newton_root(LOOP, 1.2, 5.4j).real > 0.0


def _errors_against_fine_run(
    delay: float, steps_per_delay: list[int], fine: int, order: int, history: History | None
) -> list[float]:
    """Max |q - q_fine| on the coarse grid, with h = delay / m for each m (fine a multiple of each m)."""
    duration = 20.0

    def run(m: int) -> DdeSolution:
        solution = simulate_neutral_dde(
            LOOP, delay, ALPHA, OMEGA, duration, max_step=delay / m, history=history, order=order
        )
        assert solution.step == pytest.approx(delay / m, rel=1e-14)
        return solution

    reference = run(fine)
    errors = []
    for m in steps_per_delay:
        coarse = run(m)
        on_coarse_grid = reference.displacement[:: fine // m][: coarse.time.size]
        assert coarse.time.size == on_coarse_grid.size
        errors.append(float(np.max(np.abs(coarse.displacement - on_coarse_grid))))
    return errors


@pytest.mark.parametrize(
    ("order", "history", "steps_per_delay", "fine"),
    [(5, None, [8, 16, 32], 512), (5, constant_history, [8, 16, 32], 512), (3, None, [16, 32, 64], 1024)],
)
def test_convergence_order_with_breakpoints(
    order: int, history: History | None, steps_per_delay: list[int], fine: int
) -> None:
    """From rest (q''' jumps at k tau) or a q''-jumping history, the error falls like h^(order + 1)."""
    errors = _errors_against_fine_run(0.2, steps_per_delay, fine=fine, order=order, history=history)
    observed = [math.log2(coarse / finer) for coarse, finer in itertools.pairwise(errors)]
    # Observed: order 5, h = 0.025 -> 0.0125 -> 0.00625: 6.1, 6.0 (from rest), 6.1, 6.05 (q'' jump);
    # order 3, h = 0.0125 -> 0.00625 -> 0.003125: 3.7, 3.9 (pre-asymptotic, tending to 4).
    assert min(observed) >= order + 1 - 0.5, (errors, observed)


def test_jump_of_acceleration_propagates_without_smoothing() -> None:
    """Neutral jump rule: q''(k tau+) - q''(k tau-) = (-mu*)^k (q''(0+) - q''(0-)); q and q' are continuous."""
    delay = 0.2
    m = 200
    solution = simulate_neutral_dde(
        LOOP, delay, ALPHA, OMEGA, 3.5 * delay, max_step=delay / m, history=constant_history
    )
    jump_at_zero = solution.acceleration[0] - 0.0
    assert jump_at_zero == pytest.approx(-(LOOP.kappa**2) - LOOP.v, rel=1e-14)
    for k in (1, 2, 3):
        breakpoint_index = k * m
        left = solution.acceleration[breakpoint_index - 5 : breakpoint_index]
        # Quartic extrapolation of the left samples to the breakpoint: left limit to O(h^5).
        left_limit = float(np.polyval(np.polyfit(np.arange(-5.0, 0.0), left, 4), 0.0))
        jump = solution.acceleration[breakpoint_index] - left_limit
        assert jump == pytest.approx((-LOOP.mu_star) ** k * jump_at_zero, rel=1e-7)


def test_compiled_and_plain_python_agree() -> None:
    assert dde._march_steps_compiled.py_func is dde._march_steps
    _, history = periodic_history(0.3)
    arguments = (LOOP, 0.3, ALPHA, OMEGA, 2.0)
    for hist in (None, history):
        compiled = simulate_neutral_dde(*arguments, max_step=0.01, history=hist, compiled=True)
        plain = simulate_neutral_dde(*arguments, max_step=0.01, history=hist, compiled=False)
        np.testing.assert_array_equal(compiled.time, plain.time)
        for a, b in (
            (compiled.displacement, plain.displacement),
            (compiled.velocity, plain.velocity),
            (compiled.acceleration, plain.acceleration),
        ):
            assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(b))


def test_grid_and_shapes() -> None:
    delay, duration, max_step = 0.9, 3.0, 0.07
    solution = simulate_neutral_dde(LOOP, delay, ALPHA, OMEGA, duration, max_step=max_step)
    m = round(delay / solution.step)
    assert m == math.ceil(delay / max_step)
    assert solution.step <= max_step
    assert solution.step * m == pytest.approx(delay, rel=1e-15)
    n = solution.time.size
    for array in (solution.displacement, solution.velocity, solution.acceleration):
        assert array.shape == (n,)
    np.testing.assert_allclose(solution.time, np.arange(n) * solution.step, rtol=0, atol=1e-12)
    assert solution.time[-1] >= duration - 1e-12 > solution.time[-2]
    # At rest with alpha* sin(0) = 0 the motion starts from zero.
    assert solution.displacement[0] == solution.velocity[0] == solution.acceleration[0] == 0.0


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"delay": 0.0}, "delay"),
        ({"delay": -1.0}, "delay"),
        ({"delay": float("nan")}, "delay"),
        ({"duration": 0.0}, "duration"),
        ({"duration": float("inf")}, "duration"),
        ({"forcing_amplitude": float("nan")}, "forcing_amplitude"),
        ({"forcing_angular_frequency": float("inf")}, "forcing_angular_frequency"),
        ({"max_step": 0.0}, "max_step"),
        ({"max_step": "0.1"}, "max_step"),
        ({"order": 0}, "order"),
        ({"order": 2.5}, "order"),
        ({"loop": SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=1.0)}, "mu_star"),
        ({"loop": SingleModeLoop(zeta=0.003, kappa=5.4, mu_star=-1.2)}, "mu_star"),
        ({"loop": "not a loop"}, "loop"),
        ({"history": 3.0}, "history"),
        ({"history": lambda t: (t, t, t[:-1])}, "history"),
        ({"history": lambda t: (t, t * np.nan, t)}, "history"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_argument(overrides: dict[str, object], name: str) -> None:
    arguments: dict[str, object] = {
        "loop": LOOP,
        "delay": 0.2,
        "forcing_amplitude": ALPHA,
        "forcing_angular_frequency": OMEGA,
        "duration": 1.0,
    }
    arguments.update(overrides)
    with pytest.raises(ValueError, match=name):
        simulate_neutral_dde(**arguments)  # type: ignore[arg-type]
