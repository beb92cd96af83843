"""Robot-steps per second of platoon's core beside the NumPy baseline, in one process.

Run: python benches/bench_step.py [--quick]. Prints a table; BENCHMARKS.md records the figures.
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

import platoon

from .numpy_dgvf import NumpyPlatoon, circle, figure_eight


def scenario(n: int, kind: str, steps: int) -> platoon.Scenario:
    """N robots spread evenly with gaps near d_opt, on a circle or the figure eight; D scales
    with d_opt so the gaps' dynamics stay stable (see the spacing warning)."""
    gap = 2 * math.pi / n
    path = platoon.Circle(radius=2.0) if kind == "circle" else platoon.Lissajous(a=2.0, b=0.5)
    return platoon.Scenario(
        name=f"bench-{kind}-{n}",
        path=path,
        control=platoon.Control(k=1.5, speed=1.0, kw=0.8, D=min(1.0, 0.9 * gap)),
        spacing=platoon.Spacing(d_opt=0.9 * gap, r=0.5 * gap, r_top=0.1 * gap),
        robots=platoon.Robots(count=n, layout="on_path", spread="even"),
        steps=steps,
        dt=0.05,
        record_every=steps,
    )


def best(fn, repeat: int, rounds: int = 1, pause: float = 0.3) -> float:
    """Best wall time of `repeat` calls, in `rounds` rounds `pause` seconds apart (on a shared
    machine a neighbour's load can last seconds: rounds spread over time see quiet moments)."""
    times = []
    for r in range(rounds):
        if r:
            time.sleep(pause)
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
    return min(times)


def core_rates(
    sc: platoon.Scenario, steps: int, threads: tuple[int, ...], repeat: int
) -> list[float]:
    """Robot-steps per second of the core stepping a built simulation (as the NumPy baseline
    steps a built platoon: setup excluded), one recorded row per call, for each thread count.
    Each count steps its own simulation, built and warmed up by one call first (its pages
    touched, its threads started: a long run's steady state, not its first call); the counts
    take turns call by call, so that a neighbour's load on this shared machine falls on all of
    them alike rather than on one; each gets its best of ``repeat`` calls."""
    from platoon.simulate import _build

    sims = [_build(sc, sc.integrator, t) for t in threads]

    def run(sim) -> float:
        start = time.perf_counter()
        sim.advance(steps, steps)
        return time.perf_counter() - start

    for sim in sims:
        run(sim)  # warm up
    best_times = [math.inf] * len(threads)
    for _ in range(repeat):
        for j, sim in enumerate(sims):
            best_times[j] = min(best_times[j], run(sim))
    return [sc.n_robots * steps / b for b in best_times]


def bench(n: int, kind: str, steps: int, repeat: int) -> tuple[float, float, float]:
    """(core serial, core 2 threads, numpy) robot-steps per second for one size."""
    sc = scenario(n, kind, steps)
    x0, w0 = sc.initial_state
    t1, t2 = core_rates(sc, steps, (1, 2), repeat)
    s = sc.spacing
    ref = NumpyPlatoon(
        path=circle(2.0) if kind == "circle" else figure_eight(2.0, 0.5),
        k=1.5, speed=1.0, kw=0.8, D=sc.control.D, C=sc.coordination_gain,
        r=s.r, r_top=s.r_top, R=s.R, dt=0.05,
    )  # fmt: skip
    np_steps = max(1, min(steps, 2_000_000 // (n * 40) + 1))
    t_np = best(lambda: ref.run(x0.copy(), w0.copy(), 0.0, np_steps), repeat)
    return t1, t2, n * np_steps / t_np


def main() -> None:
    """Prints the table."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer repeats")
    ap.add_argument(
        "--runs", type=int, default=1, help="repeat the table, then print each cell's best"
    )
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    sizes = [3, 100, 10_000] if args.quick else [3, 100, 10_000, 100_000, 1_000_000]
    print(
        f"platoon {platoon.__version__}, numpy {np.__version__}, {platform.processor() or platform.machine()}"
    )
    print("robot-steps per second; ratios: serial core / NumPy, and 2 threads / serial")
    head = ("path", "N", "core 1 thread", "core 2 threads", "NumPy", "vs NumPy", "2t/1t")
    runs: dict[tuple[str, int], list[tuple[float, float, float]]] = {}
    for run in range(args.runs):
        if args.runs > 1:
            print(f"run {run + 1} of {args.runs}")
        print("{:10s} {:>8s} {:>14s} {:>15s} {:>10s} {:>9s} {:>6s}".format(*head))
        for kind in ("circle", "lissajous"):
            for n in sizes:
                # About 4e7 robot-steps per call (0.2-0.5 s): a call's fixed costs (taking the
                # state into sorted order and back, its one recorded row) amortised as in a run.
                steps = max(40, min(20_000, 40_000_000 // n))
                one, two, ref = bench(n, kind, steps, 7 if n < 1_000_000 else 5)
                runs.setdefault((kind, n), []).append((one, two, ref))
                print(
                    f"{kind:10s} {n:8d} {one:14.3e} {two:15.3e} {ref:10.3e} {one / ref:9.1f} {two / one:6.2f}"
                )
    if args.runs > 1:
        # A neighbour's load slows a core for seconds at a time on a shared machine: each
        # number's best over whole runs is the machine's, the ratios of each run show the rest.
        print(f"best of {args.runs} runs, each number on its own; then the ratios of each run")
        print("{:10s} {:>8s} {:>14s} {:>15s} {:>10s} {:>9s} {:>6s}  per run".format(*head))
        for (kind, n), rs in runs.items():
            one, two, ref = (max(r[i] for r in rs) for i in range(3))
            each = "; ".join(f"{r[0] / r[2]:.1f} {r[1] / r[0]:.2f}" for r in rs)
            print(
                f"{kind:10s} {n:8d} {one:14.3e} {two:15.3e} {ref:10.3e} {one / ref:9.1f} {two / one:6.2f}  {each}"
            )
    sc = platoon.load_scenario("reference-circle-3")
    platoon.simulate(sc)
    t = best(lambda: platoon.simulate(sc, progress=False), 100, rounds=5)
    x0, w0 = sc.initial_state
    s = sc.spacing
    ref = NumpyPlatoon(
        path=circle(1.8), k=3.0, speed=-1.0, kw=1.0, D=1.0, C=sc.coordination_gain,
        r=s.r, r_top=s.r_top, R=s.R, dt=0.1,
    )  # fmt: skip
    t_np = best(lambda: ref.run(x0.copy(), w0.copy(), 0.0, 999), 3)
    print(
        f"reference-circle-3 rollout (3 robots x 999 steps, all rows recorded): "
        f"core {t * 1e6:.0f} us through platoon.simulate, numpy {t_np * 1e3:.1f} ms, "
        f"ratio {t_np / t:.0f}"
    )
    from platoon.simulate import _build

    def core_only() -> None:
        _build(sc, sc.integrator).advance(999, 999, snapshot=True)

    last = sc.with_(record_every=999)
    t_core = best(core_only, 100, rounds=5)
    t_last = best(lambda: platoon.simulate(last, progress=False), 100, rounds=5)
    print(
        f"  the same, first and last rows only: {t_last * 1e6:.0f} us through platoon.simulate, "
        f"{t_core * 1e6:.0f} us building and stepping the core simulation alone"
    )
    bench_batch(1_000 if args.quick else 10_000)


def bench_batch(rollouts: int) -> None:
    """Throughput of a sweep: `rollouts` x (3 robots x 1000 steps), summaries only."""
    base = platoon.load_scenario("reference-circle-3").with_(steps=1000)
    kw = np.random.default_rng(0).uniform(0.5, 1.0, rollouts)
    for threads in (1, None):
        t = best(
            lambda threads=threads: platoon.simulate_batch(
                base, vary={"control.kw": kw}, record="summary", threads=threads, progress=False
            ),
            2,
        )
        label = "1 thread" if threads == 1 else "all cores"
        print(
            f"batch: {rollouts} rollouts x 3 robots x 1000 steps, summary only, {label}: "
            f"{t:.2f} s ({rollouts * 3000 / t:.3e} robot-steps/s)"
        )


if __name__ == "__main__":
    main()
