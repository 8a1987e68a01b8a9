"""The end-of-run markers on the loop topics: an empty JointTrajectory (no points) ends a run; with
``header.frame_id`` = ``rtds/abort`` it ends a run that failed (``rtds_common.loop_node`` says what each node does
with them). Observers (the recorder, the online analysis) compare received bytes with these; this module imports
only the codec, so that they do not load a loop node's numerics."""

from __future__ import annotations

import numpy as np

from rtds_common.topics import JOINT_NAME
from rtds_common.trajectory_codec import encode_trajectory

#: header.frame_id of the marker that ends a failed run
ABORT_FRAME_ID = "rtds/abort"
#: the serialized end-of-run marker
END_MARKER = bytes(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME))
#: the serialized marker that ends a failed run
ABORT_MARKER = bytes(encode_trajectory(0, np.zeros(0, np.int64), JOINT_NAME, frame_id=ABORT_FRAME_ID))
