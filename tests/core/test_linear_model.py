"""rtds_core.linear_model: an n-DOF numerical substructure is validated where it enters, in one line naming the
parameter, and the MSD is its n = 1 case."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rtds_core.linear_model import (
    DAMPING_KEY,
    INTERFACE_KEY,
    LOAD_KEY,
    MASS_KEY,
    STIFFNESS_KEY,
    LinearModel,
    linear_model_from_mapping,
)
from rtds_core.validation import ParameterError

TWO_DOF: dict[str, Any] = {
    MASS_KEY: [2.0, 0.0, 0.0, 1.0],
    DAMPING_KEY: [0.4, -0.2, -0.2, 0.2],
    STIFFNESS_KEY: [4000.0, -2000.0, -2000.0, 2000.0],
    INTERFACE_KEY: 1,
    LOAD_KEY: [1.0, 1.0],
}


def test_a_valid_model_is_built_from_row_major_values_and_is_read_only() -> None:
    model = linear_model_from_mapping(TWO_DOF)
    assert model is not None and model.size == 2 and model.interface_dof == 1
    np.testing.assert_array_equal(model.stiffness_matrix_n_per_m, [[4000.0, -2000.0], [-2000.0, 2000.0]])
    np.testing.assert_array_equal(model.interface_vector, [0.0, 1.0])
    with pytest.raises(ValueError):
        model.mass_matrix_kg[0, 0] = 1.0
    # undamped natural frequencies against the closed form of the 2-DOF chain
    omega = model.natural_angular_frequencies_rad_per_s()
    expected = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(np.diag([2.0, 1.0]),
                                                                  model.stiffness_matrix_n_per_m)).real))
    np.testing.assert_allclose(omega, expected, rtol=1e-12)


def test_the_mass_spring_damper_is_the_one_dof_case() -> None:
    model = LinearModel.mass_spring_damper(5.0, 1.0, 3500.0)
    assert model.size == 1 and model.interface_dof == 0
    np.testing.assert_array_equal(model.load_vector, [1.0])
    assert model.mass_matrix_kg[0, 0] == 5.0 and model.stiffness_matrix_n_per_m[0, 0] == 3500.0


@pytest.mark.parametrize(("key", "value", "message"), [
    (STIFFNESS_KEY, [1.0, 2.0, 3.0], f"{STIFFNESS_KEY} must hold 2 * 2 = 4 values (row-major), got 3"),
    (MASS_KEY, [1.0, 0.0, 0.0], f"{MASS_KEY} must hold a square number of values (row-major), got 3"),
    (MASS_KEY, [2.0, 0.5, 0.0, 1.0], f"{MASS_KEY} must be symmetric: entry (0, 1) = 0.5 but (1, 0) = 0"),
    (MASS_KEY, [1.0, 0.0, 0.0, -1.0], f"{MASS_KEY} must be positive definite: its smallest eigenvalue is -1"),
    (MASS_KEY, [1.0, 1.0, 1.0, 1.0], f"{MASS_KEY} must be positive definite"),
    (STIFFNESS_KEY, [1.0, 2.0, 2.0, 1.0], f"{STIFFNESS_KEY} must be positive semidefinite: its smallest eigenvalue "
                                          "is -1"),
    (DAMPING_KEY, [-0.1, 0.0, 0.0, 0.0], f"{DAMPING_KEY} must be positive semidefinite"),
    (DAMPING_KEY, [0.1, float("nan"), float("nan"), 0.1], f"{DAMPING_KEY} must hold finite numbers only"),
    (STIFFNESS_KEY, "4000", f"{STIFFNESS_KEY} must be a list of numbers"),
    (STIFFNESS_KEY, [True, False, False, True], f"{STIFFNESS_KEY} must be a list of numbers"),
    (LOAD_KEY, [1.0], f"{LOAD_KEY} must hold n = 2 values, got 1"),
    (LOAD_KEY, [], f"{LOAD_KEY} must not be empty"),
    (INTERFACE_KEY, 2, f"{INTERFACE_KEY} must be in 0 .. 1 (0-based, n = 2), got 2"),
    (INTERFACE_KEY, -1, f"{INTERFACE_KEY} must be in 0 .. 1"),
    (INTERFACE_KEY, 0.5, f"{INTERFACE_KEY} must be an integer, got 0.5"),
    (INTERFACE_KEY, True, f"{INTERFACE_KEY} must be an integer, got True"),
])
def test_bad_input_is_refused_in_one_line_naming_the_parameter(key: str, value: Any, message: str) -> None:
    with pytest.raises(ParameterError) as raised:
        linear_model_from_mapping({**TWO_DOF, key: value}, source="storey.yaml")
    text = str(raised.value)
    assert text.startswith(f"storey.yaml: {message}"), text
    assert "\n" not in text


def test_a_preset_without_numerical_parameters_has_no_linear_model() -> None:
    assert linear_model_from_mapping({"msd.mass_kg": 5.0}) is None


def test_msd_and_numerical_parameters_together_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"^p.yaml: give either msd\.\* or numerical\.\* parameters, not both "
                                             r"\(found msd\.mass_kg and numerical\.mass_matrix_kg\)$"):
        linear_model_from_mapping({**TWO_DOF, "msd.mass_kg": 5.0}, source="p.yaml")


def test_a_missing_numerical_parameter_is_named() -> None:
    partial = {key: value for key, value in TWO_DOF.items() if key != LOAD_KEY}
    with pytest.raises(ParameterError, match=rf"^p.yaml: missing parameter {LOAD_KEY}$"):
        linear_model_from_mapping(partial, source="p.yaml")
