"""Whether an executor delivers the middleware's message info with raw messages, as the loop nodes need it.

    message_info_probe.py --executor events

The loop nodes take some inputs with their message info (``LeanLoop.subscribe_raw_with_info``): the clock offset
exchanges (``rtds_common.clock_sync``) and the online analysis time a message by ``received_timestamp``, when the
DDS layer received it, not when the niced or busy process took it. An executor that cannot deliver it cannot
replace the lean loop, however fast it is (bench_graph.py, part ``executors``). One node publishes raw
JointTrajectory bytes to itself and takes them with a two-argument callback under ``--executor`` (``lean``: the
LeanLoop; ``single`` / ``events``: bench/ring_peer.py's PublicLoop over rclpy's SingleThreadedExecutor / experimental
EventsExecutor). Prints one JSON line: ``executor``, ``message_info`` (true when a message came with its
``received_timestamp``), ``detail`` (what came, or the error it raised). Exit status 0 either way: the answer is
the data.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ring_peer import EXECUTORS, PublicLoop


def probe(executor: str, timeout_s: float) -> dict[str, Any]:
    """Publish to itself until a message arrives with its info (or ``timeout_s``); what happened."""
    import numpy as np
    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from rtds_common.qos import LOOP_QOS
    from rtds_common.runtime import LeanLoop
    from rtds_common.topics import JOINT_NAME
    from rtds_common.trajectory_codec import encode_trajectory

    rclpy.init(args=[])
    node = rclpy.create_node(f"message_info_probe_{executor}")
    topic = f"rtds_bench_info_{secrets.token_hex(3)}"
    received: list[Any] = []
    try:
        loop: Any = LeanLoop(node) if executor == "lean" else PublicLoop(node, executor)
        loop.subscribe_raw_with_info(JointTrajectory, topic, lambda data, info: received.append(info))
        publisher = node.create_publisher(JointTrajectory, topic, LOOP_QOS)
        sample = bytes(encode_trajectory(0, np.zeros(1, np.int64), JOINT_NAME, positions=np.zeros(1)))
        deadline = time.monotonic() + timeout_s
        while not received and time.monotonic() < deadline:
            publisher.publish(sample)
            loop.spin_once(0.05)
        if not received:
            return {"executor": executor, "message_info": False, "detail": f"nothing received in {timeout_s:g} s"}
        info = received[0]
        stamp = info.get("received_timestamp") if isinstance(info, dict) else getattr(info, "received_timestamp", None)
        return {"executor": executor, "message_info": bool(stamp), "detail": f"{type(info).__name__} "
                f"received_timestamp={stamp}"}
    except Exception as error:  # what the executor raised is the finding
        return {"executor": executor, "message_info": False, "detail": f"{type(error).__name__}: {error}"}
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--executor", choices=EXECUTORS, required=True)
    parser.add_argument("--timeout", type=float, default=5.0, help="give up after this many seconds")
    args = parser.parse_args(argv)
    print(json.dumps(probe(args.executor, args.timeout)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
