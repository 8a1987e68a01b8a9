"""Euler-Bernoulli finite-element cantilever whose tip displacement is prescribed (the physical substructure).

Discretisation: ``element_count`` equal two-node Hermite cubic elements (DOFs per node: deflection ``w`` in m
and rotation ``theta = dw/dx`` in rad), consistent mass matrix, clamped at ``x = 0`` (the root node's two DOFs
are removed). Global DOF ``2 (i - 1)`` is the deflection and ``2 (i - 1) + 1`` the rotation of node i = 1 .. n,
so the tip deflection is DOF ``2 n - 2`` and the matrices have shape (2n, 2n).

``PrescribedTipBeamStepper`` integrates the remaining ("free") DOFs of the beam whose tip deflection is
prescribed (a displacement-controlled actuator at the tip) with the Newmark average-acceleration rule and returns
the reaction force the actuator applies on the beam, i.e. what a load cell between actuator and beam reads.
With ``f`` the free DOFs and ``p`` the prescribed tip deflection,

    M_ff a_f + C_ff v_f + K_ff u_f = -(M_fp a_p + C_fp v_p + K_fp u_p),
    R = M_pf a_f + M_pp a_p + C_pf v_f + C_pp v_p + K_pf u_f + K_pp u_p.

The static tip stiffness of this model is exactly ``3 E I / L^3`` for every element count (the static
deflection under a tip load is cubic, which the elements represent exactly). The single-mode tip model of
``BeamProperties`` (``tip_stiffness_n_per_m = beta_1^4 E I / (4 L^3)``) is about ``beta_1^4 / 12 = 1.030``
times stiffer: it is the first clamped-free mode seen from the tip, not the static stiffness.

No ROS imports here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.linalg

from rtds_core.parameters import BeamProperties
from rtds_core.validation import ParameterError, checked_number

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


def _read_only(array: FloatArray) -> FloatArray:
    array.setflags(write=False)
    return array


def _check_count(name: str, value: object, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    number = int(value)
    if number < minimum or (maximum is not None and number > maximum):
        upper = "" if maximum is None else f" and <= {maximum}"
        raise ParameterError(f"{name} must be >= {minimum}{upper}, got {number}")
    return number


@dataclass(frozen=True)
class FiniteElementBeam:
    """Clamped Euler-Bernoulli beam discretised by Hermite cubic elements with consistent mass.

    Parameters
    ----------
    flexural_rigidity_n_m2 : float
        E I in N m^2, > 0.
    mass_per_length_kg_per_m : float
        m in kg/m, > 0.
    length_m : float
        L in m, > 0.
    element_count : int
        Number n >= 1 of equal elements; the model has 2n DOFs.

    Raises ParameterError (a ValueError) naming the offending parameter.
    """

    flexural_rigidity_n_m2: float
    mass_per_length_kg_per_m: float
    length_m: float
    element_count: int = 10

    def __post_init__(self) -> None:
        for name in ("flexural_rigidity_n_m2", "mass_per_length_kg_per_m", "length_m"):
            object.__setattr__(self, name, checked_number(name, getattr(self, name), positive=True))
        object.__setattr__(self, "element_count", _check_count("element_count", self.element_count, 1))

    @classmethod
    def from_beam(cls, beam: BeamProperties, element_count: int = 10) -> FiniteElementBeam:
        """The FE model of a ``BeamProperties`` beam (E I, m and L taken from it)."""
        return cls(beam.flexural_rigidity_n_m2, beam.mass_per_length_kg_per_m, beam.length_m, element_count)

    # --- sizes and indices ---------------------------------------------------------------------

    @property
    def dof_count(self) -> int:
        """2n: deflection and rotation of the nodes 1 .. n (the clamped root node is removed)."""
        return 2 * self.element_count

    @property
    def element_length_m(self) -> float:
        return self.length_m / self.element_count

    @property
    def tip_displacement_index(self) -> int:
        """Index of the tip deflection DOF (2n - 2); the tip rotation is 2n - 1."""
        return self.dof_count - 2

    @property
    def deflection_indices(self) -> npt.NDArray[np.intp]:
        """Indices of the nodal deflection DOFs of nodes 1 .. n (0, 2, .., 2n - 2; the last is the tip), shape (n,)."""
        return np.arange(0, self.dof_count, 2)

    @cached_property
    def node_positions_m(self) -> FloatArray:
        """Positions of the nodes 1 .. n in m from the clamp (i L / n; the clamp node 0 excluded), shape (n,),
        read-only. The last one is the tip, x = L."""
        return _read_only(np.arange(1, self.element_count + 1, dtype=np.float64) * self.element_length_m)

    @property
    def free_indices(self) -> npt.NDArray[np.intp]:
        """Indices of the DOFs left free when the tip deflection is prescribed, shape (2n - 1,)."""
        return np.delete(np.arange(self.dof_count), self.tip_displacement_index)

    @property
    def reference_angular_frequency_rad_per_s(self) -> float:
        """omega_0 = sqrt(E I / (m L^4)) in rad/s."""
        return math.sqrt(self.flexural_rigidity_n_m2 / (self.mass_per_length_kg_per_m * self.length_m**4))

    @property
    def static_tip_stiffness_n_per_m(self) -> float:
        """3 E I / L^3 in N/m: the exact static tip stiffness (also that of the FE model, any n)."""
        return 3.0 * self.flexural_rigidity_n_m2 / self.length_m**3

    # --- matrices ------------------------------------------------------------------------------

    def _assemble(self, element: FloatArray) -> FloatArray:
        n = self.element_count
        full = np.zeros((2 * n + 2, 2 * n + 2))
        for e in range(n):
            full[2 * e : 2 * e + 4, 2 * e : 2 * e + 4] += element
        return _read_only(np.ascontiguousarray(full[2:, 2:]))

    @cached_property
    def stiffness_matrix(self) -> FloatArray:
        """Global stiffness K after the clamp, shape (2n, 2n), units N/m, N, N m (read-only)."""
        h = self.element_length_m
        element = (self.flexural_rigidity_n_m2 / h**3) * np.array(
            [
                [12.0, 6.0 * h, -12.0, 6.0 * h],
                [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
                [-12.0, -6.0 * h, 12.0, -6.0 * h],
                [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
            ]
        )
        return self._assemble(element)

    @cached_property
    def mass_matrix(self) -> FloatArray:
        """Global consistent mass M after the clamp, shape (2n, 2n), units kg, kg m, kg m^2 (read-only)."""
        h = self.element_length_m
        element = (self.mass_per_length_kg_per_m * h / 420.0) * np.array(
            [
                [156.0, 22.0 * h, 54.0, -13.0 * h],
                [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
                [54.0, 13.0 * h, 156.0, -22.0 * h],
                [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
            ]
        )
        return self._assemble(element)

    # --- spectra and frequency response --------------------------------------------------------

    def natural_angular_frequencies_rad_per_s(self, count: int) -> FloatArray:
        """First ``count`` natural angular frequencies (rad/s) of the clamped-free beam (tip free), shape (count,).

        Solves K phi = omega^2 M phi with ``scipy.linalg.eigh``; 1 <= count <= 2n.
        """
        count = _check_count("count", count, 1, self.dof_count)
        values = scipy.linalg.eigh(
            self.stiffness_matrix, self.mass_matrix, eigvals_only=True, subset_by_index=[0, count - 1]
        )
        return np.sqrt(np.asarray(values, dtype=np.float64))

    def constrained_natural_angular_frequencies_rad_per_s(self, count: int) -> FloatArray:
        """First ``count`` natural angular frequencies (rad/s) with the tip deflection held at zero, shape (count,).

        These are the modes of the free DOFs (clamped-pinned beam); 1 <= count <= 2n - 1.
        """
        count = _check_count("count", count, 1, self.dof_count - 1)
        free = self.free_indices
        values = scipy.linalg.eigh(
            self.stiffness_matrix[np.ix_(free, free)],
            self.mass_matrix[np.ix_(free, free)],
            eigvals_only=True,
            subset_by_index=[0, count - 1],
        )
        return np.sqrt(np.asarray(values, dtype=np.float64))

    def tip_dynamic_stiffness_n_per_m(
        self, angular_frequency_rad_per_s: npt.ArrayLike, damping_matrix: FloatArray | None = None
    ) -> ComplexArray:
        """Complex tip force per unit prescribed tip deflection in N/m, shape like the input.

        ``K - omega^2 M + i omega C`` condensed onto the tip deflection DOF (the other DOFs unloaded):
        ``Z = D_pp - D_pf D_ff^{-1} D_fp`` (rtds_core.tip_substructure, the one condensation).
        ``damping_matrix`` C has shape (2n, 2n), default zero. Infinite at the constrained natural frequencies
        (undamped).
        """
        from rtds_core.tip_substructure import TipSubstructure

        omegas = np.asarray(angular_frequency_rad_per_s, dtype=np.float64)
        c = np.zeros((self.dof_count, self.dof_count)) if damping_matrix is None else damping_matrix
        tip = TipSubstructure.of_model(self.mass_matrix, c, self.stiffness_matrix, self.tip_displacement_index)
        return tip.dynamic_stiffness(1j * omegas)[0]

    # --- interpolation -------------------------------------------------------------------------

    def deflection_m(self, dofs: FloatArray, positions_m: npt.ArrayLike) -> FloatArray:
        """Hermite-interpolated deflection (m) for global DOF values ``dofs`` (shape (2n,)), shape like positions.

        ``positions_m`` lie in [0, L] (m from the clamp).
        """
        x = np.asarray(positions_m, dtype=np.float64)
        if not np.all(np.isfinite(x)) or np.any((x < 0.0) | (x > self.length_m)):
            raise ValueError(f"positions_m must lie in [0, {self.length_m:g}] m")
        values = np.asarray(dofs, dtype=np.float64)
        if values.shape != (self.dof_count,):
            raise ValueError(f"dofs must have shape ({self.dof_count},), got {values.shape}")
        full = np.concatenate([np.zeros(2), values])
        h = self.element_length_m
        element = np.minimum(np.floor(x / h).astype(np.intp), self.element_count - 1)
        xi = x / h - element
        xi2, xi3 = xi * xi, xi * xi * xi
        w0, t0 = full[2 * element], full[2 * element + 1]
        w1, t1 = full[2 * element + 2], full[2 * element + 3]
        return np.asarray(
            (1.0 - 3.0 * xi2 + 2.0 * xi3) * w0
            + h * (xi - 2.0 * xi2 + xi3) * t0
            + (3.0 * xi2 - 2.0 * xi3) * w1
            + h * (xi3 - xi2) * t1,
            dtype=np.float64,
        )


@dataclass(frozen=True)
class BeamProfile:
    """Transverse deflection of the beam along its length at ``time_s``; arrays of shape (n,), one per FE node.

    ``positions_m``: the nodes 1 .. n in m from the clamp, increasing (the clamp, where the deflection is
    always 0, is not included; shared read-only array). ``deflection_m`` (m) and ``velocity_m_per_s`` (m/s):
    the nodal deflection DOFs and their rates, new arrays. The last entry is the tip: the prescribed actuator
    state of the last step.
    """

    time_s: float
    positions_m: FloatArray
    deflection_m: FloatArray
    velocity_m_per_s: FloatArray


@dataclass(frozen=True)
class BeamState:
    """Snapshot of the stepper state at ``time_s``; global DOF vectors of shape (2n,), tip DOF included.

    Deflection entries are in m (m/s, m/s^2), rotation entries in rad (rad/s, rad/s^2).
    """

    time_s: float
    displacement: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    tip_reaction_force_n: float


def modal_damping_matrix(beam: FiniteElementBeam, modal_damping_ratio: float) -> FloatArray:
    """The damping matrix (N s/m etc., (2n, 2n), symmetric) that gives every mode of the tip-constrained beam the
    damping ratio ``modal_damping_ratio`` (>= 0) and dissipates nothing under a quasi-static tip motion:
    ``C = B^T diag(2 zeta omega_k) B``, ``B = Phi^T M_ff [I, -psi]`` (``PrescribedTipBeamStepper``'s notes)."""
    zeta = checked_number("modal_damping_ratio", modal_damping_ratio, non_negative=True)
    m, k = beam.mass_matrix, beam.stiffness_matrix
    free, p = beam.free_indices, beam.tip_displacement_index
    m_ff, k_ff = m[np.ix_(free, free)], k[np.ix_(free, free)]
    omega_sq, modes = scipy.linalg.eigh(k_ff, m_ff)
    # eta = Phi^T M_ff (u_f - psi u_p): constrained-mode coordinates relative to the static shape psi.
    psi = -np.linalg.solve(k_ff, k[free, p])
    weighted = m_ff @ modes
    projection = np.zeros((free.size, m.shape[0]))
    projection[:, free] = weighted.T
    projection[:, p] = -weighted.T @ psi
    c = (projection.T * (2.0 * zeta * np.sqrt(np.maximum(omega_sq, 0.0)))) @ projection
    return np.asarray(0.5 * (c + c.T), dtype=np.float64)


class PrescribedTipBeamStepper:
    """Discrete-time FE cantilever driven by a prescribed tip motion; returns the tip reaction force.

    Parameters
    ----------
    beam : FiniteElementBeam
        The discretised beam.
    sample_period_s : float
        Step length h in s, > 0.
    modal_damping_ratio : float, optional
        Damping ratio (>= 0, dimensionless) given to every mode of the tip-constrained beam (the free DOFs with
        the tip deflection held). The damping acts on the constrained-mode coordinates measured from the static
        shape, ``eta = Phi^T M_ff (u_f - psi u_p)`` (Craig-Bampton coordinates; Phi: M_ff-normalised modes,
        psi = -K_ff^{-1} K_fp), with ``C = B^T diag(2 zeta omega_k) B``, ``B = Phi^T M_ff [I, -psi]``. Hence
        ``C_ff = M_ff Phi diag(2 zeta omega_k) Phi^T M_ff`` (the requested ratios when the tip is held) and a
        quasi-static tip motion dissipates nothing. Damping the absolute free-DOF velocities instead
        (C_fp = 0) would make the tip damping grow linearly with the element count, since the static shape
        excites every constrained mode. Exclusive with the Rayleigh coefficients.
    rayleigh_mass_per_s, rayleigh_stiffness_s : float
        Rayleigh damping ``C = a M + b K`` on the whole model (a in 1/s, b in s, both >= 0). Default: undamped.

    Notes
    -----
    The free DOFs are integrated with the Newmark average-acceleration rule (gamma = 1/2, beta = 1/4; the
    trapezoidal rule: unconditionally stable, second order, no numerical damping). The whole update is one
    precomputed linear map of the stacked state ``z = [u_f, v_f, a_f, u_p, v_p, a_p]`` (length 6n):
    ``[u_f, v_f, a_f]_{k+1} = T z`` with the new tip state in z, then ``R_{k+1} = c . z_{k+1}``. A step is one
    (6n - 3) x 6n matrix-vector product into a preallocated buffer plus one dot product.
    Measured (Python 3.11, numpy, one core of the 2-core development container, best of 5 x 20000 steps):
    about 2.3 us per step for 10 elements and 3.4 us for 20 elements (the 1 kHz loop budget is 1000 us).

    Initial state: at rest and undeformed; the tip state at t_0 = 0 is (0, 0, 0). Each ``step`` is given the
    prescribed tip state at the END of the step (t_{k+1}).
    """

    def __init__(
        self,
        beam: FiniteElementBeam,
        sample_period_s: float,
        *,
        modal_damping_ratio: float | None = None,
        rayleigh_mass_per_s: float = 0.0,
        rayleigh_stiffness_s: float = 0.0,
    ) -> None:
        if not isinstance(beam, FiniteElementBeam):
            raise ParameterError(f"beam must be a FiniteElementBeam, got {type(beam).__name__}")
        self._beam = beam
        self._h = checked_number("sample_period_s", sample_period_s, positive=True)
        alpha = checked_number("rayleigh_mass_per_s", rayleigh_mass_per_s, non_negative=True)
        beta = checked_number("rayleigh_stiffness_s", rayleigh_stiffness_s, non_negative=True)
        m, k = beam.mass_matrix, beam.stiffness_matrix
        free, p = beam.free_indices, beam.tip_displacement_index
        m_ff, k_ff = m[np.ix_(free, free)], k[np.ix_(free, free)]
        if modal_damping_ratio is not None:
            if alpha or beta:
                raise ParameterError(
                    "modal_damping_ratio excludes rayleigh_mass_per_s / rayleigh_stiffness_s: give one kind"
                )
            c = modal_damping_matrix(beam, modal_damping_ratio)
        else:
            c = 0.5 * ((alpha * m + beta * k) + (alpha * m + beta * k).T)
        self._damping = _read_only(c)
        c_ff = c[np.ix_(free, free)]

        h = self._h
        nf = free.size
        effective = m_ff + 0.5 * h * c_ff + 0.25 * h * h * k_ff
        factor = scipy.linalg.cho_factor(effective)
        # a_{k+1} = A_u u_k + A_v v_k + A_a a_k + B [u_p, v_p, a_p]_{k+1}
        a_u = -scipy.linalg.cho_solve(factor, k_ff)
        a_v = -scipy.linalg.cho_solve(factor, c_ff + h * k_ff)
        a_a = -scipy.linalg.cho_solve(factor, 0.5 * h * c_ff + 0.25 * h * h * k_ff)
        b = -scipy.linalg.cho_solve(factor, np.column_stack([k[free, p], c[free, p], m[free, p]]))
        accel_row = np.hstack([a_u, a_v, a_a, b])
        eye, zero3 = np.eye(nf), np.zeros((nf, 3))
        base_u = np.hstack([eye, h * eye, 0.25 * h * h * eye, zero3])
        base_v = np.hstack([np.zeros((nf, nf)), eye, 0.5 * h * eye, zero3])
        transition = np.vstack([base_u + 0.25 * h * h * accel_row, base_v + 0.5 * h * accel_row, accel_row])
        self._transition = np.ascontiguousarray(transition)
        self._output = np.concatenate([k[p, free], c[p, free], m[p, free], [k[p, p], c[p, p], m[p, p]]])
        self._free = free
        self._nf = nf
        # where the nodal deflections and their velocities sit in z = [u_f, v_f, a_f, u_p, v_p, a_p]
        inner = np.searchsorted(free, beam.deflection_indices[:-1])
        self._profile_index = np.concatenate([inner, [3 * nf], nf + inner, [3 * nf + 1]]).astype(np.intp)
        self._z = np.zeros(3 * nf + 3)
        self._next = np.zeros(3 * nf)
        self._step_count = 0
        self._force = 0.0

    @property
    def beam(self) -> FiniteElementBeam:
        return self._beam

    @property
    def sample_period_s(self) -> float:
        return self._h

    @property
    def damping_matrix(self) -> FloatArray:
        """Global damping matrix C in N s/m (etc.), shape (2n, 2n), read-only."""
        return self._damping

    @property
    def time_s(self) -> float:
        """Time of the current state: step count times the sample period, in s."""
        return self._step_count * self._h

    def tip_dynamic_stiffness_n_per_m(self, angular_frequency_rad_per_s: npt.ArrayLike) -> ComplexArray:
        """Continuous-time complex tip dynamic stiffness (N/m) of this damped model, shape like the input."""
        return self._beam.tip_dynamic_stiffness_n_per_m(angular_frequency_rad_per_s, self._damping)

    def reset(self) -> None:
        """Back to rest, undeformed, at t = 0 (tip state (0, 0, 0))."""
        self._z[:] = 0.0
        self._step_count = 0
        self._force = 0.0

    def step(self, tip_displacement_m: float, tip_velocity_m_per_s: float, tip_acceleration_m_per_s2: float) -> float:
        """Advance one sample to the prescribed tip state at t_{k+1}; return the tip reaction force in N there.

        The force is the one the actuator applies ON the beam (positive along positive deflection): inertial,
        damping and elastic contributions. Inputs in m, m/s, m/s^2; a non-finite input raises ValueError and
        leaves the state unchanged.
        """
        if not (
            math.isfinite(tip_displacement_m)
            and math.isfinite(tip_velocity_m_per_s)
            and math.isfinite(tip_acceleration_m_per_s2)
        ):
            raise ValueError(
                "tip state must be finite, got "
                f"({tip_displacement_m!r}, {tip_velocity_m_per_s!r}, {tip_acceleration_m_per_s2!r})"
            )
        z = self._z
        n3 = 3 * self._nf
        z[n3] = tip_displacement_m
        z[n3 + 1] = tip_velocity_m_per_s
        z[n3 + 2] = tip_acceleration_m_per_s2
        np.dot(self._transition, z, out=self._next)
        z[:n3] = self._next
        self._step_count += 1
        self._force = float(self._output @ z)
        return self._force

    def _global(self, block: int) -> FloatArray:
        nf, beam = self._nf, self._beam
        values = np.empty(beam.dof_count)
        values[self._free] = self._z[block * nf : (block + 1) * nf]
        values[beam.tip_displacement_index] = self._z[3 * nf + block]
        return values

    @property
    def state(self) -> BeamState:
        """Copy of the current state (global DOF vectors, shape (2n,))."""
        return BeamState(
            time_s=self.time_s,
            displacement=self._global(0),
            velocity=self._global(1),
            acceleration=self._global(2),
            tip_reaction_force_n=self._force,
        )

    def deflection_m(self, positions_m: npt.ArrayLike) -> FloatArray:
        """Current deflection (m) at ``positions_m`` (m from the clamp, in [0, L]), shape like the input."""
        return self._beam.deflection_m(self._global(0), positions_m)

    def nodal_profile(self) -> BeamProfile:
        """The current transverse deflection (m) and velocity (m/s) at the FE nodes 1 .. n (``BeamProfile``).

        The tip entry is exactly the prescribed tip displacement and velocity of the last ``step`` (0 at rest).
        Cost: one gather of 2n values (about a microsecond); nothing else is allocated.
        """
        values = self._z[self._profile_index]
        n = self._beam.element_count
        return BeamProfile(self.time_s, self._beam.node_positions_m, values[:n], values[n:])
