"""Validation of numbers where they enter the library: one helper, messages that name the parameter."""

from __future__ import annotations

import math

import numpy as np


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type or out of range; the message names it."""


def checked_number(name: str, value: object, *, positive: bool = False, non_negative: bool = False) -> float:
    """``value`` as a finite float, or ParameterError naming ``name`` (bools and strings are refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    if positive and number <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {number:g}")
    if non_negative and number < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {number:g}")
    return number


def run_sample_count(duration: object, sample_period: float | None = None, name: str = "duration_s") -> int:
    """Samples of a run lasting ``duration`` (s, or equation time units) at ``sample_period`` (same unit):
    round(duration / sample_period), at least 1. ParameterError naming ``name`` for a duration that is not
    > 0 or gives no sample. Without ``sample_period`` only the duration is checked (returns 0): the CLI
    checks its ``--duration`` before it has read the preset, the node with its sample period, by the same rule."""
    seconds = checked_number(name, duration, positive=True)
    if sample_period is None:
        return 0
    count = round(seconds / sample_period)
    if count < 1:
        raise ParameterError(f"{name} = {seconds:g} is shorter than half a sample period ({sample_period:g}): "
                             "the run would have no sample")
    return count
