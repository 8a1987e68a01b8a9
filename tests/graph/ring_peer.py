"""The rest of the ring around one lone loop node (stepped mode), with malformed messages thrown at it.

    ring_peer.py --node transfer|beam|msd --exe EXE --preset FILE --samples N --fuzz M --seed S [-p NAME:=VALUE]

Starts the node under test as a child (``--ros-args --params-file FILE -p mode:=stepped ...``) and plays the
two nodes around it:

* ``transfer``: plays the MSD (publishes ``interface_command`` for samples 0..N-1, x_k = X sin(w k h), each with
  the force F_k = k_f x_k it would have integrated, which the transfer node checks) and the beam (takes
  ``actuator_command``);
* ``beam``: plays the transfer node (``actuator_command`` for samples 1..N, the same x_k shape) and the MSD
  (takes ``interface_force``);
* ``msd``: plays transfer and beam: answers each command k with the force F_{k+1} = -k_f x_k.

``--fuzz M``: M malformed messages (seeded; ``FUZZ_KINDS``), spread over the run, on the node's input topic,
interleaved with the valid ones. Each must be rejected and counted, none used: the node's output must be
what it gives without them. Stepped mode makes that exact.

``--limit-trip K``: the valid command of sample K (node ``transfer``) is far beyond the displacement limit:
the emergency stop. The harness then calls ``safety_reset`` while that command is the newest (refused), sends
one more command inside the limits (checked, not forwarded) and calls it again (accepted), and subscribes to
``safety_status`` only after all that, which is latched.

Prints one JSON line: the node's output samples, its final /diagnostics status, the safety statuses, the
reset answers, its exit code and the fuzz messages sent per kind.
"""

from __future__ import annotations

import argparse
import math
import random
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from peer_exit import close_peer, report
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rtds_common.qos import DIAGNOSTICS_QOS, LATCHED_QOS, LOOP_QOS
from rtds_common.runtime import LeanLoop
from rtds_common.start_handshake import PROBE_FRAME_ID
from rtds_common.topics import (
    ACTUATOR_COMMAND,
    DIAGNOSTICS,
    INTERFACE_COMMAND,
    INTERFACE_FORCE,
    JOINT_NAME,
    SAFETY_RESET,
    SAFETY_STATUS,
)
from rtds_common.trajectory_codec import TrajectoryFormatError, decode_trajectory, encode_trajectory

AMPLITUDE_M = 0.002
OMEGA_RAD_PER_S = 2 * math.pi * 2.0
FORCE_PER_M = 300.0
FUZZ_KINDS = ("random_bytes", "truncated", "non_finite", "wrong_joint", "two_values", "repeated_stamp",
              "older_stamp", "ahead_stamp", "unknown_frame", "unknown_marker", "points_out_of_order", "other_type",
              "missing_field")


def motion(k: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = k * h
    return (AMPLITUDE_M * np.sin(OMEGA_RAD_PER_S * t), AMPLITUDE_M * OMEGA_RAD_PER_S * np.cos(OMEGA_RAD_PER_S * t),
            -AMPLITUDE_M * OMEGA_RAD_PER_S**2 * np.sin(OMEGA_RAD_PER_S * t))


class Fuzzer:
    """Malformed messages for the input topic of the node under test; ``stamp(i)`` maps a sample index to
    the (header stamp, time_from_start) that topic uses; ``fields`` are the fields its valid messages carry."""

    def __init__(self, seed: int, stamp: Callable[[int], tuple[int, int]], fields: tuple[str, ...],
                 kinds: tuple[str, ...] = FUZZ_KINDS) -> None:
        self.kinds = kinds
        self.rng = random.Random(seed)
        self.stamp = stamp
        self.fields = fields
        self.sent: dict[str, int] = dict.fromkeys(FUZZ_KINDS, 0)

    def _valid(self, index: int, joint: str = JOINT_NAME, frame_id: str = "", value: float = 1e-4) -> bytes:
        stamp, offset = self.stamp(index)
        values = {name: np.array([value]) for name in self.fields}
        return encode_trajectory(stamp, np.array([offset], np.int64), joint, frame_id=frame_id, **values)

    @staticmethod
    def _shortest_valid(data: bytes) -> int:
        """The shortest prefix of ``data`` that still decodes (what follows is padding)."""
        length = len(data)
        while length > 4:
            try:
                decode_trajectory(data[: length - 1])
            except TrajectoryFormatError:
                break
            length -= 1
        return length

    def message(self, next_index: int, newest: int) -> bytes:
        """One malformed message while the node expects sample ``next_index`` (``newest`` already sent)."""
        kind = self.rng.choice(self.kinds)
        self.sent[kind] += 1
        rng = self.rng
        if kind == "random_bytes":
            return bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300)))
        if kind == "truncated":
            # cut into the data: the last bytes may be CDR padding (cutting only those leaves a valid message), and
            # DDS delivers a payload padded with zeros to a multiple of 4 bytes (which restores a cut of 1-3 zero
            # bytes, e.g. of time_from_start 0): cut at least 4 bytes of real data
            data = self._valid(next_index)
            return data[: rng.randrange(4, self._shortest_valid(data) - 3)]
        if kind == "non_finite":
            return self._valid(next_index, value=rng.choice([math.nan, math.inf, -math.inf]))
        if kind == "wrong_joint":
            return self._valid(next_index, joint=rng.choice(["", "interface2", "tip", "x" * 200]))
        if kind == "repeated_stamp" and newest >= 0:
            return self._valid(newest)
        if kind == "repeated_stamp":  # nothing sent yet: nothing to repeat
            return self._valid(-1)
        if kind == "older_stamp":
            return self._valid(max(newest - rng.randrange(1, 50), -5))
        if kind == "ahead_stamp":
            return self._valid(next_index + rng.randrange(1, 10_000))
        if kind == "unknown_frame":
            return self._valid(next_index, frame_id=rng.choice(["map", "rtds/other", "base_link"]))
        if kind == "unknown_marker":
            return encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME, frame_id="rtds/stop_now")
        stamp, offset = self.stamp(next_index)
        message = JointTrajectory()
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        message.joint_names = [JOINT_NAME]
        if kind == "two_values":
            point = JointTrajectoryPoint()
            for name in self.fields:
                setattr(point, name, [1e-4, 2e-4])
            point.time_from_start.sec, point.time_from_start.nanosec = divmod(offset, 1_000_000_000)
            message.points = [point]
            return bytes(serialize_message(message))
        if kind == "points_out_of_order":
            points = []
            for shift in (1_000_000, 0):
                point = JointTrajectoryPoint()
                for name in self.fields:
                    setattr(point, name, [1e-4])
                point.time_from_start.sec, point.time_from_start.nanosec = divmod(offset + shift, 1_000_000_000)
                points.append(point)
            message.points = points
            return bytes(serialize_message(message))
        if kind == "missing_field":
            point = JointTrajectoryPoint()
            setattr(point, self.fields[0], [1e-4])
            if len(self.fields) == 1:  # a force message needs effort: give it positions only
                point.effort = []
                point.positions = [1e-4]
            point.time_from_start.sec, point.time_from_start.nanosec = divmod(offset, 1_000_000_000)
            message.points = [point]
            return bytes(serialize_message(message))
        # other_type: a serialized DiagnosticArray on the trajectory topic
        array = DiagnosticArray(status=[DiagnosticStatus(name="x", message="y", values=[KeyValue(key="a", value="b")])])
        return bytes(serialize_message(array))


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--node", choices=("transfer", "beam", "msd"), required=True)
    parser.add_argument("--exe", required=True)
    parser.add_argument("--preset", required=True)
    parser.add_argument("--samples", type=int, required=True)
    parser.add_argument("--fuzz", type=int, default=0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--limit-trip", type=int, default=-1)
    parser.add_argument("--kinds", default=",".join(FUZZ_KINDS), help="the fuzz kinds to use (comma separated)")
    parser.add_argument("-p", dest="params", action="append", default=[])
    parser.add_argument("--timeout-s", type=float, default=120.0)
    args = parser.parse_args()
    deadline = time.monotonic() + args.timeout_s
    h_ns, delay_ns, n = 1_000_000, 17_000_000, args.samples
    node_params = ["-p", "mode:=stepped", "-p", "sample_period_s:=0.001", "-p", "transfer.delay_s:=0.017",
                   "-p", f"duration_s:={(n - 1) * 1e-3!r}", "-p", "idle_timeout_s:=20.0"]
    for item in args.params:
        node_params += ["-p", item]
    child = subprocess.Popen([args.exe, "--ros-args", "--params-file", args.preset, *node_params],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    rclpy.init(args=[])
    node = rclpy.create_node("ring_peer")
    loop = LeanLoop(node)
    tested = {"transfer": (INTERFACE_COMMAND, ACTUATOR_COMMAND), "beam": (ACTUATOR_COMMAND, INTERFACE_FORCE),
              "msd": (INTERFACE_FORCE, INTERFACE_COMMAND)}[args.node]
    to_node = node.create_publisher(JointTrajectory, tested[0], LOOP_QOS)
    state: dict[str, Any] = {"probe_back": False, "end": False}
    out_index: list[int] = []
    out_values: list[float] = []
    out_frames: list[str] = []
    statuses: list[dict[str, str]] = []
    msd_commands: list[tuple[int, float]] = []  # node msd: (index, x) to answer

    def on_output(data: bytes) -> None:
        batch = decode_trajectory(data)
        if batch.size == 0:
            if batch.frame_id == PROBE_FRAME_ID:
                if args.node == "msd":  # the rest of the ring: the probe goes straight back
                    to_node.publish(data)
                elif batch.stamp_ns >= 1:
                    state["probe_back"] = True
            else:
                state["end"] = True
                if args.node == "msd":
                    to_node.publish(data)
            return
        times = batch.sample_times_ns()
        index = np.rint(times / h_ns).astype(np.int64)
        values = batch.effort if args.node == "beam" else batch.positions
        assert values is not None
        out_index.extend(index.tolist())
        out_values.extend(values.tolist())
        out_frames.extend([batch.frame_id] * batch.size)
        if args.node == "msd":
            msd_commands.extend(zip(index.tolist(), values.tolist(), strict=True))

    loop.subscribe_raw(JointTrajectory, tested[1], on_output)

    def on_diagnostics(data: bytes) -> None:
        for s in deserialize_message(data, DiagnosticArray).status:
            statuses.append({"level": str(s.level[0] if isinstance(s.level, bytes) else s.level),
                             "message": s.message, **{kv.key: kv.value for kv in s.values}})

    loop.subscribe_raw(DiagnosticArray, DIAGNOSTICS, on_diagnostics, DIAGNOSTICS_QOS)
    stamp_of = {"transfer": lambda i: (i * h_ns, 0), "beam": lambda i: (i * h_ns - delay_ns, delay_ns),
                "msd": lambda i: (i * h_ns, 0)}[args.node]
    fields = {"transfer": ("positions", "velocities", "accelerations", "effort"),
              "beam": ("positions", "velocities", "accelerations"), "msd": ("effort",)}[args.node]
    fuzzer = Fuzzer(args.seed, stamp_of, fields, tuple(args.kinds.split(",")))
    rng = random.Random(args.seed + 1)
    result: dict[str, Any] = {}
    resets: list[dict[str, Any]] = []
    safety: list[dict[str, str]] = []

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            loop.spin_once(0.01)

    def fuzz_burst(count: int, next_index: int, newest: int) -> None:
        for _ in range(count):
            to_node.publish(fuzzer.message(next_index, newest))

    try:
        while not (to_node.get_subscription_count() >= 1 and node.count_publishers(tested[1]) >= 1):
            if time.monotonic() > deadline:
                raise TimeoutError("node under test not matched")
            spin_for(0.01)
        number = 0
        if args.node != "msd":
            while not state["probe_back"]:
                if time.monotonic() > deadline:
                    raise TimeoutError("no start probe came back")
                number += 1
                to_node.publish(encode_trajectory(number, np.zeros(0, np.int64), JOINT_NAME, frame_id=PROBE_FRAME_ID))
                loop.spin_until(lambda: bool(state["probe_back"]), 0.02)
        per_message = args.fuzz / max(n, 1)
        owed = 0.0
        if args.node == "msd":  # answer each command with the next force, fuzz in between
            answered = -1
            while not state["end"] and time.monotonic() < deadline:
                loop.spin_once(0.01)
                while msd_commands:
                    k, x = msd_commands.pop(0)
                    if k != answered + 1:
                        raise RuntimeError(f"msd_node sent command {k} after {answered}")
                    owed += per_message
                    burst = int(owed)
                    owed -= burst
                    left = args.fuzz - sum(fuzzer.sent.values())
                    # the MSD's last force: the rest of the fuzz before it (the MSD stops after it)
                    burst = left if k + 1 == n - 1 else min(burst, left)
                    fuzz_burst(burst, k + 1, k)
                    stamp, offset = stamp_of(k + 1)
                    to_node.publish(encode_trajectory(stamp, np.array([offset], np.int64), JOINT_NAME,
                                                      positions=np.array([x]), effort=np.array([-FORCE_PER_M * x])))
                    answered = k
            fuzz_burst(args.fuzz - sum(fuzzer.sent.values()), answered + 2, answered + 1)
        else:
            first = 0 if args.node == "transfer" else 1
            for k in range(first, first + n):
                x, v, a = motion(np.array([k]), h_ns * 1e-9)
                force = {"effort": FORCE_PER_M * x} if args.node == "transfer" else {}  # the MSD's F_k
                if k == args.limit_trip:
                    x = np.array([1.0])  # 1 m: far beyond any derived displacement limit (the force stays within)
                owed += per_message
                burst = int(owed)
                owed -= burst
                before = rng.randrange(0, burst + 1)  # some before the valid message, the rest after it
                fuzz_burst(before, k, k - 1)
                stamp, offset = stamp_of(k)
                to_node.publish(encode_trajectory(stamp, np.array([offset], np.int64), JOINT_NAME,
                                                  positions=x, velocities=v, accelerations=a, **force))
                fuzz_burst(burst - before, k + 1, k)
                if k % 50 == 0:  # paced by the node's output, as the ring paces it: at most ~100 samples (~600
                    # messages) in flight, well inside its 1000-deep input queue (a flood faster than the node
                    # decodes would overwrite valid commands there: the README's note on floods)
                    released = first + k - 100 + (17 if args.node == "transfer" else 0)
                    while (max(out_index) if out_index else 0) < released and time.monotonic() < deadline:
                        loop.spin_once(0.01)
                if k == args.limit_trip:
                    to_node.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
                    spin_for(0.3)
                    client = node.create_client(Trigger, SAFETY_RESET)
                    if not client.wait_for_service(timeout_sec=10.0):
                        raise TimeoutError("no safety_reset service")
                    for step in ("while beyond", "after a command inside"):
                        future = client.call_async(Trigger.Request())
                        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
                        answer = future.result()
                        resets.append({"when": step, "success": bool(answer.success), "message": answer.message})
                        if step == "while beyond":
                            x, v, a = motion(np.array([k + 1]), h_ns * 1e-9)
                            stamp, offset = stamp_of(k + 1)
                            to_node.publish(encode_trajectory(stamp, np.array([offset], np.int64), JOINT_NAME,
                                                              positions=x, velocities=v, accelerations=a,
                                                              effort=FORCE_PER_M * x))
                            to_node.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
                            spin_for(0.3)
                    late = node.create_subscription(DiagnosticStatus, SAFETY_STATUS, lambda m: safety.append(
                        {"level": str(m.level[0] if isinstance(m.level, bytes) else m.level), "message": m.message}),
                        LATCHED_QOS)
                    end = time.monotonic() + 5.0
                    while not safety and time.monotonic() < end:
                        rclpy.spin_once(node, timeout_sec=0.05)
                    node.destroy_subscription(late)
                    break
            fuzz_burst(args.fuzz - sum(fuzzer.sent.values()), first + n, first + n - 1)
            if args.limit_trip < 0:  # the ring's end: every output in (and answered), then the end marker
                last = first + n - 1 + (17 if args.node == "transfer" else 0)
                while (max(out_index) if out_index else 0) < last and time.monotonic() < deadline:
                    loop.spin_once(0.01)
            to_node.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
            to_node.publish(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME))
        loop.spin_until(lambda: bool(state["end"]) and any(s["level"] in "02" and s["message"] != "armed"
                                                            for s in statuses if "rejected" in s),
                        max(0.0, deadline - time.monotonic()))
        output, _ = child.communicate(timeout=max(1.0, deadline - time.monotonic()))
        final = [s for s in statuses if "rejected" in s]
        result = {"index": out_index, "value": out_values, "frames": out_frames, "exit": child.returncode,
                  "status": final[-1] if final else None, "fuzz_sent": fuzzer.sent, "resets": resets,
                  "safety_status": safety, "log": output.decode(errors="replace")[-3000:]}
    except (TimeoutError, RuntimeError, subprocess.TimeoutExpired) as error:
        result = {"error": str(error), "statuses": statuses}
    finally:
        close_peer(node, loop, child)
    return report(result)


if __name__ == "__main__":
    sys.exit(main())
