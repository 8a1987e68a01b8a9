"""Fake lab drivers for beam_node's plugin interface (rtds_beam_emulator/driver.py), used by test_beam_driver.py.

beam_node imports them with ``-p driver:=fake_driver:SpringDriver`` when tests/graph is on PYTHONPATH and
constructs ``SpringDriver(parameters, sample_period_s)`` with its ``driver_parameters.*`` parameters.

``SpringDriver``: a linear spring, force F = k x on the commanded tip displacement x (k =
``driver_parameters.stiffness_n_per_m``); the "encoder" reads the command back. Every call is appended
to ``driver_parameters.log_path`` as one line (floats as ``float.hex``, exact), flushed at once, so the
test can check the call sequence even if the process dies:

    init <sample_period_s> <k>
    reset
    apply <x> <v> <a> <F>
    stop
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rtds_beam_emulator.driver import Measurement


class SpringDriver:
    def __init__(self, parameters: Mapping[str, Any], sample_period_s: float) -> None:
        self.stiffness_n_per_m = float(parameters["stiffness_n_per_m"])
        # open for the node's lifetime (a second stop() must still be logged, not crash)
        self._log = open(str(parameters["log_path"]), "a", encoding="utf-8")  # noqa: SIM115
        self._write("init", float(sample_period_s).hex(), self.stiffness_n_per_m.hex())

    def _write(self, *fields: str) -> None:
        self._log.write(" ".join(fields) + "\n")
        self._log.flush()

    def reset(self) -> None:
        self._write("reset")

    def apply(self, displacement_m: float, velocity_m_per_s: float, acceleration_m_per_s2: float) -> Measurement:
        force = self.stiffness_n_per_m * displacement_m
        self._write("apply", float(displacement_m).hex(), float(velocity_m_per_s).hex(),
                    float(acceleration_m_per_s2).hex(), force.hex())
        return Measurement(force, displacement_m)

    def stop(self) -> None:
        self._write("stop")


class NotADriver:
    """Has reset() and stop() but no apply(): beam_node must refuse it."""

    def __init__(self, parameters: Mapping[str, Any], sample_period_s: float) -> None:
        pass

    def reset(self) -> None:
        pass

    def stop(self) -> None:
        pass
