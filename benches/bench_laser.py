"""Laser scans beside a NumPy raycaster: `python benches/bench_laser.py`."""

import os

# Before numpy loads: OpenBLAS's idle threads would spin on the second core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from platoon.bench.laser import main

main()
