"""Runs a scenario through the Rust core: checks, chunks, progress, interrupts."""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import shutil
import signal
import threading
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from . import _core
from .config import Scenario, as_scenario
from .config._checks import check_allocation
from .config.estimation import estimation_args
from .equilibria import equilibrium
from .errors import ConfigError, PlatoonWarning, SimulationError, SimulationInterrupted
from .trajectory import FRAMES, Trajectory, atomic_write, write_error

#: Most robot-steps per chunk: large enough that the per-call overhead vanishes.
CHUNK_ROBOT_STEPS = 2_000_000
#: Seconds a chunk aims at, so that Ctrl-C and the progress bar respond quickly: chunks are
#: sized from the time the previous one took (a step's cost varies 30-fold between paths).
CHUNK_SECONDS = 0.2
#: Runs of at most this many robot-steps (milliseconds) are one call into the core, without an
#: interrupt handler; longer ones go in chunks with one, so Ctrl-C keeps what was computed.
FAST_ROBOT_STEPS = 100_000
#: Runs with at least this many robot-steps show a progress bar unless told otherwise.
PROGRESS_ROBOT_STEPS = 5_000_000


def max_tangent_norm(scenario: Scenario) -> float:
    """max |f'(w)| over one period of a closed path, or over the robots' w range +- 2 pi."""
    path = scenario.path
    period = path.period
    if period is not None:
        cached = _TANGENT_MAX.get(id(path))
        if cached is not None and cached[0] is path:
            return cached[1]
        w = np.linspace(-period / 2, period / 2, 4097)
    else:
        w0 = scenario.initial_state[1]
        speed = abs(scenario.control.speed) * scenario.steps * scenario.dt
        w = np.linspace(w0.min() - 2 * math.pi, w0.max() + 2 * math.pi + speed, 4097)
    tan = path.eval(w)[1]
    value = float(np.sqrt(np.max(np.einsum("ij,ij->i", tan, tan))))
    if period is not None:
        _TANGENT_MAX[id(path)] = (path, value)
    return value


# Closed paths' max |f'| by path object (kept alive with it, so ids are not reused), so that
# checking the many variants of a batch costs one evaluation per path.
_TANGENT_MAX: dict[int, tuple[Any, float]] = {}


def spacing_stiffness(scenario: Scenario) -> float:
    """Kw (m D |alpha'(d_opt)| + C): the fastest rate of the gaps' linearised dynamics about
    d_opt (m = 2 for a pair, 4 for the alternating mode of a longer chain), 0 for one robot."""
    n = scenario.n_robots
    if n < 2:
        return 0.0
    c, s = scenario.control, scenario.spacing
    slope = _alpha_slope(c.repulsion, s.d_opt, s.r, s.r_top, s.R, c.alpha_max)
    m = 2 if n == 2 else 4
    return c.kw * (m * c.D * slope + scenario.coordination_gain)


@functools.lru_cache(maxsize=1024)
def _alpha_slope(
    kind: str, d_opt: float, r: float, r_top: float, R: float, alpha_max: float
) -> float:
    """|alpha'(d_opt)| by central differences (cached: sweeps check many equal spacings)."""
    h = 1e-6 * d_opt
    a = _core.alpha(
        kind, np.array([d_opt - h, d_opt + h]), r=r, r_top=r_top, R=R, alpha_max=alpha_max
    )
    return float(abs(a[1] - a[0]) / (2 * h))


def check_scenario(scenario: Scenario) -> list[str]:
    """Warnings worth giving before a run (each is also issued as a PlatoonWarning, or kept
    by :func:`collected_warnings` when this thread is inside one)."""
    memo = scenario._memo
    msgs = memo.get("checks")
    if msgs is None:
        msgs = memo["checks"] = _check_messages(scenario)
    sink = getattr(_COLLECTING, "sink", None)
    for m in msgs:
        if sink is not None:
            sink.append(m)
        else:
            warnings.warn(m, PlatoonWarning, stacklevel=3)
    return list(msgs)


_COLLECTING = threading.local()


@contextlib.contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """Within it, :func:`check_scenario`'s messages on this thread go into the list it gives
    instead of being issued as warnings. Per thread, unlike ``warnings.catch_warnings``, which
    swaps process-wide state: sweeps run chunks on many threads of one worker at once."""
    previous = getattr(_COLLECTING, "sink", None)
    sink: list[str] = []
    _COLLECTING.sink = sink
    try:
        yield sink
    finally:
        _COLLECTING.sink = previous


def _check_messages(scenario: Scenario) -> list[str]:
    msgs = []
    if scenario.integrator == "euler":
        k = max(scenario.control.k_per_axis(scenario.dim))
        fmax = max_tangent_norm(scenario)
        g = scenario.dt * k * (1 + fmax**2)
        if g >= 2:
            msgs.append(
                f"Euler is unstable here: dt k (1 + max|f'|^2) = {scenario.dt:g} * {k:g} * "
                f"(1 + {fmax:.4g}^2) = {g:.4g} >= 2; expect a scattered cloud of points instead of "
                "the path (reduce dt or k, or use integrator = 'rk4')"
            )
    eq_msg = _equilibrium_step_message(scenario)
    if eq_msg is not None:
        msgs.extend(eq_msg)
    elif scenario.integrator == "euler":
        spacing_gain = spacing_stiffness(scenario) * scenario.dt
        if spacing_gain >= 2:
            msgs.append(
                f"Euler is unstable at the desired spacing: dt Kw (m D |alpha'(d_opt)| + C) = "
                f"{spacing_gain:.4g} >= 2 (m = 4 for chains, 2 for a pair); gaps will not settle "
                "(scale D with d_opt, reduce dt or Kw, or use integrator = 'rk4')"
            )
    period = scenario.path.period
    n, d = scenario.n_robots, scenario.spacing.d_opt
    if period is not None and n * d > period:
        msgs.append(
            f"{n} robots at d_opt = {d:.4g} rad need {n * d:.4g} rad, more than the path's period "
            f"{period:.4g}: they cannot all keep d_opt"
        )
    return msgs


#: The step check solves the equilibrium (dense, O(N^3)) for platoons of 2 up to this many
#: point robots; larger ones get the estimate at d_opt (:func:`spacing_stiffness`).
STEP_CHECK_ROBOTS = 200


def _equilibrium_step_message(scenario: Scenario) -> list[str] | None:
    """The step check of the w-dynamics linearised at the equilibrium's gaps: Euler needs
    dt |lambda| < 2 and RK4 dt |lambda| < 2.785 for every eigenvalue lambda (real: the
    Jacobian is symmetric). None when it does not apply (robot runs, one robot or more than
    :data:`STEP_CHECK_ROBOTS`, another integrator, or no ordered equilibrium found)."""
    name = {"euler": "Euler", "rk4": "RK4"}.get(scenario.integrator)
    n = scenario.n_robots
    if name is None or scenario.robot_mode is not None or not 2 <= n <= STEP_CHECK_ROBOTS:
        return None
    try:
        eq = equilibrium(scenario)
    except ConfigError:
        return None
    lam, dt_max = eq.stiffest(scenario.integrator)
    if scenario.dt < dt_max:
        return []
    lam_s = f"{lam.real:.4g}" if lam.imag == 0 else f"{lam:.4g}"
    gap = float(np.min(eq.gaps)) if eq.gaps.size else float("nan")
    return [
        f"{name} is unstable at the desired spacing: at the equilibrium's gaps (smallest "
        f"{math.degrees(gap):.4g} deg) the w-dynamics has the eigenvalue {lam_s} 1/s, and "
        f"dt = {scenario.dt:g} s is past the largest stable step {dt_max:.4g} s "
        f"(dt |lambda| < {2 if name == 'Euler' else 2.785}); gaps will not settle "
        "(reduce dt, Kw or D" + (", or use integrator = 'rk4')" if name == "Euler" else ")")
    ]


def _build(scenario: Scenario, integrator: str, threads: int | None = None) -> Any:
    memo = scenario._memo
    args = memo.get("core")
    if args is None:
        x0, w0 = scenario.initial_state
        c, s = scenario.control, scenario.spacing
        args = memo["core"] = (
            (
                scenario.path.core,
                np.ascontiguousarray(x0, dtype=np.float64),
                np.ascontiguousarray(w0, dtype=np.float64),
            ),
            {
                "w_star0": scenario.target.w0,
                "dt": scenario.dt,
                "k": np.asarray(c.k_per_axis(scenario.dim), dtype=np.float64),
                "speed": c.speed,
                "kw": c.kw,
                "D": c.D,
                "C": None if c.C in ("auto", "equal") else float(c.C),
                "design": "equal" if c.C == "equal" else None,
                "C_anchor": c.C_anchor,
                "d_opt": s.d_opt,
                "repulsion": c.repulsion,
                "r": s.r,
                "r_top": s.r_top,
                "R": s.R,
                "alpha_max": c.alpha_max,
                "rtol": scenario.rtol,
                "atol": scenario.atol,
                "dt_min": scenario.dt_min,
                "dt_max": scenario.dt_max,
            },
        )
    return _core.Simulation(*args[0], integrator=integrator, threads=threads, **args[1])


def simulate(
    scenario: Scenario | str | os.PathLike[str],
    *,
    steps: int | None = None,
    integrator: str | None = None,
    progress: bool | None = None,
    threads: int | None = None,
    stream_to: str | Path | None = None,
) -> Trajectory:
    """Runs ``scenario`` (a Scenario, a built-in's name or a TOML file's path, as
    :func:`platoon.load_scenario` takes) and returns its :class:`Trajectory`.

    ``steps`` and ``integrator`` override the scenario's. ``progress``: True or False forces the
    progress bar on or off; None shows it for long runs. ``threads``: worker threads for large
    platoons (None: all cores; 1: serial); the arrays are bit-identical whatever the count.
    ``stream_to``: a directory; each chunk's rows are written there as they come (one ``.npy``
    file per array under ``frames/``, filled in place), so a run larger than memory fits on
    disk, and the returned trajectory's arrays are memory-mapped from those files. Ctrl-C stops
    between chunks and raises :class:`SimulationInterrupted`, whose ``trajectory`` holds every
    row computed so far (and, when streaming, is on disk and loadable).

    >>> import platoon
    >>> traj = platoon.simulate(platoon.load_scenario("reference-circle-2"), steps=10)
    >>> traj.x.shape, traj.w.shape
    ((11, 2, 2), (11, 2))
    """
    scenario = as_scenario(scenario, "simulate")
    changes: dict[str, Any] = {}
    if steps is not None:
        changes["steps"] = steps
    if integrator is not None:
        changes["integrator"] = integrator
    if changes:
        scenario = scenario.with_(**changes)
    check_scenario(scenario)
    check_memory(scenario, streamed=stream_to is not None)
    with _named_bugs(scenario):
        return _simulate(scenario, progress=progress, threads=threads, stream_to=stream_to)


@contextlib.contextmanager
def _named_bugs(scenario: Scenario) -> Iterator[None]:
    """Puts the scenario's name into the core's internal errors (a panic caught at the
    binding: a bug), so that a report says which scenario found it."""
    try:
        yield
    except SimulationError as e:
        if "this is a bug" not in str(e) or str(e).startswith(f"{scenario.name}: "):
            raise
        raise SimulationError(f"{scenario.name}: {e}") from e


def recording_bytes(scenario: Scenario) -> int:
    """Bytes of the arrays a run of ``scenario`` records (with its scans, in robot mode)."""
    rows = math.ceil(scenario.steps / scenario.record_every) + 1
    n, d = scenario.n_robots, scenario.dim
    mode = scenario.robot_mode
    if mode is None:
        estimates = n if scenario.target.estimation is not None else 0
        return rows * (2 + n * (2 * d + 2) + estimates) * 8
    # t, w*, and per robot pose 3, goal 2, cmd 2, w, repulsion, path error 2.
    total = rows * (2 + 11 * n) * 8
    if mode.laser is not None and mode.record_scan_every > 0:
        scans = math.ceil(rows / mode.record_scan_every)
        total += scans * (8 + n * mode.laser.samples * 4)
    return total


def check_memory(scenario: Scenario, *, streamed: bool) -> None:
    """Refuses, before anything runs, a run whose recording kept in memory cannot fit in
    this machine's memory (a robot run's twice: its chunks and their concatenation)."""
    nbytes = recording_bytes(scenario) * (1 if scenario.robot_mode is None else 2)
    if streamed or nbytes < 1 << 26:  # 64 MB: no need to ask the machine (it costs 20 us)
        return
    rows = math.ceil(scenario.steps / scenario.record_every) + 1
    hint = (
        "" if scenario.robot_mode is not None else " (stream them to disk: stream_to or --stream)"
    )
    check_allocation(
        "steps",
        nbytes,
        f"keeping {rows} recorded rows of {scenario.n_robots} robots in memory{hint}",
    )


def _simulate(
    scenario: Scenario,
    *,
    progress: bool | None,
    threads: int | None,
    stream_to: str | Path | None,
) -> Trajectory:
    """:func:`simulate` once the scenario is checked."""
    if scenario.robot_mode is not None:
        if stream_to is not None:
            raise ConfigError(
                "stream_to", "robot runs are kept in memory; streaming them is not supported yet"
            )
        return _simulate_robots(scenario, progress=progress, threads=threads)
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        raise ConfigError("threads", f"must be an integer >= 1 or None, got {threads!r}")
    sim = _build(scenario, scenario.integrator, threads)
    if scenario.target.estimation is not None:
        # Estimated targets step through their own loop (rust/sim/estimated.rs).
        sim = _core.EstimatedSimulation(sim, **estimation_args(scenario))
    n, total, every = scenario.n_robots, scenario.steps, scenario.record_every
    chunk = max(1, CHUNK_ROBOT_STEPS // max(n, 1))
    show = progress if progress is not None else n * total >= PROGRESS_ROBOT_STEPS
    if stream_to is None and total <= chunk and n * total <= FAST_ROBOT_STEPS and not show:
        # A tiny run (milliseconds): one call, no interrupt handler (two signal.signal calls
        # would add a tenth to a 3-robot run), no bar.
        rows = sim.advance(total, every, snapshot=True)
        return Trajectory._of_run(scenario, rows, sim.coordination_gain, True, _stepping(sim))
    sink: _Sink = (
        _StreamSink(Path(stream_to), scenario, sim.coordination_gain)
        if stream_to is not None
        else _MemorySink(scenario)
    )
    if total <= chunk and n * total <= FAST_ROBOT_STEPS and not show:
        sink.append(sim.advance(total, every, snapshot=True))
        return sink.trajectory(scenario, sim, complete=True)
    bar = progress_bar(show, total, scenario.name)
    with deferred_interrupt() as stop:
        try:
            done = 0
            todo = min(chunk, max(1, FAST_ROBOT_STEPS // max(n, 1)))
            while done < total and not stop.requested:
                todo = min(todo, total - done)
                start = time.perf_counter()
                sink.advance(sim, todo, every)
                took = time.perf_counter() - start
                done += todo
                bar.update(todo)
                todo = _next_chunk(todo, took, chunk)
        finally:
            bar.close()
        sink.snapshot(sim)
        if stop.requested:
            raise SimulationInterrupted(sink.trajectory(scenario, sim, complete=done == total))
    return sink.trajectory(scenario, sim, complete=True)


def _stepping(sim: Any) -> dict[str, float] | None:
    """The adaptive integrator's figures of a point-robot simulation (None but for dp54; an
    estimated-target simulation, which dp54 does not step, has none)."""
    return getattr(sim, "stepping", None)


def _next_chunk(steps: int, took: float, most: int) -> int:
    """Steps for the next chunk: about CHUNK_SECONDS at the pace of the last one (which took
    ``took`` s for ``steps``), growing at most fourfold, between 1 and ``most``."""
    aim = steps * 4 if took <= 0 else int(steps * CHUNK_SECONDS / took)
    return max(1, min(most, aim, steps * 4))


class _NoBar:
    """Stands in for tqdm when no bar is shown (creating a disabled tqdm costs 25 us)."""

    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(show: bool, total: int, desc: str) -> Any:
    """A tqdm progress bar over steps, or a no-op stand-in."""
    if not show:
        return _NoBar()
    return tqdm(total=total, unit="step", leave=False, desc=desc)


class _Interrupt:
    requested = False


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[_Interrupt]:
    """Turns Ctrl-C into a flag checked between chunks, so the chunk under way is kept.

    Outside the main thread (where signal handlers cannot be set) Ctrl-C behaves as usual.
    """
    state = _Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return

    def handler(signum: int, frame: Any) -> None:
        state.requested = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, previous)


def _simulate_robots(
    scenario: Scenario, *, progress: bool | None, threads: int | None
) -> Trajectory:
    """The robot mode: control periods in chunks, events and scans recorded."""
    from .robots import core_args, event_table, initial_poses

    mode = scenario.robot_mode
    # The scenario's check built one on the default threads, untouched: the first run takes it.
    sim = scenario._memo.pop("robot_sim", None) if threads is None else None
    if sim is None:
        planner = _build(scenario, scenario.integrator, 1)
        poses = initial_poses(mode, scenario.initial_state[0])
        sim = _core.RobotSimulation(
            planner, np.ascontiguousarray(poses), threads=threads, **core_args(mode)
        )
    total, every = scenario.steps, scenario.record_every
    samples = max(sim.samples, 1)
    chunk = max(1, CHUNK_ROBOT_STEPS // (scenario.n_robots * (1 + samples // 20)))
    show = progress if progress is not None else scenario.n_robots * total * samples >= 5 * 10**7
    bar = progress_bar(show, total, scenario.name)
    parts: list[dict[str, np.ndarray]] = []
    interrupted = False
    with deferred_interrupt() as stop:
        try:
            done = 0
            todo = min(chunk, max(1, FAST_ROBOT_STEPS // (scenario.n_robots * samples)))
            while done < total and not stop.requested:
                todo = min(todo, total - done)
                start = time.perf_counter()
                parts.append(sim.advance(todo, every, mode.record_scan_every))
                took = time.perf_counter() - start
                done += todo
                bar.update(todo)
                todo = _next_chunk(todo, took, chunk)
        finally:
            bar.close()
        parts.append(sim.snapshot(mode.record_scan_every > 0))
        interrupted = stop.requested
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    traj = Trajectory(
        scenario=scenario,
        t=cat["t"],
        x=np.ascontiguousarray(cat["pose"][:, :, :2]),
        w=cat["w"],
        w_star=cat["w_star"],
        repulsion=cat["repulsion"],
        path_error=cat["path_error"],
        coordination_gain=sim.coordination_gain,
        complete=not interrupted,
        pose=cat["pose"],
        goal=cat["goal"],
        cmd=cat["cmd"],
        scan=cat["scan"] if mode.record_scan_every > 0 else None,
        scan_t=cat["scan_t"] if mode.record_scan_every > 0 else None,
        events=event_table(*sim.events()),
    )
    if interrupted:
        raise SimulationInterrupted(traj)
    return traj


class _Sink:
    """Where a run's chunks go."""

    def append(self, rows: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def advance(self, sim: Any, steps: int, every: int) -> None:
        """Advances ``sim`` by ``steps``, keeping the rows it records."""
        self.append(sim.advance(steps, every))

    def snapshot(self, sim: Any) -> None:
        """Keeps ``sim``'s current state as one more row."""
        self.append(sim.snapshot())

    def trajectory(self, scenario: Scenario, sim: Any, *, complete: bool) -> Trajectory:
        raise NotImplementedError


class _MemorySink(_Sink):
    """The run's arrays, allocated once for all its rows (their pages are taken as rows are
    written) and filled in place by the core: no chunk is copied, nothing concatenated."""

    def __init__(self, scenario: Scenario) -> None:
        rows = math.ceil(scenario.steps / scenario.record_every) + 1
        n, d = scenario.n_robots, scenario.dim
        self.arrays = {
            "t": np.empty(rows), "x": np.empty((rows, n, d)), "w": np.empty((rows, n)),
            "w_star": np.empty(rows), "repulsion": np.empty((rows, n)),
            "path_error": np.empty((rows, n, d)),
        }  # fmt: skip
        # Estimated targets: their estimates too, the rows copied in (no advance_into there).
        self.estimated = scenario.target.estimation is not None
        if self.estimated:
            self.arrays["w_hat"] = np.empty((rows, n))
        self.rows = 0

    def append(self, rows: dict[str, np.ndarray]) -> None:
        k = len(rows["t"])
        for name, a in self.arrays.items():
            a[self.rows : self.rows + k] = rows[name]
        self.rows += k

    def advance(self, sim: Any, steps: int, every: int) -> None:
        if self.estimated:
            return super().advance(sim, steps, every)
        # The first row's x and w are the start, which the scenario holds: a large platoon's
        # are written at the end (``trajectory``), not held beside the run all along.
        self.rows += sim.advance_into(steps, every, self.arrays, self.rows, defer_start=True)

    def snapshot(self, sim: Any) -> None:
        """The last row: the simulation's state goes into it (no copy beside the row), and
        the simulation is not used after."""
        if self.estimated:
            return super().snapshot(sim)
        self.rows += sim.snapshot_into(self.arrays, self.rows, last=True)

    def trajectory(self, scenario: Scenario, sim: Any, *, complete: bool) -> Trajectory:
        if not self.estimated and sim.start_deferred:
            sim.write_start_into(self.arrays, 0)
        k, arrays = self.rows, self.arrays
        if k < len(arrays["t"]):  # an interrupted run: the rows written
            arrays = {name: a[:k] for name, a in arrays.items()}
        return Trajectory._of_run(scenario, arrays, sim.coordination_gain, complete, _stepping(sim))


class _StreamSink(_Sink):
    """Writes each chunk into pre-sized ``.npy`` files and records how many rows are valid."""

    def __init__(self, directory: Path, scenario: Scenario, coordination_gain: float) -> None:
        self.dir = directory
        rows = math.ceil(scenario.steps / scenario.record_every) + 1
        n, d = scenario.n_robots, scenario.dim
        shapes = {
            "t": (rows,), "x": (rows, n, d), "w": (rows, n), "w_star": (rows,),
            "repulsion": (rows, n), "path_error": (rows, n, d),
        }  # fmt: skip
        if scenario.target.estimation is not None:
            shapes["w_hat"] = (rows, n)
        frames = directory / FRAMES
        files = {a: frames / f"{a}.npy" for a in shapes}
        try:
            frames.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError("stream_to", f"cannot create {frames}: {e.strerror or e}") from None
        # The files about to be replaced give their room back first.
        reclaimed = sum(_allocated(f) for f in files.values())
        needed = sum(_npy_bytes(sh) for sh in shapes.values()) + STREAM_SLACK_BYTES
        check_room(directory, needed, "stream_to", reclaimed)
        try:
            (directory / "trajectory.npz").unlink(missing_ok=True)
            if "w_hat" not in shapes:  # an estimated run's, left in this directory
                (frames / "w_hat.npy").unlink(missing_ok=True)
            with atomic_write(directory / "scenario.toml") as fh:
                fh.write(scenario.to_toml(resolved=True).encode("utf-8"))
            self.files = {a: _preallocated_npy(files[a], sh) for a, sh in shapes.items()}
        except OSError as e:
            raise write_error(getattr(e, "filename", None) or directory, e) from e
        self.rows = self.recorded = 0
        self.meta = {
            "rows": rows,
            "rows_written": 0,
            "complete": False,
            "coordination_gain": coordination_gain,
        }
        self._write_meta()

    def _on_disk(self) -> str:
        """What a failed write leaves: the rows meta.json counts, all of them loadable."""
        done = self.recorded
        return f"; {done} rows are on disk in {self.dir} (platoon.load_trajectory reads them)"

    def _write_meta(self) -> None:
        # meta.json is replaced whole, so it always counts rows that are on disk.
        try:
            with atomic_write(self.dir / FRAMES / "meta.json") as fh:
                fh.write(json.dumps(self.meta).encode("utf-8"))
        except SimulationError as e:
            note = self._on_disk() if self.recorded else ""
            raise SimulationError(f"{e}{note}") from e.__cause__
        self.recorded = self.meta["rows_written"]

    def append(self, rows: dict[str, np.ndarray]) -> None:
        k = len(rows["t"])
        try:
            for a, f in self.files.items():
                f[self.rows : self.rows + k] = rows[a]
                f.flush()
        except OSError as e:
            raise write_error(self.dir / FRAMES, e, self._on_disk() if self.recorded else "") from e
        self.rows += k
        self.meta["rows_written"] = self.rows
        self._write_meta()

    def trajectory(self, scenario: Scenario, sim: Any, *, complete: bool) -> Trajectory:
        self.meta["complete"] = complete
        self._write_meta()
        for f in self.files.values():
            f.flush()
        del self.files
        from .trajectory import load_trajectory

        return load_trajectory(self.dir)


#: Room for meta.json, scenario.toml and the filesystem's own blocks beside the arrays.
STREAM_SLACK_BYTES = 1 << 16


def _npy_bytes(shape: tuple[int, ...]) -> int:
    """Size of a float64 ``.npy`` file of ``shape`` (header included)."""
    return 128 + 8 * math.prod(shape) if math.prod(shape) else 128


def _allocated(path: Path) -> int:
    """Bytes of disk a file holds (0 if there is none)."""
    try:
        return path.stat().st_blocks * 512
    except (OSError, AttributeError):
        return 0


def check_room(directory: Path, needed: int, field: str, reclaimed: int = 0) -> None:
    """Raises ConfigError(``field``) when the filesystem of ``directory`` has less than
    ``needed`` bytes free (counting ``reclaimed``, the files a run replaces)."""
    free = shutil.disk_usage(directory).free
    if needed > free + reclaimed:
        have = free + reclaimed
        raise ConfigError(
            field,
            f"not enough room in {directory}: the run writes {needed} bytes "
            f"({needed / 1e6:.1f} MB), {have} bytes ({have / 1e6:.1f} MB) are free",
        )


def _preallocated_npy(path: Path, shape: tuple[int, ...]) -> np.memmap:
    """A float64 ``.npy`` file of ``shape``, its blocks allocated on disk, memory-mapped.

    A sparse file (what ``open_memmap`` makes) gets its blocks when the map is written; on a
    full disk that write is a SIGBUS that kills the process without a word, so the blocks are
    reserved here, where a full disk is an OSError.
    """
    with path.open("wb") as fh:
        header = {"descr": "<f8", "fortran_order": False, "shape": shape}
        np.lib.format.write_array_header_1_0(fh, header)
        size = fh.tell() + 8 * math.prod(shape)
        fh.flush()
        try:
            os.posix_fallocate(fh.fileno(), 0, size)
        except AttributeError:  # no posix_fallocate (macOS): a sparse file, as before
            fh.truncate(size)
        except OSError as e:
            e.filename = str(path)
            raise
    return np.lib.format.open_memmap(path, mode="r+")
