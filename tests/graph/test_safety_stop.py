"""The emergency stop in the node graph (stepped, so every figure is exact): the instability guard and the limits.

Each run is the installed ``rtds_experiment`` with its default safety. What the graph does up to the stop must
be the reference loop sample for sample, the stop must come at the sample that ``rtds_core.safety`` applied
to the reference picks, the actuator must then follow the safe ramp to the safe position, and the MSD must
stop at the first safe-stop force without integrating any of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from harness import (
    envelope_residual,
    guarded_reference,
    preset_parameters,
    reference,
    reference_trip,
    run_experiment,
)

from rtds_analysis.bag import recorded_samples
from rtds_core.safety import SafeRamp, SafetyLimits, reference_motion
from rtds_core.steppers import Command

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

H = 1e-3


def _check_stop(summary: dict[str, Any], preset: str, delay: float, trip_sample: int, kind: str,
                limits: SafetyLimits, load_cell: bool = False, limit: float | None = None) -> None:
    """``load_cell``: the transfer node read the forces on interface_force itself (safety.independent_force_check).
    ``limit``: the ``kind`` limit given (None: all derived)."""
    transfer, msd, beam = (summary["nodes"][n] for n in ("transfer_node", "msd_node", "beam_node"))
    assert transfer["level"] == "2" and transfer["message"].startswith(f"emergency stop at sample {trip_sample}: "), \
        transfer["message"]
    assert kind in transfer["message"]
    assert transfer["safety.stopped"] == "True" and int(transfer["safety.trips"]) == 1
    assert float(transfer["safety.displacement_limit"]) == pytest.approx(limits.displacement, rel=1e-8)
    assert msd["level"] == "2" and msd["message"].startswith("stopped by the transfer node's emergency stop"), msd
    assert beam["level"] == "0" and beam["safe_stop_seen"] == "True", beam
    samples = recorded_samples(summary["bag"], 1_000_000)
    commands, actuator = samples["/interface_command"], samples["/actuator_command"]
    last = commands.index[-1]
    np.testing.assert_array_equal(commands.index, np.arange(last + 1))  # nothing lost in the bag
    ref = reference(preset, delay, last)
    # the graph is the reference up to its last sample: no safe-stop force was integrated
    assert envelope_residual(np.asarray(commands.value), ref.displacement_m) <= 1e-9
    index, frames, x = np.asarray(actuator.index), actuator.frame, np.asarray(actuator.value)
    np.testing.assert_array_equal(index, np.arange(1, index.size + 1))
    first_ramp = frames.index("rtds/safe_stop")
    assert set(frames[first_ramp:]) == {"rtds/safe_stop"} and set(frames[:first_ramp]) == {""}
    forwarded = index[first_ramp - 1]
    assert envelope_residual(x[:first_ramp], ref.delayed_displacement_m[1:first_ramp + 1]) <= 1e-9
    if not (kind == "force" and load_cell):  # nothing from the tripping command on (a force the node reads on
        assert forwarded <= trip_sample - 1 + int(delay / H + 1e-9)  # interface_force may come after its command)
    assert int(transfer["safety.load_cell_forces_checked"]) > 0 if load_cell else \
        int(transfer["safety.load_cell_forces_checked"]) == 0
    assert np.abs(x).max() <= limits.displacement
    # the ramp: the quintic from the last forwarded motion to rest at 0 in 2 / omega_ref
    start = Command(forwarded * H, float(ref.delayed_displacement_m[forwarded]),
                    float(ref.delayed_velocity_m_per_s[forwarded]), float(ref.delayed_acceleration_m_per_s2[forwarded]))
    ramp = SafeRamp(start, 0.0, 2.0 / reference_motion(preset_parameters(preset, delay)).angular_frequency)
    expected = [ramp.at(k * H).displacement_m for k in index[first_ramp:]]
    np.testing.assert_allclose(x[first_ramp:], expected, rtol=0, atol=1e-15)
    assert x[-1] == 0.0
    if not load_cell:  # the reference loop under the same safety code: the same stop, forwarded and ramp
        _, guarded = guarded_reference(preset, delay, last + 1000, **({} if limit is None else {kind: limit}))
        assert guarded.stop is not None and guarded.stop.trip.sample == trip_sample
        assert guarded.stop.forwarded == forwarded >= last  # (the MSD stops at the first ramp force at the latest)
        np.testing.assert_array_equal(x[first_ramp:], [c.displacement_m for c in guarded.stop.ramp])
        np.testing.assert_array_equal(x[:first_ramp], guarded.delayed_displacement_m[1:first_ramp + 1])
        np.testing.assert_array_equal(np.asarray(commands.value), guarded.displacement_m[:last + 1])


def test_instability_guard_stops_section5_at_1p2_before_the_stroke_limit(tmp_path: Path, ros_domain_id: int) -> None:
    limits, trip, kind = reference_trip("paper_section5", 1.2, 40_000)
    assert kind == "instability"
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_section5", 1.2, 40.0)
    assert run.process.returncode == 1 and not run.process.leftovers
    _check_stop(run.summary, "paper_section5", 1.2, trip, "instability: the displacement envelope grew", limits)
    # the terminal's last line: the outcome, the reason and the next step; --json has the same
    last = run.process.stderr.strip().splitlines()[-1]
    assert last.startswith(f"rtds_experiment: FAILED after {trip} of 40000 samples: transfer_node's emergency stop "
                           f"at sample {trip}: instability: "), last
    assert "run again with --no-safety" in last
    assert (run.summary["samples_done"], run.summary["samples_planned"]) == (trip, 40000)
    assert run.summary["stop_reason"] in last and run.summary["next_step"] in last
    samples = recorded_samples(run.summary["bag"], 1_000_000)
    assert np.abs(samples["/interface_command"].value).max() < limits.displacement  # before the stroke limit


@pytest.mark.parametrize(("parameter", "value", "kind", "load_cell"),
                         [("safety.displacement_limit", 0.0015, "displacement", False),
                          ("safety.force_limit", 0.4, "force", False), ("safety.force_limit", 0.4, "force", True)],
                         ids=["displacement", "force", "force_read_on_interface_force"])
def test_a_limit_crossing_stops_the_rig(tmp_path: Path, ros_domain_id: int, parameter: str, value: float,
                                        kind: str, load_cell: bool) -> None:
    """The 17 ms rig settles at 2.02 mm and 0.68 N: a 1.5 mm displacement or a 0.4 N force limit is crossed. The
    force is the one each MSD command carries, or (``load_cell``) the beam's, read by the transfer node itself."""
    key = parameter.split(".")[1].removesuffix("_limit")
    limits, trip, core_kind = reference_trip("paper_experiment", 0.017, 20_000, **{key: value})
    assert core_kind == kind
    extra = ["safety.independent_force_check:=true"] if load_cell else []
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", 0.017, 20.0,
                         ros_params=[f"{parameter}:={value!r}", *extra])
    assert run.process.returncode == 1 and not run.process.leftovers
    _check_stop(run.summary, "paper_experiment", 0.017, trip, kind, limits, load_cell, value)
