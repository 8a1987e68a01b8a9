"""rtds_transfer: The transfer system: delays the interface command (delay line of rtds_core)."""

import os

# Before numpy loads: idle OpenBLAS worker threads spin and steal the CPU from a real-time loop
# (measured in BENCHMARKS.md). A value set by the user wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
