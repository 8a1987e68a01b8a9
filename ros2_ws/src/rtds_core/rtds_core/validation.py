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
