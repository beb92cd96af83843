"""The DGVF step, rollouts and sweeps beside NumPy: `python benches/bench_step.py [--quick]`."""

import os

# Before numpy loads: OpenBLAS's idle threads would spin on the second core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from platoon.bench.step import main

main()
