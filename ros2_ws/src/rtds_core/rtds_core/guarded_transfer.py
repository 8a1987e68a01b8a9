"""The transfer system under the safety monitor: the order of the checks, the emergency stop and the safe ramp.

transfer_node runs this class (stepped and real time) and ``run_closed_loop`` runs it too (its ``safety``
argument), so "the graph equals the reference loop" covers the safety decisions as well.

Stepped sample k (command k carries the force F_k its MSD integrated):

1. F_k is checked (``SafetyMonitor.check_force``), then command k (limits, then the instability guard);
2. command k goes into the chain (``TransferSystem.push_values``);
3. every sample the chain can release now (up to k + lookahead) is checked before it goes to the actuator
   (``SafetyMonitor.check_actuator``) and released.

The first crossing latches a ``Trip``: nothing more is forwarded, and the actuator ramps from its last released
motion to rest at the safe position (``SafeRamp`` over ``ramp_duration_s``). Commands and forces that come after
the stop are still checked: they are the reset's condition. In real time, sample k is ``actuate``d at its
deadline from the delayed (or held) command and checked the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rtds_core.safety import SafeRamp, SafetyLimits, SafetyMonitor, Trip
from rtds_core.steppers import Command
from rtds_core.transfer_system import TransferSystem


@dataclass(frozen=True)
class SafeStopSettings:
    """The monitor's limits, where the actuator goes on a stop and how long the ramp there takes (units of the
    run: m and s in SI)."""

    limits: SafetyLimits
    safe_position: float = 0.0
    ramp_duration_s: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.safe_position) and self.ramp_duration_s > 0.0):
            raise ValueError(f"safe stop needs a finite safe_position and ramp_duration_s > 0, got "
                             f"{self.safe_position!r} and {self.ramp_duration_s!r}")


class GuardedTransfer:
    """A ``TransferSystem`` whose every input and output is checked by a ``SafetyMonitor`` (None: unchecked).

    ``pushed``: the newest command in the chain (-1: none); ``released``: samples 1 .. released went to the
    actuator; ``last_output``: the last of them; ``ramp``: the safe ramp once a stop began (None before)."""

    def __init__(self, transfer: TransferSystem, monitor: SafetyMonitor | None, safe_position: float = 0.0,
                 ramp_duration_s: float = 1.0) -> None:
        self.transfer = transfer
        self.monitor = monitor
        self.safe_position = safe_position
        self.ramp_duration_s = ramp_duration_s
        self.sample_period_s = transfer.delay_line.sample_period_s
        self.pushed = -1
        self.released = 0
        self.last_output = Command(0.0, 0.0, 0.0, 0.0)
        self.ramp: SafeRamp | None = None

    @classmethod
    def from_settings(cls, transfer: TransferSystem, settings: SafeStopSettings | None) -> GuardedTransfer:
        if settings is None:
            return cls(transfer, None)
        return cls(transfer, SafetyMonitor(settings.limits), settings.safe_position, settings.ramp_duration_s)

    # --- inputs ----------------------------------------------------------------------------------------------
    def check_forces(self, first: int, forces: Sequence[float]) -> Trip | None:
        """The measured forces F_first, ... against the force limit (every one, also after a stop: the reset's
        condition); the trip one of them latched now (None: none, or the run was stopped already)."""
        if self.monitor is None:
            return None
        latched = None
        for i, force in enumerate(forces):
            trip = self.monitor.check_force(first + i, force)
            if trip is not None and self.ramp is None and latched is None:
                latched = trip
        return latched

    def admit(self, index: int, position: float, velocity: float, acceleration: float,
              force: float | None = None) -> Trip | None:
        """Command ``index`` (the next in sequence: ``pushed + 1``, the caller rejects any other) with the force it
        carries (stepped; None: none): checked, then into the chain (``pushed`` becomes ``index``). Returns the
        trip it latched (nothing pushed; the caller stops). After a stop it is checked only, never pushed."""
        monitor = self.monitor
        if self.ramp is not None:
            if monitor is not None:
                if force is not None:
                    self.check_forces(index, [force])
                monitor.check_command(index, position, velocity)
            return None
        if monitor is not None:
            if force is not None:
                trip = self.check_forces(index, [force])
                if trip is not None:
                    return trip
            trip = monitor.check_command(index, position, velocity)
            if trip is not None:
                return trip
        self.transfer.push_values(index, position, velocity, acceleration)
        self.pushed = index
        return None

    # --- outputs ---------------------------------------------------------------------------------------------
    def check_output(self, k: int, command: Command) -> Trip | None:
        """A motion about to go to the actuator against the displacement and velocity limits."""
        if self.monitor is None:
            return None
        return self.monitor.check_actuator(k, command.displacement_m, command.velocity_m_per_s)

    def release_up_to(self, last: int) -> tuple[list[Command], Trip | None]:
        """Stepped: samples released + 1 .. last, each checked; the ones that passed (now released) and the trip
        that ended them (None: all passed). Nothing after a stop."""
        commands: list[Command] = []
        if self.ramp is not None:
            return commands, None
        for k in range(self.released + 1, last + 1):
            command = self.transfer.release(k)
            trip = self.check_output(k, command)
            if trip is not None:
                return commands, trip
            commands.append(command)
            self.released, self.last_output = k, command
        return commands, None

    def actuate(self, k: int, delayed: Command) -> Command | Trip:
        """Real time: the actuator's motion at sample k for its delayed (or held) command, checked; released,
        or the trip it latched (not released)."""
        command = self.transfer.actuate(k, delayed)
        trip = self.check_output(k, command)
        if trip is not None:
            return trip
        self.released, self.last_output = k, command
        return command

    # --- the stop --------------------------------------------------------------------------------------------
    def stop(self, kind: str, sample: int, detail: str) -> Trip | None:
        """A trip from outside the limits (a watchdog, a fault, an intruder): latched (None without a monitor,
        or when one is latched already). The caller starts the ramp."""
        return self.monitor.stop(kind, sample, detail) if self.monitor is not None else None

    def start_ramp(self) -> SafeRamp:
        """Stop forwarding: the actuator from its last released motion to rest at the safe position."""
        start = self.last_output._replace(time_s=self.released * self.sample_period_s)
        self.ramp = SafeRamp(start, self.safe_position, self.ramp_duration_s)
        return self.ramp

    def ramp_commands(self) -> tuple[int, list[Command]]:
        """Stepped: the whole ramp at once from sample released + 1 (its first sample, the commands; they are
        released)."""
        assert self.ramp is not None
        h = self.sample_period_s
        count = math.ceil(self.ramp_duration_s / h - 1e-9)
        first = self.released + 1
        points = [self.ramp.at((first + i) * h) for i in range(count)]
        self.released += count
        self.last_output = points[-1]
        return first, points

    def ramp_sample(self, k: int) -> Command:
        """Real time: the ramp's command at sample k (released)."""
        assert self.ramp is not None
        command = self.ramp.at(k * self.sample_period_s)
        self.released, self.last_output = k, command
        return command

    def ramp_done(self, k: int) -> bool:
        """Whether the ramp has reached the safe position by sample k."""
        return self.ramp is not None and self.ramp.done(k * self.sample_period_s)

    def ramp_running(self) -> bool:
        """A ramp that has not reached the safe position by the last released sample (a reset's condition)."""
        return self.ramp is not None and not self.ramp.done(self.released * self.sample_period_s)
