"""The physical substructure as its tip sees it: a linear model whose DOF 0 (the tip) the actuator prescribes.

A ``TipSubstructure`` is (M_b, C_b, K_b), shape (N, N), symmetric, M_b positive definite, DOF 0 the tip; the other
N - 1 DOFs (f) are free. With the tip displacement u prescribed, the free DOFs follow

    M_ff x_f'' + C_ff x_f' + K_ff x_f = -(m_fp u'' + c_fp u' + k_fp u)

and the force the actuator needs is the tip dynamic stiffness times u (Laplace domain, D_b(s) = M_b s^2 + C_b s + K_b):

    Z(s) = D_pp(s) - d_pf(s) D_ff(s)^-1 d_fp(s),

zero at the free substructure's own roots (det D_b = 0) and infinite at those with the tip held (det D_ff = 0).
Z(s) / s^2 tends to the Schur complement m_eff = m_pp - m_pf M_ff^-1 m_fp: the mass the tip feels at high frequency.

Three physical beams (SI; ``scaled`` converts to an equation's units):

* ``single_mode``: the first mode's tip mass and stiffness (N = 1: Z = m s^2 + k), as ``SingleModeBeamStepper``;
* ``modal``: the first n analytic modes of the clamped-free beam, undamped, with their tip values b_k: modal
  coordinates q with m L (q_k'' + omega_k^2 q_k) = b_k P and the constraint b^T q = u, written in the coordinates
  (u, r), q = b u / S + Q r (S = b^T b, Q an orthonormal basis of b's complement): M_b = m L diag(1 / S, I),
  K_b = m L T^T diag(omega_k^2) T, T = [b / S, Q]; then Z = m L / sum_k b_k^2 / (s^2 + omega_k^2) (docs/theory.md
  section 12; rtds_core.characteristic.MultiModeLoop's in the MSD's units);
* ``finite_element``: the FE beam of ``PrescribedTipBeamStepper`` (its mass, stiffness and damping matrices with the
  tip deflection moved to DOF 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rtds_core.beam_modes import tip_values
from rtds_core.linear_model import second_order_roots
from rtds_core.parameters import BeamProperties

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, eq=False)
class TipSubstructure:
    """(M_b, C_b, K_b) of the module doc, DOF 0 the tip (in the units of whoever built it)."""

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray

    def __post_init__(self) -> None:
        shapes = {np.shape(self.mass), np.shape(self.damping), np.shape(self.stiffness)}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2 or np.shape(self.mass)[0] != np.shape(self.mass)[1]:
            raise ValueError(f"tip substructure: M, C and K must be square and of one shape, got {sorted(shapes)}")
        if np.shape(self.mass)[0] < 1:
            raise ValueError("tip substructure: at least the tip DOF")

    @classmethod
    def single_mode(cls, beam: BeamProperties) -> TipSubstructure:
        """The first mode's tip mass m L / 4 and stiffness (kg, N/m), undamped."""
        return cls(np.array([[beam.tip_mass_kg]]), np.zeros((1, 1)), np.array([[beam.tip_stiffness_n_per_m]]))

    @classmethod
    def modal(cls, beam: BeamProperties, mode_count: int) -> TipSubstructure:
        """The first ``mode_count`` analytic modes, undamped (module doc); kg, N/m."""
        if mode_count < 1:
            raise ValueError(f"mode_count must be >= 1, got {mode_count}")
        b = tip_values(mode_count)
        total = float(b @ b)
        basis, _ = np.linalg.qr(np.column_stack([b, np.eye(mode_count)[:, :mode_count - 1]]))
        transform = np.column_stack([b / total, basis[:, 1:mode_count]])
        omega_sq = np.array([beam.natural_angular_frequency_rad_per_s(k) ** 2 for k in range(1, mode_count + 1)])
        mass = beam.mass_kg * (transform.T @ transform)
        stiffness = beam.mass_kg * (transform.T @ (omega_sq[:, None] * transform))
        return cls(0.5 * (mass + mass.T), np.zeros_like(mass), 0.5 * (stiffness + stiffness.T))

    @classmethod
    def finite_element(cls, beam: BeamProperties, element_count: int,
                       modal_damping_ratio: float = 0.0) -> TipSubstructure:
        """The FE beam of ``element_count`` Hermite elements as beam_node emulates it (rtds_core.fe_beam: consistent
        mass, every tip-held mode damped at ``modal_damping_ratio``), its tip deflection moved to DOF 0; SI."""
        from rtds_core.fe_beam import FiniteElementBeam, modal_damping_matrix

        fe = FiniteElementBeam(beam.flexural_rigidity_n_m2, beam.mass_per_length_kg_per_m, beam.length_m,
                               element_count=element_count)
        damping = (modal_damping_matrix(fe, modal_damping_ratio) if modal_damping_ratio > 0.0
                   else np.zeros_like(fe.mass_matrix))
        return cls.of_model(fe.mass_matrix, damping, fe.stiffness_matrix, fe.tip_displacement_index)

    @classmethod
    def of_model(cls, mass: FloatArray, damping: FloatArray, stiffness: FloatArray, tip: int) -> TipSubstructure:
        """A model's matrices with its DOF ``tip`` the tip, moved to DOF 0."""
        order = np.r_[tip, np.delete(np.arange(mass.shape[0]), tip)]
        pick = np.ix_(order, order)
        return cls(np.array(mass[pick]), np.array(damping[pick]), np.array(stiffness[pick]))

    def scaled(self, time_unit: float, mass_unit: float) -> TipSubstructure:
        """The same substructure in units of ``time_unit`` (s) and ``mass_unit`` (kg): M / mu, C t / mu, K t^2 / mu."""
        return TipSubstructure(self.mass / mass_unit, self.damping * time_unit / mass_unit,
                               self.stiffness * time_unit**2 / mass_unit)

    @property
    def size(self) -> int:
        return int(self.mass.shape[0])

    @property
    def limit_mass(self) -> float:
        """m_eff = lim Z(s) / s^2 (module doc)."""
        return self.coupling().mass

    def dynamic_matrix(self, s: npt.ArrayLike) -> ComplexArray:
        """D_b(s) = M_b s^2 + C_b s + K_b, shape s.shape + (N, N)."""
        z = np.asarray(s, dtype=np.complex128)[..., None, None]
        return np.asarray(self.mass * z * z + self.damping * z + self.stiffness, dtype=np.complex128)

    def dynamic_stiffness(self, s: npt.ArrayLike) -> tuple[ComplexArray, ComplexArray]:
        """(Z(s), Z'(s)), shape of s. With y = D_ff^-1 d_fp: Z = D_pp - d_pf y and, D_b symmetric,
        Z' = D'_pp - 2 d'_pf y + y^T D'_ff y (D' = 2 M_b s + C_b)."""
        z = np.asarray(s, dtype=np.complex128)
        if self.size == 1:
            m, c, k = float(self.mass[0, 0]), float(self.damping[0, 0]), float(self.stiffness[0, 0])
            return (np.asarray(m * z * z + c * z + k, dtype=np.complex128),
                    np.asarray(2.0 * m * z + c, dtype=np.complex128))
        d = self.dynamic_matrix(z)
        derivative = 2.0 * self.mass * z[..., None, None] + self.damping
        try:
            y = np.linalg.solve(d[..., 1:, 1:], d[..., 1:, :1])[..., 0]
        except np.linalg.LinAlgError:  # s at a pole (an undamped mode with the tip held): Z infinite there
            y = np.empty((*z.shape, self.size - 1), dtype=np.complex128)
            for index in np.ndindex(*z.shape):
                try:
                    y[index] = np.linalg.solve(d[index][1:, 1:], d[index][1:, 0])
                except np.linalg.LinAlgError:
                    y[index] = np.inf
        value = d[..., 0, 0] - np.einsum("...j,...j->...", d[..., 0, 1:], y)
        slope = (derivative[..., 0, 0] - 2.0 * np.einsum("...j,...j->...", derivative[..., 0, 1:], y)
                 + np.einsum("...j,...jk,...k->...", y, derivative[..., 1:, 1:], y))
        return np.asarray(value, dtype=np.complex128), np.asarray(slope, dtype=np.complex128)

    def free_and_held_roots(self) -> tuple[ComplexArray, ComplexArray]:
        """(roots of det D_b: the zeros of Z, roots of det D_ff: its poles; none for N = 1), each from the first-order
        form's eigenvalues."""
        free = second_order_roots(self.mass, self.damping, self.stiffness)
        held = (second_order_roots(self.mass[1:, 1:], self.damping[1:, 1:], self.stiffness[1:, 1:]) if self.size > 1
                else np.zeros(0, dtype=np.complex128))
        return free, held

    def coupling(self) -> TipCoupling:
        """The tip force and the free DOFs' motion with x_f'' eliminated (``TipCoupling``)."""
        m, c, k = self.mass, self.damping, self.stiffness
        if self.size == 1:
            return TipCoupling(float(m[0, 0]), float(c[0, 0]), float(k[0, 0]), np.zeros(0), np.zeros(0),
                               np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 3)))
        m_ff = m[1:, 1:]
        drive = _solved(m_ff, np.column_stack([m[1:, 0], c[1:, 0], k[1:, 0]]))
        row = drive[:, 0]  # M_ff^-1 m_fp; M_b symmetric, so m_pf M_ff^-1 = row^T
        return TipCoupling(float(m[0, 0] - m[0, 1:] @ row), float(c[0, 0] - m[0, 1:] @ drive[:, 1]),
                           float(k[0, 0] - m[0, 1:] @ drive[:, 2]), c[0, 1:] - row @ c[1:, 1:],
                           k[0, 1:] - row @ k[1:, 1:], _solved(m_ff, c[1:, 1:]), _solved(m_ff, k[1:, 1:]), drive)


@dataclass(frozen=True, eq=False)
class TipCoupling:
    """A tip substructure in the terms of the state-space forms. With the free DOFs' acceleration
    x_f'' = -(M_ff^-1 C_ff) x_f' - (M_ff^-1 K_ff) x_f - M_ff^-1 (m_fp u'' + c_fp u' + k_fp u) eliminated, the tip force
    is F = m_eff u'' + c_eff u' + k_eff u + g_c . x_f' + g_k . x_f. ``drive`` is M_ff^-1 [m_fp, c_fp, k_fp], (N-1, 3);
    the arrays are empty for N = 1."""

    mass: float
    damping: float
    stiffness: float
    force_from_velocity: FloatArray
    force_from_displacement: FloatArray
    free_damping: FloatArray
    free_stiffness: FloatArray
    drive: FloatArray


def _solved(matrix: FloatArray, right: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.solve(matrix, right), dtype=np.float64)
