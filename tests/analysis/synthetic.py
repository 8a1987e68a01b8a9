"""Synthetic runs for the analysis tests: the section-6 rig's parameters, bags with a known answer (loop
topics, diagnostics, beam profiles), sweep folders, and the installed CLI with its one-line errors."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from rtds_analysis.bag import BagWriter
from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

TYPES = get_typestore(Stores.ROS2_JAZZY)
H_NS = 1_000_000  # 1 ms
FORCING_HZ = 2.0
ROOT = complex(-0.4, 2 * math.pi * 4.59)
DELAY_SAMPLES = 17
PARAMETERS = {  # the section-6 rig of paper_experiment.yaml, 17 ms
    "units": "SI", "sample_period_s": 0.001, "beam.youngs_modulus_pa": 2.1e11, "beam.density_kg_per_m3": 7850.0,
    "beam.length_m": 1.0, "beam.width_m": 0.05, "beam.thickness_m": 0.005, "msd.mass_kg": 5.0,
    "msd.damping_n_s_per_m": 1.0, "msd.stiffness_n_per_m": 3500.0, "forcing.amplitude_n": 6.0,
    "forcing.frequency_hz": FORCING_HZ, "transfer.delay_s": 0.017}


def diagnostics_bytes(statuses: dict[str, dict[str, str]]) -> bytes:
    T = TYPES.types
    array = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""),
        status=[T["diagnostic_msgs/msg/DiagnosticStatus"](
            level=0, name=f"/{name}", message="finished", hardware_id=name,
            values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()])
            for name, values in statuses.items()])
    return bytes(TYPES.serialize_cdr(array, "diagnostic_msgs/msg/DiagnosticArray"))


def synthetic_bag(path: Path, seconds: float = 30.0, with_diagnostics: bool = True,
                  noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    n = round(seconds * 1000)
    t = np.arange(n + DELAY_SAMPLES) * 1e-3 - DELAY_SAMPLES * 1e-3
    u_all = 1e-3 * np.sin(2 * np.pi * FORCING_HZ * t + 0.3) + np.where(
        t >= 0, 4e-4 * np.exp(ROOT.real * t) * np.cos(ROOT.imag * t + 0.7), 0.0)
    u_all += noise * np.random.default_rng(2).standard_normal(t.size)
    u, y = u_all[DELAY_SAMPLES:], u_all[:n]  # y_k = u_{k - d}
    bag = BagWriter(path)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/interface_force", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    bag.set_custom_data("rtds.parameters", json.dumps(PARAMETERS))
    bag.set_custom_data("rtds.mode", "stepped")
    one = np.zeros(1, np.int64)
    for k in range(n):
        bag.write("/interface_command", k, encode_trajectory(k * H_NS, one, JOINT_NAME, positions=u[k:k + 1],
                                                             velocities=u[k:k + 1], accelerations=u[k:k + 1]))
        bag.write("/interface_force", k, encode_trajectory(k * H_NS - 17 * H_NS, one + 17 * H_NS, JOINT_NAME,
                                                           positions=y[k:k + 1], effort=y[k:k + 1]))
    if with_diagnostics:
        bag.write("/diagnostics", n, diagnostics_bytes({"transfer_node": {"injected_delay_s": "0.017"},
                                                         "beam_node": {"execution_lag_s.p50": "nan"}}))
    bag.close()
    return u, y


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from rtds_analysis.analyze import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)


def one_line_error(result: subprocess.CompletedProcess[str], needle: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtds_analyze: error:") and needle in lines[0], lines


ORIGIN_NS = 1_700_000_000 * 1_000_000_000 + 250_000  # a wall-clock sample 0, like a real-time run
EVERY = 20  # a profile every 20 samples (50 Hz)
NODES = np.arange(1, 11) / 10.0  # 10 elements on a 1 m beam


def deflection(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    omega = 2 * math.pi * FORCING_HZ
    shape = x**2 * (3.0 - x) / 2.0
    return 2e-3 * np.sin(omega * t)[:, None] * shape[None, :] + 3e-4 * np.cos(3 * omega * t)[:, None] * x[None, :]


def joint_state(stamp_ns: int, names: list[str], position: np.ndarray, velocity: np.ndarray) -> bytes:
    T = TYPES.types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    message = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                        frame_id=""),
        name=names, position=np.asarray(position, np.float64), velocity=np.asarray(velocity, np.float64),
        effort=np.zeros(0))
    return bytes(TYPES.serialize_cdr(message, "sensor_msgs/msg/JointState"))


def names_of(x: np.ndarray, unit: str = "m") -> list[str]:
    return [f"x={value:.4f}{unit}" for value in x]


def write_bag(path: Path, seconds: float = 12.0, profile: bool = True, mutate: Any = None,
              register_profile: bool = True) -> dict[str, np.ndarray]:
    """A run of ``seconds`` at 1 kHz: interface_command, interface_force (tip = command 17 samples later),
    and (``profile``) beam_profile every EVERY samples; ``mutate(k, names, w, v)`` may alter message k."""
    n = round(seconds * 1000)
    t = np.arange(n) * 1e-3
    u = 1e-3 * np.sin(2 * math.pi * FORCING_HZ * t + 0.3)
    bag = BagWriter(path)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/interface_force", "trajectory_msgs/msg/JointTrajectory")
    if register_profile:
        bag.add_topic("/beam_profile", "sensor_msgs/msg/JointState")
    bag.set_custom_data("rtds.parameters", json.dumps(PARAMETERS))
    bag.set_custom_data("rtds.mode", "realtime")
    one = np.zeros(1, np.int64)
    # a start probe first (empty, stamp = probe number): not sample 0
    probe = encode_trajectory(1, np.zeros(0, np.int64), JOINT_NAME, frame_id="rtds/start_probe")
    bag.write("/interface_command", 0, probe)
    sample_times = np.arange(EVERY, n, EVERY)
    w = deflection(sample_times * 1e-3, NODES)
    v = np.gradient(w, axis=0)
    for k in range(n):
        stamp = ORIGIN_NS + k * H_NS
        bag.write("/interface_command", stamp, encode_trajectory(stamp, one, JOINT_NAME, positions=u[k:k + 1],
                                                                 velocities=u[k:k + 1], accelerations=u[k:k + 1]))
        y = u[k - 17:k - 16] if k >= 17 else np.zeros(1)
        bag.write("/interface_force", stamp, encode_trajectory(stamp - 17 * H_NS, one + 17 * H_NS, JOINT_NAME,
                                                               positions=y, effort=y))
        if profile and k and k % EVERY == 0:
            row = k // EVERY - 1
            names, position, velocity = names_of(NODES), w[row], v[row]
            if mutate is not None:
                names, position, velocity = mutate(row, names, position, velocity)
            bag.write("/beam_profile", stamp + 1000, joint_state(stamp, names, position, velocity))
    bag.close()
    return {"time": sample_times * 1e-3, "w": w, "v": v}


def synthetic_sweep(folder: Path, frequencies: list[float]) -> None:
    points = []
    for index, frequency in enumerate(frequencies):
        bag = folder / f"point_{index:02d}" / "bag"
        bag.parent.mkdir(parents=True)
        synthetic_bag(bag, seconds=20.0)  # 1 mm at 2 Hz: the measured amplitude whatever the point says
        points.append({"index": index, "frequency": frequency, "delay": 0.017, "bag": str(bag)})
    (folder / "sweep.json").write_text(json.dumps({"kind": "frequency", "points": points}))


FRAME_DELAY_S = 0.005  # three_storey_frame.yaml is stable at 5 ms
STATE_EVERY = 10  # numerical_state every 10 samples (100 Hz)


def frame_parameters() -> dict[str, Any]:
    """three_storey_frame.yaml's flat parameters at FRAME_DELAY_S."""
    from rtds_core.parameters import read_ros_parameter_file

    preset = Path(__file__).resolve().parents[2] / "ros2_ws/src/rtds_bringup/config/three_storey_frame.yaml"
    return {**read_ros_parameter_file(preset), "transfer.delay_s": FRAME_DELAY_S}


def write_n_dof_bag(path: Path, amplitudes: np.ndarray, seconds: float = 12.0, mutate: Any = None,
                    interface_dof: int = 2, transient_rate_per_s: float = -0.8) -> dict[str, np.ndarray]:
    """A run of the three-storey frame at 1 kHz: every DOF j moves as Im(X_j exp(i omega t)) for the complex
    ``amplitudes`` X (m) plus a 3.3 Hz transient of growth rate ``transient_rate_per_s`` (decaying by default).
    interface_command is DOF ``interface_dof``, interface_force its position FRAME_DELAY_S later, numerical_state
    every STATE_EVERY samples (``mutate(row, names, x, v)`` may alter message ``row``); diagnostics give the
    injected delay."""
    n = round(seconds * 1000)
    t = np.arange(n) * 1e-3
    omega = 2 * math.pi * FORCING_HZ
    transient = 3e-4 * np.exp(transient_rate_per_s * t) * np.sin(2 * math.pi * 3.3 * t)
    x = np.imag(amplitudes[None, :] * np.exp(1j * omega * t)[:, None]) + transient[:, None]
    v = np.gradient(x, 1e-3, axis=0)
    u = x[:, interface_dof]
    d = round(FRAME_DELAY_S * 1000)
    bag = BagWriter(path)
    bag.add_topic("/interface_command", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/interface_force", "trajectory_msgs/msg/JointTrajectory")
    bag.add_topic("/numerical_state", "sensor_msgs/msg/JointState")
    bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    bag.set_custom_data("rtds.parameters", json.dumps(frame_parameters()))
    bag.set_custom_data("rtds.mode", "stepped")
    one = np.zeros(1, np.int64)
    names = [f"dof_{j}" for j in range(amplitudes.size)]
    for k in range(n):
        stamp = k * H_NS
        bag.write("/interface_command", stamp, encode_trajectory(stamp, one, JOINT_NAME, positions=u[k:k + 1],
                                                                 velocities=u[k:k + 1], accelerations=u[k:k + 1]))
        y = u[k - d:k - d + 1] if k >= d else np.zeros(1)
        bag.write("/interface_force", stamp, encode_trajectory(stamp - d * H_NS, one + d * H_NS, JOINT_NAME,
                                                               positions=y, effort=y))
        if k % STATE_EVERY == 0:
            row_names, position, velocity = names, x[k], v[k]
            if mutate is not None:
                row_names, position, velocity = mutate(k // STATE_EVERY, names, position, velocity)
            bag.write("/numerical_state", stamp + 1000, joint_state(stamp, row_names, position, velocity))
    bag.write("/diagnostics", n, diagnostics_bytes({"transfer_node": {"injected_delay_s": str(FRAME_DELAY_S)},
                                                     "beam_node": {"execution_lag_s.p50": "nan"}}))
    bag.close()
    return {"time": t[::STATE_EVERY], "x": x[::STATE_EVERY], "v": v[::STATE_EVERY]}
