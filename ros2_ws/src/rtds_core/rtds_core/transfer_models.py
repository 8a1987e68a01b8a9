"""What a real transfer system does to the command stream besides a clean delay: a delay that changes from
sample to sample, and lost samples. Deterministic (seeded), so that the node graph still equals the reference
loop (``run_closed_loop(..., delay_profile=, loss=)``) sample for sample.

* ``DelayProfile``: tau_k for each sample k = 1, 2, ...: ``constant`` (tau), ``jitter`` (tau + J u_k, u_k
  uniform in [-1, 1] from a seeded generator: bounded by J), or ``trace`` (a delay against time read from a
  text file, linear between its rows, held beyond its ends). The delay line reads the command at
  t_k - tau_k (``DelayLine.delayed_by``, the same quintic Hermite interpolation). ``min_delay_s`` bounds the
  lookahead of the stepped graph.
* ``SampleLoss``: each MSD command is lost with probability p (seeded); the transfer system then uses, per
  ``missing_sample``: ``hold`` (the previous command's displacement, at rest: v = a = 0) or ``extrapolate``
  (the previous command carried one sample on at constant acceleration). Every loss is counted.
* ``SampleReordering`` (a fault injection of the transfer node's input): command k is delivered after command
  k + 1 with probability p (seeded), as a network that reorders would; ``Resequencer`` puts them back in order
  (what the transfer node does with commands that arrive ahead of the one it expects), counting each.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

from rtds_core.steppers import Command
from rtds_core.validation import checked_number

FloatArray = npt.NDArray[np.float64]
Item = TypeVar("Item")  # what travels with a command's sample index (its values)
DELAY_MODELS = ("constant", "jitter", "trace")
MISSING_SAMPLE_POLICIES = ("hold", "extrapolate")
_BLOCK = 4096


class _SeededUniform:
    """u_k in [0, 1) for k = 0, 1, ... from numpy's default generator with ``seed``, drawn in blocks; any k
    can be asked for (a k before the current block regenerates from the start)."""

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)
        self._restart()

    def _restart(self) -> None:
        self._generator = np.random.default_rng(self.seed)
        self._first = -_BLOCK
        self._values: list[float] = []

    def __call__(self, k: int) -> float:
        if k < self._first:
            self._restart()
        while k >= self._first + _BLOCK:
            self._first += _BLOCK
            self._values = self._generator.random(_BLOCK).tolist()
        return self._values[k - self._first]


def read_delay_trace(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """(times, delays) of a trace file: two numbers per line (time, delay; '#' starts a comment), times strictly
    increasing. ValueError with the file's name on anything else."""
    rows = []
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ValueError(f"delay trace {path}: {error.strerror or error}") from None
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].replace(",", " ").split()
        if not content:
            continue
        if len(content) != 2:
            raise ValueError(f"delay trace {path}, line {number}: expected 'time delay', got {line.strip()!r}")
        try:
            rows.append((float(content[0]), float(content[1])))
        except ValueError:
            raise ValueError(f"delay trace {path}, line {number}: not numbers: {line.strip()!r}") from None
    if not rows:
        raise ValueError(f"delay trace {path}: no rows")
    data = np.array(rows)
    if not np.all(np.isfinite(data)):
        raise ValueError(f"delay trace {path}: values must be finite")
    if np.any(np.diff(data[:, 0]) <= 0.0):
        raise ValueError(f"delay trace {path}: times must increase strictly")
    return data[:, 0].copy(), data[:, 1].copy()


class DelayProfile:
    """tau_k per sample (see the module docstring); times in s (or equation time units)."""

    def __init__(self, model: str, delay_s: float, sample_period_s: float, jitter_s: float = 0.0, seed: int = 0,
                 trace_file: str | Path | None = None) -> None:
        if model not in DELAY_MODELS:
            raise ValueError(f"delay model must be one of {', '.join(DELAY_MODELS)}, got {model!r}")
        self.model = model
        self.delay_s = checked_number("delay_s", delay_s, positive=True)
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        self.jitter_s = checked_number("jitter_s", jitter_s, non_negative=True)
        self._uniform = _SeededUniform(seed)
        self._times: FloatArray | None = None
        self._delays: FloatArray | None = None
        if model == "trace":
            if trace_file is None or str(trace_file) == "":
                raise ValueError("delay model 'trace' needs a trace file")
            self._times, self._delays = read_delay_trace(trace_file)
            lowest, highest = float(self._delays.min()), float(self._delays.max())
        elif model == "jitter":
            lowest, highest = self.delay_s - self.jitter_s, self.delay_s + self.jitter_s
        else:
            lowest = highest = self.delay_s
        if lowest < sample_period_s * (1.0 - 1e-9):
            raise ValueError(f"the delay goes down to {lowest:g}, below one sample period ({sample_period_s:g})")
        #: the shortest and longest delay the profile can give
        self.min_delay_s = lowest
        self.max_delay_s = highest

    @property
    def min_whole_samples(self) -> int:
        """floor(min delay / h): the stepped graph's lookahead."""
        return math.floor(self.min_delay_s / self.sample_period_s + 1e-9)

    def delay_at(self, index: int) -> float:
        """tau_index."""
        if self.model == "constant":
            return self.delay_s
        if self.model == "jitter":
            return self.delay_s + self.jitter_s * (2.0 * self._uniform(index) - 1.0)
        assert self._times is not None and self._delays is not None
        return float(np.interp(index * self.sample_period_s, self._times, self._delays))


class SampleLoss:
    """Seeded loss of MSD commands with probability ``probability``, and what replaces a lost one."""

    def __init__(self, probability: float, seed: int, missing_sample: str, sample_period_s: float) -> None:
        self.probability = checked_number("drop probability", probability, non_negative=True)
        if self.probability >= 1.0:
            raise ValueError(f"drop probability must be < 1, got {probability}")
        if missing_sample not in MISSING_SAMPLE_POLICIES:
            raise ValueError(f"missing_sample must be one of {', '.join(MISSING_SAMPLE_POLICIES)}, "
                             f"got {missing_sample!r}")
        self.missing_sample = missing_sample
        self.sample_period_s = checked_number("sample_period_s", sample_period_s, positive=True)
        self._uniform = _SeededUniform(seed)
        self.reset()

    def reset(self) -> None:
        self.dropped = 0
        self._previous = (0.0, 0.0, 0.0)

    def lost(self, index: int) -> bool:
        """Whether the command of sample ``index`` (>= 1; sample 0 is never lost) is lost."""
        return index >= 1 and self._uniform(index) < self.probability

    def pass_values(self, index: int, displacement: float, velocity: float,
                    acceleration: float) -> tuple[float, float, float]:
        """The command the transfer system uses for sample ``index`` (each sample once, in order)."""
        if self.lost(index):
            self.dropped += 1
            x, v, a = self._previous
            h = self.sample_period_s
            if self.missing_sample == "hold":
                displacement, velocity, acceleration = x, 0.0, 0.0
            else:
                displacement, velocity, acceleration = x + h * v + 0.5 * h * h * a, v + h * a, a
        self._previous = (displacement, velocity, acceleration)
        return displacement, velocity, acceleration

    def pass_command(self, index: int, command: Command) -> Command:
        x, v, a = self.pass_values(index, command.displacement_m, command.velocity_m_per_s,
                                   command.acceleration_m_per_s2)
        return Command(command.time_s, x, v, a)


class SampleReordering(Generic[Item]):
    """Seeded swaps of neighbouring commands: command k (>= 1) is delivered after command k + 1 with probability
    ``probability`` (never two swaps in a row: k + 1 is then delivered in its place)."""

    def __init__(self, probability: float, seed: int) -> None:
        self.probability = checked_number("reorder probability", probability, non_negative=True)
        if self.probability >= 1.0:
            raise ValueError(f"reorder probability must be < 1, got {probability}")
        self._uniform = _SeededUniform(seed)
        self.reset()

    def reset(self) -> None:
        self.swapped = 0
        self._held: tuple[int, Item] | None = None

    def held_back(self, index: int) -> bool:
        """Whether command ``index`` is delivered after the next one."""
        return index >= 1 and self._uniform(index) < self.probability

    def deliver(self, index: int, item: Item) -> list[tuple[int, Item]]:
        """The commands to hand on now, in delivery order, when command ``index`` (carrying ``item``) comes in order
        from the MSD: none (it is held back), one, or two (the next one, then the one held back)."""
        if self._held is not None:
            held, self._held = self._held, None
            self.swapped += 1
            return [(index, item), held]
        if self.held_back(index):
            self._held = (index, item)
            return []
        return [(index, item)]

    def flush(self) -> list[tuple[int, Item]]:
        """At the end of the stream: a command still held back (it had no successor to swap with)."""
        held, self._held = self._held, None
        return [held] if held is not None else []


class Resequencer(Generic[Item]):
    """Commands by sample index back into order: the next expected one is handed on with every one after it that
    already arrived; one ahead is kept (up to ``depth`` of them, counted ``resequenced`` once handed on); a repeated
    or older one, or one further ahead than ``depth``, is refused (the caller counts and rejects it)."""

    def __init__(self, depth: int) -> None:
        if depth < 0:
            raise ValueError(f"resequencing depth must be >= 0, got {depth}")
        self.depth = depth
        self.reset()

    def reset(self, next_index: int = 0) -> None:
        self.next_index = next_index
        self.resequenced = 0
        self._ahead: dict[int, Item] = {}

    @property
    def waiting(self) -> int:
        return len(self._ahead)

    def accept(self, index: int, item: Item) -> list[tuple[int, Item]] | None:
        """The commands now in order (possibly none: ``index`` is kept until the gap before it fills); None: refused
        (repeated or older than the next expected, or beyond ``depth`` ahead)."""
        if index < self.next_index or index in self._ahead or index > self.next_index + self.depth:
            return None
        if index > self.next_index:
            self._ahead[index] = item
            return []
        ready = [(index, item)]
        self.next_index += 1
        while self.next_index in self._ahead:
            ready.append((self.next_index, self._ahead.pop(self.next_index)))
            self.next_index += 1
            self.resequenced += 1
        return ready
