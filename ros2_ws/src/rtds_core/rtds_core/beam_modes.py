"""Analytic modes of the clamped-free Euler-Bernoulli beam.

Nondimensional coordinate ``x = X / L`` in [0, 1]. The eigenvalues ``beta_k`` solve

    cosh(beta) cos(beta) + 1 = 0,

and the mode shapes

    u_k(x) = cosh(beta_k x) - cos(beta_k x) - gamma_k (sinh(beta_k x) - sin(beta_k x)),
    gamma_k = (cosh beta_k + cos beta_k) / (sinh beta_k + sin beta_k),

are normalised so that ``integral_0^1 u_k(x)^2 dx = 1`` (unit modal mass when the beam's total mass
is the mass unit). With this normalisation ``|u_k(1)| = 2`` for every k, with sign ``(-1)^(k+1)``.
The dimensional natural angular frequencies are ``omega_k = beta_k^2 * omega_0`` with
``omega_0^2 = E I / (m L^4)`` (m: mass per unit length).

All evaluations are written in an overflow-free form so that any k (hundreds) is accurate.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def _frequency_equation_scaled(beta: float) -> float:
    """cos(beta) + 1/cosh(beta): same roots as cosh(beta)cos(beta) + 1, well conditioned for large beta."""
    return math.cos(beta) + 1.0 / math.cosh(beta) if beta < 700.0 else math.cos(beta)


def clamped_free_eigenvalue(mode_number: int) -> float:
    """Root ``beta_k`` (k = mode_number >= 1) of cosh(b) cos(b) + 1 = 0, to machine precision.

    The k-th root lies in ((k - 1) pi, k pi); it tends to (2k - 1) pi / 2 as k grows.
    """
    if mode_number < 1:
        raise ValueError(f"mode_number must be >= 1, got {mode_number}")
    low = 0.5 if mode_number == 1 else (mode_number - 1) * math.pi
    return _bisected_root(low, mode_number * math.pi)


def _bisected_root(low: float, high: float) -> float:
    """The root of the frequency equation in [low, high] (one sign change there), by bisection down to adjacent
    floats: the float of smaller |residual| (about 60 halvings; pure Python, so that the nodes, which all compute
    beta_1 when they start, do not import scipy.optimize for it: 0.4 s of each process's start-up)."""
    f_low = _frequency_equation_scaled(low)
    while True:
        mid = 0.5 * (low + high)
        if not low < mid < high:  # low and high are adjacent floats
            return low if abs(f_low) <= abs(_frequency_equation_scaled(high)) else high
        f_mid = _frequency_equation_scaled(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid > 0.0) == (f_low > 0.0):
            low, f_low = mid, f_mid
        else:
            high = mid


def clamped_free_eigenvalues(mode_count: int) -> FloatArray:
    """The first ``mode_count`` roots beta_1 .. beta_n, shape (mode_count,)."""
    return np.array([clamped_free_eigenvalue(k) for k in range(1, mode_count + 1)])


def mode_shape(mode_number: int, x: npt.ArrayLike) -> FloatArray:
    """Unit-modal-mass mode shape u_k(x) at nondimensional positions x in [0, 1] (any shape)."""
    beta = clamped_free_eigenvalue(mode_number)
    xs = np.asarray(x, dtype=np.float64)
    if np.any((xs < 0.0) | (xs > 1.0)):
        raise ValueError("x must lie in [0, 1] (nondimensional position along the beam)")
    bx = beta * xs
    # cosh(bx) - gamma sinh(bx) = exp(-bx) + (1 - gamma) sinh(bx), and
    # (1 - gamma) sinh(bx) = (sin b - cos b - exp(-b)) * sinh(bx) / (sinh b + sin b), evaluated as
    # exponentials relative to exp(b) so that nothing overflows.
    denominator = 0.5 * (1.0 - math.exp(-2.0 * beta)) + math.sin(beta) * math.exp(-beta)
    sinh_ratio = 0.5 * (np.exp(bx - beta) - np.exp(-bx - beta)) / denominator
    one_minus_gamma = math.sin(beta) - math.cos(beta) - math.exp(-beta)
    gamma = 1.0 - one_minus_gamma * math.exp(-beta) / denominator
    hyperbolic_part = np.exp(-bx) + one_minus_gamma * sinh_ratio
    return np.asarray(hyperbolic_part - np.cos(bx) + gamma * np.sin(bx), dtype=np.float64)


def tip_value(mode_number: int) -> float:
    """u_k(1): the unit-modal-mass mode shape at the free end (magnitude 2)."""
    return float(mode_shape(mode_number, 1.0))


def tip_values(mode_count: int) -> FloatArray:
    """u_1(1) .. u_n(1), shape (mode_count,)."""
    return np.array([tip_value(k) for k in range(1, mode_count + 1)])


def tip_equivalent_mass_kg(beam_mass_kg: float, mode_number: int = 1) -> float:
    """Mass at the tip that has the kinetic energy of mode k at the same tip velocity: m / u_k(1)^2."""
    return beam_mass_kg / tip_value(mode_number) ** 2
