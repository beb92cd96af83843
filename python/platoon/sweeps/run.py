"""Running a sweep: chunks of rollouts on this machine's threads, any
``concurrent.futures.Executor`` or a Dask cluster, their rows written as they come."""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import re
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ..batch import SUMMARY_FIELDS, _variant, batch_refusal, simulate_batch
from ..config import Scenario
from ..errors import ConfigError, PlatoonError, SimulationError, SimulationInterrupted
from ..properties import PROPERTY_FIELDS
from ..simulate import _COLLECTING, collected_warnings
from .description import ROBOT_FIELDS, Keep, Sweep, load_sweep
from .store import Store, read_failed, read_table

#: Chunks kept in flight per worker thread of an executor: one running, one queued, so a
#: worker never waits for the driver; more would only be lost by a killed worker.
IN_FLIGHT_PER_THREAD = 2
#: Most distinct warning messages a sweep keeps (a random design can give many).
MAX_WARNINGS = 20


@dataclass(frozen=True)
class Task:
    """One chunk's work, as it travels to a worker: for each group of rollouts sharing a
    shape, its base scenario and the ``vary`` columns."""

    chunk: int
    groups: tuple[tuple[Scenario, dict[str, np.ndarray], int, int], ...]
    keep: Keep
    threads: int | None


@dataclass
class ChunkResult:
    """What a worker sends back: the figures of the chunk's rollouts in order (or the error
    that stopped it), the kept arrays, the checks' warnings."""

    chunk: int
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    error: str | None = None
    seconds: float = 0.0


def run_chunk(task: Task) -> ChunkResult:
    """Runs one chunk (on a worker): point robots through :func:`platoon.simulate_batch`,
    robot runs and estimated targets (:func:`platoon.batch.batch_refusal`) through
    :func:`platoon.simulate`, parallel across the chunk's scenarios. An
    error of the rollouts' (a ConfigError, a SimulationError) is returned, not raised, so the
    chunk is recorded as failed and the sweep goes on."""
    start = time.perf_counter()
    parts: list[dict[str, np.ndarray]] = []
    arrays: dict[str, np.ndarray] = {}
    with collected_warnings() as caught:
        try:
            for g, (base, vary, lo, hi) in enumerate(task.groups):
                if batch_refusal(base) is None:
                    got, kept = _point_group(base, vary, task.keep, task.threads)
                else:
                    got, kept = _one_by_one(base, vary, hi - lo, task.keep, task.threads)
                parts.append(got)
                if kept:
                    arrays[f"@{g}.rollouts"] = np.arange(lo, hi, dtype=np.int64)
                    arrays |= {f"{k}@{g}": v for k, v in kept.items()}
        except SimulationInterrupted:  # Ctrl-C in a rollout run in this thread: the sweep's
            raise
        except PlatoonError as e:
            where = _where(task, len(parts))
            return ChunkResult(
                task.chunk, error=f"{where}{type(e).__name__}: {e}", warnings=_messages(caught),
                seconds=time.perf_counter() - start,
            )  # fmt: skip
    names = list(dict.fromkeys(k for p in parts for k in p))
    metrics = {
        k: np.concatenate([p[k] if k in p else _failed_rows((k,), _rows(p), "")[k] for p in parts])
        for k in names
    }  # a group of point robots beside robot runs: null counts where they do not apply
    if arrays:
        arrays["rollout"] = np.concatenate(
            [np.arange(lo, hi, dtype=np.int64) for _, _, lo, hi in task.groups]
        )
    return ChunkResult(task.chunk, metrics, arrays, _messages(caught), None,
                       time.perf_counter() - start)  # fmt: skip


def _where(task: Task, group: int) -> str:
    if len(task.groups) == 1:
        return ""
    _, _, lo, hi = task.groups[group]
    return f"in the batch of rollouts {lo}..{hi - 1}: "


def _messages(caught: list[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(caught))


#: The column that says why a rollout has no figures (null for every rollout that ran).
ERROR_COLUMN = "error"
#: Columns whose values are true/false (null in a failed rollout's row), and counts.
_BOOL_FIELDS = ("order_settled", "stuck")
_INT_FIELDS = ("stalls", "waits")
_NAMED = re.compile(r"^rollout (\d+): ")


def _failed_rows(names: tuple[str, ...], n: int, message: str) -> dict[str, np.ndarray]:
    """The rows of ``n`` rollouts that did not run to the end: NaN figures, null flags and
    counts, and ``message`` in the error column."""
    out: dict[str, np.ndarray] = {}
    for k in names:
        if k in _BOOL_FIELDS or k in _INT_FIELDS or k.endswith("_pass"):
            out[k] = np.full(n, None, dtype=object)
        else:
            out[k] = np.full(n, np.nan)
    out[ERROR_COLUMN] = np.full(n, message, dtype=object)
    return out


def _failed_arrays(base: Scenario, n: int, keep: Keep) -> dict[str, np.ndarray]:
    """NaN kept arrays for ``n`` failed rollouts, shaped as their siblings'."""
    robots, dim = base.n_robots, base.dim
    kept: dict[str, np.ndarray] = {}
    if keep.final:
        kept |= {"final_x": np.full((n, robots, dim), np.nan),
                 "final_w": np.full((n, robots), np.nan), "final_w_star": np.full(n, np.nan)}  # fmt: skip
    if keep.trajectories:  # as simulate_batch records every keep.every-th step
        rows = math.ceil(base.steps / keep.every) + 1
        kept["t"] = np.minimum(np.arange(rows) * keep.every, base.steps) * base.dt
        shapes = {"x": (rows, robots, dim), "path_error": (rows, robots, dim), "w": (rows, robots),
                  "repulsion": (rows, robots), "w_star": (rows,)}  # fmt: skip
        for a in keep.trajectories:
            kept[a] = np.full((n, *shapes[a]), np.nan, dtype=keep.dtype)
    return kept


def _joined(
    parts: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]],
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    parts = [p for p in parts if len(next(iter(p[0].values())))]
    metrics = {k: np.concatenate([m[k] for m, _ in parts]) for k in parts[0][0]}
    kept = {
        k: parts[0][1][k] if k == "t" else np.concatenate([a[k] for _, a in parts])
        for k in parts[0][1]
    }
    return metrics, kept


def _rows(metrics: dict[str, np.ndarray]) -> int:
    return len(next(iter(metrics.values())))


def _rows_of(vary: dict[str, np.ndarray]) -> int:
    return len(next(iter(vary.values()))) if vary else 1


def _point_group(
    base: Scenario, vary: dict[str, np.ndarray], keep: Keep, threads: int | None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The group's rollouts in one batch; a rollout whose state stops being finite gets a row
    of its own with its error, and the others are run again without it (the batch names the
    first it finds; the rollouts on either side of it are run as two batches, and so on)."""
    n = _rows_of(vary)
    try:
        metrics, kept = _point_batch(base, vary, keep, threads)
    except SimulationError as e:
        found = _NAMED.match(str(e))
        names = SUMMARY_FIELDS + PROPERTY_FIELDS
        if n == 1:
            message = f"SimulationError: {_NAMED.sub('', str(e))}"
            return _failed_rows(names, 1, message), _failed_arrays(base, 1, keep)
        k = int(found.group(1)) if found and int(found.group(1)) < n else n // 2
        if found:  # k is known to fail: its row, then the rollouts on either side
            message = f"SimulationError: {_NAMED.sub('', str(e))}"
            middle = (_failed_rows(names, 1, message), _failed_arrays(base, 1, keep))
            sides = [(0, k), (k + 1, n)]
        else:
            middle, sides = None, [(0, k), (k, n)]
        parts = []
        for lo, hi in sides:
            if hi > lo:
                parts.append(_point_group(base, _sliced(vary, lo, hi), keep, threads))
            if middle is not None and lo == 0:
                parts.append(middle)
        return _joined(parts)
    metrics[ERROR_COLUMN] = np.full(n, None, dtype=object)
    return metrics, kept


def _sliced(vary: dict[str, np.ndarray], lo: int, hi: int) -> dict[str, np.ndarray]:
    return {k: v[lo:hi] for k, v in vary.items()}


def _point_batch(
    base: Scenario, vary: dict[str, np.ndarray], keep: Keep, threads: int | None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    res = simulate_batch(
        base, vary=vary or None, record="summary", threads=threads, progress=False,
        tail=keep.tail, tol_path=keep.tol_path, tol_gap=keep.tol_gap, tol_rate=keep.tol_rate,
    )  # fmt: skip
    metrics = {k: res.summary[k] for k in SUMMARY_FIELDS + PROPERTY_FIELDS}
    kept: dict[str, np.ndarray] = {}
    if keep.final:
        kept |= {"final_x": res.final_x, "final_w": res.final_w, "final_w_star": res.final_w_star}
    if keep.trajectories:
        tr = simulate_batch(
            base, vary=vary or None, record=keep.trajectories, record_every=keep.every,
            dtype=keep.dtype, threads=threads, progress=False,
        )  # fmt: skip
        kept["t"] = tr.t
        kept |= {a: tr.arrays[a] for a in keep.trajectories}
    return metrics, kept


def _one_by_one(
    base: Scenario, vary: dict[str, np.ndarray], n: int, keep: Keep, threads: int | None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    from ..metrics import summary
    from ..properties import properties
    from ..simulate import simulate

    scenarios = [_variant(base, vary, i) for i in range(n)] if vary else [base]
    robots = base.robot_mode is not None

    names = SUMMARY_FIELDS + PROPERTY_FIELDS + (ROBOT_FIELDS if robots else ())

    def one(sc: Scenario) -> tuple[dict[str, Any], Any, list[str]]:
        with collected_warnings() as caught:
            try:
                traj = simulate(sc, progress=False, threads=1)
            except SimulationInterrupted:  # Ctrl-C, not this rollout's failure
                raise
            except PlatoonError as e:  # this rollout's: a row of its own, the others go on
                row = {
                    k: v[0] for k, v in _failed_rows(names, 1, f"{type(e).__name__}: {e}").items()
                }
                return row, None, caught
        s = summary(traj, tail=keep.tail, tol_path=keep.tol_path, tol_gap=keep.tol_gap)
        fig = {k: getattr(s, k) for k in SUMMARY_FIELDS if hasattr(s, k)}
        fig |= {"final_gap_min": min(s.final_gaps, default=np.nan),
                "final_gap_max": max(s.final_gaps, default=np.nan),
                "converged_at": np.nan if s.converged_at is None else s.converged_at}  # fmt: skip
        if robots:
            fig |= {k: getattr(s, k) for k in ROBOT_FIELDS}
        fig |= properties(
            traj, tail=keep.tail, tol_path=keep.tol_path, tol_gap=keep.tol_gap,
            tol_rate=keep.tol_rate,
        ).row()  # fmt: skip
        fig[ERROR_COLUMN] = None
        return fig, traj, caught

    workers = threads if threads is not None else (os.cpu_count() or 1)
    if workers > 1 and len(scenarios) > 1:
        with cf.ThreadPoolExecutor(min(workers, len(scenarios))) as pool:
            done = list(pool.map(one, scenarios))
    else:
        done = [one(sc) for sc in scenarios]
    metrics = {k: _column([f[k] for f, _, _ in done]) for k in (*names, ERROR_COLUMN)}
    sink = getattr(_COLLECTING, "sink", None)
    if sink is not None:  # what the pool's threads collected, as if checked here
        for _, _, caught in done:
            sink.extend(caught)
    if not keep.final and not keep.trajectories:
        return metrics, {}
    blank = _failed_arrays(base, 1, keep)
    kept: dict[str, np.ndarray] = {}
    if keep.final:
        kept["final_x"] = np.stack([t.x[-1] if t else blank["final_x"][0] for _, t, _ in done])
        kept["final_w"] = np.stack([t.w[-1] if t else blank["final_w"][0] for _, t, _ in done])
        kept["final_w_star"] = np.array(
            [t.w_star[-1] if t else np.nan for _, t, _ in done], dtype=np.float64
        )
    if keep.trajectories:
        ran = next((t for _, t, _ in done if t), None)
        rows = np.arange(0, len(ran.t) if ran else 1, keep.every)
        kept["t"] = ran.t[rows] if ran else blank["t"]

        def nan(a: str) -> np.ndarray:
            return np.full_like(getattr(ran, a)[rows], np.nan) if ran else blank[a][0]

        for a in keep.trajectories:
            kept[a] = np.stack([getattr(t, a)[rows] if t else nan(a) for _, t, _ in done]).astype(
                keep.dtype
            )
    return metrics, kept


def _column(values: list[Any]) -> np.ndarray:
    """One figure over a chunk's rollouts: as numpy makes it, or objects where a failed
    rollout's null sits among flags or counts."""
    if any(v is None for v in values):
        return np.array(values, dtype=object)
    return np.array(values)


# --------------------------------------------------------------------------- executors


class _Runner:
    """Submits chunks and hands back those that finished, whatever runs them."""

    capacity = 1

    def submit(self, task: Task) -> Any:
        raise NotImplementedError

    def finished(self, pending: set[Any]) -> Iterator[tuple[Any, ChunkResult | BaseException]]:
        raise NotImplementedError

    def cancel(self, pending: set[Any]) -> None:
        pass

    def close(self) -> None:
        pass


class _Executor(_Runner):
    def __init__(self, executor: cf.Executor) -> None:
        self.ex = executor
        workers = getattr(executor, "_max_workers", None) or os.cpu_count() or 1
        self.capacity = IN_FLIGHT_PER_THREAD * int(workers)

    def submit(self, task: Task) -> Any:
        return self.ex.submit(run_chunk, task)

    def finished(self, pending: set[Any]) -> Iterator[tuple[Any, ChunkResult | BaseException]]:
        done, _ = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
        for f in done:
            exc = f.exception()
            yield f, exc if exc is not None else f.result()

    def cancel(self, pending: set[Any]) -> None:
        for f in pending:
            f.cancel()


class _Dask(_Runner):
    def __init__(self, client: Any) -> None:
        self.client = client
        threads = sum(client.nthreads().values()) or 1
        self.capacity = IN_FLIGHT_PER_THREAD * threads

    def submit(self, task: Task) -> Any:
        return self.client.submit(
            run_chunk, task, pure=False, key=f"platoon-chunk-{task.chunk}-{time.monotonic_ns()}"
        )

    def finished(self, pending: set[Any]) -> Iterator[tuple[Any, ChunkResult | BaseException]]:
        from distributed import wait

        try:
            done, _ = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
        except TimeoutError:  # nothing finished yet (Dask raises where concurrent.futures not)
            return
        for f in done:
            # Not ``f.exception()`` after a look at ``f.status``: a finished chunk's result
            # lives on its worker, and when that worker dies the future goes back to pending
            # (Dask computes it again), so the status seen and the exception read can
            # disagree: ``exception()`` then waits and returns None for a chunk that did not
            # fail. ``result()`` waits for the recomputation too, and raises the chunk's own
            # error where it had one.
            try:
                got: ChunkResult | BaseException = f.result()
            except Exception as e:  # the chunk's error, KilledWorker, a cancel (re-raised above)
                got = e
                f.release()
            yield f, got

    def cancel(self, pending: set[Any]) -> None:
        if pending:
            self.client.cancel(list(pending))


class _Inline(_Executor):
    """This process: one chunk at a time, each on all of the machine's threads, computed on a
    thread of its own so that the main thread keeps Ctrl-C (``simulate_batch`` keeps an
    interrupt that comes during its last steps, in the main thread, to itself) and writes one
    chunk while the next is computed."""

    def __init__(self) -> None:
        super().__init__(cf.ThreadPoolExecutor(1, thread_name_prefix="platoon-sweep"))
        self.capacity = 2

    def close(self) -> None:
        self.ex.shutdown(wait=False, cancel_futures=True)


def _is_dask_client(executor: Any) -> bool:
    if not type(executor).__module__.startswith("distributed"):
        return False
    from distributed import Client

    return isinstance(executor, Client)


def _runner(executor: Any) -> _Runner:
    if executor is None:
        return _Inline()
    if _is_dask_client(executor):
        return _Dask(executor)
    if isinstance(executor, cf.Executor):
        return _Executor(executor)
    raise ConfigError(
        "executor",
        f"must be None, a concurrent.futures.Executor or a dask.distributed.Client, got "
        f"{type(executor).__name__}",
    )


# --------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class SweepResult:
    """Where a sweep stands after :func:`sweep`: its directory, the chunks computed by this
    call and found on disk, the failed ones (chunk -> message)."""

    out: Path
    rollouts: int
    chunks: int
    computed: int
    skipped: int
    failed: dict[int, str]
    complete: bool

    def table(self) -> Any:
        """Every finished rollout's row (a ``pyarrow.Table`` sorted by rollout)."""
        return read_table(self.out)

    def failed_rollouts(self) -> dict[int, str]:
        """The rollouts that did not run to the end (a state that stopped being finite, a
        robot that starts in an obstacle): rollout -> its error, from the table's ``error``
        column; their figures are NaN or null."""
        return failed_rollouts(self.out)


def failed_rollouts(out: str | os.PathLike[str]) -> dict[int, str]:
    """The rollouts of the sweep in ``out`` whose rows carry an error: rollout -> message."""
    import pyarrow.compute as pc
    import pyarrow.dataset as pads

    rollouts = Path(out) / "rollouts"
    if not any(rollouts.glob("*.parquet")):
        return {}
    ds = pads.dataset(rollouts, format="parquet")
    t = ds.to_table(columns=["rollout", ERROR_COLUMN], filter=pc.field(ERROR_COLUMN).is_valid())
    return dict(
        zip(t.column("rollout").to_pylist(), t.column(ERROR_COLUMN).to_pylist(), strict=True)
    )


class SweepInterrupted(PlatoonError, KeyboardInterrupt):
    """Ctrl-C during a sweep; ``result`` says what is on disk (run again to resume)."""

    def __init__(self, result: SweepResult) -> None:
        super().__init__("interrupted")
        self.result = result


def sweep(
    description: Sweep | str | os.PathLike[str],
    executor: Any = None,
    out: str | os.PathLike[str] = "sweep-out",
    *,
    threads: int | None = None,
    progress: bool | None = None,
    retry_failed: bool = False,
    on_chunk: Callable[[int, ChunkResult], None] | None = None,
) -> SweepResult:
    """Runs a sweep (a :class:`Sweep`, a sweep file or a built-in's name) into ``out``.

    ``executor``: None (this process, one chunk at a time on all of this machine's threads),
    any ``concurrent.futures.Executor`` (a ProcessPoolExecutor, say) or a
    ``dask.distributed.Client``; the rows are the same, bit for bit, whichever runs them (a
    rollout's numbers and seed come from its place in the plan, not from a worker).
    ``threads``: threads per chunk (default: all cores inline, 1 on an executor's workers).
    Rows go to ``out`` as chunks finish; a chunk already on disk is never computed again, so
    calling again on the same ``out`` resumes (``retry_failed`` runs the failed chunks again
    too). A rollout that fails gets a row with its ``error`` and NaN figures; a chunk that cannot
    run at all is recorded as failed; the rest goes on. Ctrl-C
    stops at once, losing only the chunks in flight: :class:`SweepInterrupted`.
    """
    from ..simulate import deferred_interrupt

    sw = load_sweep(description) if not isinstance(description, Sweep) else description
    plan = sw.plan()
    runner = _runner(executor)
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        raise ConfigError("threads", f"must be an integer >= 1 or None, got {threads!r}")
    if threads is None and not isinstance(runner, _Inline):
        threads = 1
    store = Store(out, sw, plan)
    if retry_failed:
        store.forget_failed()
    done, failed = store.done(), store.failed()
    todo = [c for c in range(plan.chunks) if c not in done and c not in failed]
    skipped = plan.chunks - len(todo)
    show = progress if progress is not None else plan.rollouts >= 10_000
    already = sum(plan.chunk_range(c)[1] - plan.chunk_range(c)[0] for c in done | failed)
    bar = (
        tqdm(total=plan.rollouts, initial=already, unit="rollout", desc=sw.name, smoothing=0.1)
        if show
        else None
    )
    found: Counter[str] = Counter()
    computed = 0
    new_failed: dict[int, str] = {}
    lost: list[tuple[int, str]] = []
    queue = iter(todo)
    pending: dict[Any, int] = {}

    def task(c: int) -> Task:
        start, stop = plan.chunk_range(c)
        groups = tuple(
            (plan.group_base(g), plan.vary(lo, hi), lo, hi)
            for g, lo, hi in plan.groups(start, stop)
        )
        return Task(c, groups, sw.keep, threads)

    def result(complete: bool) -> SweepResult:
        fails = {c: r["error"] for c, r in read_failed(store.dir).items()}
        store.write_manifest(
            done=len(store.done()), failed=len(fails), complete=complete, warnings=found
        )
        return SweepResult(
            store.dir, plan.rollouts, plan.chunks, computed, skipped, fails, complete
        )

    with deferred_interrupt() as stop:
        try:
            while True:
                while len(pending) < runner.capacity and not stop.requested and not lost:
                    c = next(queue, None)
                    if c is None:
                        break
                    try:
                        pending[runner.submit(task(c))] = c
                    except BrokenProcessPool as e:
                        lost.append((c, f"{type(e).__name__}: {e}"))
                if not pending or stop.requested:
                    break
                for fut, got in runner.finished(set(pending)):
                    c = pending.pop(fut)
                    if isinstance(got, BaseException):
                        if isinstance(got, (KeyboardInterrupt, cf.CancelledError)):
                            raise got
                        if isinstance(got, BrokenProcessPool):
                            lost.append((c, f"{type(got).__name__}: {got}"))
                            continue
                        got = ChunkResult(c, error=f"{type(got).__name__}: {got}")
                    for m in got.warnings:
                        if m in found or len(found) < MAX_WARNINGS:
                            found[m] += 1
                    if got.error is not None:
                        store.write_failed(c, got.error)
                        new_failed[c] = got.error
                    else:
                        store.write_chunk(c, got.metrics, got.arrays)
                        computed += 1
                    if bar is not None:
                        lo, hi = plan.chunk_range(c)
                        bar.update(hi - lo)
                    if on_chunk is not None:
                        on_chunk(c, got)
                if lost and not pending:
                    break
        except KeyboardInterrupt:
            stop.requested = True
        finally:
            if bar is not None:
                bar.close()
            runner.cancel(set(pending))
            runner.close()
        if stop.requested:
            raise SweepInterrupted(result(complete=False))
    if lost:
        r = result(complete=False)
        left = plan.chunks - len(store.done()) - len(r.failed)
        raise SimulationError(
            f"the executor broke ({lost[0][1]}); {left} of {plan.chunks} chunks are not done: "
            f"{store.dir} keeps every finished chunk, run the sweep again to resume"
        )
    return result(complete=len(store.done()) == plan.chunks)
