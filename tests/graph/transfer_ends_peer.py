"""Both ends of the ring around a lone transfer_node: plays the MSD (interface_command) and the beam
(answers start probes, collects actuator_command), to test the transfer node when it runs late.

    transfer_ends_peer.py --transfer EXE --preset FILE --delay-s 0.017 --count 2000 --lag-s 1.0

Starts ``transfer_node`` (real time) as a child, completes the start handshake, then publishes ``--count``
commands in one message, stamped as if the run had started ``--lag-s`` ago (every deadline already
passed: the transfer node is late for all of them), position_k = velocity * k h, and the end marker at once. It
collects everything the transfer node releases until its end marker and prints one JSON line:
``{"released_index": [...], "released_position": [...], "transfer_exit": int, ...}``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from peer_exit import close_peer, report
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from rtds_common.qos import DIAGNOSTICS_QOS, LOOP_QOS
from rtds_common.runtime import LeanLoop
from rtds_common.start_handshake import PROBE_FRAME_ID
from rtds_common.topics import ACTUATOR_COMMAND, DIAGNOSTICS, INTERFACE_COMMAND, INTERFACE_FORCE, JOINT_NAME
from rtds_common.trajectory_codec import decode_trajectory, encode_trajectory

PERIOD_NS = 1_000_000
VELOCITY_M_PER_S = 0.5


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--transfer", required=True)
    parser.add_argument("--preset", required=True)
    parser.add_argument("--delay-s", type=float, required=True)
    parser.add_argument("--count", type=int, required=True)
    parser.add_argument("--lag-s", type=float, required=True)
    parser.add_argument("--timeout-s", type=float, default=60.0)
    args = parser.parse_args()
    deadline = time.monotonic() + args.timeout_s
    transfer = subprocess.Popen([args.transfer, "--ros-args", "--params-file", args.preset, "-p", "mode:=realtime",
                                 "-p", f"transfer.delay_s:={args.delay_s!r}", "-p", "sample_period_s:=0.001",
                                 # this peer plays the MSD without its clock exchanges: no offset to wait for
                                 "-p", "realtime.clock_correction:=false",
                                 # its ramp x = v t reaches 0.45 m: limits for that motion (the rig's are 20 mm)
                                 "-p", "safety.displacement_limit:=1.0", "-p", "safety.velocity_limit:=1.0"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    rclpy.init(args=[])
    node = rclpy.create_node("transfer_ends_peer")
    loop = LeanLoop(node)
    publisher = node.create_publisher(JointTrajectory, INTERFACE_COMMAND, LOOP_QOS)
    # the beam's side: the transfer node also reads the measured force (its force limit) and starts once matched
    _forces = node.create_publisher(JointTrajectory, INTERFACE_FORCE, LOOP_QOS)
    state: dict[str, object] = {"probe_back": False, "end": False}
    indices: list[int] = []
    positions: list[float] = []

    def on_actuator(data: bytes) -> None:
        batch = decode_trajectory(data)
        if batch.size == 0:
            if batch.frame_id == PROBE_FRAME_ID:
                state["probe_back"] = True
            else:
                state["end"] = True
            return
        assert batch.positions is not None
        indices.extend((np.rint(batch.sample_times_ns() / PERIOD_NS)).astype(np.int64).tolist())
        positions.extend(batch.positions.tolist())

    loop.subscribe_raw(JointTrajectory, ACTUATOR_COMMAND, on_actuator)
    statuses: list[dict[str, str]] = []

    def on_diagnostics(data: bytes) -> None:
        message = deserialize_message(data, DiagnosticArray)
        statuses.extend({"message": s.message, **{kv.key: kv.value for kv in s.values}} for s in message.status)

    loop.subscribe_raw(DiagnosticArray, DIAGNOSTICS, on_diagnostics, DIAGNOSTICS_QOS)
    result: dict[str, object] = {}
    try:
        while not (publisher.get_subscription_count() >= 1 and node.count_publishers(ACTUATOR_COMMAND) >= 1):
            if time.monotonic() > deadline:
                raise TimeoutError("transfer_node not matched")
            time.sleep(0.01)
        number = 0
        while not state["probe_back"]:
            if time.monotonic() > deadline:
                raise TimeoutError("no start probe came back")
            number += 1
            publisher.publish(encode_trajectory(number, np.zeros(0, np.int64), JOINT_NAME, frame_id=PROBE_FRAME_ID))
            loop.spin_until(lambda: bool(state["probe_back"]), 0.02)
        epoch_ns = (time.time_ns() - round(args.lag_s * 1e9)) // PERIOD_NS * PERIOD_NS
        k = np.arange(args.count)
        publisher.publish(encode_trajectory(epoch_ns, k * PERIOD_NS, JOINT_NAME,
                                            positions=VELOCITY_M_PER_S * k * PERIOD_NS / 1e9,
                                            velocities=np.full(args.count, VELOCITY_M_PER_S),
                                            accelerations=np.zeros(args.count)))
        publisher.publish(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME))
        loop.spin_until(lambda: bool(state["end"]) and bool(statuses), max(0.0, deadline - time.monotonic()))
        output, _ = transfer.communicate(timeout=max(1.0, deadline - time.monotonic()))
        epoch_index = epoch_ns // PERIOD_NS
        result = {"released_index": [i - epoch_index for i in indices], "released_position": positions,
                  "end_seen": state["end"], "transfer_exit": transfer.returncode, "transfer_status": statuses,
                  "transfer_log": output.decode(errors="replace")[-2000:]}
    except (TimeoutError, subprocess.TimeoutExpired) as error:
        result = {"error": str(error)}
    finally:
        close_peer(node, loop, transfer)
    return report(result)


if __name__ == "__main__":
    sys.exit(main())
