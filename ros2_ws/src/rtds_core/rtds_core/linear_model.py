"""A linear numerical substructure with n degrees of freedom: M x'' + C x' + K x = f(t) - b F(t).

``x`` (n,) are the model's displacements (m); ``b`` = e_i selects the interface DOF i, whose displacement the
actuator follows and on which the physical substructure's force F (N) acts; the external force is
``f(t) = A l sin(2 pi f t)`` with the load vector ``l`` (n,) and the forcing amplitude A (N, ``forcing.amplitude_n``).
The mass-spring-damper is the case n = 1 (M = [m], C = [c], K = [k], i = 0, l = [1]).

Preset parameters (ROS 2 parameter names; matrices row-major, n * n values; ``msd.*`` and ``numerical.*``
together are refused)::

    numerical.mass_matrix_kg            M, symmetric positive definite (kg)
    numerical.damping_matrix_n_s_per_m  C, symmetric positive semidefinite (N s/m)
    numerical.stiffness_matrix_n_per_m  K, symmetric positive semidefinite (N/m)
    numerical.interface_dof             i, 0-based
    numerical.load_vector               l, n values (dimensionless: the external force is A l sin(2 pi f t))

Validation happens once, here (``LinearModel``), with a one-line ``ParameterError`` naming the parameter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_core.validation import ParameterError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

MASS_KEY = "numerical.mass_matrix_kg"
DAMPING_KEY = "numerical.damping_matrix_n_s_per_m"
STIFFNESS_KEY = "numerical.stiffness_matrix_n_per_m"
INTERFACE_KEY = "numerical.interface_dof"
LOAD_KEY = "numerical.load_vector"
NUMERICAL_KEYS = (MASS_KEY, DAMPING_KEY, STIFFNESS_KEY, INTERFACE_KEY, LOAD_KEY)
#: relative tolerance of the symmetry check and of the semidefinite checks (times the matrix's largest entry)
SYMMETRY_TOLERANCE = 1e-12


def _finite_vector(name: str, values: object) -> FloatArray:
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ParameterError(f"{name} must be a list of numbers, got {values!r}")
    try:
        array = np.array(values, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a list of numbers, got {values!r}") from None
    if any(isinstance(value, (bool, np.bool_)) for value in np.asarray(values, dtype=object).ravel()):
        raise ParameterError(f"{name} must be a list of numbers, got {values!r}")
    if array.size == 0:
        raise ParameterError(f"{name} must not be empty")
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} must hold finite numbers only")
    return array


def _square_matrix(name: str, values: object, size: int | None) -> FloatArray:
    """A symmetric n x n matrix from n * n row-major values (or an n x n array)."""
    array = _finite_vector(name, values)
    n = size if size is not None else round(float(np.sqrt(array.size)))
    if n * n != array.size:
        expected = f"{n} * {n} = {n * n}" if size is not None else "a square number of"
        raise ParameterError(f"{name} must hold {expected} values (row-major), got {array.size}")
    matrix = array.reshape(n, n)
    scale = float(np.max(np.abs(matrix))) or 1.0
    if not np.allclose(matrix, matrix.T, rtol=0.0, atol=SYMMETRY_TOLERANCE * scale):
        i, j = np.unravel_index(int(np.argmax(np.abs(matrix - matrix.T))), matrix.shape)
        raise ParameterError(f"{name} must be symmetric: entry ({i}, {j}) = {matrix[i, j]:g} but ({j}, {i}) = "
                             f"{matrix[j, i]:g}")
    return np.asarray(0.5 * (matrix + matrix.T), dtype=np.float64)


def _check_definite(name: str, matrix: FloatArray, strictly: bool) -> None:
    eigenvalues = np.linalg.eigvalsh(matrix)
    scale = float(np.max(np.abs(matrix))) or 1.0
    smallest = float(eigenvalues[0])
    if strictly and smallest <= SYMMETRY_TOLERANCE * scale * matrix.shape[0]:
        raise ParameterError(f"{name} must be positive definite: its smallest eigenvalue is {smallest:g}")
    if not strictly and smallest < -SYMMETRY_TOLERANCE * scale * matrix.shape[0]:
        raise ParameterError(f"{name} must be positive semidefinite: its smallest eigenvalue is {smallest:g}")


@dataclass(frozen=True, eq=False)
class LinearModel:
    """The numerical substructure (module doc): SI matrices of shape (n, n), load vector (n,), interface DOF.

    Construction validates (sizes, symmetry, M positive definite, C and K positive semidefinite, finite values,
    interface index in range) and raises ParameterError naming the parameter; afterwards the arrays are
    read-only copies.
    """

    mass_matrix_kg: FloatArray
    damping_matrix_n_s_per_m: FloatArray
    stiffness_matrix_n_per_m: FloatArray
    interface_dof: int
    load_vector: FloatArray

    def __post_init__(self) -> None:
        mass = _square_matrix(MASS_KEY, self.mass_matrix_kg, None)
        n = mass.shape[0]
        damping = _square_matrix(DAMPING_KEY, self.damping_matrix_n_s_per_m, n)
        stiffness = _square_matrix(STIFFNESS_KEY, self.stiffness_matrix_n_per_m, n)
        _check_definite(MASS_KEY, mass, strictly=True)
        _check_definite(DAMPING_KEY, damping, strictly=False)
        _check_definite(STIFFNESS_KEY, stiffness, strictly=False)
        index: object = self.interface_dof  # as given (a YAML value: checked)
        whole = isinstance(index, (int, np.integer)) or (isinstance(index, float) and index.is_integer())
        if isinstance(index, (bool, np.bool_)) or not whole:
            raise ParameterError(f"{INTERFACE_KEY} must be an integer, got {index!r}")
        interface = int(index)  # type: ignore[call-overload]
        if not 0 <= interface < n:
            raise ParameterError(f"{INTERFACE_KEY} must be in 0 .. {n - 1} (0-based, n = {n}), got {interface}")
        load = _finite_vector(LOAD_KEY, self.load_vector)
        if load.size != n:
            raise ParameterError(f"{LOAD_KEY} must hold n = {n} values, got {load.size}")
        for name, array in (("mass_matrix_kg", mass), ("damping_matrix_n_s_per_m", damping),
                            ("stiffness_matrix_n_per_m", stiffness), ("load_vector", load)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        object.__setattr__(self, "interface_dof", interface)

    @classmethod
    def mass_spring_damper(cls, mass_kg: float, damping_n_s_per_m: float, stiffness_n_per_m: float) -> LinearModel:
        """The n = 1 model of ``msd.*``: M = [m], C = [c], K = [k], interface 0, load [1]."""
        return cls(np.array([[mass_kg]]), np.array([[damping_n_s_per_m]]), np.array([[stiffness_n_per_m]]), 0,
                   np.array([1.0]))

    @property
    def size(self) -> int:
        """n, the number of degrees of freedom."""
        return int(self.mass_matrix_kg.shape[0])

    @property
    def interface_vector(self) -> FloatArray:
        """b = e_i, shape (n,)."""
        b = np.zeros(self.size)
        b[self.interface_dof] = 1.0
        return b

    def natural_angular_frequencies_rad_per_s(self) -> FloatArray:
        """Undamped natural angular frequencies sqrt(eig(K, M)) (rad/s), ascending, shape (n,)."""
        import scipy.linalg

        eigenvalues = scipy.linalg.eigh(self.stiffness_matrix_n_per_m, self.mass_matrix_kg, eigvals_only=True)
        return np.asarray(np.sqrt(np.clip(eigenvalues, 0.0, None)), dtype=np.float64)


def shear_frame(floors: int, floor_mass_kg: float = 2.0, storey_stiffness_n_per_m: float = 4000.0,
                damping_ratio: float = 0.01) -> LinearModel:
    """A shear frame of ``floors`` equal floors and storeys (a building storey model), the interface on the roof
    (the last DOF) and the forcing on every floor (load vector of ones); Rayleigh damping C = a M + b K with
    ``damping_ratio`` at its first two modes (at its only mode for one floor)."""
    mass = np.eye(floors) * floor_mass_kg
    stiffness = storey_stiffness_n_per_m * (2.0 * np.eye(floors) - np.eye(floors, k=1) - np.eye(floors, k=-1))
    stiffness[-1, -1] = storey_stiffness_n_per_m
    omega = np.sort(np.sqrt(np.linalg.eigvalsh(stiffness / floor_mass_kg)))
    first, second = (omega[0], omega[1]) if floors > 1 else (omega[0], omega[0])
    alpha = 2.0 * damping_ratio * first * second / (first + second)
    beta = 2.0 * damping_ratio / (first + second)
    return LinearModel(mass, alpha * mass + beta * stiffness, stiffness, floors - 1, np.ones(floors))


def model_parameters(model: LinearModel) -> dict[str, Any]:
    """The ``numerical`` block of a preset for ``model`` (nested, row-major lists): what a YAML preset holds."""
    return {"mass_matrix_kg": model.mass_matrix_kg.ravel().tolist(),
            "damping_matrix_n_s_per_m": model.damping_matrix_n_s_per_m.ravel().tolist(),
            "stiffness_matrix_n_per_m": model.stiffness_matrix_n_per_m.ravel().tolist(),
            "interface_dof": model.interface_dof, "load_vector": model.load_vector.tolist()}


def linear_model_from_mapping(flat: Mapping[str, Any], source: str = "parameters") -> LinearModel | None:
    """The ``numerical.*`` model of a flat parameter mapping (ROS names), None when it has none.

    ParameterError (naming ``source`` and the parameter) when only some of the keys are given, or when
    ``msd.*`` parameters are given too.
    """
    given = [key for key in NUMERICAL_KEYS if key in flat]
    if not given:
        return None
    msd = sorted(key for key in flat if key.startswith("msd."))
    if msd:
        raise ParameterError(f"{source}: give either msd.* or numerical.* parameters, not both (found {msd[0]} "
                             f"and {given[0]})")
    missing = [key for key in NUMERICAL_KEYS if key not in flat]
    if missing:
        raise ParameterError(f"{source}: missing parameter {missing[0]}")
    try:
        return LinearModel(flat[MASS_KEY], flat[DAMPING_KEY], flat[STIFFNESS_KEY], flat[INTERFACE_KEY],
                           flat[LOAD_KEY])
    except ParameterError as error:
        raise ParameterError(f"{source}: {error}") from None


def first_order_form(mass: FloatArray, damping: FloatArray, stiffness: FloatArray) -> FloatArray:
    """The first-order form of M x'' + C x' + K x = 0 for (x, x'), shape (2n, 2n)."""
    n = mass.shape[0]
    first_order = np.zeros((2 * n, 2 * n))
    first_order[:n, n:] = np.eye(n)
    first_order[n:, :n] = -np.linalg.solve(mass, stiffness)
    first_order[n:, n:] = -np.linalg.solve(mass, damping)
    return first_order


def second_order_roots(mass: FloatArray, damping: FloatArray, stiffness: FloatArray) -> ComplexArray:
    """Roots of det(M s^2 + C s + K): eigenvalues of its first-order form, shape (2n,)."""
    import scipy.linalg  # here: rtds_experiment reads presets through this module and loads no scipy

    return np.asarray(scipy.linalg.eigvals(first_order_form(mass, damping, stiffness)), dtype=np.complex128)
