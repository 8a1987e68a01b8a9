"""Characteristic functions of the substructured loop: the one place where they are written.

Every loop here has the form "MSD polynomial + delayed beam-tip dynamic stiffness":

    h(s; tau) = P(s) + Z(s) exp(-s tau),     P(s) = s^2 + 2 zeta s + kappa^2,

in the equation's own time unit (t~ = omega_0 t). ``Z(s)`` is the dynamic stiffness of the beam tip
(force per unit prescribed tip displacement, in MSD units M omega_0^2):

* single mode (eq. 2.6): ``Z(s) = mu* s^2 + v`` (v = mu* beta_1^4 for the physical beam);
* n-mode beam with prescribed tip displacement (eq. 2.4 rewritten as a constrained, well-posed
  system, see docs/theory.md): ``Z(s) = mu / G(s)``, ``G(s) = sum_k u_k(1)^2 / (s^2 + beta_k^4)``.
  For n = 1 this is ``mu / u_1(1)^2 (s^2 + beta_1^4)``, i.e. eq. 2.6.

Large |s|: ``Z(s) / s^2 -> mu*_eff`` (``mu*`` single mode, ``mu / sum u_k(1)^2`` n modes), so the
equation is of neutral type and its roots accumulate along Re s = ln|mu*_eff| / tau.

Each loop also gives the first-order neutral state-space form

    d/dt [X(t) - D X(t - tau)] = A0 X(t) + A1 X(t - tau)

used by the Chebyshev collocation of the infinitesimal generator (stability.py).

``CompensatedLoop`` is a loop whose transfer system also predicts and lags (rtds_core.compensation):
exp(-s tau) becomes E(s) = exp(-s tau) C(s) A(s), C(s) = sum_j a_j exp(-s j Delta) (polynomial forward
prediction), A(s) = 1 / (1 + s T) (first-order actuator lag), i.e. a loop with the n + 1 delays tau + j Delta.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from rtds_core.beam_modes import clamped_free_eigenvalues, tip_values
from rtds_core.linear_loop import LinearLoop
from rtds_core.validation import checked_number

ComplexArray = npt.NDArray[np.complex128]
FloatArray = npt.NDArray[np.float64]
BETA_1_POW4: float = float(clamped_free_eigenvalues(1)[0] ** 4)




class Loop(Protocol):
    """What the stability code needs from a loop model (single- or multi-mode)."""

    @property
    def zeta(self) -> float: ...

    @property
    def kappa(self) -> float: ...

    @property
    def neutral_coefficient(self) -> float: ...

    def delayed_stiffness(self, s: npt.ArrayLike) -> ComplexArray: ...

    def delayed_stiffness_derivative(self, s: npt.ArrayLike) -> ComplexArray: ...

    def characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray: ...

    def characteristic_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray: ...

    def state_space(self) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def msd_polynomial(s: npt.ArrayLike, zeta: float, kappa: float) -> ComplexArray:
    """P(s) = s^2 + 2 zeta s + kappa^2 (the numerical MSD, in MSD units)."""
    z = np.asarray(s, dtype=np.complex128)
    return z * z + 2.0 * zeta * z + kappa * kappa


@dataclass(frozen=True)
class SingleModeLoop:
    """Eq. (2.6): q'' + 2 zeta q' + kappa^2 q + mu* q''(t - tau) + v q(t - tau) = forcing.

    Attributes are nondimensional (time unit 1 / omega_0). ``v`` defaults to ``mu* beta_1^4``.
    """

    zeta: float
    kappa: float
    mu_star: float
    v: float = field(default=float("nan"))

    def __post_init__(self) -> None:
        for name in ("zeta", "kappa", "mu_star"):
            checked_number(name, getattr(self, name))
        if np.isnan(self.v):
            object.__setattr__(self, "v", self.mu_star * BETA_1_POW4)
        checked_number("v", self.v)
        if self.kappa <= 0.0:
            raise ValueError(f"kappa must be > 0, got {self.kappa}")

    @property
    def neutral_coefficient(self) -> float:
        """lim Z(s)/s^2 = mu*."""
        return self.mu_star

    def delayed_stiffness(self, s: npt.ArrayLike) -> ComplexArray:
        z = np.asarray(s, dtype=np.complex128)
        return self.mu_star * z * z + self.v

    def delayed_stiffness_derivative(self, s: npt.ArrayLike) -> ComplexArray:
        return 2.0 * self.mu_star * np.asarray(s, dtype=np.complex128)

    def characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """h(s) = s^2 + 2 zeta s + kappa^2 + (mu* s^2 + v) exp(-s tau)."""
        z = np.asarray(s, dtype=np.complex128)
        return msd_polynomial(z, self.zeta, self.kappa) + self.delayed_stiffness(z) * np.exp(-z * delay)

    def characteristic_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """dh/ds = 2 s + 2 zeta + (2 mu* s - tau (mu* s^2 + v)) exp(-s tau)."""
        z = np.asarray(s, dtype=np.complex128)
        zs = self.delayed_stiffness(z)
        return 2.0 * z + 2.0 * self.zeta + (self.delayed_stiffness_derivative(z) - delay * zs) * np.exp(-z * delay)

    def state_space(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(D, A0, A1) for X = (q, q')."""
        d = np.array([[0.0, 0.0], [0.0, -self.mu_star]])
        a0 = np.array([[0.0, 1.0], [-self.kappa**2, -2.0 * self.zeta]])
        a1 = np.array([[0.0, 0.0], [-self.v, 0.0]])
        return d, a0, a1


@dataclass(frozen=True)
class MultiModeLoop:
    """n-mode beam (clamped-free, undamped) whose tip displacement is prescribed, coupled to the MSD.

    ``mu`` is the beam-to-MSD mass ratio m L / M (not mu*). The beam's modal coordinates obey
    mu (q_k'' + beta_k^4 q_k) = u_k(1) P with the constraint sum_k u_k(1) q_k = x(t - tau); P is the tip
    force the actuator applies, and the MSD sees -P. See docs/theory.md for the derivation.
    """

    zeta: float
    kappa: float
    mu: float
    mode_count: int

    def __post_init__(self) -> None:
        for name in ("zeta", "kappa", "mu"):
            checked_number(name, getattr(self, name))
        if self.mode_count < 1:
            raise ValueError(f"mode_count must be >= 1, got {self.mode_count}")
        if self.kappa <= 0.0:
            raise ValueError(f"kappa must be > 0, got {self.kappa}")

    @property
    def betas(self) -> FloatArray:
        return clamped_free_eigenvalues(self.mode_count)

    @property
    def tips(self) -> FloatArray:
        return tip_values(self.mode_count)

    @property
    def neutral_coefficient(self) -> float:
        """lim Z(s)/s^2 = mu / sum_k u_k(1)^2 (= mu / (4 n))."""
        return float(self.mu / np.sum(self.tips**2))

    def compliance(self, s: npt.ArrayLike) -> ComplexArray:
        """G(s) = sum_k u_k(1)^2 / (s^2 + beta_k^4): tip displacement per unit tip force, times mu."""
        z = np.asarray(s, dtype=np.complex128)[..., None]
        return np.asarray(np.sum(self.tips**2 / (z * z + self.betas**4), axis=-1), dtype=np.complex128)

    def _compliance_derivative(self, s: npt.ArrayLike) -> ComplexArray:
        z = np.asarray(s, dtype=np.complex128)[..., None]
        return np.asarray(np.sum(-2.0 * z * self.tips**2 / (z * z + self.betas**4) ** 2, axis=-1), dtype=np.complex128)

    def delayed_stiffness(self, s: npt.ArrayLike) -> ComplexArray:
        return self.mu / self.compliance(s)

    def delayed_stiffness_derivative(self, s: npt.ArrayLike) -> ComplexArray:
        g = self.compliance(s)
        return -self.mu * self._compliance_derivative(s) / (g * g)

    def characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """G(s) P(s) + mu exp(-s tau): zeros are the loop's roots; finite where Z(s) has poles."""
        z = np.asarray(s, dtype=np.complex128)
        return self.compliance(z) * msd_polynomial(z, self.zeta, self.kappa) + self.mu * np.exp(-z * delay)

    def characteristic_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        z = np.asarray(s, dtype=np.complex128)
        p = msd_polynomial(z, self.zeta, self.kappa)
        return (
            self._compliance_derivative(z) * p
            + self.compliance(z) * (2.0 * z + 2.0 * self.zeta)
            - delay * self.mu * np.exp(-z * delay)
        )

    def state_space(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(D, A0, A1) for X = (x, x', r, r'), r: beam coordinates orthogonal to the tip constraint."""
        n = self.mode_count
        b = self.tips
        lam = np.diag(self.betas**4)
        s_sum = float(b @ b)
        # Orthonormal basis Q of the complement of b (n x (n-1)).
        full_q, _ = np.linalg.qr(np.column_stack([b, np.eye(n)[:, : n - 1]]) if n > 1 else b[:, None])
        q_basis = full_q[:, 1:n]
        m = n - 1
        dim = 2 + 2 * m
        d = np.zeros((dim, dim))
        a0 = np.zeros((dim, dim))
        a1 = np.zeros((dim, dim))
        d[1, 1] = -self.mu / s_sum
        a0[0, 1] = 1.0
        a0[1, 0] = -self.kappa**2
        a0[1, 1] = -2.0 * self.zeta
        a1[1, 0] = -self.mu * float(b @ lam @ b) / s_sum**2
        if m:
            a0[1, 2 : 2 + m] = -self.mu / s_sum * (b @ lam @ q_basis)
            a0[2 : 2 + m, 2 + m :] = np.eye(m)
            a0[2 + m :, 2 : 2 + m] = -(q_basis.T @ lam @ q_basis)
            a1[2 + m :, 0] = -(q_basis.T @ lam @ b) / s_sum
        return d, a0, a1


@dataclass(frozen=True)
class CompensatedLoop:
    """A single-mode (eq. 2.6) or n-mode loop whose transfer system predicts and lags (compensation.py):

        h(s) = (1 + s T) P(s) + Z(s) exp(-s tau) C(s),    C(s) = sum_j a_j exp(-s j Delta)

    (``base`` single mode; n modes: (1 + s T) G(s) P(s) + mu exp(-s tau) C(s)), i.e. the loop's
    characteristic function times (1 + s T), which has the same zeros and no pole at s = -1 / T.
    ``prediction_weights`` a_j (``compensation.extrapolation_weights``), ``point_spacing`` Delta and the lag
    ``actuator_time_constant`` T (0: none) are in the equation's time unit. With T > 0 the loop is retarded
    (the lag removes the acceleration feed-through); with T = 0 it is neutral with the difference operator
    1 + mu* sum_j a_j exp(-s (tau + j Delta)), strongly stable iff mu* sum_j |a_j| < 1
    (``neutral_coefficient``; Hale and Verduyn Lunel, Introduction to Functional Differential Equations, 1993,
    section 9.6). The lag is modelled for the single-mode base only.

    Instead of the first-order lag, a second-order servo A(s) = w^2 / (s^2 + 2 zeta_a w s + w^2)
    (``servo_natural_frequency`` w > 0, rad per time unit, ``servo_damping_ratio`` zeta_a): (1 + s T) above
    becomes D(s) = 1 + 2 zeta_a s / w + s^2 / w^2 (``actuator_denominator``).
    """

    base: SingleModeLoop | MultiModeLoop | LinearLoop
    prediction_weights: tuple[float, ...] = (1.0,)
    point_spacing: float = 1.0
    actuator_time_constant: float = 0.0
    servo_natural_frequency: float = 0.0
    servo_damping_ratio: float = 0.0

    def __post_init__(self) -> None:
        if not self.prediction_weights:
            raise ValueError("prediction_weights must not be empty")
        for weight in self.prediction_weights:
            checked_number("prediction weight", weight)
        checked_number("point_spacing", self.point_spacing, positive=True)
        checked_number("actuator_time_constant", self.actuator_time_constant, non_negative=True)
        checked_number("servo_natural_frequency", self.servo_natural_frequency, non_negative=True)
        checked_number("servo_damping_ratio", self.servo_damping_ratio, non_negative=True)
        if self.actuator_time_constant > 0.0 and self.servo_natural_frequency > 0.0:
            raise ValueError("give either actuator_time_constant (first-order lag) or servo_natural_frequency")
        if self.has_actuator and isinstance(self.base, MultiModeLoop):
            raise ValueError("actuator dynamics are modelled for the single-mode beam only")
        if self.servo_natural_frequency > 0.0 and isinstance(self.base, LinearLoop):
            raise ValueError("the second-order servo is modelled for the MSD only (an n-DOF model: the first-order "
                             "lag)")

    @property
    def has_actuator(self) -> bool:
        return self.actuator_time_constant > 0.0 or self.servo_natural_frequency > 0.0

    @property
    def denominator_coefficients(self) -> tuple[float, float, float]:
        """(d0, d1, d2) of D(s) = d0 + d1 s + d2 s^2 = 1 / A(s): (1, T, 0), (1, 2 zeta_a / w, 1 / w^2), (1, 0, 0)."""
        if self.servo_natural_frequency > 0.0:
            w = self.servo_natural_frequency
            return 1.0, 2.0 * self.servo_damping_ratio / w, 1.0 / (w * w)
        return 1.0, self.actuator_time_constant, 0.0

    def actuator_denominator(self, s: npt.ArrayLike) -> ComplexArray:
        """D(s) = 1 / A(s)."""
        z = np.asarray(s, dtype=np.complex128)
        d0, d1, d2 = self.denominator_coefficients
        return d0 + z * (d1 + z * d2)

    def response(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """X(s) / forcing(s) = 1 / (P + Z E) = D / h: the MSD's response to its forcing (x alpha*)."""
        return self.actuator_denominator(s) / self.characteristic(s, delay)

    @property
    def zeta(self) -> float:
        assert not isinstance(self.base, LinearLoop)
        return self.base.zeta

    @property
    def kappa(self) -> float:
        assert not isinstance(self.base, LinearLoop)
        return self.base.kappa

    @property
    def neutral_coefficient(self) -> float:
        """mu*_eff sum_j |a_j| (no actuator dynamics; its strong-stability margin), 0 with a lag or a servo
        (retarded)."""
        if self.has_actuator:
            return 0.0
        return float(self.base.neutral_coefficient * np.sum(np.abs(self.prediction_weights)))

    def delays(self, delay: float) -> FloatArray:
        """tau + j Delta, j = 0..n."""
        return np.asarray(delay + self.point_spacing * np.arange(len(self.prediction_weights)), dtype=np.float64)

    def _predictor(self, z: ComplexArray) -> tuple[ComplexArray, ComplexArray]:
        """C(s) and C'(s)."""
        lags = self.point_spacing * np.arange(len(self.prediction_weights))
        terms = np.asarray(self.prediction_weights) * np.exp(-z[..., None] * lags)
        return np.sum(terms, axis=-1), np.sum(-lags * terms, axis=-1)

    def _parts(self, z: ComplexArray) -> tuple[ComplexArray, ComplexArray, ComplexArray, ComplexArray]:
        """(f0, f0', f1, f1') with h = (1 + s T) f0 + f1 exp(-s tau) C(s) (f0 = P, f1 = Z, or G P and mu; an n-DOF
        base: 1 and Z_P G_N, its receptance form)."""
        base = self.base
        if isinstance(base, LinearLoop):
            zp, dzp = base.tip_stiffness_of(z)
            g, dg = base.receptance(z)
            return np.ones_like(z), np.zeros_like(z), zp * g, dzp * g + zp * dg
        p = msd_polynomial(z, base.zeta, base.kappa)
        dp = 2.0 * z + 2.0 * base.zeta
        if isinstance(base, MultiModeLoop):
            g = base.compliance(z)
            return g * p, base._compliance_derivative(z) * p + g * dp, np.full_like(z, base.mu), np.zeros_like(z)
        return p, dp, base.delayed_stiffness(z), base.delayed_stiffness_derivative(z)

    def characteristic(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        z = np.asarray(s, dtype=np.complex128)
        f0, _, f1, _ = self._parts(z)
        c, _ = self._predictor(z)
        return self.actuator_denominator(z) * f0 + f1 * np.exp(-z * delay) * c

    def characteristic_derivative(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        z = np.asarray(s, dtype=np.complex128)
        _, d1, d2 = self.denominator_coefficients
        f0, df0, f1, df1 = self._parts(z)
        c, dc = self._predictor(z)
        e = np.exp(-z * delay)
        return (d1 + 2.0 * d2 * z) * f0 + self.actuator_denominator(z) * df0 + (df1 * c + f1 * (dc - delay * c)) * e

    def transfer(self, s: npt.ArrayLike, delay: float) -> ComplexArray:
        """E(s) = exp(-s tau) C(s) A(s): actuator displacement per unit MSD command."""
        z = np.asarray(s, dtype=np.complex128)
        c, _ = self._predictor(z)
        return np.exp(-z * delay) * c / self.actuator_denominator(z)

    def _linear_lag_state_space(self, taus: FloatArray, weights: tuple[float, ...],
                                t: float) -> tuple[FloatArray, list[tuple[float, FloatArray, FloatArray]]]:
        """``delayed_state_space`` of an n-DOF base with the first-order lag, X = (the base's state, x_a): the beam's
        tip follows x_a (T x_a' + x_a = sum_j a_j u_j, u_j = u(t - tau_j)), so x_a' = (sum_j a_j u_j - x_a) / T and
        x_a'' = x_a / T^2 + sum_j a_j (u'_j / T - u_j / T^2) replace u(t - tau) and its derivatives in the tip force
        F = m_b x_a'' + c_b x_a' + k_b x_a + g_c x_f' + g_k x_f and in the free DOFs' motion (TipCoupling):
        retarded (no delayed second derivative)."""
        base = self.base
        assert isinstance(base, LinearLoop)
        n, i = base.size, base.interface
        tip = base.tip.coupling()
        column = np.linalg.solve(base.mass, base.interface_vector)  # M^-1 b
        _, plain, _ = base.state_space()
        inner = plain.shape[0]  # 2n + 2f
        rates = slice(2 * n + (inner - 2 * n) // 2, inner)  # x_f' (empty for the single mode)
        dim = inner + 1
        a0 = np.zeros((dim, dim))
        a0[:inner, :inner] = plain
        # (x_a, u_j, u'_j) coefficients of x_a'' and x_a' (per unit weight a_j)
        acceleration = np.array([1.0 / t**2, -1.0 / t**2, 1.0 / t])
        velocity = np.array([-1.0 / t, 1.0 / t, 0.0])
        force = tip.mass * acceleration + tip.damping * velocity + tip.stiffness * np.array([1.0, 0.0, 0.0])
        free = -(np.outer(tip.drive[:, 0], acceleration) + np.outer(tip.drive[:, 1], velocity)
                 + np.outer(tip.drive[:, 2], [1.0, 0.0, 0.0]))  # x_f'' terms, (f, 3)
        a0[n:2 * n, inner] = -force[0] * column
        a0[rates, inner] = free[:, 0]
        a0[inner, inner] = -1.0 / t
        delayed = np.zeros((dim, dim))
        delayed[n:2 * n, i] = -force[1] * column
        delayed[n:2 * n, n + i] = -force[2] * column
        delayed[rates, i] = free[:, 1]
        delayed[rates, n + i] = free[:, 2]
        delayed[inner, i] = 1.0 / t
        return a0, [(float(tau), np.zeros((dim, dim)), w * delayed) for tau, w in zip(taus, weights, strict=True)]

    def delayed_state_space(self, delay: float) -> tuple[FloatArray, list[tuple[float, FloatArray, FloatArray]]]:
        """(A0, [(tau_j, D_j, A_j)]) of d/dt [X - sum_j D_j X(t - tau_j)] = A0 X + sum_j A_j X(t - tau_j).

        No lag: the base's (D, A0, A1) with D_j = a_j D, A_j = a_j A1. Lag (single mode), X = (q, q', x_a):
        q'' = -kappa^2 q - 2 zeta q' - (v + mu*/T^2) x_a + sum_j a_j (mu*/T^2 q_j - mu*/T q'_j),
        x_a' = (sum_j a_j q_j - x_a) / T, q_j = q(t - tau_j); from mu* x_a'' + v x_a with T x_a' + x_a = u.
        """
        taus = self.delays(delay)
        weights = self.prediction_weights
        t = self.actuator_time_constant
        if not self.has_actuator:
            d, a0, a1 = self.base.state_space()
            return a0, [(float(tau), w * d, w * a1) for tau, w in zip(taus, weights, strict=True)]
        if isinstance(self.base, LinearLoop):
            return self._linear_lag_state_space(taus, weights, t)
        base = self.base
        assert isinstance(base, SingleModeLoop)
        mu = base.mu_star
        if self.servo_natural_frequency > 0.0:
            # X = (q, q', x_a, x_a'): x_a'' = (u - x_a - d1 x_a') / d2, mu* x_a'' + v x_a in the MSD
            _, d1, d2 = self.denominator_coefficients
            a0 = np.array([[0.0, 1.0, 0.0, 0.0],
                           [-base.kappa**2, -2.0 * base.zeta, mu / d2 - base.v, mu * d1 / d2],
                           [0.0, 0.0, 0.0, 1.0],
                           [0.0, 0.0, -1.0 / d2, -d1 / d2]])
            a1 = np.zeros((4, 4))
            a1[1, 0] = -mu / d2
            a1[3, 0] = 1.0 / d2
            return a0, [(float(tau), np.zeros((4, 4)), w * a1) for tau, w in zip(taus, weights, strict=True)]
        a0 = np.array([[0.0, 1.0, 0.0],
                       [-base.kappa**2, -2.0 * base.zeta, -(base.v + mu / t**2)],
                       [0.0, 0.0, -1.0 / t]])
        a1 = np.array([[0.0, 0.0, 0.0], [mu / t**2, -mu / t, 0.0], [1.0 / t, 0.0, 0.0]])
        return a0, [(float(tau), np.zeros((3, 3)), w * a1) for tau, w in zip(taus, weights, strict=True)]
