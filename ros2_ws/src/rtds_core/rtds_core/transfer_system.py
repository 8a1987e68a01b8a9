"""The transfer system of one loop as one object: the chain that ``run_closed_loop`` and transfer_node share.

    MSD command -> SampleLoss -> PolynomialPredictor -> DelayLine (DelayProfile: tau_k) -> actuator -> limits

Each part is optional (transfer_models.py, compensation.py). ``push_values(k, ...)`` takes the MSD command of
sample k (each once, in order from 0); ``release(k)`` gives the actuator's motion at sample k (each once, in
order from 1). An adaptive predictor is then told, by ``observe(k)`` after ``push_values(k, ...)``, the
actuator's displacement at that same sample k: the order ``run_closed_loop`` uses, so a node graph built on
this class equals it whatever order its messages arrive in.
"""

from __future__ import annotations

from rtds_core.compensation import ActuatorLimits, FirstOrderActuator, PolynomialPredictor, SecondOrderActuator
from rtds_core.steppers import Command, DelayLine
from rtds_core.transfer_models import DelayProfile, SampleLoss


class TransferSystem:
    def __init__(self, delay_line: DelayLine, predictor: PolynomialPredictor | None = None,
                 actuator: FirstOrderActuator | SecondOrderActuator | None = None,
                 limits: ActuatorLimits | None = None, delay_profile: DelayProfile | None = None,
                 loss: SampleLoss | None = None) -> None:
        if delay_profile is not None and \
                delay_line.capacity < delay_profile.max_delay_s / delay_line.sample_period_s + 2:
            raise ValueError(f"the delay line keeps {delay_line.capacity} samples, the delay profile reaches "
                             f"{delay_profile.max_delay_s:g}: give it extra_history_samples")
        self.delay_line = delay_line
        self.predictor = predictor
        self.actuator = actuator
        self.limits = limits
        self.delay_profile = delay_profile
        self.loss = loss
        #: nothing but the delay line: ``release`` is the bare ``delayed_at``
        self.plain = predictor is None and actuator is None and limits is None and delay_profile is None \
            and loss is None
        #: commands up to k - lookahead are all that sample k needs (the shortest delay of a profile)
        self.lookahead = delay_line.whole_samples if delay_profile is None else delay_profile.min_whole_samples
        self._executed = [0.0] * delay_line.capacity  # the actuator's displacement by sample (ring)
        self._last_executed = 0

    def reset(self) -> None:
        """Back to rest: the delay line and every part."""
        self.delay_line.reset()
        for part in (self.predictor, self.actuator, self.loss, self.limits):
            if part is not None:
                part.reset()
        self._last_executed = 0

    def push_values(self, index: int, displacement: float, velocity: float, acceleration: float) -> None:
        """The MSD command of sample ``index`` (= the delay line's count) into the chain."""
        if self.loss is not None:
            displacement, velocity, acceleration = self.loss.pass_values(index, displacement, velocity, acceleration)
        if self.predictor is not None:
            displacement, velocity, acceleration = self.predictor.predict_values(displacement, velocity, acceleration)
        self.delay_line.push_values(displacement, velocity, acceleration)

    def observe(self, index: int) -> bool:
        """After ``push_values(index, ...)``: an adaptive predictor learns from the actuator's displacement at
        sample ``index``. False when that sample has not been released yet (real time: skipped)."""
        predictor = self.predictor
        if predictor is None or not predictor.adaptation_gain or index < 1:
            return True
        if index > self._last_executed:
            return False
        predictor.observe(self._executed[index & self.delay_line.mask])
        return True

    def delayed(self, k: int) -> Command:
        """The (predicted) command at t_k minus the delay of sample k (LookupError if not pushed yet)."""
        if self.delay_profile is None:
            return self.delay_line.delayed_at(k)
        return self.delay_line.delayed_by(k, self.delay_profile.delay_at(k))

    def actuate(self, k: int, command: Command) -> Command:
        """The actuator's motion at sample k for its delayed command (each sample once, in order)."""
        if self.actuator is not None:
            command = self.actuator.step(command)
        if self.limits is not None:
            command = self.limits.apply(command)
        self._executed[k & self.delay_line.mask] = command.displacement_m
        self._last_executed = k
        return command

    def release(self, k: int) -> Command:
        """``actuate(k, delayed(k))``."""
        if self.plain:
            return self.delay_line.delayed_at(k)
        return self.actuate(k, self.delayed(k))
