"""Peak memory per robot of a large run: the core through ``platoon.simulate``, beside the
Numba counting-sort kernel and the NumPy baseline, each in a fresh subprocess.

Run: ``platoon bench memory [--quick]`` (or ``python benches/bench_memory.py``). Each child
builds a random start (the step bench's ``random`` family on the circle), then measures the
peak resident set (``VmHWM`` in ``/proc/self/status``) of the run over its resident set
once the initial state exists, divided by the robots: what the run itself costs. The peak is
reset just before the run (``/proc/self/clear_refs``), so that building the start (and
compiling Numba's kernels) does not count; where that file cannot be written the child says
so and its peak includes them.

By default the child runs with glibc's mmap threshold fixed at 1 MiB
(``MALLOC_MMAP_THRESHOLD_``), so that every large buffer is its own mapping, returned when
freed, and the peak is what the run holds live. With glibc's defaults the threshold grows
with each large buffer freed, later buffers come from the heaps of the threads' arenas, which
keep them after a free (180 bytes a robot against a live 143 +- 1 before the last row came
from the sorted storage, at any thread count). ``platoon bench memory`` prints both.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass

IMPLS = ("core", "numba", "numpy")
#: The core's run: 100 steps, every 100th recorded (two rows: the start and the end).
STEPS = 100
#: glibc's tunable that fixes the mmap threshold (bytes) in the child: the live peak.
LIVE_ENV = {"MALLOC_MMAP_THRESHOLD_": str(1 << 20)}
#: NumPy's peak is the same every step (its temporaries are freed after each): 5 steps.
NUMPY_STEPS = 5


def _rss() -> int:
    """The resident set now, bytes."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak() -> int:
    """The peak resident set of this process' memory, bytes: VmHWM, which clear_refs resets.

    Not ``ru_maxrss``: Linux carries the largest resident set of the image a process replaced
    across ``execve``, and a child forked from a large parent (pytest after a few hundred
    tests: 550 MB) reported the parent's size as its own peak (228-295 bytes a robot
    instead of 143, only in full test runs). ``ru_maxrss`` where /proc is missing.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _reset_peak() -> bool:
    """Resets the peak resident set to the current one (Linux 4.0+); whether it could."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


@dataclass(frozen=True)
class Result:
    """One child's figures."""

    impl: str
    n: int
    steps: int
    baseline: int  # bytes resident once the initial state exists
    peak: int  # bytes, the run's peak
    reset: bool  # whether the peak was reset before the run
    seconds: float

    @property
    def per_robot(self) -> float:
        """(peak - baseline) / N, bytes."""
        return (self.peak - self.baseline) / self.n


def child(impl: str, n: int, steps: int) -> Result:
    """Runs one implementation in this process and measures it (call it in a fresh one)."""
    import warnings

    import platoon

    from .step import numba_module, numpy_platoon, scenario

    nb = None
    if impl == "numba":
        nb = numba_module()
        if nb is None:
            raise SystemExit("numba not installed")
        nb.warm_up(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        sc = scenario(n, "circle", steps, "random")
        x0, w0 = sc.initial_state
        if impl == "core":  # what a first run imports and sets up, before the baseline
            platoon.simulate(scenario(3, "circle", 2, "random"), progress=False)
    gc.collect()
    reset = _reset_peak()
    baseline = _rss()
    t0 = time.perf_counter()
    if impl == "core":
        traj = platoon.simulate(sc, progress=False)
        assert len(traj) == 2, len(traj)
    elif impl == "numba":
        assert nb is not None
        g = nb.Gains.of(sc).array()
        x, w, ws = nb.fresh(x0, w0, sc.target.w0, g)  # the final row, beside the start
        nb.steps(x, w, ws, steps, g, 1)
    elif impl == "numpy":
        x, w, _ = numpy_platoon(sc).run(x0.copy(), w0.copy(), 0.0, steps)
    else:
        raise SystemExit(f"unknown implementation {impl!r}")
    seconds = time.perf_counter() - t0
    return Result(impl, n, steps, baseline, _peak(), reset, seconds)


def measure(impl: str, n: int, steps: int, *, live: bool = True) -> Result:
    """Runs :func:`child` in a fresh subprocess and returns its figures; ``live``: with the
    mmap threshold fixed (the run's live peak), else with the allocator's defaults."""
    code = (
        "import json, sys; from dataclasses import asdict; "
        "from platoon.bench.memory import child; "
        f"print(json.dumps(asdict(child({impl!r}, {n}, {steps}))))"
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    for name in LIVE_ENV:
        env.pop(name, None)
    if live:
        env.update(LIVE_ENV)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    if out.returncode:
        raise RuntimeError(f"the {impl} child at N = {n} failed:\n{out.stderr.strip()}")
    return Result(**json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    """Prints one row per implementation and size."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="N = 10^6 only (not 10^7)")
    args = ap.parse_args()
    from .step import NUMBA_MISSING, numba_module

    impls = ["core", "numpy"]
    if numba_module() is None:
        print(NUMBA_MISSING)
    else:
        impls.insert(1, "numba")
    sizes = [1_000_000] if args.quick else [1_000_000, 10_000_000]
    print(
        "peak resident memory of a run over the resident memory once its random start exists, "
        "each in a fresh process;\n"
        f"core: platoon.simulate, {STEPS} steps, record_every={STEPS} (two rows: x, w, "
        "w_star, repulsion, path_error); Numba: the counting-sort kernel,\n"
        f"{STEPS} steps in place on a copy of the start (serial); NumPy: {NUMPY_STEPS} steps "
        "(its peak is the same every step);\n"
        "live: glibc's mmap threshold fixed at 1 MiB (what the run holds); defaults: glibc's "
        "own (what its thread arenas also keep)"
    )
    print(
        f"{'impl':6s} {'malloc':8s} {'N':>9s} {'steps':>5s} {'state MB':>9s} {'run MB':>8s} {'B/robot':>8s} {'s':>6s}"
    )
    for n in sizes:
        for impl, live in [(i, v) for i in impls for v in (True, False)]:
            r = measure(impl, n, NUMPY_STEPS if impl == "numpy" else STEPS, live=live)
            state = n * 3 * 8  # x (N, 2) and w (N,)
            print(
                f"{impl:6s} {'live' if live else 'defaults':8s} {n:9d} {r.steps:5d} {state / 1e6:9.1f} "
                f"{(r.peak - r.baseline) / 1e6:8.1f} {r.per_robot:8.1f} {r.seconds:6.2f}"
                + ("" if r.reset else "  (peak not reset: includes the setup)")
            )


if __name__ == "__main__":
    main()
