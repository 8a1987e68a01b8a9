"""Stability of the neutral delay loop h(s; tau) = P(s) + Z(s) exp(-s tau) (see characteristic.py).

Corrected formulas (derivation in docs/theory.md; the paper's (4.1) and its delay formula are wrong):

* Crossing frequencies. s = i psi is a root iff |P(i psi)| = |Z(i psi)|. For the single mode,
  with w = psi^2,
      (1 - mu*^2) w^2 + (4 zeta^2 - 2 kappa^2 + 2 mu* v) w + (kappa^4 - v^2) = 0,
      w_pm = [(kappa^2 - 2 zeta^2 - mu* v) pm sqrt((kappa^2 - 2 zeta^2 - mu* v)^2 - (1 - mu*^2)(kappa^4 - v^2))]
             / (1 - mu*^2),
  and psi_pm = sqrt(w_pm) for each real positive w_pm (the paper prints psi for psi^2, kappa for kappa^2,
  and the opposite sign of (2 zeta^2 - kappa^2)).
* Critical delays. exp(-i psi tau) = -P(i psi) / Z(i psi), i.e. for the single mode
      cos(psi tau) = (psi^2 - kappa^2) / (v - mu* psi^2),   sin(psi tau) = 2 zeta psi / (v - mu* psi^2),
  so psi tau = theta + 2 pi n, theta = atan2(sin, cos) in [0, 2 pi), n = 0, 1, 2, ... The sine condition
  picks the branch (the paper's "arccos(...) pm 2 pi n, n >= 1" loses both the n = 0 branch and the sign).
* Direction: sign Re(ds/dtau) = sign Re(-(dh/dtau)/(dh/ds)) at s = i psi.

The rightmost roots at one delay come from a Chebyshev collocation of the infinitesimal generator of
the neutral equation (generalised eigenproblem, sound for neutral type) refined by Newton on h. A
``CompensatedLoop`` (forward prediction, actuator lag) has several delays tau + j Delta: the same collocation
on [-max delay, 0], with each delayed state read from the collocation polynomial (barycentric interpolation).
All roots with Re s >= 0 lie in the disk |s| <= R of ``right_half_plane_root_bound``; the collocation
degree is chosen to resolve that disk, and an argument-principle count is available as a check.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from rtds_core.characteristic import (
    BETA_1_POW4,
    CompensatedLoop,
    Loop,
    MultiModeLoop,
    SingleModeLoop,
    msd_polynomial,
)
from rtds_core.linear_loop import LinearLoop

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
Direction = Literal["destabilising", "stabilising"]
#: a plain loop, one whose transfer system predicts and lags, or an n-DOF numerical substructure's
AnyLoop = Loop | CompensatedLoop | LinearLoop
#: the loops whose crossings ``crossings`` finds
CrossingLoop = Loop | LinearLoop


def _require_neutral_well_posed(loop: AnyLoop) -> None:
    if isinstance(loop, CompensatedLoop):
        _require_neutral_well_posed(loop.base)
        if loop.neutral_coefficient >= 1.0:
            raise ValueError(
                f"the compensated loop's neutral gain mu* sum|a_j| = {loop.neutral_coefficient:g} is >= 1 without an "
                "actuator lag: its difference operator is not strongly stable (the prediction amplifies the "
                "acceleration feed-through at high frequency); add a lag or lower the order or horizon")
        return
    if abs(loop.neutral_coefficient) >= 1.0:
        raise ValueError(
            f"mu_star must satisfy |mu_star| < 1 (got neutral coefficient {loop.neutral_coefficient:g}): the neutral "
            "spectrum then reaches the right half-plane and the loop is unstable for every delay"
        )


# --- crossings -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Crossing:
    """A pair of roots +-i psi crossing the imaginary axis at ``delay`` (equation time unit)."""

    delay: float
    angular_frequency: float
    direction: Direction
    branch: int  # n in psi tau = theta + 2 pi n


def single_mode_crossing_frequencies(loop: SingleModeLoop) -> FloatArray:
    """Positive crossing frequencies psi (sorted) of eq. (2.6) from the corrected closed form."""
    _require_neutral_well_posed(loop)
    a = 1.0 - loop.mu_star**2
    half_b = loop.kappa**2 - 2.0 * loop.zeta**2 - loop.mu_star * loop.v  # -b/2
    c = loop.kappa**4 - loop.v**2
    discriminant = half_b**2 - a * c
    if discriminant < 0.0:
        return np.empty(0)
    root = math.sqrt(discriminant)
    ws = [(half_b + root) / a, (half_b - root) / a]
    return np.array(sorted(math.sqrt(w) for w in ws if w > 0.0))


def _squared_modulus_mismatch(loop: Loop, psi: float) -> float:
    """|P(i psi)|^2 G(i psi)^2 - mu^2 (multi-mode) or |P|^2 - |Z|^2 (single mode): zero at crossings."""
    s = 1j * psi
    p = complex(msd_polynomial(s, loop.zeta, loop.kappa))
    if isinstance(loop, MultiModeLoop):
        g = float(np.real(loop.compliance(s)))
        return abs(p) ** 2 * g * g - loop.mu**2
    return abs(p) ** 2 - abs(complex(loop.delayed_stiffness(s))) ** 2


def crossing_frequency_bound(loop: Loop) -> float:
    """psi above which |P(i psi)| > |Z(i psi)| (no crossings): from |P| >= psi^2 - kappa^2 and the
    asymptotic Z ~ mu*_eff psi^2 + O(1); evaluated generously and checked numerically by callers."""
    mu_eff = abs(loop.neutral_coefficient)
    z0 = abs(complex(loop.delayed_stiffness(0.0))) if not isinstance(loop, MultiModeLoop) else 0.0
    base = math.sqrt((loop.kappa**2 + z0) / (1.0 - mu_eff)) + 1.0
    if isinstance(loop, MultiModeLoop):
        base = max(base, float(loop.betas[-1] ** 2) * 2.0 + 2.0)
    return 4.0 * base


def crossing_frequencies(loop: CrossingLoop, samples: int = 20000) -> FloatArray:
    """Positive crossing frequencies psi of any loop, by bracketing |P| = |Z| on a fine grid (sorted).

    For the single mode this reproduces ``single_mode_crossing_frequencies`` (tested); it is the
    method used for the multi-mode loop, whose Z(i psi) = mu / G(i psi) has poles. An n-DOF loop:
    |Z_P G_N| = 1 (``LinearLoop.crossing_frequencies``).
    """
    from scipy.optimize import brentq  # (as in LinearLoop.crossing_frequencies)

    _require_neutral_well_posed(loop)
    if isinstance(loop, LinearLoop):
        return loop.crossing_frequencies()
    if isinstance(loop, SingleModeLoop):
        return single_mode_crossing_frequencies(loop)
    top = crossing_frequency_bound(loop)
    grid = np.linspace(1e-9, top, samples)
    values = np.array([_squared_modulus_mismatch(loop, float(p)) for p in grid])
    found: list[float] = []
    for left, right, f_left, f_right in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if np.isfinite(f_left) and np.isfinite(f_right) and f_left * f_right < 0.0:
            root = float(brentq(lambda p: _squared_modulus_mismatch(loop, p), left, right, xtol=1e-15, rtol=1e-15))
            # Reject sign changes across poles of G (there the mismatch jumps, it does not vanish).
            if abs(_squared_modulus_mismatch(loop, root)) < 1e-6 * (1.0 + abs(f_left) + abs(f_right)):
                found.append(root)
    return np.array(found)


def crossing_phase(loop: CrossingLoop, psi: float) -> float:
    """theta in [0, 2 pi) with exp(-i theta) = -P(i psi) / Z(i psi) (n-DOF: -1 / (Z_P G_N)): the n = 0 value of
    psi tau."""
    s = 1j * psi
    if isinstance(loop, LinearLoop):
        ratio = -1.0 / complex(loop.loop_gain(s))
    else:
        ratio = -complex(msd_polynomial(s, loop.zeta, loop.kappa)) / complex(loop.delayed_stiffness(s))
    # exp(-i theta) = ratio  =>  theta = -arg(ratio)
    return float(np.mod(-np.angle(ratio), 2.0 * np.pi))


def root_velocity(loop: CrossingLoop, root: complex, delay: float) -> complex:
    """ds/dtau along a root branch: -(dh/dtau) / (dh/ds), with dh/dtau = -s Z(s) exp(-s tau)."""
    if isinstance(loop, LinearLoop):
        return complex(-complex(loop.characteristic_delay_derivative(root, delay))
                       / complex(loop.characteristic_derivative(root, delay)))
    dh_dtau = -root * complex(loop.delayed_stiffness(root)) * complex(np.exp(-root * delay))
    scale = 1.0
    if isinstance(loop, MultiModeLoop):  # characteristic() is G(s) h(s): same zeros, scale dh/dtau by G
        scale = complex(loop.compliance(root))  # type: ignore[assignment]
    return complex(-(scale * dh_dtau) / complex(loop.characteristic_derivative(root, delay)))


def crossings(loop: CrossingLoop, max_delay: float) -> list[Crossing]:
    """All imaginary-axis crossings with 0 < delay <= max_delay, sorted by delay, with direction."""
    if not (math.isfinite(max_delay) and max_delay > 0.0):
        raise ValueError(f"max_delay must be a finite number > 0, got {max_delay!r}")
    result: list[Crossing] = []
    for psi in crossing_frequencies(loop):
        theta = crossing_phase(loop, float(psi))
        branch = 0
        while True:
            delay = (theta + 2.0 * math.pi * branch) / psi
            if delay > max_delay:
                break
            if delay > 0.0:
                velocity = root_velocity(loop, 1j * float(psi), delay)
                direction: Direction = "destabilising" if velocity.real > 0.0 else "stabilising"
                result.append(Crossing(float(delay), float(psi), direction, branch))
            branch += 1
    result.sort(key=lambda c: c.delay)
    return result


# --- roots ---------------------------------------------------------------------------------


def right_half_plane_root_bound(loop: AnyLoop) -> float:
    """R such that every root with Re s >= 0 has |s| <= R.

    Single mode: for Re s >= 0, |exp(-s tau)| <= 1, so |s^2 + 2 zeta s + kappa^2| <= mu*|s|^2 + |v|,
    and |s|^2 - 2|zeta||s| - kappa^2 <= |mu*||s|^2 + |v| gives the bound. Multi mode: a generous
    bound from the large-|s| behaviour of Z, checked in tests by an argument-principle count.
    """
    if isinstance(loop, CompensatedLoop):
        return _compensated_root_bound(loop)
    if isinstance(loop, LinearLoop):
        return loop.root_bound()
    mu = abs(loop.neutral_coefficient)
    if isinstance(loop, SingleModeLoop):
        a = 1.0 - mu
        b = 2.0 * abs(loop.zeta)
        c = loop.kappa**2 + abs(loop.v)
        return (b + math.sqrt(b * b + 4.0 * a * c)) / (2.0 * a)
    return crossing_frequency_bound(loop)


def _compensated_root_bound(loop: CompensatedLoop) -> float:
    """R with every root of Re s >= 0 in |s| <= R. For Re s >= 0: |exp(-s tau) C(s)| <= S = sum|a_j| and
    |1 + s T| >= max(1, T |s|), so a root needs max(1, T r)(r^2 - 2 zeta r - kappa^2) <= S (mu* r^2 + |v|)
    (single mode; n modes: the base's bound times sqrt(S), generous, checked by the argument principle); a servo
    D(s) = 1 + 2 zeta_a s / w + s^2 / w^2 has |D| >= r^2 / w^2 - 2 zeta_a r / w - 1.
    The inequality is scanned on a fine geometric grid of r up to 1e7."""
    gain = float(np.sum(np.abs(loop.prediction_weights)))
    base = loop.base
    if isinstance(base, LinearLoop):  # the prediction and the first-order lag (CompensatedLoop allows no servo)
        return base.root_bound(gain, loop.actuator_time_constant)
    if not isinstance(base, SingleModeLoop):
        return right_half_plane_root_bound(base) * math.sqrt(max(gain, 1.0))
    r = np.geomspace(1e-3, 1e7, 20000)
    if loop.servo_natural_frequency > 0.0:  # |D(s)| >= r^2 / w^2 - 2 zeta_a r / w - 1 (and >= 0)
        w = loop.servo_natural_frequency
        lag = np.maximum(0.0, (r / w) ** 2 - 2.0 * loop.servo_damping_ratio * r / w - 1.0)
    else:
        lag = np.maximum(1.0, loop.actuator_time_constant * r)
    msd_lower = r * r - 2.0 * abs(base.zeta) * r - base.kappa**2
    possible = lag * msd_lower <= gain * (abs(base.mu_star) * r * r + abs(base.v))
    if possible[-1]:
        raise ValueError("no bound on right-half-plane roots (neutral gain >= 1 without a lag)")
    last = int(np.flatnonzero(possible)[-1]) if possible.any() else 0
    return float(r[min(last + 1, r.size - 1)])


@functools.lru_cache(maxsize=64)
def _chebyshev_differentiation(n: int) -> tuple[FloatArray, FloatArray]:
    """Nodes x_j = cos(pi j / n), j = 0..n, and the differentiation matrix (Trefethen, Spectral Methods)."""
    j = np.arange(n + 1)
    x = np.cos(np.pi * j / n)
    c = np.ones(n + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** j
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
    d -= np.diag(d.sum(axis=1))
    return x, d


#: the largest collocation degree ``collocation_degree`` chooses
MAX_COLLOCATION_DEGREE = 160


def _needed_degree(loop: AnyLoop, delay: float, radius: float | None = None) -> int:
    """The Chebyshev degree that resolves all roots with |s| <= R (about R tau / 2 oscillations; tau the longest
    delay), uncapped; ``radius`` is R when the caller has it."""
    radius = right_half_plane_root_bound(loop) if radius is None else radius
    longest = float(loop.delays(delay)[-1]) if isinstance(loop, CompensatedLoop) else delay
    return int(max(16, math.ceil(1.2 * radius * longest + 14)))


def collocation_degree(loop: AnyLoop, delay: float) -> int:
    """Chebyshev degree N that resolves all roots with |s| <= R (about R tau / 2 oscillations) and more
    (tau: the longest delay; at most MAX_COLLOCATION_DEGREE)."""
    return min(MAX_COLLOCATION_DEGREE, _needed_degree(loop, delay))


def _interpolation_row(nodes: FloatArray, x: float) -> FloatArray:
    """Values at x of the Lagrange basis on the Chebyshev points ``nodes`` (barycentric formula), shape (N+1,)."""
    n = nodes.size - 1
    weights = (-1.0) ** np.arange(n + 1)
    weights[0] *= 0.5
    weights[-1] *= 0.5
    gaps = x - nodes
    exact = np.flatnonzero(np.abs(gaps) < 1e-14)
    if exact.size:
        row = np.zeros(n + 1)
        row[exact[0]] = 1.0
        return row
    terms = weights / gaps
    return np.asarray(terms / terms.sum(), dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _history_rows(degree: int, k: int) -> tuple[FloatArray, FloatArray]:
    """(kron(D_N[1:, :1], I_k), kron(D_N[1:, 1:], I_k)) on the reference interval [-1, 1]: the history rows of
    ``_collocation_eigenvalues`` (cached; scaled by 2 / tau_max there)."""
    _, diff = _chebyshev_differentiation(degree)
    eye = np.eye(k)
    return (np.asarray(np.kron(diff[1:, :1], eye), dtype=np.float64),
            np.asarray(np.kron(diff[1:, 1:], eye), dtype=np.float64))


def _collocation_eigenvalues(a0: FloatArray, terms: list[tuple[float, FloatArray, FloatArray]],
                             degree: int) -> ComplexArray:
    """Eigenvalues of the Chebyshev collocation of the infinitesimal generator of
    d/dt [X - sum_j D_j X(t - tau_j)] = A0 X + sum_j A_j X(t - tau_j) on [-tau_max, 0].

    Only the delayed components w = S X are kept in the history (those of X that some D_j or A_j reads: the
    interface's (u, u') of an n-DOF loop, all of a single-mode one): unknowns X(0) (dim) and w at the Chebyshev
    nodes theta_1..theta_N, w(0) = S X(0). Rows 1..N: lambda w_j = (D_N w)_j; row 0 is the neutral splicing
    condition lambda (X(0) - sum_j D_j X(-tau_j)) = A0 X(0) + sum_j A_j X(-tau_j), w(-tau_j) read from the
    collocation polynomial. The eigenfunctions exp(lambda theta) v are those of the full history, so the
    eigenvalues are; the matrix has dim + k N rows instead of dim (N + 1). The problem A v = lambda B v has B = I
    outside block row 0, so B^-1 A is A with block row 0 replaced by B00^-1 (A_0 - B01 A_rest): a standard
    eigenproblem."""
    dim = a0.shape[0]
    read = np.zeros(dim, dtype=bool)
    for _, d_j, a_j in terms:
        read |= np.any(d_j != 0.0, axis=0) | np.any(a_j != 0.0, axis=0)
    every = bool(read.all())  # a single-mode loop: every component is delayed, S = I
    used = np.flatnonzero(read)
    k = used.size
    tau_max = max(tau for tau, _, _ in terms)
    nodes, _ = _chebyshev_differentiation(degree)
    first, rest = _history_rows(degree, k)
    size = dim + k * degree
    big = np.empty((size, size))  # block row 0 is zeroed below; the history rows are written whole
    scale = 2.0 / tau_max  # theta = tau_max (x - 1) / 2: d/dtheta = (2 / tau_max) d/dx
    if every:
        np.multiply(first, scale, out=big[dim:, :dim])
    else:
        big[dim:, :dim] = 0.0
        big[dim:, used] = scale * first  # w(0) = S X(0)
    np.multiply(rest, scale, out=big[dim:, dim:])
    big[:dim, :] = 0.0
    big[:dim, :dim] = a0
    lhs_row = np.zeros((dim, size))
    lhs_row[:, :dim] = np.eye(dim)
    history_a = big[:dim, dim:].reshape(dim, degree, k)  # views: block j is the history node theta_{j+1}
    history_d = lhs_row[:, dim:].reshape(dim, degree, k)
    for tau, d_j, a_j in terms:
        row = _interpolation_row(nodes, 1.0 - 2.0 * tau / tau_max)  # theta = -tau  <->  x = 1 - 2 tau / tau_max
        a_s, d_s = (a_j, d_j) if every else (a_j[:, used], d_j[:, used])
        if row[0]:
            big[:dim, used] += row[0] * a_s
            lhs_row[:, used] -= row[0] * d_s
        weights = row[1:]
        nodes_read = np.flatnonzero(weights)  # one node when tau_j is a node (the delay itself: the last one)
        history_a[:, nodes_read, :] += weights[nodes_read][None, :, None] * a_s[:, None, :]
        history_d[:, nodes_read, :] -= weights[nodes_read][None, :, None] * d_s[:, None, :]
    big[:dim, :] = np.linalg.solve(lhs_row[:, :dim], big[:dim, :] - lhs_row[:, dim:] @ big[dim:, :])
    return np.asarray(np.linalg.eigvals(big), dtype=np.complex128)


def generator_eigenvalues(loop: AnyLoop, delay: float, degree: int | None = None) -> ComplexArray:
    """Eigenvalues of the Chebyshev collocation of the loop's infinitesimal generator (unrefined; degree N:
    ``collocation_degree`` by default): ``_collocation_eigenvalues`` of its state-space form (one delay; a
    compensated loop: one per prediction point)."""
    n = degree or collocation_degree(loop, delay)
    if isinstance(loop, CompensatedLoop):
        a0, terms = loop.delayed_state_space(delay)
        return _collocation_eigenvalues(a0, terms, n)
    d_mat, a0, a1 = loop.state_space()
    return _collocation_eigenvalues(a0, [(delay, d_mat, a1)], n)


def newton_refine(
    loop: AnyLoop, delay: float, guesses: npt.ArrayLike, tolerance: float = 1e-13, max_iterations: int = 8
) -> tuple[ComplexArray, npt.NDArray[np.bool_]]:
    """Newton on h for an array of guesses; returns (roots, converged).

    Converged: the last step was <= tolerance * (1 + |s|). Guesses from the collocation are already
    close (quadratic convergence from the first step), so a guess that needs more than
    ``max_iterations`` is a spurious discretisation eigenvalue and is reported as not converged.
    """
    s = np.array(guesses, dtype=np.complex128, copy=True)
    converged = np.zeros(s.shape, dtype=bool)
    for _ in range(max_iterations):
        with np.errstate(all="ignore"):
            step = loop.characteristic(s, delay) / loop.characteristic_derivative(s, delay)
        step = np.where(np.isfinite(step) & ~converged, step, 0.0)
        s -= step
        converged |= np.abs(step) <= tolerance * (1.0 + np.abs(s))
        if converged.all():
            break
    return s, converged


@dataclass(frozen=True)
class RootReport:
    roots: ComplexArray  # rightmost first, Im >= 0
    unstable_count: int  # roots with Re > 0, counted with conjugates (algebraic count)
    neutral_asymptote: float  # ln|mu*_eff| / tau
    #: whether the collocation resolved the whole disk |s| <= R that holds every right-half-plane root; when not
    #: (a beam with many stiff modes: the degree is capped), ``unstable_count`` is the argument principle's and
    #: ``roots`` may miss right-half-plane roots of high frequency
    resolved: bool = True


def neutral_spectrum_asymptote(loop: AnyLoop, delay: float) -> float:
    """Re s of the neutral root chain as |Im s| -> infinity: ln|mu*_eff| / tau (-inf for mu* = 0 and for a
    retarded compensated loop; NaN for a neutral compensated loop, whose several delays give several chains)."""
    if isinstance(loop, CompensatedLoop):
        return -math.inf if loop.neutral_coefficient == 0.0 else math.nan
    mu = abs(loop.neutral_coefficient)
    return -math.inf if mu == 0.0 else math.log(mu) / delay


def rightmost_roots(loop: AnyLoop, delay: float, count: int = 6, degree: int | None = None) -> RootReport:
    """The ``count`` rightmost characteristic roots with Im >= 0, refined by Newton to ~1e-13.

    The unstable count is taken over all refined roots (each pair with Im > 0 counts twice).
    ``degree`` overrides the collocation degree (default: enough to resolve every root with
    |s| <= R, the right-half-plane bound; a larger one resolves higher-frequency roots too).
    """
    _require_neutral_well_posed(loop)
    if not (math.isfinite(delay) and delay > 0.0):
        raise ValueError(f"delay must be a finite number > 0, got {delay!r}")
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    radius = right_half_plane_root_bound(loop)
    needed = _needed_degree(loop, delay, radius)
    eig = generator_eigenvalues(loop, delay, degree or min(MAX_COLLOCATION_DEGREE, needed))
    eig = eig[np.isfinite(eig) & (eig.imag >= -1e-9)]
    # Candidates: the rightmost collocation eigenvalues, and every one that may lie in the closed
    # right half-plane (all true RHP roots are in |s| <= R, resolved by the chosen degree).
    order = np.argsort(-eig.real)
    rightmost = np.zeros(eig.size, dtype=bool)
    rightmost[order[: count + 6]] = True
    near_rhp = (np.abs(eig) <= 1.5 * radius) & (eig.real > -0.5)
    refined, ok = newton_refine(loop, delay, eig[rightmost | near_rhp])
    refined = refined[ok]
    refined = np.where(np.abs(refined.imag) < 1e-10 * (1.0 + np.abs(refined)), refined.real + 0j, refined)
    refined = refined[refined.imag >= 0.0]
    refined = refined[np.argsort(-refined.real)]
    # Several candidates may converge to one root: keep the first of each cluster.
    distinct = np.ones(refined.size, dtype=bool)
    if refined.size > 1:
        gaps = np.abs(refined[:, None] - refined[None, :]) <= 1e-8 * (1.0 + np.abs(refined[None, :]))
        distinct = ~np.any(np.tril(gaps, k=-1), axis=1)
    roots = refined[distinct]
    unstable = int(np.sum(np.where(roots.imag > 0.0, 2, 1)[roots.real > 0.0]))
    resolved = degree is not None or needed <= MAX_COLLOCATION_DEGREE
    if not resolved:
        unstable = argument_principle_count(loop, delay)
    return RootReport(roots[:count], unstable, neutral_spectrum_asymptote(loop, delay), resolved)


def argument_principle_count(
    loop: AnyLoop, delay: float, radius: float | None = None, real_offset: float = 0.0, points: int = 20000
) -> int:
    """Number of zeros of h in {Re s > real_offset, |s - real_offset| < R} by the winding number.

    An independent check of ``rightmost_roots(...).unstable_count`` (R defaults to the proven bound).
    The contour must not pass through a root; with a fine polyline the winding is exact in practice.
    """
    big_r = radius if radius is not None else 1.05 * right_half_plane_root_bound(loop) + 1.0
    half = points // 2
    y = np.linspace(big_r, -big_r, half)
    segment_axis = real_offset + 1j * y
    phi = np.linspace(-np.pi / 2, np.pi / 2, half)
    segment_arc = real_offset + big_r * np.exp(1j * phi)
    contour = np.concatenate([segment_axis, segment_arc[1:], segment_axis[:1]])
    if isinstance(loop, LinearLoop):  # the determinant form: entire, so the count is of zeros only
        values = loop.determinant_characteristic(contour, delay)
    else:
        values = loop.characteristic(contour, delay)
    if isinstance(loop, CompensatedLoop) and isinstance(loop.base, LinearLoop):  # its receptance form times
        # the factor of the determinant form (the same lemma): entire
        values = values * loop.base.entire_factor(contour)
    base = loop.base if isinstance(loop, CompensatedLoop) else loop
    if isinstance(base, MultiModeLoop):
        # G(s) has poles at s = +-i beta_k^2 on the axis; multiplying by prod(s^2 + beta_k^4) gives an
        # entire function with the same zeros, so the contour may run along the axis.
        values = values * np.prod(contour[:, None] ** 2 + base.betas[None, :] ** 4, axis=1)
    phase = np.unwrap(np.angle(values))
    return round(float(phase[-1] - phase[0]) / (2.0 * np.pi))


# --- stability chart -----------------------------------------------------------------------


@dataclass(frozen=True)
class StabilityChart:
    """Stability over a (delay, mu*) grid: ``stable[i, j]`` for mu_star[i], delay[j]."""

    delay: FloatArray
    mu_star: FloatArray
    stable: npt.NDArray[np.bool_]
    unstable_count: npt.NDArray[np.int64]


def stability_chart(
    zeta: float,
    kappa: float,
    delays: npt.ArrayLike,
    mu_stars: npt.ArrayLike,
    v_over_mu_star: float = BETA_1_POW4,
    max_branches: int | None = None,
) -> StabilityChart:
    """Number of right-half-plane roots of eq. (2.6) on a (delay, mu*) grid, with v = mu* * v_over_mu_star.

    Vectorised D-subdivision: for each mu*, the count at delay tau is the count of the delay-free
    polynomial (1 + mu*) s^2 + 2 zeta s + kappa^2 + v plus 2 for each destabilising crossing below tau and
    minus 2 for each stabilising one (crossings from the corrected closed form). |mu*| >= 1 is unstable
    for every delay (neutral spectrum in the right half-plane) and is marked with count -1.
    """
    tau = np.asarray(delays, dtype=np.float64)
    mus = np.asarray(mu_stars, dtype=np.float64)
    if tau.ndim != 1 or mus.ndim != 1 or np.any(tau <= 0.0) or not np.all(np.isfinite(tau)):
        raise ValueError("delays must be a 1-D array of finite values > 0")
    if not np.all(np.isfinite(mus)):
        raise ValueError("mu_stars must be finite")
    v = mus * v_over_mu_star
    well_posed = np.abs(mus) < 1.0
    mu_ok = np.where(well_posed, mus, 0.0)
    v_ok = np.where(well_posed, v, 0.0)
    # delay-free polynomial (1 + mu*) s^2 + 2 zeta s + (kappa^2 + v): RHP roots by Routh-Hurwitz on a 2nd-order
    lead, mid, last = 1.0 + mu_ok, 2.0 * zeta * np.ones_like(mu_ok), kappa**2 + v_ok
    signs = np.sign(np.stack([lead, mid, last]))
    base_count = (signs[0] != signs[1]).astype(np.int64) + (signs[1] != signs[2]).astype(np.int64)
    # crossing frequencies w = psi^2 from the quadratic (both branches)
    a = 1.0 - mu_ok**2
    half_b = kappa**2 - 2.0 * zeta**2 - mu_ok * v_ok
    c = kappa**4 - v_ok**2
    disc = half_b**2 - a * c
    sqrt_disc = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
    counts = np.repeat(base_count[:, None], tau.size, axis=1)
    tau_max = float(tau.max())
    for sign in (1.0, -1.0):
        w = (half_b + sign * sqrt_disc) / a
        valid = well_posed & (disc > 0.0) & (w > 0.0)
        psi = np.sqrt(np.where(valid, w, 1.0))
        z = v_ok - mu_ok * psi**2
        z = np.where(np.abs(z) > 0.0, z, 1e-300)
        cos_t = (psi**2 - kappa**2) / z
        sin_t = 2.0 * zeta * psi / z
        theta = np.mod(np.arctan2(sin_t, cos_t), 2.0 * np.pi)
        # direction: sign of Re ds/dtau is the same on every branch n of one psi (standard result for a
        # fixed psi: it depends only on the slope of |P|^2 - |Z|^2 in w); evaluated at n = 0 per mu*.
        s0 = 1j * psi
        tau0 = np.where(theta > 0.0, theta / psi, 2.0 * np.pi / psi)
        e = np.exp(-s0 * tau0)
        zs = mu_ok * s0**2 + v_ok
        dh_ds = 2.0 * s0 + 2.0 * zeta + (2.0 * mu_ok * s0 - tau0 * zs) * e
        velocity = (s0 * zs * e) / dh_ds
        direction = np.where(velocity.real > 0.0, 2, -2).astype(np.int64)
        n_max = int(np.ceil(np.max(np.where(valid, psi, 0.0)) * tau_max / (2.0 * np.pi))) + 1
        if max_branches is not None:
            n_max = min(n_max, max_branches)
        for n in range(n_max + 1):
            tau_n = (theta + 2.0 * np.pi * n) / psi
            active = valid & (tau_n > 0.0)
            crossed = active[:, None] & (tau[None, :] > tau_n[:, None])
            counts += crossed * direction[:, None]
    counts = np.where(well_posed[:, None], counts, -1)
    return StabilityChart(tau, mus, (counts == 0), counts.astype(np.int64))


# --- rig-side nonlinearity: a cubic tip spring --------------------------------------------------------


@dataclass(frozen=True)
class CubicHopf:
    """The self-excited oscillation of the single-mode loop with a tip spring v q + k3 q^3 past its linear
    stability boundary (first-harmonic describing function): the effective stiffness v_eff = v + (3/4) k3 A^2
    grows with the amplitude A of the oscillation until the loop is on its stability boundary."""

    effective_stiffness: float  # v* with Re s = 0 at the delay
    angular_frequency: float  # Im s there (rad per time unit): the predicted Hopf frequency
    amplitude: float  # A with v + (3/4) k3 A^2 = v* (the oscillation alone; a forced part adds (3/2) k3 B^2)


def cubic_hopf(loop: SingleModeLoop, delay: float, cubic_stiffness: float,
               search_max: float | None = None) -> CubicHopf:
    """The limit cycle a hardening cubic tip spring (``cubic_stiffness`` k3 > 0, equation units) gives to a loop
    that is linearly unstable at ``delay``: the smallest v* > v where the rightmost root reaches the imaginary
    axis (bracketed on a grid of v, refined by Brent's method), its frequency, and the amplitude
    A = sqrt(4 (v* - v) / (3 k3)). ValueError if the loop is stable at ``delay`` or no v* exists below
    ``search_max`` (default 10 (v + kappa^2))."""
    from scipy.optimize import brentq  # (as in LinearLoop.crossing_frequencies)

    if not cubic_stiffness > 0.0:
        raise ValueError(f"cubic_stiffness must be > 0 (hardening), got {cubic_stiffness}")

    def real_part(v: float) -> float:
        return float(rightmost_roots(SingleModeLoop(loop.zeta, loop.kappa, loop.mu_star, v), delay, 1).roots[0].real)

    if real_part(loop.v) <= 0.0:
        raise ValueError(f"the loop is stable at delay {delay:g}: no self-excited oscillation")
    top = search_max if search_max is not None else 10.0 * (abs(loop.v) + loop.kappa**2)
    grid = np.linspace(loop.v, top, 200)
    values = [real_part(float(v)) for v in grid]
    for i in range(grid.size - 1):
        left, right, f_left, f_right = grid[i], grid[i + 1], values[i], values[i + 1]
        if f_left > 0.0 >= f_right:
            v_star = float(brentq(real_part, float(left), float(right), xtol=1e-12))
            root = rightmost_roots(SingleModeLoop(loop.zeta, loop.kappa, loop.mu_star, v_star), delay, 1).roots[0]
            return CubicHopf(v_star, float(root.imag), math.sqrt(4.0 * (v_star - loop.v) / (3.0 * cubic_stiffness)))
    raise ValueError(f"no stiffness in [{loop.v:g}, {top:g}] stabilises the loop at delay {delay:g}")
