"""Delay compensation and actuator dynamics of the transfer system, as per-sample steppers.

One sample of the transfer system, in this order (``rtds_core.closed_loop.run_closed_loop`` and transfer_node):

    MSD command c_k -> ``PolynomialPredictor`` (forward prediction over tau_p) -> ``DelayLine`` (tau)
                    -> ``FirstOrderActuator`` (lag T) -> beam

The predictor stands where a lab's controller computes the command it sends; the delay and the lag stand
for the actuator, which answers late and smoothly. ``rtds_core.characteristic.CompensatedLoop`` is the
theory of exactly this chain.

**Polynomial forward prediction** (Horiuchi et al., Earthq. Eng. Struct. Dyn. 28, 1999; the scheme of the
paper's rig, Wallace et al., Proc. R. Soc. A 461, 2005): the polynomial of order n through the n + 1 commands
c_k, c_{k-m}, ..., c_{k-nm} (spacing Delta = m h) is evaluated at t_k + tau_p:

    p_k = sum_{j=0}^{n} a_j c_{k - j m},   a_j = prod_{i != j} (p + i) / (i - j),   p = tau_p / Delta,

the Lagrange extrapolation weights (``extrapolation_weights``). The same weights act on displacement,
velocity and acceleration: the predictor is a linear time-invariant filter, so its velocity output is the
derivative of its displacement output. Before t = 0 the history is at rest. Transfer function
C(s) = sum_j a_j exp(-s j Delta); C(s) exp(s tau_p) = 1 + O((s Delta)^(n+1)) for |s Delta| small, and
sum_j |a_j| (the gain at the Nyquist-like frequency pi / Delta for n >= 1) grows fast with p and n: that is
the noise amplification and, for a neutral loop, the high-frequency instability of over-eager prediction.

**First-order actuator lag**: T x_a' + x_a = u(t), u = the delayed (predicted) command, A(s) = 1 / (1 + s T).
Each sample integrates it exactly for an input that is linear over the sample (first-order hold, the
approximation the MSD stepper makes for its force): x_{k+1} = u_{k+1} - T s_k + (x_k - u_k + T s_k) e^{-h/T},
s_k = (u_{k+1} - u_k) / h; local error O(h^3) (the input's curvature), global O(h^2). Velocity and
acceleration come from the ODE itself: v_a = (u - x_a) / T, a_a = (u' - v_a) / T, with u' the command's
velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from rtds_core.characteristic import CompensatedLoop, MultiModeLoop, SingleModeLoop
from rtds_core.linear_loop import LinearLoop
from rtds_core.steppers import Command
from rtds_core.validation import checked_number

FloatArray = npt.NDArray[np.float64]
MAX_PREDICTION_ORDER = 3


def _lagrange_weights(order: int, p: float) -> list[float]:
    """a_j = prod_{i != j} (p + i) / (i - j), j = 0..order (plain floats: the adaptive predictor's per-sample
    update uses it too)."""
    weights = []
    for j in range(order + 1):
        weight = 1.0
        for i in range(order + 1):
            if i != j:
                weight *= (p + i) / (i - j)
        weights.append(weight)
    return weights


def extrapolation_weights(order: int, horizon: float, spacing: float) -> FloatArray:
    """Lagrange weights a_j, j = 0..order, of the polynomial through samples at 0, -spacing, ..., -order spacing
    evaluated at +horizon (same time unit for both). Shape (order + 1,); they sum to 1 (order 0: [1])."""
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 0 <= order <= MAX_PREDICTION_ORDER:
        raise ValueError(f"prediction order must be an integer in 0..{MAX_PREDICTION_ORDER}, got {order!r}")
    checked_number("horizon", horizon, non_negative=True)
    checked_number("spacing", spacing, positive=True)
    return np.array(_lagrange_weights(int(order), horizon / spacing))


class PolynomialPredictor:
    """Forward prediction of the MSD command over ``horizon_s`` by a polynomial of ``order`` (0-3) through
    commands ``spacing_samples`` samples apart (see the module docstring). ``predict`` is called once per
    sample, in order, from k = 0; it returns the predicted command stamped with the input's time.

    **Adaptive horizon** (``adaptation_gain`` > 0), after the adaptive forward prediction of the paper's authors
    (Wallace, Wagg and Neild, Proc. R. Soc. A 461, 3807-3826, 2005), here with a normalised-gradient law:
    after each ``predict`` the loop gives ``observe`` the actuator's displacement x_m at that same sample. With
    x_d the desired (MSD) displacement and v_d its velocity, a residual delay delta leaves the error
    e = x_d - x_m ~ delta v_d, so

        tau_p <- clip(tau_p + gain e v_d / P, 0, max_horizon),   P <- 0.999 P + 0.001 v_d^2

    moves the horizon towards the delay the actuator really has (injected + lag), with a time constant of
    about 1 / gain samples; the weights follow the horizon.
    """

    def __init__(self, order: int, horizon_s: float, spacing_samples: int, sample_period_s: float,
                 adaptation_gain: float = 0.0, max_horizon_s: float = math.inf) -> None:
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        if isinstance(spacing_samples, bool) or not isinstance(spacing_samples, (int, np.integer)) \
                or spacing_samples < 1:
            raise ValueError(f"spacing_samples must be an integer >= 1, got {spacing_samples!r}")
        self.order = int(order)
        self.horizon_s = checked_number("horizon_s", horizon_s, non_negative=True)
        self.spacing_samples = int(spacing_samples)
        #: a_j, j = 0..order, on c_k, c_{k-m}, ..., c_{k - order m}
        self.weights: FloatArray = extrapolation_weights(self.order, self.horizon_s,
                                                         self.spacing_samples * self.sample_period_s)
        self.adaptation_gain = checked_number("adaptation_gain", adaptation_gain, non_negative=True)
        if not max_horizon_s >= self.horizon_s:
            raise ValueError(f"max_horizon_s ({max_horizon_s:g}) must be >= horizon_s ({self.horizon_s:g})")
        self.max_horizon_s = float(max_horizon_s)
        self.initial_horizon_s = self.horizon_s
        self._capacity = self.order * self.spacing_samples + 1
        self.reset()

    @property
    def spacing_s(self) -> float:
        return self.spacing_samples * self.sample_period_s

    def _set_horizon(self, horizon_s: float) -> None:
        self.horizon_s = horizon_s
        weights = _lagrange_weights(self.order, horizon_s / self.spacing_s)
        #: (weight, lag in samples) of each fit point
        self._taps = [(w, j * self.spacing_samples) for j, w in enumerate(weights)]

    def reset(self) -> None:
        """Back to the at-rest history (and the initial horizon)."""
        self._set_horizon(self.initial_horizon_s)
        self._power = 0.0
        self._x = [0.0] * self._capacity
        self._v = [0.0] * self._capacity
        self._a = [0.0] * self._capacity
        self._newest = self._capacity - 1  # the slot of the newest command (the next goes to 0)

    def predict_values(self, displacement: float, velocity: float, acceleration: float) -> tuple[float, float, float]:
        """``predict`` on plain numbers: the predicted (displacement, velocity, acceleration)."""
        newest = self._newest + 1
        if newest == self._capacity:
            newest = 0
        self._newest = newest
        xs, vs, accs = self._x, self._v, self._a
        xs[newest] = displacement
        vs[newest] = velocity
        accs[newest] = acceleration
        x = v = a = 0.0
        for weight, lag in self._taps:
            slot = newest - lag  # in (-capacity, capacity): a negative index wraps around the ring
            x += weight * xs[slot]
            v += weight * vs[slot]
            a += weight * accs[slot]
        return x, v, a

    def observe(self, measured_displacement: float) -> None:
        """The actuator's displacement at the sample last predicted: adapts the horizon (no-op if not adaptive)."""
        if self.adaptation_gain == 0.0:
            return
        velocity = self._v[self._newest]
        self._power = 0.999 * self._power + 0.001 * velocity * velocity
        if self._power <= 0.0:
            return
        error = self._x[self._newest] - measured_displacement
        horizon = self.horizon_s + self.adaptation_gain * error * velocity / self._power
        self._set_horizon(min(max(horizon, 0.0), self.max_horizon_s))

    def predict(self, command: Command) -> Command:
        """The prediction made at ``command``'s sample (the newest one) from it and the stored older ones."""
        x, v, a = self.predict_values(command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2)
        return Command(command.time_s, x, v, a)


class FirstOrderActuator:
    """Actuator lag T x_a' + x_a = u (time constant ``time_constant_s`` > 0), advanced one sample at a time from
    rest (see the module docstring for the discretisation and its error)."""

    def __init__(self, time_constant_s: float, sample_period_s: float) -> None:
        self.time_constant_s = checked_number("time_constant_s", time_constant_s, positive=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        self._decay = math.exp(-self.sample_period_s / self.time_constant_s)
        self.reset()

    def reset(self) -> None:
        self._x = 0.0
        self._input = 0.0

    def step_values(self, displacement: float, velocity: float) -> tuple[float, float, float]:
        """``step`` on plain numbers: the input's displacement and velocity at the sample in, the actuator's
        (displacement, velocity, acceleration) out."""
        t = self.time_constant_s
        slope = (displacement - self._input) / self.sample_period_s
        x = displacement - t * slope + (self._x - self._input + t * slope) * self._decay
        self._x = x
        self._input = displacement
        actuator_velocity = (displacement - x) / t
        return x, actuator_velocity, (velocity - actuator_velocity) / t

    def step(self, command: Command) -> Command:
        """Actuator state at ``command``'s sample for the input ``command`` (u, u', u'' at that sample)."""
        x, v, a = self.step_values(command.displacement_m, command.velocity_m_per_s)
        return Command(command.time_s, x, v, a)


class SecondOrderActuator:
    """Servo x_a'' + 2 zeta w x_a' + w^2 x_a = w^2 u (``natural_frequency_rad_per_s`` w > 0, ``damping_ratio``
    zeta), advanced one sample at a time from rest. Each sample is integrated exactly for an input that is
    linear over the sample (one 4 x 4 matrix exponential of the state and the input ramp); the acceleration
    comes from the ODE at the sample. Error O(h^2) from the input's curvature, like ``FirstOrderActuator``."""

    def __init__(self, natural_frequency_rad_per_s: float, damping_ratio: float, sample_period_s: float) -> None:
        self.natural_frequency_rad_per_s = checked_number("natural_frequency_rad_per_s", natural_frequency_rad_per_s,
                                                          positive=True)
        self.damping_ratio = checked_number("damping_ratio", damping_ratio, non_negative=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        w, zeta, h = self.natural_frequency_rad_per_s, self.damping_ratio, self.sample_period_s
        generator = np.array([[0.0, 1.0, 0.0, 0.0], [-w * w, -2.0 * zeta * w, w * w, 0.0],
                              [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
        propagator = scipy.linalg.expm(generator * h)
        self._rows = [[float(value) for value in propagator[row]] for row in (0, 1)]
        self.reset()

    def reset(self) -> None:
        self._x = 0.0
        self._v = 0.0
        self._input = 0.0

    def step_values(self, displacement: float, velocity: float) -> tuple[float, float, float]:
        """The input's displacement (and velocity, unused: the servo follows position) at the sample in, the
        actuator's (displacement, velocity, acceleration) out."""
        del velocity
        slope = (displacement - self._input) / self.sample_period_s
        (a00, a01, a02, a03), (a10, a11, a12, a13) = self._rows
        x = a00 * self._x + a01 * self._v + a02 * self._input + a03 * slope
        v = a10 * self._x + a11 * self._v + a12 * self._input + a13 * slope
        self._x, self._v, self._input = x, v, displacement
        w = self.natural_frequency_rad_per_s
        return x, v, w * w * (displacement - x) - 2.0 * self.damping_ratio * w * v

    def step(self, command: Command) -> Command:
        x, v, a = self.step_values(command.displacement_m, command.velocity_m_per_s)
        return Command(command.time_s, x, v, a)


class ActuatorLimits:
    """The actuator's physical limits, applied to its motion every sample (0 = no limit on that channel):
    the stroke clips the displacement (the piston sits at its end stop: velocity and acceleration 0 there),
    the velocity and acceleration limits clip those channels. Inside all limits the motion passes unchanged
    (bit for bit); every sample that hit a limit is counted per channel."""

    def __init__(self, stroke_m: float = 0.0, velocity_m_per_s: float = 0.0,
                 acceleration_m_per_s2: float = 0.0) -> None:
        self.stroke_m = checked_number("stroke_m", stroke_m, non_negative=True)
        self.velocity_m_per_s = checked_number("velocity_m_per_s", velocity_m_per_s, non_negative=True)
        self.acceleration_m_per_s2 = checked_number("acceleration_m_per_s2", acceleration_m_per_s2, non_negative=True)
        self.reset()

    def reset(self) -> None:
        self.stroke_hits = 0
        self.velocity_hits = 0
        self.acceleration_hits = 0

    def apply_values(self, displacement: float, velocity: float, acceleration: float) -> tuple[float, float, float]:
        stroke, top_velocity, top_acceleration = self.stroke_m, self.velocity_m_per_s, self.acceleration_m_per_s2
        if stroke and abs(displacement) > stroke:
            self.stroke_hits += 1
            return math.copysign(stroke, displacement), 0.0, 0.0
        if top_velocity and abs(velocity) > top_velocity:
            self.velocity_hits += 1
            velocity = math.copysign(top_velocity, velocity)
        if top_acceleration and abs(acceleration) > top_acceleration:
            self.acceleration_hits += 1
            acceleration = math.copysign(top_acceleration, acceleration)
        return displacement, velocity, acceleration

    def apply(self, command: Command) -> Command:
        x, v, a = self.apply_values(command.displacement_m, command.velocity_m_per_s, command.acceleration_m_per_s2)
        return Command(command.time_s, x, v, a)


@dataclass(frozen=True)
class TransferDynamics:
    """What the transfer system does besides delaying: the compensator and the actuator lag.

    ``prediction_order``: -1 = no compensation, 0-3 = polynomial forward prediction of that order;
    ``prediction_horizon_s`` < 0: predict over the delay plus the actuator time constant (the lag's
    low-frequency delay); ``point_spacing_samples``: m, the fit points are m samples apart;
    ``actuator_time_constant_s``: T, 0 = no lag; ``adaptation_gain`` > 0: the horizon adapts online (starting
    from the one above, within [0, ``max_horizon_s``]; < 0: 4 x (delay + T)). Times in s (or equation units).
    """

    prediction_order: int = -1
    prediction_horizon_s: float = -1.0
    point_spacing_samples: int = 1
    actuator_time_constant_s: float = 0.0
    adaptation_gain: float = 0.0
    max_horizon_s: float = -1.0
    servo_natural_frequency_rad_per_s: float = 0.0
    servo_damping_ratio: float = 0.7
    stroke_limit_m: float = 0.0
    velocity_limit_m_per_s: float = 0.0
    acceleration_limit_m_per_s2: float = 0.0

    def __post_init__(self) -> None:
        if not -1 <= self.prediction_order <= MAX_PREDICTION_ORDER:
            raise ValueError(f"prediction order must be -1 (off) or 0..{MAX_PREDICTION_ORDER}, "
                             f"got {self.prediction_order}")
        checked_number("prediction_horizon_s", self.prediction_horizon_s)
        if self.point_spacing_samples < 1:
            raise ValueError(f"point_spacing_samples must be >= 1, got {self.point_spacing_samples}")
        checked_number("actuator_time_constant_s", self.actuator_time_constant_s, non_negative=True)
        checked_number("adaptation_gain", self.adaptation_gain, non_negative=True)
        checked_number("max_horizon_s", self.max_horizon_s)
        checked_number("servo_natural_frequency_rad_per_s", self.servo_natural_frequency_rad_per_s, non_negative=True)
        checked_number("servo_damping_ratio", self.servo_damping_ratio, non_negative=True)
        for name in ("stroke_limit_m", "velocity_limit_m_per_s", "acceleration_limit_m_per_s2"):
            checked_number(name, getattr(self, name), non_negative=True)
        if self.servo_natural_frequency_rad_per_s > 0.0 and self.actuator_time_constant_s > 0.0:
            raise ValueError("choose one actuator model: a first-order lag or a second-order servo, not both")

    @property
    def compensated(self) -> bool:
        return self.prediction_order >= 0

    def horizon_s(self, delay_s: float) -> float:
        """The prediction horizon used with this delay."""
        if self.prediction_horizon_s >= 0.0:
            return self.prediction_horizon_s
        return delay_s + self.actuator_delay_s

    def predictor(self, delay_s: float, sample_period_s: float) -> PolynomialPredictor | None:
        if not self.compensated:
            return None
        horizon = self.horizon_s(delay_s)
        most = self.max_horizon_s if self.max_horizon_s >= 0 else 4.0 * (delay_s + self.actuator_delay_s)
        return PolynomialPredictor(self.prediction_order, horizon, self.point_spacing_samples, sample_period_s,
                                   self.adaptation_gain, max(most, horizon))

    @property
    def actuator_delay_s(self) -> float:
        """The actuator's low-frequency delay: T, or 2 zeta / w for the servo (added to the default horizon)."""
        if self.servo_natural_frequency_rad_per_s > 0.0:
            return 2.0 * self.servo_damping_ratio / self.servo_natural_frequency_rad_per_s
        return self.actuator_time_constant_s

    def limits(self) -> ActuatorLimits | None:
        """The stroke, velocity and acceleration limits (None when there are none)."""
        if not (self.stroke_limit_m or self.velocity_limit_m_per_s or self.acceleration_limit_m_per_s2):
            return None
        return ActuatorLimits(self.stroke_limit_m, self.velocity_limit_m_per_s, self.acceleration_limit_m_per_s2)

    def actuator(self, sample_period_s: float) -> FirstOrderActuator | SecondOrderActuator | None:
        if self.servo_natural_frequency_rad_per_s > 0.0:
            return SecondOrderActuator(self.servo_natural_frequency_rad_per_s, self.servo_damping_ratio,
                                       sample_period_s)
        if self.actuator_time_constant_s == 0.0:
            return None
        return FirstOrderActuator(self.actuator_time_constant_s, sample_period_s)

    def theory(self, base: SingleModeLoop | MultiModeLoop | LinearLoop, delay: float, sample_period: float,
               time_unit_s: float = 1.0) -> CompensatedLoop:
        """The ``CompensatedLoop`` of this chain around ``base`` at ``delay`` (equation units; the chain's times
        are divided by ``time_unit_s``, the seconds per equation time unit, 1 for an equation-unit setup)."""
        spacing = self.point_spacing_samples * sample_period / time_unit_s
        weights: tuple[float, ...] = (1.0,)
        if self.compensated:
            horizon = self.horizon_s(delay * time_unit_s) / time_unit_s
            weights = tuple(float(w) for w in extrapolation_weights(self.prediction_order, horizon, spacing))
        return CompensatedLoop(base, weights, spacing, self.actuator_time_constant_s / time_unit_s,
                               self.servo_natural_frequency_rad_per_s * time_unit_s, self.servo_damping_ratio)
