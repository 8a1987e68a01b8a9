"""The beam side behind a small interface: emulated beams, or a lab's DAQ/actuator driver.

A driver turns the commanded tip state of one sample into what the rig measures. beam_node calls it
once per sample, in sample order, from one thread:

    class BeamDriver(Protocol):
        def reset(self) -> None: ...                     # before a run: beam at rest
        def apply(self, displacement_m, velocity_m_per_s, acceleration_m_per_s2) -> Measurement: ...
        def stop(self) -> None: ...                      # end of run or fault: bring the actuator to rest

``apply`` gets the command for the sample being executed now (already delayed by the transfer system)
and returns the load-cell force (N, the force the actuator applies ON the beam, positive along positive
displacement) and the measured tip displacement (m, encoder). It must return within one sample period in
real-time mode. A physical rig plugs in with the ROS parameter ``driver: "my_package.my_module:MyDriver"``;
the class is constructed as ``MyDriver(parameters, sample_period_s)`` where ``parameters`` are the node's
parameters under ``driver_parameters.`` (prefix removed).

Optional: ``profile()`` -> the beam's current deflection along its length after the last ``apply`` (at rest
after ``reset``), an object with ``positions_m`` (shape (n,), m from the clamp, the same in every call),
``deflection_m`` (shape (n,), m; the last entry is the tip) and ``velocity_m_per_s`` (shape (n,) in m/s, or
None), like ``rtds_core.fe_beam.BeamProfile``. A rig with a row of displacement sensors can provide it; beam_node
then publishes it on ``beam_profile`` (every ``profile_rate_hz``). It is called at most once per published
profile, never on the other samples. The emulated driver provides it for the FE beam (the model's exact nodal
state: sensor noise and quantisation are not applied), not for the single-mode beam.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np

from rtds_core.fe_beam import BeamProfile, PrescribedTipBeamStepper
from rtds_core.steppers import BeamStepper


class Measurement(NamedTuple):
    force_n: float
    tip_displacement_m: float


class BeamDriver(Protocol):
    def reset(self) -> None: ...

    def apply(self, displacement_m: float, velocity_m_per_s: float, acceleration_m_per_s2: float) -> Measurement: ...

    def stop(self) -> None: ...


class EmulatedBeamDriver:
    """A beam stepper of rtds_core (single mode or FE) with optional load-cell/encoder noise and quantisation.

    Noise: zero-mean Gaussian with the given standard deviations (seeded); quantisation: rounding to the
    given resolution (0 = off). With both off the measurement is exact (what the reference loop computes).
    """

    def __init__(self, stepper: BeamStepper, force_noise_n: float = 0.0, force_resolution_n: float = 0.0,
                 encoder_noise_m: float = 0.0, encoder_resolution_m: float = 0.0, seed: int = 0) -> None:
        self.stepper = stepper
        self.force_noise_n = force_noise_n
        self.force_resolution_n = force_resolution_n
        self.encoder_noise_m = encoder_noise_m
        self.encoder_resolution_m = encoder_resolution_m
        self._seed = seed
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.stepper.reset()
        self._rng = np.random.default_rng(self._seed)

    def apply(self, displacement_m: float, velocity_m_per_s: float, acceleration_m_per_s2: float) -> Measurement:
        force = self.stepper.step(displacement_m, velocity_m_per_s, acceleration_m_per_s2)
        position = displacement_m  # the emulated actuator follows its command exactly
        if self.force_noise_n > 0.0:
            force += float(self._rng.normal(0.0, self.force_noise_n))
        if self.encoder_noise_m > 0.0:
            position += float(self._rng.normal(0.0, self.encoder_noise_m))
        if self.force_resolution_n > 0.0:
            force = round(force / self.force_resolution_n) * self.force_resolution_n
        if self.encoder_resolution_m > 0.0:
            position = round(position / self.encoder_resolution_m) * self.encoder_resolution_m
        return Measurement(force, position)

    def stop(self) -> None:
        """Nothing to move: an emulator is always safe."""

    @property
    def provides_profile(self) -> bool:
        """Whether ``profile()`` has something to give: the FE beam (not the single-mode beam)."""
        return isinstance(self.stepper, PrescribedTipBeamStepper)

    def profile(self) -> BeamProfile:
        """The FE stepper's exact nodal deflection and velocity (``PrescribedTipBeamStepper.nodal_profile``)."""
        if not isinstance(self.stepper, PrescribedTipBeamStepper):
            raise TypeError("the single-mode beam has no deflection profile")
        return self.stepper.nodal_profile()


def profile_function(driver: BeamDriver) -> Callable[[], Any] | None:
    """The driver's optional ``profile`` method (see the module doc), or None when it has none."""
    if isinstance(driver, EmulatedBeamDriver):
        return driver.profile if driver.provides_profile else None
    method = getattr(driver, "profile", None)
    return method if callable(method) else None


def load_driver_class(spec: str) -> type[Any]:
    """'package.module:ClassName' -> the class (ValueError with the reason otherwise)."""
    module_name, _, class_name = spec.partition(":")
    if not module_name or not class_name:
        raise ValueError(f"driver must be 'emulated' or 'package.module:ClassName', got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"driver module {module_name!r} cannot be imported: {error}") from None
    driver_class = getattr(module, class_name, None)
    if not isinstance(driver_class, type):
        raise ValueError(f"driver class {class_name!r} not found in {module_name!r}")
    for method in ("reset", "apply", "stop"):
        if not callable(getattr(driver_class, method, None)):
            raise ValueError(f"driver {spec!r} lacks the method {method}() of the BeamDriver interface")
    return driver_class


def make_plugin_driver(spec: str, parameters: Mapping[str, Any], sample_period_s: float) -> BeamDriver:
    driver: BeamDriver = load_driver_class(spec)(dict(parameters), sample_period_s)
    return driver
