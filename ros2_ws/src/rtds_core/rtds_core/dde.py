"""High-accuracy time integration of the neutral single-mode loop, eq. (2.6), by the method of steps.

The equation, in the equation's own (nondimensional) time t:

    q''(t) + 2 zeta q'(t) + kappa^2 q(t) + mu* q''(t - tau) + v q(t - tau) = alpha* sin(omega t),   |mu*| < 1.

It is of *neutral* type: the delayed highest derivative carries every jump of q'' (or of a higher derivative)
present at t = 0 on to t = tau, 2 tau, ... without smoothing. The integrator therefore never interpolates
across these breakpoints.

Method (exact in structure; the only approximation is the interpolation of the delayed term):

* Grid ``t_n = n h`` with ``h = tau / m``, ``m = max(order + 1, ceil(tau / max_step))``: delayed times fall on
  the grid and the breakpoints ``k tau`` are grid points. Segment ``j`` covers ``[j tau, (j + 1) tau]`` with
  local indices ``0..m``.
* Write ``X = (q, q')``. On segment ``j`` the delayed part ``d(t) = -mu* q''(t - tau) - v q(t - tau)`` is a
  known function, read from segment ``j - 1`` at the *same local index*. Its grid values are stored per
  segment (``m + 1`` values, so local index ``m`` of segment ``j - 1`` is the left limit at the breakpoint and
  local index ``0`` of segment ``j`` the right limit). At a grid point ``q'' = g - 2 zeta q' - kappa^2 q`` with
  ``g = alpha* sin(omega t) + d``, exactly (no interpolation).
* Over one step ``[t_n, t_n + h]``, ``d`` is replaced by its degree-``order`` Lagrange polynomial through
  ``order + 1`` consecutive grid values of the previous segment; the stencil is centred on the step and shifted
  at the segment ends so that it never leaves the segment (one weight set per stencil offset).
* The linear ODE ``X' = A X + B (d + alpha* sin(omega t))``, ``A = [[0, 1], [-kappa^2, -2 zeta]]``,
  ``B = (0, 1)``, is then integrated *exactly* over the step:
  ``X_{n+1} = exp(A h) X_n + sum_k W_k d_k + alpha* Im(exp(i omega t_n) c)`` where
  ``W_k = int_0^h exp(A (h - s)) B L_k(s) ds`` (L_k: Lagrange basis) and
  ``c = int_0^h exp(A (h - s)) B exp(i omega s) ds`` are computed once from the matrix exponential of an
  augmented (Van Loan) matrix. This holds at resonance (``zeta = 0``, ``omega = kappa``) as well.

The local error is that of the interpolation, ``O(h^(order + 2))`` per step, so the global error is
``O(h^(order + 1))`` (order 6 for the default ``order = 5``). The phase ``exp(i omega t_n)`` is advanced by an
exact rotation and recomputed from ``sin``/``cos`` at every segment start and every 1024 steps.

The hot loop (`_march_steps`) is one function compiled by numba; ``compiled=False`` runs the very same
function as plain Python (its ``py_func``), which is what the benchmark compares.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from rtds_core.characteristic import SingleModeLoop
from rtds_core.validation import checked_number

FloatArray = npt.NDArray[np.float64]
HistoryFunction = Callable[[FloatArray], tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike]]

MAX_ORDER = 10
_PHASE_RESYNC_MASK = 1023  # recompute sin/cos exactly every 1024 steps (and at every segment start)


@dataclass(frozen=True)
class DdeSolution:
    """Samples of the solution of eq. (2.6) on the grid ``t_n = n * step``.

    All arrays have shape ``(n_samples,)`` and are nondimensional (time unit 1 / omega_0):

    * ``time``: t_n;
    * ``displacement``: q(t_n) (first modal coordinate, in the unit of alpha*);
    * ``velocity``: q'(t_n);
    * ``acceleration``: q''(t_n); at the breakpoints t = k tau, where q'' may jump, the right limit.

    ``step`` is the grid spacing h = delay / m (m an integer, so every breakpoint is a grid point).
    """

    time: FloatArray
    displacement: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    step: float


def _march_steps(
    n_steps: int,
    m: int,
    order: int,
    propagator: FloatArray,
    weights: FloatArray,
    phase_gain: FloatArray,
    damping2: float,
    stiffness: float,
    mu_star: float,
    v: float,
    alpha: float,
    omega: float,
    h: float,
    history_delayed: FloatArray,
    q0: float,
    qd0: float,
    delayed_prev: FloatArray,
    delayed_cur: FloatArray,
    time: FloatArray,
    q_out: FloatArray,
    qd_out: FloatArray,
    qdd_out: FloatArray,
) -> None:
    """Method-of-steps march (the hot loop): fills ``time``, ``q_out``, ``qd_out``, ``qdd_out`` in place.

    Shapes: ``propagator`` (2, 2) = exp(A h); ``weights`` (order, order + 1, 2): forcing weights W[r, k] for a
    step at position r inside its stencil; ``phase_gain`` (3, 2): rows ``alpha* Im c``, ``alpha* Re c`` (the
    sinusoid's step contributions multiplying cos(omega t_n) and sin(omega t_n)) and ``(cos, sin)(omega h)``;
    ``history_delayed`` (m + 1,): d on segment 0, i.e. -mu* q''(t) - v q(t) for t = -tau + l h;
    ``delayed_prev``, ``delayed_cur`` (m + 1,): work buffers; outputs (n_steps + 1,).
    No allocation happens here.
    """
    e00 = propagator[0, 0]
    e01 = propagator[0, 1]
    e10 = propagator[1, 0]
    e11 = propagator[1, 1]
    cos_gain_q = phase_gain[0, 0]
    cos_gain_v = phase_gain[0, 1]
    sin_gain_q = phase_gain[1, 0]
    sin_gain_v = phase_gain[1, 1]
    cos_h = phase_gain[2, 0]
    sin_h = phase_gain[2, 1]
    half = (order - 1) // 2
    last_offset = m - order

    for index in range(m + 1):
        delayed_prev[index] = history_delayed[index]
    q = q0
    qd = qd0
    sin_t = 0.0
    cos_t = 1.0
    qdd = alpha * sin_t + delayed_prev[0] - damping2 * qd - stiffness * q
    delayed_cur[0] = -mu_star * qdd - v * q
    time[0] = 0.0
    q_out[0] = q
    qd_out[0] = qd
    qdd_out[0] = qdd

    local = 0
    for n in range(n_steps):
        offset = local - half
        if offset < 0:
            offset = 0
        elif offset > last_offset:
            offset = last_offset
        position = local - offset
        force_q = 0.0
        force_v = 0.0
        for k in range(order + 1):
            delayed = delayed_prev[offset + k]
            force_q += weights[position, k, 0] * delayed
            force_v += weights[position, k, 1] * delayed
        q_next = e00 * q + e01 * qd + force_q + cos_t * cos_gain_q + sin_t * sin_gain_q
        qd = e10 * q + e11 * qd + force_v + cos_t * cos_gain_v + sin_t * sin_gain_v
        q = q_next
        local += 1
        t_next = (n + 1) * h
        if local == m or (local & _PHASE_RESYNC_MASK) == 0:
            sin_t = math.sin(omega * t_next)
            cos_t = math.cos(omega * t_next)
        else:
            cos_next = cos_t * cos_h - sin_t * sin_h
            sin_t = sin_t * cos_h + cos_t * sin_h
            cos_t = cos_next
        qdd = alpha * sin_t + delayed_prev[local] - damping2 * qd - stiffness * q
        delayed_cur[local] = -mu_star * qdd - v * q
        if local == m:
            # Breakpoint: the value just stored is the left limit; the new segment reads this one.
            delayed_prev, delayed_cur = delayed_cur, delayed_prev
            local = 0
            qdd = alpha * sin_t + delayed_prev[0] - damping2 * qd - stiffness * q
            delayed_cur[0] = -mu_star * qdd - v * q
        time[n + 1] = t_next
        q_out[n + 1] = q
        qd_out[n + 1] = qd
        qdd_out[n + 1] = qdd


_march_steps_compiled: Any = numba.njit(cache=True)(_march_steps)


def _lagrange_coefficients(nodes: FloatArray, k: int) -> FloatArray:
    """Ascending monomial coefficients, shape (len(nodes),), of the k-th Lagrange basis polynomial."""
    others = np.delete(nodes, k)
    coefficients = np.poly(others)[::-1] / np.prod(nodes[k] - others)
    return np.asarray(coefficients, dtype=np.float64)


def step_operators(
    loop: SingleModeLoop, delay: float, forcing_angular_frequency: float, m: int, order: int
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.complex128]]:
    """Exact one-step operators for step h = delay / m.

    Returns ``(propagator, weights, sinusoid)``:

    * ``propagator`` (2, 2): exp(A h), A = [[0, 1], [-kappa^2, -2 zeta]];
    * ``weights`` (order, order + 1, 2): ``W[r, k] = int_0^h exp(A (h - s)) B L_k(r + s / h) ds``, with L_k the
      Lagrange basis on the nodes 0..order (in units of h) and r the step's position in its stencil;
    * ``sinusoid`` (2,) complex: ``c = int_0^h exp(A (h - s)) B exp(i omega s) ds``.
    """
    h = delay / m
    a = np.array([[0.0, 1.0], [-(loop.kappa**2), -2.0 * loop.zeta]])
    size = 3 + order
    # Van Loan: z = (X, w_0..w_order), w_0(s) = sum_j w_j (s/h)^j / j!, so top-right block F gives
    # int_0^h exp(A (h - s)) B (s/h)^j ds = j! F[:, j].
    augmented = np.zeros((size, size))
    augmented[:2, :2] = a * h
    augmented[1, 2] = h
    for j in range(order):
        augmented[2 + j, 3 + j] = 1.0
    exponential = expm(augmented)
    propagator = np.array(exponential[:2, :2], dtype=np.float64)
    monomial = exponential[:2, 2:] * np.array([math.factorial(j) for j in range(order + 1)])
    weights = np.empty((order, order + 1, 2))
    for position in range(order):
        nodes = np.arange(order + 1, dtype=np.float64) - position
        for k in range(order + 1):
            weights[position, k, :] = monomial @ _lagrange_coefficients(nodes, k)
    sinusoid_matrix = np.zeros((3, 3), dtype=np.complex128)
    sinusoid_matrix[:2, :2] = a * h
    sinusoid_matrix[1, 2] = h
    sinusoid_matrix[2, 2] = 1j * forcing_angular_frequency * h
    sinusoid = np.array(expm(sinusoid_matrix)[:2, 2], dtype=np.complex128)
    return propagator, weights, sinusoid


def _history_delayed_part(
    history: HistoryFunction | None, loop: SingleModeLoop, delay: float, m: int
) -> tuple[FloatArray, float, float]:
    """d = -mu* q'' - v q on the grid of segment -1 (shape (m + 1,)) and the initial (q(0), q'(0))."""
    if history is None:
        return np.zeros(m + 1), 0.0, 0.0
    if not callable(history):
        raise ValueError(f"history must be None or a callable history(t) -> (q, q', q''), got {history!r}")
    times = (np.arange(m + 1, dtype=np.float64) - m) * (delay / m)
    times[-1] = 0.0
    values = history(times)
    try:
        q, qd, qdd = (np.asarray(part, dtype=np.float64) for part in values)
    except (TypeError, ValueError) as error:
        raise ValueError(f"history must return three real arrays (q, q', q''): {error}") from None
    for name, part in (("q", q), ("q'", qd), ("q''", qdd)):
        if part.shape != times.shape:
            raise ValueError(f"history: {name} has shape {part.shape}, expected {times.shape}")
        if not np.all(np.isfinite(part)):
            raise ValueError(f"history: {name} is not finite on [-delay, 0]")
    delayed = np.ascontiguousarray(-loop.mu_star * qdd - loop.v * q, dtype=np.float64)
    return delayed, float(q[-1]), float(qd[-1])


def simulate_neutral_dde(
    loop: SingleModeLoop,
    delay: float,
    forcing_amplitude: float,
    forcing_angular_frequency: float,
    duration: float,
    max_step: float = 0.01,
    history: HistoryFunction | None = None,
    order: int = 5,
    compiled: bool = True,
) -> DdeSolution:
    """Integrate eq. (2.6) on [0, duration] (nondimensional time) by the exact method of steps.

    Args:
        loop: zeta, kappa, mu* (|mu*| < 1 required: neutral stability of the difference operator) and v.
        delay: tau > 0.
        forcing_amplitude: alpha* (unit of q).
        forcing_angular_frequency: omega (rad per unit time).
        duration: > 0; the samples run from t = 0 to the first grid point >= duration.
        max_step: upper bound (up to rounding) of the step h = delay / m (m integer, m >= order + 1).
        history: ``None`` for rest (q = q' = q'' = 0 for t <= 0), or a vectorised callable
            ``history(t) -> (q, q', q'')`` for t of shape (m + 1,) in [-delay, 0]; its value at t = 0 gives the
            initial state and its q'' at 0 is the left limit (the right limit follows from the equation).
        order: degree p of the interpolant of the delayed term (1..10); global error O(h^(p + 1)).
        compiled: run the numba-compiled kernel (True) or the same kernel as plain Python (False).

    Returns:
        DdeSolution with arrays of shape (n_samples,), n_samples = ceil(duration / h) + 1.

    Raises:
        ValueError: an argument is out of range or not finite (the message names it).
    """
    if not isinstance(loop, SingleModeLoop):
        raise ValueError(f"loop must be a SingleModeLoop, got {type(loop).__name__}")
    delay = checked_number("delay", delay)
    forcing_amplitude = checked_number("forcing_amplitude", forcing_amplitude)
    forcing_angular_frequency = checked_number("forcing_angular_frequency", forcing_angular_frequency)
    duration = checked_number("duration", duration)
    max_step = checked_number("max_step", max_step)
    if delay <= 0.0:
        raise ValueError(f"delay must be > 0, got {delay:g}")
    if duration <= 0.0:
        raise ValueError(f"duration must be > 0, got {duration:g}")
    if max_step <= 0.0:
        raise ValueError(f"max_step must be > 0, got {max_step:g}")
    if not abs(loop.mu_star) < 1.0:
        raise ValueError(f"loop.mu_star must satisfy |mu*| < 1 (neutral equation), got {loop.mu_star:g}")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"order must be an integer in [1, {MAX_ORDER}], got {order!r}")
    order = int(order)
    m = max(order + 1, math.ceil(delay / max_step * (1.0 - 1e-12)))  # tolerate rounding of delay / m
    h = delay / m
    n_steps = max(1, math.ceil(duration / h - 1e-9))
    if n_steps > 2**31:
        raise ValueError(f"duration / max_step too large ({n_steps} steps)")

    delayed_history, q0, qd0 = _history_delayed_part(history, loop, delay, m)
    propagator, weights, sinusoid = step_operators(loop, delay, forcing_angular_frequency, m, order)
    phase_gain = np.array(
        [
            forcing_amplitude * sinusoid.imag,
            forcing_amplitude * sinusoid.real,
            [math.cos(forcing_angular_frequency * h), math.sin(forcing_angular_frequency * h)],
        ],
        dtype=np.float64,
    )
    time = np.empty(n_steps + 1)
    q = np.empty(n_steps + 1)
    qd = np.empty(n_steps + 1)
    qdd = np.empty(n_steps + 1)
    kernel = _march_steps_compiled if compiled else _march_steps_compiled.py_func
    kernel(
        n_steps,
        m,
        order,
        np.ascontiguousarray(propagator),
        np.ascontiguousarray(weights),
        phase_gain,
        2.0 * loop.zeta,
        loop.kappa**2,
        float(loop.mu_star),
        float(loop.v),
        forcing_amplitude,
        forcing_angular_frequency,
        h,
        delayed_history,
        q0,
        qd0,
        np.empty(m + 1),
        np.empty(m + 1),
        time,
        q,
        qd,
        qdd,
    )
    return DdeSolution(time=time, displacement=q, velocity=qd, acceleration=qdd, step=h)
