"""beam_node publishes the FE beam's deflection profile on beam_profile; rtds_experiment records it, rtds_analyze
draws the space-time figure.

The graph: the installed ``rtds_experiment --preset paper_section5 --beam fe --mode stepped --delay 0.9``
(three node processes + the recorder, private ROS_DOMAIN_ID and /dev/shm as the other graph tests). Checked
against independent computations from the bag's other topics:

* the profile samples are exactly the executed samples k (from actuator_command) with k a multiple of
  d = round(1 / (profile_rate_hz h)) = 20: none missing, none extra (a wrong rate or a lost message fails);
* each profile's tip value equals the actuator displacement executed at its stamp, and the whole profile
  (deflections and velocities at every node) equals an in-process FE stepper (rtds_core) driven by the
  recorded actuator commands, sampled after the same sample: a stale or shifted profile fails;
* rtds_analyze on the bag writes space_time.png and reports the profile count.
The raw JointState encoder of beam_node deserializes (rclpy) to the intended message.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from harness import INSTALL, SAMPLE_PERIOD, preset_parameters, run_experiment
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from rtds_analysis.bag import open_reader
from rtds_beam_emulator.beam_node import profile_joint_names
from rtds_common.sensor_codec import JointStateArrayEncoder
from rtds_common.trajectory_codec import decode_trajectory
from rtds_core.closed_loop import build_loop
from rtds_core.fe_beam import PrescribedTipBeamStepper

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

ANALYZE = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "rtds_analyze"
DELAY = 0.9
DURATION = 8.0
EVERY = 20  # profile_rate_hz default 50 at h = 1e-3 (equation time units)
NS = 1_000_000_000
TYPES = get_typestore(Stores.ROS2_JAZZY)


def read_bag(bag: Path) -> tuple[dict[int, tuple[float, float, float]], list[dict[str, Any]]]:
    """actuator samples {index: (x, v, a)} and the beam_profile messages (stamp_ns, names, position, velocity)."""
    types = TYPES
    reader = open_reader(bag)
    actuator: dict[int, tuple[float, float, float]] = {}
    profiles: list[dict[str, Any]] = []
    try:
        wanted = [c for c in reader.connections if c.topic in ("/actuator_command", "/beam_profile")]
        for connection, _, data in reader.messages(connections=wanted):
            if connection.topic == "/beam_profile":
                message = types.deserialize_cdr(bytes(data), connection.msgtype)
                profiles.append({"stamp_ns": message.header.stamp.sec * NS + message.header.stamp.nanosec,
                                 "names": list(message.name), "position": np.array(message.position),
                                 "velocity": np.array(message.velocity)})
                continue
            batch = decode_trajectory(bytes(data))
            if batch.size == 0:
                continue
            assert batch.positions is not None and batch.velocities is not None and batch.accelerations is not None
            for i, t in enumerate(batch.sample_times_ns().tolist()):
                actuator[round(t / (SAMPLE_PERIOD * NS))] = (float(batch.positions[i]), float(batch.velocities[i]),
                                                              float(batch.accelerations[i]))
    finally:
        reader.close()
    return actuator, profiles


def test_fe_beam_profile_recorded_at_its_rate_equals_the_fe_model_and_is_drawn(tmp_path: Path,
                                                                               ros_domain_id: int) -> None:
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_section5", DELAY, DURATION, beam="fe",
                         safety=False)  # 0.9 grows: the profile of a growing beam, studied as such
    run.check_completed()
    beam = run.summary["nodes"]["beam_node"]
    assert beam["beam_model"] == "fe" and int(beam["profile_every_samples"]) == EVERY
    bag = Path(run.summary["bag"])
    actuator, profiles = read_bag(bag)
    applied = sorted(actuator)
    assert applied == list(range(1, len(applied) + 1)) and len(applied) == int(beam["applied"])
    samples = int(run.summary["samples"])
    assert len(applied) >= samples  # the transfer releases the lookahead beyond the MSD's last sample

    # the rate: exactly the executed samples that are multiples of d, each once, in order
    indices = [p["stamp_ns"] / (SAMPLE_PERIOD * NS) for p in profiles]
    assert all(abs(k - round(k)) < 1e-6 for k in indices)
    assert [round(k) for k in indices] == [k for k in applied if k % EVERY == 0]
    assert len(profiles) == len(applied) // EVERY == int(beam["profiles"])
    assert run.summary["bag_counts"]["/beam_profile"] == len(profiles)
    print(f"\n{samples} MSD samples, {len(applied)} executed, {len(profiles)} profiles (every {EVERY})")

    # the layout: one joint per FE node, positions in beam lengths (equation units: no unit in the name)
    names = [f"x={i / 10:.4f}" for i in range(1, 11)]
    assert all(p["names"] == names for p in profiles)
    assert all(p["position"].shape == p["velocity"].shape == (10,) for p in profiles)

    # the reference: the same FE beam, driven here by the recorded actuator commands
    stepper = build_loop(preset_parameters("paper_section5", DELAY), SAMPLE_PERIOD, "fe").beam
    assert isinstance(stepper, PrescribedTipBeamStepper)
    expected = {}
    for k in applied:
        stepper.step(*actuator[k])
        if k % EVERY == 0:
            expected[k] = stepper.nodal_profile()
    worst = 0.0
    for profile in profiles:
        k = round(profile["stamp_ns"] / (SAMPLE_PERIOD * NS))
        tip = actuator[k][0]
        assert profile["position"][-1] == pytest.approx(tip, rel=1e-9, abs=1e-300)
        reference = expected[k]
        scale = max(float(np.max(np.abs(reference.deflection_m))), 1e-300)
        worst = max(worst, float(np.max(np.abs(profile["position"] - reference.deflection_m))) / scale)
        np.testing.assert_allclose(profile["velocity"], reference.velocity_m_per_s, rtol=1e-9,
                                   atol=1e-9 * float(np.max(np.abs(reference.velocity_m_per_s))))
    print(f"max |profile - FE reference| / max |reference| = {worst:.3g}")
    assert worst <= 1e-9
    # not trivially constant: the beam moves, and the inner nodes are not the tip scaled
    deflections = np.array([p["position"] for p in profiles])
    assert np.ptp(deflections[:, -1]) > 0 and np.ptp(deflections[:, 0]) > 0

    result = subprocess.run([str(ANALYZE), str(bag), "--json", "--out", str(tmp_path / "analysis")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["profile_samples"] == len(profiles)
    space_time = tmp_path / "analysis" / "space_time.png"
    assert str(space_time) in summary["figures"] and space_time.stat().st_size > 10_000
    assert "space_time.png" in (tmp_path / "analysis" / "report.md").read_text()


@pytest.mark.parametrize(("count", "velocity"), [(1, True), (3, False), (10, True), (25, True)])
def test_profile_encoder_deserializes_to_the_intended_message(count: int, velocity: bool) -> None:
    names = profile_joint_names(np.arange(1, count + 1) / count, si_units=True)
    assert names[-1] == "x=1.0000m"
    encoder = JointStateArrayEncoder(names, with_velocity=velocity)
    rng = np.random.default_rng(count)
    for _ in range(10):
        stamp = int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))
        w, v = rng.normal(scale=1e-3, size=count), rng.normal(size=count)
        data = encoder.encode(stamp, w, v)
        expected = JointState()
        expected.header.stamp.sec, expected.header.stamp.nanosec = divmod(stamp, NS)
        expected.name = names
        expected.position = w.tolist()
        expected.velocity = v.tolist() if velocity else []
        assert deserialize_message(data, JointState) == expected
        # rosbags (rtds_analyze's reader) too; it refuses rclpy's own bytes (padding after an empty sequence)
        message = TYPES.deserialize_cdr(data, "sensor_msgs/msg/JointState")
        assert list(message.name) == names and message.position.tolist() == w.tolist()
        assert message.velocity.tolist() == (v.tolist() if velocity else []) and message.effort.size == 0
        assert len(data) == len(TYPES.serialize_cdr(message, "sensor_msgs/msg/JointState"))
    with pytest.raises(ValueError, match="expected"):
        encoder.encode(0, np.zeros(count + 1), np.zeros(count))
