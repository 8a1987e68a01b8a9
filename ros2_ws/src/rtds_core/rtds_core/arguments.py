"""argparse types that the command lines share (rtds_theory, rtds_experiment). Nothing numerical is imported
here: rtds_experiment parses its sweep options with them before it starts a graph, and a run must not wait for
scipy or numba to load in the runner."""

from __future__ import annotations

import argparse
import math


def parse_range(text: str) -> tuple[float, float, int]:
    """'A:B:N' -> (A, B, N)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected START:STOP:COUNT, got {text!r}")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:STOP:COUNT, got {text!r}") from None
    if not (math.isfinite(start) and math.isfinite(stop)) or count < 2 or stop <= start:
        raise argparse.ArgumentTypeError(f"need finite START < STOP and COUNT >= 2, got {text!r}")
    return start, stop, count
