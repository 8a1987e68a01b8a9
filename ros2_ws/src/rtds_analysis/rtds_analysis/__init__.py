"""rtds_analysis: recording (rosbag2 bags via rosbags) and analysis of rtds runs."""

import os

# Before numpy loads (as in the loop nodes): idle OpenBLAS worker threads would spin on a busy machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
