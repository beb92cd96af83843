"""The ``platoon`` command: run scenarios, list the built-ins, show a saved run."""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import _core
from .config import Scenario, builtin_scenarios, load_scenario
from .errors import ConfigError, PlatoonError, SimulationError, SimulationInterrupted
from .metrics import DIVERGED_PATH_ERROR, properties, summary
from .trajectory import COLUMNS_FILE, Trajectory, load_trajectory

DEFAULT_SCENARIO = "reference-circle-3"


def _warn(message, category, filename, lineno, file=None, line=None) -> None:  # type: ignore[no-untyped-def]
    print(f"platoon: warning: {message}", file=sys.stderr)


#: Runs whose recording would exceed this are streamed to disk instead of kept in memory.
STREAM_BYTES = 1 << 30
#: Per-robot CSVs are written only up to this many robot-rows (they are the reference's format,
#: meant for small platoons).
CSV_ROBOT_ROWS = 5_000_000


def _write_arrays(
    traj: Trajectory, out: Path, streamed: bool, csv_header: bool = False
) -> list[Path]:
    """Saves the run's arrays (unless streamed: they are on disk), the per-robot CSVs (with a
    header line if ``csv_header``) and ``columns.txt``, which describes their columns."""
    if streamed:
        written = [out / "frames", out / "scenario.toml"]
    else:
        traj.save(out)
        written = [out / "trajectory.npz", out / "scenario.toml"]
    if len(traj) * traj.n_robots <= CSV_ROBOT_ROWS:
        written += [*traj.to_csv(out, header=csv_header), out / COLUMNS_FILE]
    else:
        print(f"platoon: skipped the per-robot CSVs ({traj.n_robots} robots)", file=sys.stderr)
    return written


def _available_memory() -> int:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 34


def _prepare_out(out: Path, needed: int, reclaimed: int) -> None:
    """Makes the output directory (parents too) and checks that it takes files and has room for
    ``needed`` bytes (``reclaimed``: what the files it replaces hold), before the run, so that
    a bad ``--out`` is one line up front rather than a traceback after the run."""
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError("--out", f"cannot create {out}: {e.strerror or e}") from None
    try:
        # A real file, not os.access: root passes access checks on a read-only filesystem.
        fd, probe = tempfile.mkstemp(prefix=".platoon-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ConfigError("--out", f"cannot write into {out}: {e.strerror or e}") from None
    from .simulate import check_room

    check_room(out, needed, "--out", reclaimed)


def _sizes(scenario: Scenario, plots: bool) -> tuple[int, int, int]:
    """Bytes a run writes: its arrays, its per-robot CSVs (0 when skipped), everything (with
    the figures and a margin)."""
    rows = math.ceil(scenario.steps / scenario.record_every) + 1
    n, d = scenario.n_robots, scenario.dim
    arrays = rows * (n * (2 * d + 2) + 2) * 8
    mode = scenario.robot_mode
    if mode is not None:
        arrays += rows * n * 7 * 8  # pose, goal, cmd
        every = getattr(mode, "record_scan_every", 0)
        laser = getattr(mode, "laser", None)
        if every and laser is not None:
            arrays += math.ceil(rows / every) * (n * laser.samples * 4 + 8)
    # %.6g with a sign, a point, an exponent and the delimiter: at most 14 characters.
    csv = rows * n * (2 * d + 2) * 14 if rows * n <= CSV_ROBOT_ROWS else 0
    return arrays, csv, arrays + csv + (FIGURE_BYTES if plots else 0) + (1 << 16)


#: Room kept for the figures (six PNGs of a few hundred kB at most).
FIGURE_BYTES = 4 << 20
#: Room kept for ``--animate`` (a default GIF of a 20 s animation takes a few MB).
ANIMATION_BYTES = 32 << 20


def _run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.steps is not None:
        scenario = scenario.with_(steps=args.steps)
    if args.integrator is not None:
        scenario = scenario.with_(integrator=args.integrator)
    out = Path(args.out) if args.out else Path("platoon-out") / scenario.name
    est, csv, needed = _sizes(scenario, plots=not args.no_plots)
    needed += ANIMATION_BYTES if args.animate else 0
    streamed = scenario.robot_mode is None and (
        args.stream or est > min(STREAM_BYTES, 0.4 * _available_memory())
    )
    # A streamed run truncates the frames of a run there before; their blocks come back.
    reclaimed = (
        sum(f.stat().st_blocks * 512 for f in (out / "frames").glob("*.npy"))
        if streamed and (out / "frames").is_dir()
        else 0
    )
    _prepare_out(out, needed, reclaimed)
    # Imported before the announcement, so that the run and its Ctrl-C handler start right after.
    from .simulate import deferred_interrupt, simulate

    print(
        f"platoon: {scenario.name}: {scenario.n_robots} robots, {scenario.steps} steps of "
        f"{scenario.dt:g} s ({scenario.integrator}); writing {est / 1e6:.1f} MB of arrays"
        + (f" and {csv / 1e6:.1f} MB of CSVs" if csv else "")
        + f" to {out}"
        + (" as it goes (streamed)" if streamed else ""),
        file=sys.stderr,
    )
    if (sensor := _stage_sensor(scenario)) is not None:
        print(f"platoon: laser from the Stage world: {sensor}", file=sys.stderr)
    start = time.perf_counter()
    # Ctrl-C during a run too small for simulate's own handler, or while the arrays are
    # written, only sets this flag: what was computed is saved, then the status is 130.
    with deferred_interrupt() as stop:
        try:
            traj = simulate(
                scenario,
                progress=args.progress,
                threads=args.threads,
                stream_to=out if streamed else None,
            )
        except SimulationInterrupted as e:
            traj, interrupted = e.trajectory, True
        else:
            interrupted = stop.requested
        elapsed = time.perf_counter() - start
        written = _write_arrays(traj, out, streamed, args.csv_header)
    if interrupted or stop.requested:
        print(
            f"platoon: interrupted after {len(traj) - 1} recorded steps; "
            f"saved to {out} (load with platoon.load_trajectory)",
            file=sys.stderr,
        )
        return 130
    if not args.no_plots:
        from .plot import save_equilibrium_figure, save_figures

        written += save_figures(traj, out)
        written += save_equilibrium_figure(traj, out)
    if args.animate:
        from .animate import default_name, save

        written.append(save(traj, out / default_name()))
    figures = summary(traj)
    print(figures)
    _print_estimates(traj)
    if (st := traj.stepping) is not None:
        print(
            f"dp54: {st['accepted']:.0f} steps accepted, {st['rejected']:.0f} rejected "
            f"({st['rejected_events']:.0f} at the barrier or not finite); steps "
            f"{st['h_min']:.3g}..{st['h_max']:.3g} s; smallest gap in w at any accepted step "
            f"{st['min_gap']:.6g} rad ({math.degrees(st['min_gap']):.4g} deg)"
        )
    # The paper's claims, PASS or FAIL; a failure is news, not an error: the status stays 0.
    print(properties(traj))
    print(f"simulated in {elapsed:.3f} s; wrote {len(written)} files to {out}:")
    for p in written:
        print(f"  {p.name}")
    if figures.diverged:
        print(
            f"platoon: run diverged: the path error is {figures.final_path_error:.3e} m at the "
            f"end (over {DIVERGED_PATH_ERROR:g} m); saved to {out}",
            file=sys.stderr,
        )
        return 1
    return 0


def _stage_sensor(scenario: Scenario) -> str | None:
    """The Stage sensor a robot run's laser comes from, in words (None if none)."""
    mode = scenario.robot_mode
    if mode is None or mode.laser is None:
        return None
    return mode.world.sensor_summary


def _scenarios(_: argparse.Namespace) -> int:
    for name in builtin_scenarios():
        sc = load_scenario(name)
        print(f"{name:28s} {sc.n_robots:3d} robots  {sc.path.type:15s} {sc.description}")
    return 0


def _show(args: argparse.Namespace) -> int:
    traj = load_trajectory(args.dir)
    print(f"{traj.scenario.name}: {traj.scenario.description}")
    print(summary(traj))
    _print_estimates(traj)
    print(properties(traj))
    return 0


def _print_estimates(traj: Trajectory) -> None:
    """The line on the robots' target estimates, in runs with estimated targets."""
    from .estimates import estimate_line

    line = estimate_line(traj)
    if line is not None:
        print(line)


def _export(args: argparse.Namespace) -> int:
    from .export import FORMATS, check_out, default_out, export, require_rosbags

    if args.dir is None:
        raise ConfigError("RUN_DIR", "is required: a directory written by `platoon run`")
    if args.format not in FORMATS:
        raise ConfigError("--format", f"must be one of {', '.join(FORMATS)}, got {args.format!r}")
    if args.robot_topics < 0:
        raise ConfigError("--robot-topics", f"must be >= 0, got {args.robot_topics}")
    require_rosbags()
    traj = load_trajectory(args.dir)
    out = Path(args.out) if args.out else default_out(args.dir, traj.scenario.name, args.format)
    check_out(out, args.format, "--out")
    print(
        f"platoon: exporting {traj.scenario.name} ({len(traj)} rows of {traj.n_robots} robots) "
        f"to {out} ({args.format})",
        file=sys.stderr,
    )
    start = time.perf_counter()
    export(traj, out, format=args.format, robot_topics=args.robot_topics, field="--out")
    files = [out] if out.is_file() else [f for f in out.iterdir() if f.is_file()]
    size = sum(f.stat().st_size for f in files)
    print(f"wrote {out} ({size / 1e6:.1f} MB) in {time.perf_counter() - start:.2f} s")
    return 0


def _animate(args: argparse.Namespace) -> int:
    from .animate import DEFAULT_SIZE, check_out, default_name, frame_timing, save

    if args.dir is None:
        raise ConfigError("RUN_DIR", "is required: a directory written by `platoon run`")
    options = {
        "fps": _number("--fps", args.fps),
        "speed": None if args.speed is None else _number("--speed", args.speed),
        "trail": None if args.trail is None else _number("--trail", args.trail),
        "scans": args.scans,
    }
    out = Path(args.out) if args.out else Path(args.dir) / default_name()
    try:
        traj = load_trajectory(args.dir)
        check_out(out, options["fps"])
        timing = frame_timing(traj, options["fps"], options["speed"])
        start = time.perf_counter()
        save(traj, out, **options)
    except ConfigError as e:
        # The API names its arguments; here they are the command's options.
        if e.field in ("fps", "speed", "trail", "scans", "out"):
            raise ConfigError(f"--{e.field}", e.message) from None
        raise
    w, h = DEFAULT_SIZE
    print(
        f"wrote {out} ({timing.frames} frames of {w}x{h} at {timing.fps:g} fps, "
        f"{timing.speed:g}x; {out.stat().st_size / 1e6:.1f} MB) in "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0


def _report(args: argparse.Namespace) -> int:
    from .report import write_report

    start = time.perf_counter()
    out = write_report(args.dir, args.out, animation=args.animation)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - start:.1f} s")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from .sweeps import SweepInterrupted, builtin_sweeps, load_sweep, sweep

    if args.list:
        for name in builtin_sweeps():
            sw = load_sweep(name)
            print(f"{name:20s} {sw.rollouts:8d} rollouts  {sw.description}")
        return 0
    if args.sweep is None:
        raise ConfigError("SWEEP", "is required: a sweep file or a built-in's name (--list)")
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", f"must be >= 1, got {args.workers}")
    if args.threads is not None and args.threads < 1:
        raise ConfigError("--threads", f"must be >= 1, got {args.threads}")
    sw = load_sweep(args.sweep)
    if args.chunk is not None:
        import dataclasses

        if args.chunk < 1:
            raise ConfigError("--chunk", f"must be >= 1, got {args.chunk}")
        sw = dataclasses.replace(sw, chunk=args.chunk)
    out = Path(args.out) if args.out else Path("platoon-out") / f"sweep-{sw.name}"
    plan = sw.plan()  # every rollout checked before a cluster starts
    client, cluster = _dask(args)
    where = (
        f"the cluster at {args.scheduler}"
        if args.scheduler
        else f"a local Dask cluster of {args.workers} worker processes"
        if client is not None
        else "this machine's threads"
    )
    print(
        f"platoon: sweep {sw.name}: {_count(plan.rollouts, 'rollout')} of {sw.scenario.name} "
        f"in {_count(plan.chunks, 'chunk')} of {sw.chunk}, on {where}; writing to {out}",
        file=sys.stderr,
    )
    start = time.perf_counter()
    try:
        res = sweep(
            sw, executor=client, out=out, threads=args.threads, progress=args.progress,
            retry_failed=args.retry_failed,
        )  # fmt: skip
    except SweepInterrupted as e:
        done = len(list((e.result.out / "rollouts").glob("chunk-*.parquet")))
        print(
            f"platoon: interrupted; {done} of {e.result.chunks} chunks are in {out}: "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    took = time.perf_counter() - start
    print(
        f"{_count(res.computed, 'chunk')} computed in {took:.1f} s, {res.skipped} found in {out}; "
        f"{len(res.failed)} failed; table: {out / 'rollouts'} (platoon.sweeps.read_table)"
    )
    for c, msg in list(res.failed.items())[:3]:
        print(f"platoon: chunk {c} failed: {msg}", file=sys.stderr)
    bad = res.failed_rollouts()
    if bad:
        print(f"{len(bad)} of {res.rollouts} rollouts did not run to the end (their rows have "
              "NaN figures and an 'error'), for example:")  # fmt: skip
        for r, msg in list(bad.items())[:3]:
            print(f"  rollout {r}: {msg}")
    if args.plot:
        from .plot import save_sweep_figures

        for p in save_sweep_figures(out):
            print(f"  {p}")
    return 0 if res.complete else 1


def _dask(args: argparse.Namespace) -> tuple[Any, Any]:
    """The Dask client (and the LocalCluster it started) that ``--workers`` or
    ``--scheduler`` ask for; (None, None) for this machine's threads."""
    if args.workers is None and args.scheduler is None:
        return None, None
    flag = "--scheduler" if args.scheduler else "--workers"
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError(flag, "needs the dask extra: pip install 'platoon[dask]'") from None
    if args.scheduler:
        try:
            return Client(args.scheduler, timeout=args.connect_timeout), None
        except (OSError, TimeoutError, ValueError) as e:
            raise ConfigError("--scheduler", f"cannot connect to {args.scheduler}: {e}") from None
    cluster = LocalCluster(
        n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None
    )
    return Client(cluster), cluster


def _number(flag: str, text: str) -> float:
    """A command-line number, or a ConfigError naming the flag (the range is checked later)."""
    try:
        return float(text)
    except ValueError:
        raise ConfigError(flag, f"must be a number, got {text!r}") from None


def _bench(args: argparse.Namespace) -> int:
    import subprocess

    if args.runs < 1:
        raise ConfigError("--runs", f"must be >= 1, got {args.runs}")
    if args.family is not None:
        families = ("even", "random", "crowded")  # platoon.bench.step.FAMILIES
        names = [f.strip() for f in args.family.split(",")]
        if not all(f in families for f in names):
            raise ConfigError(
                "--family", f"must be names of {', '.join(families)}, got {args.family!r}"
            )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")  # idle OpenBLAS threads spin otherwise
    which = ["step", "laser"] if args.which == "all" else [args.which]
    for name in which:
        argv = ["platoon bench"]
        if name == "step":
            argv += [*(["--quick"] if args.quick else []), "--runs", str(args.runs)]
            if args.family is not None:
                argv += ["--family", args.family]
            if args.integrator != "euler":
                argv += ["--integrator", args.integrator]
        elif name == "memory" and args.quick:
            argv += ["--quick"]
        module = {"stage": "stage_laser"}.get(name, name)
        code = f"import sys; sys.argv = {argv!r}; from platoon.bench.{module} import main; main()"
        status = subprocess.run([sys.executable, "-c", code], env=env, check=False).returncode
        if status:
            return status
    return 0


def parser() -> argparse.ArgumentParser:
    """The argument parser of the ``platoon`` command."""
    p = argparse.ArgumentParser(prog="platoon", description=__doc__)
    p.add_argument("--version", action="version", version=f"platoon {_core.__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario file or built-in, save arrays, CSVs, figures")
    run.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"a TOML file or a built-in name (default: {DEFAULT_SCENARIO})",
    )
    run.add_argument("--out", help="output directory (default: platoon-out/NAME)")
    run.add_argument("--steps", type=int, help="override the number of steps")
    run.add_argument(
        "--integrator", choices=["euler", "rk4", "dp54"], help="override the integrator"
    )
    run.add_argument("--no-plots", action="store_true", help="skip the figures")
    run.add_argument(
        "--animate",
        action="store_true",
        help="also write animation.mp4 (animation.gif without the video extra)",
    )
    run.add_argument(
        "--csv-header",
        action="store_true",
        help="start each robot CSV with a line of column names (columns.txt describes them)",
    )
    run.add_argument(
        "--stream",
        action="store_true",
        help="write rows to disk as they come (automatic for runs larger than memory allows)",
    )
    run.add_argument(
        "--threads", type=int, help="worker threads for large platoons (default: all cores)"
    )
    bar = run.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None)
    bar.add_argument("--no-progress", dest="progress", action="store_false")
    run.set_defaults(func=_run)
    swp = sub.add_parser(
        "sweep", help="run a parameter study (a sweep file or built-in) into a Parquet table"
    )
    swp.add_argument("sweep", nargs="?", metavar="SWEEP", help="a sweep file or a built-in's name")
    swp.add_argument("--out", help="the sweep's directory (default: platoon-out/sweep-NAME)")
    where = swp.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="start a local Dask cluster of N worker processes"
    )
    where.add_argument("--scheduler", help="join a running Dask cluster: tcp://HOST:PORT")
    swp.add_argument(
        "--connect-timeout", type=float, default=30.0, help="seconds to reach --scheduler"
    )
    swp.add_argument("--chunk", type=int, help="rollouts per chunk (default: the sweep's)")
    swp.add_argument(
        "--threads", type=int, help="threads per chunk (default: all cores here, 1 on workers)"
    )
    swp.add_argument("--plot", action="store_true", help="write the figures to DIR/figures/")
    swp.add_argument(
        "--retry-failed", action="store_true", help="run the chunks that failed before again"
    )
    swp.add_argument("--list", action="store_true", help="list the built-in sweeps")
    sbar = swp.add_mutually_exclusive_group()
    sbar.add_argument("--progress", dest="progress", action="store_true", default=None)
    sbar.add_argument("--no-progress", dest="progress", action="store_false")
    swp.set_defaults(func=_sweep)
    sc = sub.add_parser("scenarios", help="list the built-in scenarios")
    sc.set_defaults(func=_scenarios)
    bench = sub.add_parser("bench", help="time the core beside NumPy (see BENCHMARKS.md)")
    bench.add_argument(
        "which", nargs="?", default="all", choices=["all", "step", "laser", "stage", "memory"]
    )
    bench.add_argument("--quick", action="store_true", help="smaller sizes")
    bench.add_argument(
        "--family",
        help="step: comma-separated start families, of even, random, crowded (default: all)",
    )
    bench.add_argument(
        "--runs",
        type=int,
        default=1,
        help="step: repeat the table, then print each cell's best (for a shared, noisy machine)",
    )
    bench.add_argument(
        "--integrator",
        default="euler",
        choices=["euler", "rk4"],
        help="step: rk4 times RK4's steps beside Euler's (10^4 to 10^6 robots)",
    )
    bench.set_defaults(func=_bench)
    show = sub.add_parser("show", help="print the summary of a saved run")
    show.add_argument("dir", help="a directory written by `platoon run`")
    show.set_defaults(func=_show)
    from .export import ROBOT_TOPICS

    export = sub.add_parser(
        "export", help="write a saved run as a ROS bag (MCAP, rosbag2 or rosbag1) for Foxglove"
    )
    export.add_argument("dir", nargs="?", metavar="RUN_DIR", help="a directory of `platoon run`")
    export.add_argument(
        "--format", default="mcap", help="mcap (one file, default), rosbag2 (a folder), rosbag1"
    )
    export.add_argument(
        "--out", help="the file (rosbag2: folder) to write (default: RUN_DIR/NAME.mcap, ...)"
    )
    export.add_argument(
        "--robot-topics",
        type=int,
        default=ROBOT_TOPICS,
        help=f"per-robot topics up to this many robots, a PoseArray beyond ({ROBOT_TOPICS})",
    )
    export.set_defaults(func=_export)
    anim = sub.add_parser(
        "animate", help="write a saved run as a video (MP4, GIF) or an HTML animation"
    )
    anim.add_argument("dir", nargs="?", metavar="RUN_DIR", help="a directory of `platoon run`")
    anim.add_argument(
        "--out", help="FILE.mp4, .gif or .html (default: RUN_DIR/animation.mp4, .gif without "
        "the video extra)"
    )  # fmt: skip
    anim.add_argument("--fps", default="20", help="frames per second (default: 20)")
    anim.add_argument(
        "--speed",
        help="simulated seconds per second of video (default: the run in at most 20 s, "
        "never slower than real time)",
    )
    anim.add_argument(
        "--trail", help="seconds of trail behind each robot, 0 for none (default: a tenth of a lap)"
    )
    anim.add_argument(
        "--scans", action="store_true", help="draw the recorded laser scans: hits and beams"
    )
    anim.set_defaults(func=_animate)
    rep = sub.add_parser(
        "report", help="write one self-contained HTML page of a saved run (report.html)"
    )
    rep.add_argument("dir", metavar="RUN_DIR", help="a directory written by `platoon run`")
    rep.add_argument("--out", help="the page to write (default: RUN_DIR/report.html)")
    rep.add_argument(
        "--animation",
        choices=["auto", "video", "jshtml", "none"],
        default="auto",
        help="embed the animation as MP4 (video extra), jshtml, or not (default: auto)",
    )
    rep.set_defaults(func=_report)
    return p


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, 1 for a failed run)."""
    args = parser().parse_args(argv)
    warnings.showwarning = _warn
    try:
        return int(args.func(args))
    except ConfigError as e:
        print(f"platoon: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"platoon: run failed: {e}", file=sys.stderr)
        return 1
    except PlatoonError as e:
        print(f"platoon: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # Outside a run (loading, figures): nothing computed is lost.
        print("platoon: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
