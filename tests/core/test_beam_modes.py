"""Clamped-free beam modes against independent computations (quadrature, the ODE, asymptotics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from rtds_core.beam_modes import clamped_free_eigenvalue, clamped_free_eigenvalues, mode_shape, tip_value


@pytest.mark.parametrize("k", [1, 2, 3, 7, 30, 200])
def test_eigenvalue_solves_frequency_equation(k: int) -> None:
    beta = clamped_free_eigenvalue(k)
    # relative residual of cosh(b) cos(b) + 1 = 0 written as cos(b) + 1/cosh(b)
    assert abs(math.cos(beta) + 1.0 / math.cosh(beta)) < 4e-16 * beta
    assert (k - 1) * math.pi < beta < k * math.pi


def test_first_eigenvalue_and_asymptote() -> None:
    assert clamped_free_eigenvalue(1) == pytest.approx(1.8751040687119611, abs=1e-13)
    betas = clamped_free_eigenvalues(12)
    asymptote = (2 * np.arange(1, 13) - 1) * math.pi / 2
    errors = np.abs(betas - asymptote)
    assert errors[-1] < 1e-8 and np.all(np.diff(errors[1:]) < 0)


@pytest.mark.parametrize("k", [1, 2, 3, 10, 40])
def test_mode_shapes_have_unit_modal_mass_and_are_orthogonal(k: int) -> None:
    norm, _ = quad(lambda x: float(mode_shape(k, x)) ** 2, 0, 1, limit=500)
    assert norm == pytest.approx(1.0, abs=1e-9)
    other = 1 if k != 1 else 2
    cross, _ = quad(lambda x: float(mode_shape(k, x) * mode_shape(other, x)), 0, 1, limit=500)
    assert abs(cross) < 1e-9


@pytest.mark.parametrize("k", [1, 2, 5, 25])
def test_mode_shape_satisfies_beam_ode_and_boundary_conditions(k: int) -> None:
    """u'''' = beta^4 u inside; u(0) = u'(0) = 0; u''(1) = u'''(1) = 0 (finite differences)."""
    beta = clamped_free_eigenvalue(k)
    h = 1e-3 / k
    x = np.linspace(0.2, 0.8, 7)
    fourth = (mode_shape(k, x + 2 * h) - 4 * mode_shape(k, x + h) + 6 * mode_shape(k, x) - 4 * mode_shape(k, x - h)
              + mode_shape(k, x - 2 * h)) / h**4
    np.testing.assert_allclose(fourth, beta**4 * mode_shape(k, x), atol=2e-3 * beta**4)
    assert abs(float(mode_shape(k, 0.0))) < 1e-12
    # u(0) = u'(0) = 0 and u''(0) = 2 beta^2, so u(h) = beta^2 h^2 + O(h^3)
    assert abs(float(mode_shape(k, h)) - beta**2 * h**2) < beta**3 * h**3
    end = np.array([1 - 3 * h, 1 - 2 * h, 1 - h, 1.0])
    values = mode_shape(k, end)
    second = (values[3] - 2 * values[2] + values[1]) / h**2
    assert abs(second) < 1e-2 * beta**2


@pytest.mark.parametrize("k", [1, 2, 3, 50, 300])
def test_tip_value_is_two_with_alternating_sign(k: int) -> None:
    assert tip_value(k) == pytest.approx(2.0 * (-1) ** (k + 1), abs=1e-9)


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="mode_number"):
        clamped_free_eigenvalue(0)
    with pytest.raises(ValueError, match="x must lie"):
        mode_shape(1, 1.5)
