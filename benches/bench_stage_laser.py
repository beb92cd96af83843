"""Laser scans on Stage's cave and hospital worlds: `python benches/bench_stage_laser.py`."""

import os

# Before numpy loads: OpenBLAS's idle threads would spin on the second core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from platoon.bench.stage_laser import main

main()
