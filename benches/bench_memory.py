"""Peak memory per robot of large runs, core beside Numba and NumPy:
`python benches/bench_memory.py [--quick]`."""

import os

# Before numpy loads: OpenBLAS's idle threads would spin on the second core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from platoon.bench.memory import main

main()
