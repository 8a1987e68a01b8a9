"""The coupled loop of an n-DOF numerical substructure (rtds_core.linear_model) and the physical beam.

Equation (SI), with u = x_i the interface displacement and Z_P(s) the tip dynamic stiffness of the physical
substructure (rtds_core.tip_substructure: the single-mode beam's m_b s^2 + k_b, the first n analytic modes, or the
FE beam), its tip following u(t - tau):

    M x'' + C x' + K x + b F(t) = A l sin(omega t),     b = e_i,     F(s) = Z_P(s) exp(-s tau) u(s).

Its characteristic function, in two forms (docs/theory.md derives both):

* determinant form   h_D(s) = det(D(s) + exp(-s tau) Z_P(s) b b^T) det(D_ff(s)) / (det(M) det(M_ff)),
  D(s) = M s^2 + C s + K, D_ff the tip substructure's free DOFs (1 for the single mode): the determinant of the
  coupled model of both substructures, entire; its zeros are the loop's roots;
* receptance form    h_R(s) = 1 + exp(-s tau) Z_P(s) G_N(s),   G_N(s) = b^T D(s)^-1 b,
  h_D = h_R det(D) / det(M) (matrix determinant lemma): the same zeros where det D(s) != 0; it has poles at
  the numerical model's own roots (on the imaginary axis when C = 0).

Large |s|: G_N(s) ~ (M^-1)_ii / s^2 and Z_P(s) ~ m_b s^2 (m_b the mass the tip feels, ``TipSubstructure.limit_mass``),
so Z_P G_N -> mu_eff = m_b (M^-1)_ii: the loop is neutral and its roots
accumulate along Re s = ln|mu_eff| / tau; |mu_eff| < 1 is needed (strong stability of the difference operator).
For n = 1 this is eq. (2.6): mu_eff = m_b / M = mu*.

``LinearLoop`` holds the loop in the equation's time unit 1 / omega_0 (omega_0 of the beam, as eq. 2.6) and the
mass unit M_ii (the interface DOF's mass), so n = 1 gives SingleModeLoop's numbers: M = 1, C = 2 zeta,
K = kappa^2, m_b = mu*, k_b = v. Roots s (per time unit) are s_SI / omega_0; delays tau omega_0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rtds_core.linear_model import LinearModel, first_order_form, second_order_roots
from rtds_core.parameters import BeamProperties
from rtds_core.tip_substructure import TipSubstructure

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: points per interval of the crossing-frequency scan, and the relative distances 2^-j (j = 1..) of the points
#: clustered around each resonance and antiresonance (a lightly damped peak can be narrower than any fixed grid)
SCAN_POINTS = 4000
CLUSTER_LEVELS = 48
#: ``LinearLoop.root_bound``: the radii tried (times the highest feature frequency), the points on each part of
#: the boundary, and the largest |Z_P G_N| allowed there
ROOT_BOUND_FACTORS = (1.1, 1.25, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
ROOT_BOUND_POINTS = 2000
ROOT_BOUND_MARGIN = 0.99


@dataclass(frozen=True, eq=False)
class LinearLoop:
    """The loop of the module doc in equation units: matrices (n, n), interface index, load (n,), the physical
    substructure seen from its tip (``tip``, in the same units).

    ``time_unit_s`` (1 / omega_0) and ``mass_unit_kg`` (M_ii) convert back to SI.
    """

    mass: FloatArray
    damping: FloatArray
    stiffness: FloatArray
    interface: int
    load: FloatArray
    tip: TipSubstructure
    time_unit_s: float = 1.0
    mass_unit_kg: float = 1.0

    @classmethod
    def from_experiment(cls, model: LinearModel, beam: BeamProperties,
                        tip: TipSubstructure | None = None) -> LinearLoop:
        """The loop of ``model`` and the physical substructure ``tip`` (SI; default the single-mode ``beam``: tip
        mass m L / 4, tip stiffness of mode 1), in the time unit 1 / omega_0 of ``beam`` and the mass unit M_ii."""
        time_unit = 1.0 / beam.reference_angular_frequency_rad_per_s
        mass_unit = float(model.mass_matrix_kg[model.interface_dof, model.interface_dof])
        physical = TipSubstructure.single_mode(beam) if tip is None else tip
        return cls(model.mass_matrix_kg / mass_unit, model.damping_matrix_n_s_per_m * time_unit / mass_unit,
                   model.stiffness_matrix_n_per_m * time_unit**2 / mass_unit, model.interface_dof,
                   model.load_vector.copy(), physical.scaled(time_unit, mass_unit), time_unit, mass_unit)

    @property
    def size(self) -> int:
        return int(self.mass.shape[0])

    @property
    def interface_vector(self) -> FloatArray:
        b = np.zeros(self.size)
        b[self.interface] = 1.0
        return b

    @property
    def neutral_coefficient(self) -> float:
        """mu_eff = m_b (M^-1)_ii = lim Z_P(s) G_N(s)."""
        return float(self.tip.limit_mass * np.linalg.inv(self.mass)[self.interface, self.interface])

    # --- the two forms of the characteristic function ---------------------------------------------------

    def dynamic_matrix(self, s: npt.ArrayLike) -> ComplexArray:
        """D(s) = M s^2 + C s + K, shape s.shape + (n, n)."""
        z = np.asarray(s, dtype=np.complex128)[..., None, None]
        return np.asarray(self.mass * z * z + self.damping * z + self.stiffness, dtype=np.complex128)

    def tip_stiffness_of(self, s: npt.ArrayLike) -> tuple[ComplexArray, ComplexArray]:
        """(Z_P(s), Z_P'(s)) (single mode: (m_b s^2 + k_b, 2 m_b s))."""
        return self.tip.dynamic_stiffness(s)

    def receptance(self, s: npt.ArrayLike) -> tuple[ComplexArray, ComplexArray]:
        """(G_N(s), G_N'(s)): the numerical model's interface receptance and its derivative,
        G' = -y^T D'(s) y with y = D(s)^-1 b (D symmetric), D' = 2 M s + C."""
        z = np.asarray(s, dtype=np.complex128)
        matrices = self.dynamic_matrix(z)
        b = np.broadcast_to(self.interface_vector.astype(np.complex128), (*z.shape, self.size))
        y = np.linalg.solve(matrices, b[..., None])[..., 0]
        g = y[..., self.interface]
        derivative = 2.0 * self.mass * z[..., None, None] + self.damping
        dg = -np.einsum("...j,...jk,...k->...", y, derivative, y)
        return np.asarray(g, dtype=np.complex128), np.asarray(dg, dtype=np.complex128)

    def loop_gain(self, s: npt.ArrayLike) -> ComplexArray:
        """Z_P(s) G_N(s): the loop's gain without its delay."""
        z, _ = self.tip_stiffness_of(s)
        g, _ = self.receptance(s)
        return np.asarray(z * g, dtype=np.complex128)

    def characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """h_R(s) = 1 + exp(-s tau) Z_P(s) G_N(s) (receptance form)."""
        z = np.asarray(s, dtype=np.complex128)
        return np.asarray(1.0 + np.exp(-z * delay) * self.loop_gain(z), dtype=np.complex128)

    def characteristic_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """dh_R/ds = exp(-s tau) (Z' G + Z G' - tau Z G)."""
        z = np.asarray(s, dtype=np.complex128)
        zp, dzp = self.tip_stiffness_of(z)
        g, dg = self.receptance(z)
        return np.asarray(np.exp(-z * delay) * (dzp * g + zp * dg - delay * zp * g), dtype=np.complex128)

    def characteristic_delay_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """dh_R/dtau = -s exp(-s tau) Z_P G_N."""
        z = np.asarray(s, dtype=np.complex128)
        return np.asarray(-z * np.exp(-z * delay) * self.loop_gain(z), dtype=np.complex128)

    def determinant_characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """h_D(s) (determinant form: entire): the determinant of the coupled model of both substructures, the beam's
        tip DOF eliminated by the constraint that it follows exp(-s tau) x_i,

            [[D(s) + exp(-s tau) D_pp(s) b b^T,  b d_pf(s)], [exp(-s tau) d_fp(s) b^T,  D_ff(s)]],

        over det(M) det(M_ff); by the Schur complement it is det(D + exp(-s tau) Z_P b b^T) det(D_ff) / (det M
        det M_ff)."""
        z = np.asarray(s, dtype=np.complex128)
        n, i, f = self.size, self.interface, self.tip.size - 1
        delayed = np.exp(-z * delay)
        beam = self.tip.dynamic_matrix(z)
        matrices = np.zeros((*z.shape, n + f, n + f), dtype=np.complex128)
        matrices[..., :n, :n] = self.dynamic_matrix(z)
        matrices[..., i, i] += delayed * beam[..., 0, 0]
        matrices[..., i, n:] = beam[..., 0, 1:]
        matrices[..., n:, i] = delayed[..., None] * beam[..., 1:, 0]
        matrices[..., n:, n:] = beam[..., 1:, 1:]
        scale = np.linalg.det(self.mass) * (np.linalg.det(self.tip.mass[1:, 1:]) if f else 1.0)
        return np.asarray(np.linalg.det(matrices) / scale, dtype=np.complex128)

    def entire_factor(self, s: npt.ArrayLike) -> ComplexArray:
        """det(D(s)) det(D_ff(s)) / (det(M) det(M_ff)): the receptance form times this is the determinant form, entire
        (it removes the poles of G_N and those of Z_P); 1 for the free DOFs of the single mode."""
        z = np.asarray(s, dtype=np.complex128)
        factor = np.linalg.det(self.dynamic_matrix(z)) / np.linalg.det(self.mass)
        if self.tip.size > 1:
            factor = factor * (np.linalg.det(self.tip.dynamic_matrix(z)[..., 1:, 1:])
                               / np.linalg.det(self.tip.mass[1:, 1:]))
        return np.asarray(factor, dtype=np.complex128)

    # --- state space and the delayed components (the collocation in rtds_core.stability) -------------------

    def state_space(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(D, A0, A1) of d/dt [X - D X(t - tau)] = A0 X + A1 X(t - tau), X = (x, x', x_f, x_f') (2n + 2f): the
        model, then the f = N - 1 free DOFs of the tip substructure (none for the single mode), which follow the
        delayed interface (``TipCoupling``): x'' = -M^-1 (C x' + K x) - M^-1 b F with F = m_b u''(t - tau)
        + c_b u'(t - tau) + k_b u(t - tau) + g_c x_f' + g_k x_f, and x_f'' as TipCoupling says."""
        n, i, f = self.size, self.interface, self.tip.size - 1
        tip = self.tip.coupling()
        column = np.linalg.solve(self.mass, self.interface_vector)  # M^-1 b
        dim = 2 * n + 2 * f
        a0 = np.zeros((dim, dim))
        a0[:2 * n, :2 * n] = first_order_form(self.mass, self.damping, self.stiffness)
        d = np.zeros((dim, dim))
        d[n:2 * n, n + i] = -tip.mass * column
        a1 = np.zeros((dim, dim))
        a1[n:2 * n, i] = -tip.stiffness * column
        a1[n:2 * n, n + i] = -tip.damping * column
        if f:
            free, rates = slice(2 * n, 2 * n + f), slice(2 * n + f, dim)
            a0[n:2 * n, free] = -np.outer(column, tip.force_from_displacement)
            a0[n:2 * n, rates] = -np.outer(column, tip.force_from_velocity)
            a0[free, rates] = np.eye(f)
            a0[rates, free] = -tip.free_stiffness
            a0[rates, rates] = -tip.free_damping
            d[rates, n + i] = -tip.drive[:, 0]
            a1[rates, i] = -tip.drive[:, 2]
            a1[rates, n + i] = -tip.drive[:, 1]
        return d, a0, a1

    # --- frequencies ---------------------------------------------------------------------------------------

    def feature_frequencies(self) -> FloatArray:
        """Where |Z_P G_N| on the imaginary axis has its narrow features (> 0): the model's resonances (poles of
        G_N), its antiresonances (zeros of G_N: the model with the interface DOF held), and the beam's own: its free
        modes (zeros of Z_P; the single mode's sqrt(k_b / m_b)) and its modes with the tip held (poles of Z_P)."""
        n, i = self.size, self.interface
        found = [abs(second_order_roots(self.mass, self.damping, self.stiffness).imag)]
        if n > 1:
            keep = [j for j in range(n) if j != i]
            held = np.ix_(keep, keep)
            found.append(abs(second_order_roots(self.mass[held], self.damping[held], self.stiffness[held]).imag))
        found += [abs(roots.imag) for roots in self.tip.free_and_held_roots()]
        values = np.concatenate(found)
        return np.unique(values[values > 0.0])

    def crossing_frequency_bound(self) -> float:
        """psi beyond which no crossing lies: well past every feature frequency, where |Z_P G_N| is near its
        limit mu_eff < 1 (checked by the scan's last points)."""
        features = self.feature_frequencies()
        top = float(features[-1]) if features.size else 1.0
        roots = np.concatenate([second_order_roots(self.mass, self.damping, self.stiffness),
                                *self.tip.free_and_held_roots()])
        rate = float(np.max(np.abs(roots.real), initial=0.0))
        return 20.0 * (top + rate + 1.0)

    def crossing_frequencies(self) -> FloatArray:
        """Every psi > 0 with |Z_P(i psi) G_N(i psi)| = 1 (sorted): sign changes of ln|Z_P G_N| on a scan that is
        linear up to ``crossing_frequency_bound`` and clustered around each feature frequency, each refined by
        Brent's method. A crossing is where the loop can have a root on the imaginary axis for some delay."""
        from scipy.optimize import brentq  # here: the nodes import this module, and scipy.optimize costs 0.2 s

        top = self.crossing_frequency_bound()
        features = self.feature_frequencies()
        offsets = 2.0 ** -np.arange(1, CLUSTER_LEVELS + 1)
        clustered = (features[:, None] * (1.0 + np.concatenate([offsets, -offsets])[None, :])).ravel()
        grid = np.unique(np.concatenate([np.linspace(top * 1e-9, top, SCAN_POINTS), clustered, features]))
        grid = grid[(grid > 0.0) & (grid <= top)]

        def mismatch(psi: npt.ArrayLike) -> FloatArray:
            with np.errstate(all="ignore"):
                return np.asarray(np.log(np.abs(self.loop_gain(1j * np.asarray(psi)))), dtype=np.float64)

        values = mismatch(grid)
        found: list[float] = []
        ok = np.isfinite(values)
        for j in np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(values[:-1]) * np.sign(values[1:]) < 0.0)):
            root = float(brentq(lambda p: float(mismatch(p)), grid[j], grid[j + 1], xtol=1e-14, rtol=1e-15))
            found.append(root)
        return np.array(found)

    @functools.lru_cache(maxsize=8)  # noqa: B019 (a frozen loop: its bounds are kept with it)
    def root_bound(self, gain: float = 1.0, lag: float = 0.0) -> float:
        """R with every root of Re s >= 0 in |s| <= R, for the loop 1 + sT + exp(-s tau) C(s) Z_P G_N whose
        prediction C is bounded by ``gain`` there (1: the plain delay; sum |a_j| for a forward prediction,
        rtds_core.compensation) and ``lag`` is the actuator's T (0: none). There |exp(-s tau)| <= 1 and |1 + sT| >= 1,
        so a root needs gain |Z_P G_N| / |1 + sT| >= 1. That function is analytic in Re s > 0 (the model's roots
        have Re <= 0) and tends to gain mu_eff < 1 (a well-posed loop without lag) or to 0 (with one), so by the
        maximum modulus principle it stays below 1 on all of {Re s >= 0, |s| > R} once it does on that region's
        boundary: the arc |s| = R and the imaginary axis beyond R. The smallest R of multiples of the highest feature
        frequency for which the sampled boundary stays below ROOT_BOUND_MARGIN; checked in the tests by
        argument-principle counts on larger disks."""
        features = self.feature_frequencies()
        top = float(features[-1]) if features.size else 1.0
        limit = self.crossing_frequency_bound()
        arc = np.exp(1j * np.linspace(-0.5 * np.pi, 0.5 * np.pi, ROOT_BOUND_POINTS))
        for factor in ROOT_BOUND_FACTORS:
            radius = factor * top
            axis = np.geomspace(radius, max(limit, 100.0 * radius), ROOT_BOUND_POINTS)
            boundary = np.concatenate([radius * arc, 1j * axis])
            with np.errstate(all="ignore"):
                reach = gain * np.abs(self.loop_gain(boundary)) / np.abs(1.0 + boundary * lag)
            if np.all(np.isfinite(reach)) and float(np.max(reach)) < ROOT_BOUND_MARGIN:
                return radius
        raise ValueError(f"no root bound found up to {ROOT_BOUND_FACTORS[-1] * top:g} (gain {gain:g}, lag {lag:g}): "
                         "the loop's delayed gain does not fall below 1")

    # --- forced response ------------------------------------------------------------------------------------

    def forced_response(self, angular_frequency: float, delay: float) -> ComplexArray:
        """Complex amplitudes X (n,) of every DOF in the steady state under l sin(omega t) (per unit amplitude, in
        equation units): x(t) = Im(X exp(i omega t)), X = (D(i omega) + exp(-i omega tau) Z_P(i omega) b b^T)^-1 l.
        The interface's is X_i; only meaningful for a stable loop."""
        s = 1j * angular_frequency
        zp, _ = self.tip_stiffness_of(s)
        matrix = self.dynamic_matrix(s)
        matrix[self.interface, self.interface] += np.exp(-s * delay) * zp
        return np.asarray(np.linalg.solve(matrix, self.load.astype(np.complex128)), dtype=np.complex128)


def forced_response_m(loop: LinearLoop, frequency_hz: float, delay_s: float, amplitude_n: float) -> ComplexArray:
    """``LinearLoop.forced_response`` in SI: complex amplitudes (m) of every DOF under A l sin(2 pi f t), A in N
    (x_j(t) = Im(X_j exp(i omega t)) in the steady state of a stable loop)."""
    unit = loop.time_unit_s
    scaled = loop.forced_response(2.0 * math.pi * frequency_hz * unit, delay_s / unit)
    return np.asarray(scaled * amplitude_n * unit**2 / loop.mass_unit_kg, dtype=np.complex128)
