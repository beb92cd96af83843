"""Batches of rollouts: many scenarios of equal shape in one call, parallel across rollouts."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from . import _core
from .config import Robots, Scenario, as_scenario
from .errors import ConfigError, SimulationInterrupted
from .properties import PROPERTY_FIELDS as PROPERTY_FIELDS
from .properties import TOL_RATE_FLOOR, TOL_RATE_FRACTION
from .simulate import (
    CHUNK_ROBOT_STEPS,
    PROGRESS_ROBOT_STEPS,
    _alpha_slope,
    _build,
    _next_chunk,
    check_scenario,
    deferred_interrupt,
    max_tangent_norm,
    progress_bar,
)
from .trajectory import ARRAYS, Trajectory

#: Fewest steps a call of the batch's advance takes (unless fewer are left).
MIN_CALL_STEPS = 64
RECORDABLE = ("x", "w", "w_star", "repulsion", "path_error")
#: The fields ``vary`` accepts: dotted names as in scenario files.
VARIABLE = (
    "control.k", "control.speed", "control.kw", "control.D", "control.C",
    "spacing.d_opt", "spacing.r", "spacing.r_top", "spacing.R",
    "target.w0", "robots.seed", "robots.x", "robots.w",
)  # fmt: skip
#: Whether batches may step small platoons four rollouts per vector lane set (the same bits
#: as rollout by rollout, tested; ``sim/batch_lanes.rs``). On: on the reference sweep it is
#: several times faster than stepping rollout by rollout. Tests turn it off to compare.
_LANES = True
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

    scenarios: Sequence[Scenario]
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


def _check_vary(vary: Mapping[str, Any]) -> int:
    """The number of rollouts ``vary`` gives (every key allowed, every entry one per rollout)."""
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
    return b


def batch_refusal(scenario: Scenario) -> tuple[str, str] | None:
    """Why :func:`simulate_batch` cannot step ``scenario``, as (the field below the rollout,
    the reason), or None when it can: the one test batches and sweeps share (a sweep runs
    such rollouts through :func:`platoon.simulate` instead)."""
    if scenario.robot_mode is not None:
        return "", "batches run point robots; run robot scenarios with simulate"
    if scenario.target.estimation is not None:
        return ".target.mode", "batches step shared targets; run estimated targets with simulate"
    return None


def _variant(base: Scenario, vary: Mapping[str, Any], i: int) -> Scenario:
    """Rollout ``i`` of ``vary`` as a scenario (validated; errors name ``vary[i]``)."""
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
                # Kept: the base's mode and estimation (an estimated base stays estimated).
                changes["target"] = dataclasses.replace(base.target, **fields)
            else:
                changes[table] = dataclasses.replace(getattr(base, table), **fields)
        return base.with_(**changes)
    except ConfigError as e:
        raise ConfigError(f"vary[{i}].{e.field}", e.message) from None


def _variants(base: Scenario, vary: Mapping[str, Any]) -> list[Scenario]:
    return [_variant(base, vary, i) for i in range(_check_vary(vary))]


class _Rollouts(Sequence[Scenario]):
    """The scenarios of a batch run by arrays (:func:`_by_arrays`), each built when first asked
    for: the same scenarios :func:`_variants` builds."""

    def __init__(self, base: Scenario, vary: Mapping[str, Any], b: int) -> None:
        self._base, self._vary, self._b = base, vary, b
        self._built: dict[int, Scenario] = {}

    def __len__(self) -> int:
        return self._b

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self._b))]
        k = int(i) + (self._b if int(i) < 0 else 0)
        if not 0 <= k < self._b:
            raise IndexError(i)
        if k not in self._built:
            self._built[k] = _variant(self._base, self._vary, k)
        return self._built[k]

    def __repr__(self) -> str:
        return f"<{self._b} rollouts of {self._base.name!r}>"


#: vary fields a batch takes as arrays (one column each, validated at once) and the core's
#: names for them.
_ARRAY_FIELDS = {
    "control.k": "k", "control.speed": "speed", "control.kw": "kw", "control.D": "D",
    "control.C": "C", "spacing.d_opt": "d_opt", "spacing.r": "r", "spacing.r_top": "r_top",
    "spacing.R": "R", "target.w0": "w_star0", "robots.x": "x0", "robots.w": "w0",
    "robots.seed": "",
}  # fmt: skip


def _column(values: Any, kinds: str) -> np.ndarray | None:
    """``values`` as an array of numbers of the given numpy kinds, or None (any other value,
    left to the per-scenario path and its messages)."""
    if isinstance(values, (str, bytes)):
        return None
    try:
        a = np.asarray(values)
    except (TypeError, ValueError):
        return None
    return a if a.dtype.kind in kinds and a.dtype != np.bool_ else None


def _by_arrays(base: Scenario, vary: Mapping[str, Any], b: int) -> dict[str, np.ndarray] | None:
    """The core's columns for ``vary`` over ``base``, each validated as a whole (the first bad
    rollout raising the ConfigError its scenario would), or None where a varied field needs
    whole scenarios (types or shapes other than one number per rollout, robots other than
    base's, an open path whose checks depend on the varied speed or robots)."""
    if base.robot_mode is not None or not set(vary) <= set(_ARRAY_FIELDS):
        return None
    if base.control.C == "equal":
        return None  # the equal-spacing design: whole scenarios (docs/equal-spacing.md)
    n, dim = base.n_robots, base.dim
    robots = {k for k in vary if k.startswith("robots.")}
    if base.path.period is None and (robots or "control.speed" in vary):
        return None
    if "robots.seed" in vary and (base.robots.count is None or len(robots) > 1):
        return None
    if robots - {"robots.seed"} and base.robots.x is None:
        return None
    cols: dict[str, np.ndarray] = {}
    for key, values in vary.items():
        kinds = "iu" if key == "robots.seed" else "iuf"
        a = _column(values, kinds)
        shape = {"robots.x": (b, n, dim), "robots.w": (b, n)}.get(key, (b,))
        if key == "control.k" and a is not None and a.ndim == 2 and a.shape[1] in (1, dim):
            shape = a.shape
        if a is None or a.shape != shape:
            return None
        cols[key] = a if key == "robots.seed" else a.astype(np.float64)
    bad = np.zeros(b, dtype=bool)

    def rows(a: np.ndarray) -> np.ndarray:
        return a.reshape(b, -1)

    for key, a in cols.items():
        if key == "robots.seed":
            bad |= (a < 0) | (a > 2**63 - 1)
            continue
        fin = ~np.isfinite(rows(a)).all(axis=1)
        if key == "control.k":
            bad |= fin | (rows(a) <= 0).any(axis=1)
        elif key in ("control.kw", "control.D", "control.C"):
            bad |= fin | (a < 0)
        else:
            bad |= fin
    if any(k.startswith("spacing.") for k in cols):
        sp = base.spacing
        d, r, r_top, big_r = (
            cols.get(f"spacing.{f}", np.float64(getattr(sp, f)))
            for f in ("d_opt", "r", "r_top", "R")
        )
        with np.errstate(invalid="ignore"):
            bad |= ~((d > 0) & (r > 0) & (r_top >= 0) & (big_r > 0))
            bad |= ~((r_top < r) & (r < big_r) & (r < d) & (d < big_r))
    if bad.any():
        i = int(np.argmax(bad))
        _variant(base, vary, i)  # raises the ConfigError rollout i's scenario raises
        raise ConfigError(f"vary[{i}]", "is not a valid rollout")  # pragma: no cover
    out: dict[str, np.ndarray] = {}
    for key, a in cols.items():
        name = _ARRAY_FIELDS[key]
        if key == "robots.seed":
            x0 = np.empty((b, n, dim))
            w0 = np.empty((b, n))
            starts: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # a sweep repeats its seeds
            for i, seed in enumerate(a.tolist()):
                if seed not in starts:
                    try:
                        starts[seed] = dataclasses.replace(base.robots, seed=seed).initial_state(
                            base.path
                        )
                    except ConfigError as e:
                        raise ConfigError(f"vary[{i}].{e.field}", e.message) from None
                x0[i], w0[i] = starts[seed]
            out["x0"], out["w0"] = x0, w0
        else:
            out[name] = np.ascontiguousarray(a)
    return out


def _check_arrays(base: Scenario, vary: Mapping[str, Any], cols: Mapping[str, np.ndarray]) -> None:
    """:func:`check_scenario`'s warnings for every rollout of an array batch: the figures it
    checks computed for all rollouts at once, and the rollouts where one is reached checked
    (and warned about) as scenarios, in order."""
    b = len(next(iter(cols.values())))
    n, c, sp = base.n_robots, base.control, base.spacing

    def col(name: str, default: float) -> np.ndarray:
        v = cols.get(name)
        return np.full(b, default) if v is None else v

    flag = np.zeros(b, dtype=bool)
    if base.integrator == "euler":
        k = cols.get("k")
        kmax = (
            np.full(b, max(c.k_per_axis(base.dim))) if k is None else k.reshape(b, -1).max(axis=1)
        )
        fmax = max_tangent_norm(base)
        flag |= base.dt * kmax * (1 + fmax**2) >= 2
        if n >= 2:
            spacing = np.stack(
                [col(f, float(getattr(sp, f))) for f in ("d_opt", "r", "r_top", "R")], axis=1
            )
            dd = col("D", c.D)
            key = np.column_stack([spacing, dd])
            if {"d_opt", "r", "r_top", "R", "D"} & set(cols):
                uniq, inverse = np.unique(key, axis=0, return_inverse=True)
                inverse = inverse.reshape(-1)
            else:
                # One row repeated: np.unique's sort of B rows would cost more than the rest.
                uniq, inverse = key[:1], np.zeros(b, dtype=np.intp)
            slopes = np.array(
                [_alpha_slope(c.repulsion, u[0], u[1], u[2], u[3], c.alpha_max) for u in uniq]
            )[inverse]
            if "C" in cols:
                cc = cols["C"]
            elif c.C != "auto":
                cc = np.full(b, float(c.C))
            else:
                cc = np.array(
                    [
                        _core.auto_coordination_gain(
                            c.repulsion,
                            r=u[1],
                            r_top=u[2],
                            R=u[3],
                            d_opt=u[0],
                            D=u[4],
                            robots=n,
                            alpha_max=c.alpha_max,
                        )
                        for u in uniq
                    ]
                )[inverse]
            m = 2 if n == 2 else 4
            flag |= col("kw", c.kw) * (m * dd * slopes + cc) * base.dt >= 2
    period = base.path.period
    if period is not None:
        flag |= n * col("d_opt", sp.d_opt) > period
    for i in np.flatnonzero(flag).tolist():
        check_scenario(_variant(base, vary, i))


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
    tol_rate: float | None = None,
) -> BatchResult:
    """Runs many rollouts of equal shape at once, in parallel across rollouts (GIL released).

    ``scenarios``: a list of scenarios with the same robots, dimension, steps, dt and
    record_every; or one scenario with ``vary``, a mapping of dotted fields to one value per
    rollout (e.g. ``{"control.kw": [0.5, 1.0], "robots.seed": [1, 2]}``); each scenario a
    Scenario, a built-in's name or a TOML file's path (as :func:`platoon.load_scenario` takes).
    ``record``: "all", a subset of ("x", "w", "w_star", "repulsion", "path_error"), or
    "summary" (no arrays: the figures of :func:`platoon.metrics.summary` computed in Rust as
    the rows come, with ``tail``, ``tol_path`` and ``tol_gap`` as there, and those of
    :func:`platoon.metrics.properties`, :data:`PROPERTY_FIELDS`, with ``tol_rate`` as there).
    ``dtype`` float32 halves the memory.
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
        cols = None
        if vary:
            b = _check_vary(vary)
            cols = _by_arrays(base, vary, b)
        scs: Sequence[Scenario] = (
            [base]
            if not vary
            else _Rollouts(base, vary, b)
            if cols is not None
            else _variants(base, vary)
        )
    else:
        cols = None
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
    for i, s in enumerate(scs if cols is None else (first,)):
        refused = batch_refusal(s)
        if refused is not None:
            raise ConfigError(f"scenarios[{i}]{refused[0]}", refused[1])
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
    if tol_rate is not None and not (isinstance(tol_rate, (int, float)) and tol_rate > 0):
        raise ConfigError("tol_rate", f"must be a number > 0, got {tol_rate!r}")
    if cols is None:
        for s in scs:
            check_scenario(s)
    else:
        _check_arrays(first, vary or {}, cols)
    b, n, dim = len(scs), first.n_robots, first.dim
    total, every = first.steps, first.record_every
    rows = math.ceil(total / every) + 1
    summary_spec = None
    if record == "summary":
        if cols is None:
            d_opt = [s.spacing.d_opt for s in scs]
            speed = [s.control.speed for s in scs]
            radii = {f: [float(getattr(s.spacing, f)) for s in scs] for f in ("r", "r_top", "R")}
        else:
            d_opt = cols.get("d_opt", np.full(b, first.spacing.d_opt)).tolist()
            speed = cols.get("speed", np.full(b, first.control.speed)).tolist()
            radii = {
                f: cols.get(f, np.full(b, float(getattr(first.spacing, f)))).tolist()
                for f in ("r", "r_top", "R")
            }
        if tol_rate is None:
            rate_tol = [TOL_RATE_FRACTION * abs(v) if v != 0 else TOL_RATE_FLOOR for v in speed]
        else:
            rate_tol = [float(tol_rate)] * b
        summary_spec = {
            "rows": [float(rows)] * b,
            "tail": [float(tail)] * b,
            "tol_path": [float(tol_path)] * b,
            "tol_gap": [float(tol_gap) if tol_gap is not None else 0.02 * d for d in d_opt],
            "d_opt": d_opt,
            "speed": speed,
            **radii,
            "tol_rate": rate_tol,
        }
    if cols is None:
        sims = [_build(s, s.integrator, 1) for s in scs]
        batch = _core.Batch(sims, summary=summary_spec, threads=threads)
    else:
        try:
            batch = _core.Batch.varied(
                _build(first, first.integrator, 1), cols, summary=summary_spec, threads=threads
            )
        except ConfigError as e:
            # The core's check of a rollout (the automatic C, say): as its scenario gives it.
            if e.field.startswith("vary["):
                i = int(e.field[5 : e.field.index("]")])
                _build(scs[i], first.integrator, 1)
            raise
    batch.lanes = _LANES
    if record == "summary":
        targets = _gap_targets(scs, cols)
        if any(t is not None for t in targets):
            batch.set_gap_targets(targets)
    shapes = {
        "x": (b, rows, n, dim),
        "path_error": (b, rows, n, dim),
        "w": (b, rows, n),
        "repulsion": (b, rows, n),
        "w_star": (b, rows),
    }
    out = {a: np.empty(shapes[a], dtype=dtype) for a in names}
    # Steps a call: about CHUNK_SECONDS each after the first (so Ctrl-C and the bar answer),
    # but at least MIN_CALL_STEPS: each call loads and stores every rollout (about a
    # microsecond each), and a count of robot-steps alone gave 10^5 rollouts 6 steps a call,
    # 2.1x slower than ten calls of 10^4 rollouts.
    chunk = max(MIN_CALL_STEPS, CHUNK_ROBOT_STEPS // max(n * b, 1))
    show = progress if progress is not None else n * b * total >= PROGRESS_ROBOT_STEPS
    bar = progress_bar(show, total, f"{b} rollouts")
    row, done = 0, 0
    with deferred_interrupt() as stop:
        try:
            while done < total and not stop.requested:
                todo = min(chunk, total - done)
                start = time.perf_counter()
                row += batch.advance(todo, every, row, done + todo == total, out)
                chunk = max(MIN_CALL_STEPS, _next_chunk(todo, time.perf_counter() - start, total))
                done += todo
                bar.update(todo)
        finally:
            bar.close()
        if stop.requested and done < total:
            row += batch.advance(0, every, row, True, out)
            raise SimulationInterrupted(_result(scs, batch, out, row, complete=False))
    return _result(scs, batch, out, row, complete=True)


#: The core's columns of a varied batch that move the equilibrium's gaps. At phi = 0 the
#: w-dynamics in the frame of w* are Kw (D mu_i - C wrap(w_i - w*)), so Kw never moves them,
#: and D and C only through C / D; under ``C = "auto"`` (C proportional to D) neither does.
#: The others (seeds, starts, k, speed, w0) do not: every rollout then shares one solve.
_EQUILIBRIUM_COLUMNS = ("d_opt", "r", "r_top", "R")
_EQUILIBRIUM_GAINS = ("D", "C")


def _gap_targets(
    scs: Sequence[Scenario], cols: dict[str, np.ndarray] | None
) -> list[list[float] | None]:
    """Each rollout's equilibrium gaps its summary judges convergence by (None: d_opt), as
    :func:`platoon.metrics.summary` does; one solve per distinct set of what moves them,
    found from the arrays without building every rollout's scenario (10^4 of those cost a
    varied batch of small platoons four times its stepping)."""
    from .metrics import gap_targets, scenario_equilibrium

    def solve(s: Scenario) -> list[float] | None:
        t = gap_targets(scenario_equilibrium(s))
        return None if t is None else t.tolist()

    if cols is not None:
        moving = [c for c in _EQUILIBRIUM_COLUMNS if c in cols]
        if scs[0].control.C != "auto" or "C" in cols:
            moving += [c for c in _EQUILIBRIUM_GAINS if c in cols]
        if not moving:
            return [solve(scs[0])] * len(scs)
        keys = np.stack([cols[c] for c in moving], axis=1)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        solved = [solve(scs[int(i)]) for i in first]
        return [solved[k] for k in inverse.ravel().tolist()]
    out: list[list[float] | None] = []
    seen: dict[tuple[Any, ...], list[float] | None] = {}
    for s in scs:
        c, sp = s.control, s.spacing
        key = (c.kw, c.D, s.coordination_gain, sp.d_opt, sp.r, sp.r_top, sp.R, c.alpha_max,
               c.repulsion, s.path.period, s.n_robots)  # fmt: skip
        if key not in seen:
            seen[key] = solve(s)
        out.append(seen[key])
    return out


def _result(
    scs: Sequence[Scenario], batch: Any, out: dict[str, np.ndarray], rows: int, *, complete: bool
) -> BatchResult:
    first = scs[0]
    every = first.record_every
    steps_at = np.minimum(np.arange(rows) * every, batch.steps_done).astype(np.float64)
    t = steps_at * first.dt
    x, w, ws = batch.state()
    return BatchResult(
        scenarios=scs if isinstance(scs, _Rollouts) else tuple(scs),
        t=t,
        arrays={a: v[:, :rows] for a, v in out.items()},
        final_x=x,
        final_w=w,
        final_w_star=ws,
        summary=dict(batch.summaries()),
        complete=complete,
    )
