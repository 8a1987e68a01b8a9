"""A sensor_msgs/JointState topic sampled from the loop: the beam's deflection profile, the numerical model's DOFs.

One message every ``d = max(1, round(1 / (rate h)))`` samples: the samples whose index k (execution time / h) is
a multiple of d, header.stamp = the execution time of sample k (the time base of the loop topics), header.frame_id
empty, fixed joint names, position and velocity one value per joint (velocity empty when built without it),
effort empty. Published raw (a CDR template filled from numpy, rtds_common.sensor_codec) on SENSOR_QOS
(rtds_common.qos) right after the sample is computed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from rtds_common.qos import SENSOR_QOS
from rtds_common.sensor_codec import JointStateArrayEncoder


def samples_per_message(rate: float, sample_period: float) -> int:
    """d = max(1, round(1 / (rate h))) for ``rate`` > 0 (messages per time unit) and the sample period h; 0 for
    ``rate`` 0 (off)."""
    return max(1, round(1.0 / (rate * sample_period))) if rate > 0.0 else 0


class SampledJointStates:
    """Publisher of the module doc on ``topic`` of ``node``; ``every`` = d; ``published`` counts the messages;
    ``publisher`` is the rclpy publisher (to wait for its readers' acknowledgements before the process ends)."""

    def __init__(self, node: Any, topic: str, names: list[str], rate: float, sample_period: float,
                 with_velocity: bool = True) -> None:
        self.every = samples_per_message(rate, sample_period)
        if self.every == 0:
            raise ValueError(f"{topic}: a rate of 0 publishes nothing: make no SampledJointStates")
        self.published = 0
        self._encoder = JointStateArrayEncoder(names, with_velocity=with_velocity)
        self.publisher = node.create_publisher(JointState, topic, SENSOR_QOS)

    def due(self, index: int) -> bool:
        """Whether sample ``index`` is one the topic carries."""
        return index % self.every == 0

    def first_due(self, first: int, count: int) -> int:
        """The position in a batch of ``count`` samples from index ``first`` of its first due sample (-1: none)."""
        due = -(-first // self.every) * self.every - first
        return due if due < count else -1

    def publish(self, stamp_ns: int, positions: np.ndarray, velocities: np.ndarray | None) -> None:
        """One message (ValueError when the arrays do not have the joints' shape (n,))."""
        self.publisher.publish(self._encoder.encode(stamp_ns, positions, velocities))
        self.published += 1
