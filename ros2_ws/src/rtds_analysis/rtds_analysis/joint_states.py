"""A sensor_msgs/JointState topic of a bag as arrays: the one reader of beam_profile and numerical_state.

Both topics have one message per recorded sample, header.stamp = the sample's execution time (ns, the time base
of the loop topics), the same joint names in every message, ``position`` one value per joint and ``velocity``
one per joint or empty. ``read_joint_states`` checks that layout and returns the messages sorted by stamp, with
times relative to the run's sample 0 (the first interface_command sample; the first message when the bag has no
interface_command), as rtds_analyze's. No ROS import here.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.bag import BagError, open_reader

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class JointStates:
    """The messages of one JointState topic: ``time`` (m,) in time units from the run's sample 0, ``stamps_ns``
    (m,), the joint ``names`` (n), ``position`` (m, n) and ``velocity`` (m, n) or None (empty in a message)."""

    time: FloatArray
    stamps_ns: npt.NDArray[np.int64]
    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray | None


def run_origin_ns(reader: Any, connections: list[Any]) -> int | None:
    """Time (ns) of the run's sample 0: the first sample of the first non-empty interface_command batch."""
    from rtds_common.trajectory_codec import TrajectoryFormatError, decode_trajectory

    command = [c for c in connections if c.topic.rstrip("/").split("/")[-1] == "interface_command"]
    if not command:
        return None
    for _, _, data in reader.messages(connections=command[:1]):
        try:
            batch = decode_trajectory(bytes(data))
        except TrajectoryFormatError:
            continue
        if batch.size:  # start probes and end markers are empty; sample 0 is the first batch with samples
            return int(batch.stamp_ns) + int(batch.offsets_ns[0])
    return None


def read_joint_states(path: Path | str, topic: str, error: type[BagError] = BagError) -> JointStates | None:
    """The messages of ``topic`` (found by name, any namespace) in the bag at ``path``; None when the bag has no
    such topic or it is empty. BagError with a one-line reason for an unreadable bag; ``error`` (a BagError) for
    messages that break the layout (names that differ between messages, position or velocity counts that differ
    from the number of names)."""
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    reader = open_reader(path)
    try:
        connections = list(reader.connections)
        chosen = [c for c in connections if c.topic.rstrip("/").split("/")[-1] == topic]
        if not chosen or sum(c.msgcount for c in chosen) == 0:
            return None
        types = get_typestore(Stores.ROS2_JAZZY)
        names: tuple[str, ...] | None = None
        stamps: list[int] = []
        rows: list[FloatArray] = []
        velocities: list[FloatArray] = []
        try:
            for count, (connection, _, data) in enumerate(reader.messages(connections=chosen)):
                message: Any = types.deserialize_cdr(bytes(data), connection.msgtype)
                if names is None:
                    names = tuple(message.name)
                elif tuple(message.name) != names:
                    raise error(f"{path}: {topic} message {count}: joint names differ from the first message's")
                n = len(names)
                position, velocity = np.asarray(message.position), np.asarray(message.velocity)
                if position.size != n:
                    raise error(f"{path}: {topic} message {count}: {position.size} positions for {n} names")
                if velocity.size not in (0, n):
                    raise error(f"{path}: {topic} message {count}: {velocity.size} velocities for {n} names")
                stamps.append(message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec)
                rows.append(position)
                velocities.append(velocity)
        except (ValueError, KeyError, OSError, IndexError, struct.error) as failure:  # truncated or corrupt
            raise BagError(f"{path}: cannot read {topic}: {str(failure).splitlines()[0] or type(failure).__name__}") \
                from None
        origin = run_origin_ns(reader, connections)
    finally:
        reader.close()
    assert names is not None
    stamp_array = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(stamp_array, kind="stable")
    stamp_array = stamp_array[order]
    rates: FloatArray | None = None
    if all(v.size for v in velocities):
        rates = np.asarray(velocities, dtype=np.float64)[order]
    origin_ns = origin if origin is not None else int(stamp_array[0])
    time = np.asarray((stamp_array - origin_ns) * 1e-9, dtype=np.float64)  # stamps: ns of the run's time unit
    return JointStates(time, stamp_array, names, np.asarray(rows, dtype=np.float64)[order], rates)
