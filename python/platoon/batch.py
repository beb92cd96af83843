"""Batches of rollouts: many scenarios of equal shape in one call, parallel across rollouts."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from . import _core
from .config import Robots, Scenario, Target, as_scenario
from .errors import ConfigError, SimulationInterrupted
from .simulate import (
    CHUNK_ROBOT_STEPS,
    PROGRESS_ROBOT_STEPS,
    _build,
    check_scenario,
    deferred_interrupt,
    progress_bar,
)
from .trajectory import ARRAYS, Trajectory

RECORDABLE = ("x", "w", "w_star", "repulsion", "path_error")
#: The fields ``vary`` accepts: dotted names as in scenario files.
VARIABLE = (
    "control.k", "control.speed", "control.kw", "control.D", "control.C",
    "spacing.d_opt", "spacing.r", "spacing.r_top", "spacing.R",
    "target.w0", "robots.seed", "robots.x", "robots.w",
)  # fmt: skip
SUMMARY_FIELDS = (
    "final_path_error", "tail_path_error", "final_gap_min", "final_gap_max", "max_gap_error",
    "order_settled", "converged_at", "w_rate", "duration",
)  # fmt: skip


@dataclass(frozen=True, repr=False)
class BatchResult:
    """B rollouts: ``arrays`` holds each recorded array stacked (B, S, ...) (``w_star`` (B, S));
    ``t`` (S,) is shared; ``summary`` holds per-rollout figures (B,) when asked for (see
    :func:`platoon.metrics.summary`; gaps as min/max, ``converged_at`` NaN when not converged);
    ``final_x`` (B, N, n), ``final_w`` (B, N), ``final_w_star`` (B,) are the last states."""

    scenarios: tuple[Scenario, ...]
    t: np.ndarray
    arrays: dict[str, np.ndarray]
    final_x: np.ndarray
    final_w: np.ndarray
    final_w_star: np.ndarray
    summary: dict[str, np.ndarray] = field(default_factory=dict)
    complete: bool = True

    def __len__(self) -> int:
        return len(self.scenarios)

    def __repr__(self) -> str:
        what = ", ".join(self.arrays) or "summary only"
        state = "" if self.complete else ", interrupted"
        return (
            f"BatchResult({len(self)} rollouts x {len(self.t)} rows of "
            f"{self.final_w.shape[1]} robots: {what}{state})"
        )

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        if name in RECORDABLE:
            raise AttributeError(f"'{name}' was not recorded (record={tuple(arrays)})")
        raise AttributeError(name)

    def trajectory(self, b: int) -> Trajectory:
        """Rollout ``b`` as a :class:`Trajectory` (needs every array recorded in float64)."""
        missing = [a for a in RECORDABLE if a not in self.arrays]
        if missing:
            raise ConfigError("record", f"rollout trajectories need every array; missing {missing}")
        sc = self.scenarios[b]
        parts = {a: self.arrays[a][b] for a in RECORDABLE}
        return Trajectory(
            scenario=sc, t=self.t, coordination_gain=sc.coordination_gain, complete=self.complete,
            **{a: np.asarray(parts[a], dtype=np.float64) for a in ARRAYS if a != "t"},
        )  # fmt: skip


def _variants(base: Scenario, vary: Mapping[str, Any]) -> list[Scenario]:
    lengths = {}
    for key, values in vary.items():
        if key not in VARIABLE:
            from .config import _suggest

            raise ConfigError(
                f"vary.{key}",
                f"cannot vary{_suggest(key, VARIABLE)}; allowed: {', '.join(VARIABLE)}",
            )
        try:
            lengths[key] = len(values)
        except TypeError:
            raise ConfigError(
                f"vary.{key}", "needs one value per rollout (a list or array)"
            ) from None
    if len(set(lengths.values())) != 1:
        raise ConfigError("vary", f"every entry needs the same number of rollouts, got {lengths}")
    b = next(iter(lengths.values()))
    if b == 0:
        raise ConfigError("vary", "needs at least one rollout")
    out = []
    for i in range(b):
        tables: dict[str, dict[str, Any]] = {}
        for key, values in vary.items():
            table, name = key.split(".")
            v = values[i]
            tables.setdefault(table, {})[name] = v.item() if isinstance(v, np.generic) else v
        changes: dict[str, Any] = {}
        try:
            for table, fields in tables.items():
                if table == "robots":
                    if "seed" in fields:
                        changes["robots"] = dataclasses.replace(base.robots, seed=fields["seed"])
                    else:
                        changes["robots"] = Robots(
                            x=fields.get("x", base.robots.x), w=fields.get("w", base.robots.w)
                        )
                elif table == "target":
                    changes["target"] = Target(**fields)
                else:
                    changes[table] = dataclasses.replace(getattr(base, table), **fields)
            out.append(base.with_(**changes))
        except ConfigError as e:
            raise ConfigError(f"vary[{i}].{e.field}", e.message) from None
    return out


def simulate_batch(
    scenarios: Scenario | str | os.PathLike[str] | Sequence[Scenario | str | os.PathLike[str]],
    *,
    vary: Mapping[str, Any] | None = None,
    steps: int | None = None,
    record: Literal["all", "summary"] | Sequence[str] = "all",
    record_every: int | None = None,
    dtype: Literal["float64", "float32"] = "float64",
    threads: int | None = None,
    progress: bool | None = None,
    tail: float = 0.2,
    tol_path: float = 5e-2,
    tol_gap: float | None = None,
) -> BatchResult:
    """Runs many rollouts of equal shape at once, in parallel across rollouts (GIL released).

    ``scenarios``: a list of scenarios with the same robots, dimension, steps, dt and
    record_every; or one scenario with ``vary``, a mapping of dotted fields to one value per
    rollout (e.g. ``{"control.kw": [0.5, 1.0], "robots.seed": [1, 2]}``); each scenario a
    Scenario, a built-in's name or a TOML file's path (as :func:`platoon.load_scenario` takes).
    ``record``: "all", a subset of ("x", "w", "w_star", "repulsion", "path_error"), or
    "summary" (no arrays: the figures of :func:`platoon.metrics.summary` computed in Rust as
    the rows come, with ``tail``, ``tol_path`` and ``tol_gap`` as there). ``dtype`` float32
    halves the memory.
    Results equal the same rollouts run one by one with :func:`platoon.simulate`.

    >>> import platoon
    >>> base = platoon.load_scenario("reference-circle-3")
    >>> res = platoon.simulate_batch(base, vary={"control.kw": [0.5, 1.0]}, record="summary")
    >>> res.summary["order_settled"].tolist()
    [True, True]
    """
    if isinstance(scenarios, (Scenario, str, os.PathLike)):
        scenarios = as_scenario(scenarios, "simulate_batch")
        base = scenarios.with_(steps=steps) if steps is not None else scenarios
        if record_every is not None:
            base = base.with_(record_every=record_every)
        scs = _variants(base, vary) if vary else [base]
    else:
        if vary:
            raise ConfigError("vary", "give one base scenario with vary, or a list of scenarios")
        if not isinstance(scenarios, Sequence):
            as_scenario(scenarios, "simulate_batch")  # a TypeError saying what it takes
        scs = [as_scenario(s, "simulate_batch") for s in scenarios]
        if not scs:
            raise ConfigError("scenarios", "needs a scenario or a non-empty list of scenarios")
        if steps is not None or record_every is not None:
            changes = {
                k: v for k, v in (("steps", steps), ("record_every", record_every)) if v is not None
            }
            scs = [s.with_(**changes) for s in scs]
    first = scs[0]
    for i, s in enumerate(scs):
        if s.robot_mode is not None:
            raise ConfigError(
                f"scenarios[{i}]", "batches run point robots; run robot scenarios with simulate"
            )
        for attr in ("n_robots", "dim", "steps", "dt", "record_every"):
            if getattr(s, attr) != getattr(first, attr):
                raise ConfigError(
                    f"scenarios[{i}].{attr}",
                    f"every rollout needs the same {attr} as the first ({getattr(first, attr)}), "
                    f"got {getattr(s, attr)}",
                )
    if dtype not in ("float64", "float32"):
        raise ConfigError("dtype", f"must be 'float64' or 'float32', got {dtype!r}")
    if record == "all":
        names: tuple[str, ...] = RECORDABLE
    elif record == "summary":
        names = ()
    else:
        names = tuple(record)
        for n in names:
            if n not in RECORDABLE:
                raise ConfigError(
                    "record",
                    f"unknown array {n!r}; allowed: {', '.join(RECORDABLE)}, or 'all' / 'summary'",
                )
    if not 0 < tail <= 1:
        raise ConfigError("tail", f"must be in (0, 1], got {tail}")
    for s in scs:
        check_scenario(s)
    b, n, dim = len(scs), first.n_robots, first.dim
    total, every = first.steps, first.record_every
    rows = math.ceil(total / every) + 1
    sims = [_build(s, s.integrator, 1) for s in scs]
    summary_spec = None
    if record == "summary":
        summary_spec = {
            "rows": [float(rows)] * b,
            "tail": [float(tail)] * b,
            "tol_path": [float(tol_path)] * b,
            "tol_gap": [
                float(tol_gap) if tol_gap is not None else 0.02 * s.spacing.d_opt for s in scs
            ],
            "d_opt": [s.spacing.d_opt for s in scs],
            "speed": [s.control.speed for s in scs],
        }
    batch = _core.Batch(sims, summary=summary_spec, threads=threads)
    shapes = {
        "x": (b, rows, n, dim),
        "path_error": (b, rows, n, dim),
        "w": (b, rows, n),
        "repulsion": (b, rows, n),
        "w_star": (b, rows),
    }
    out = {a: np.empty(shapes[a], dtype=dtype) for a in names}
    chunk = max(1, CHUNK_ROBOT_STEPS // max(n * b, 1))
    show = progress if progress is not None else n * b * total >= PROGRESS_ROBOT_STEPS
    bar = progress_bar(show, total, f"{b} rollouts")
    row, done = 0, 0
    with deferred_interrupt() as stop:
        try:
            while done < total and not stop.requested:
                todo = min(chunk, total - done)
                row += batch.advance(todo, every, row, done + todo == total, out)
                done += todo
                bar.update(todo)
        finally:
            bar.close()
        if stop.requested and done < total:
            row += batch.advance(0, every, row, True, out)
            raise SimulationInterrupted(_result(scs, batch, out, row, complete=False))
    return _result(scs, batch, out, row, complete=True)


def _result(
    scs: list[Scenario], batch: Any, out: dict[str, np.ndarray], rows: int, *, complete: bool
) -> BatchResult:
    first = scs[0]
    every = first.record_every
    steps_at = np.minimum(np.arange(rows) * every, batch.steps_done).astype(np.float64)
    t = steps_at * first.dt
    x, w, ws = batch.state()
    return BatchResult(
        scenarios=tuple(scs),
        t=t,
        arrays={a: v[:, :rows] for a, v in out.items()},
        final_x=x,
        final_w=w,
        final_w_star=ws,
        summary=dict(batch.summaries()),
        complete=complete,
    )
