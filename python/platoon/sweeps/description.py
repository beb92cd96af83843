"""A sweep: a base scenario, axes of values, what to keep per rollout, the chunk size.

The same description comes from a TOML file (:func:`load_sweep`) or from Python objects
(:class:`Sweep`); either is checked whole when built, and :meth:`Sweep.plan` checks every
rollout it generates before anything runs (a :class:`platoon.ConfigError` naming the axis).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..batch import (
    _ARRAY_FIELDS,
    RECORDABLE,
    SUMMARY_FIELDS,
    _by_arrays,
    _variant,
)
from ..config import Scenario, as_scenario
from ..config._checks import _bool, _choice, _cut, _int, _positive, _show, _suggest
from ..config.scenario import _ROBOT_TABLES, _TABLES, _TOP
from ..config.toml import dump_toml, loads
from ..errors import ConfigError
from ..properties import PROPERTY_FIELDS
from .axes import MAX_ROLLOUTS, AxisSpec, axis_field, axis_spec

#: Fields an axis sets as one number per rollout through :func:`platoon.simulate_batch`'s
#: ``vary`` arrays (validated as arrays, stepped together); any other field is applied to a
#: copy of the base scenario, and rollouts that share those values run as one batch.
ARRAY_AXES = tuple(k for k in _ARRAY_FIELDS if k not in ("robots.x", "robots.w"))
#: ``*_deg`` twins of array axes (degrees, converted with math.radians as scenario files do).
DEG_AXES = {
    f"{k}_deg": k for k in ("spacing.d_opt", "spacing.r", "spacing.r_top", "spacing.R", "target.w0")
}
#: Per-rollout figures of robot runs besides :data:`platoon.batch.SUMMARY_FIELDS`.
ROBOT_FIELDS = ("stalls", "waits", "wait_time", "stuck")
#: Rollouts per chunk unless told: a chunk of the reference circle takes about 0.1 s on a core.
DEFAULT_CHUNK = 1000
#: Rollouts checked per block when a plan is validated (bounds the driver's memory).
CHECK_BLOCK = 100_000


@dataclass(frozen=True)
class Keep:
    """What a sweep keeps per rollout besides its summary figures (always kept, computed in
    Rust by :func:`platoon.simulate_batch`, the paper's claims among them; ``tail``,
    ``tol_path``, ``tol_gap`` as :func:`platoon.metrics.summary` takes them, ``tol_rate`` as
    :func:`platoon.metrics.properties` does). ``final``: the final states (x, w, w*).
    ``trajectories``: arrays to record (of ``x``, ``w``, ``w_star``, ``repulsion``,
    ``path_error``), every ``every``-th step, as ``dtype``; point robots run a second time
    for them (summaries stay those of every step)."""

    final: bool = False
    trajectories: tuple[str, ...] = ()
    every: int = 10
    dtype: Literal["float32", "float64"] = "float32"
    tail: float = 0.2
    tol_path: float = 5e-2
    tol_gap: float | None = None
    tol_rate: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "final", _bool("keep.final", self.final))
        traj = self.trajectories
        if isinstance(traj, str) or not isinstance(traj, Sequence):
            raise ConfigError("keep.trajectories", f"must be a list of arrays, got {_show(traj)}")
        for i, a in enumerate(traj):
            _choice(f"keep.trajectories[{i}]", a, RECORDABLE)
        object.__setattr__(self, "trajectories", tuple(dict.fromkeys(traj)))
        object.__setattr__(self, "every", _int("keep.every", self.every, 1))
        _choice("keep.dtype", self.dtype, ("float32", "float64"))
        tail = _positive("keep.tail", self.tail)
        if tail > 1:
            raise ConfigError("keep.tail", f"must be in (0, 1], got {_show(tail)}")
        object.__setattr__(self, "tail", tail)
        object.__setattr__(self, "tol_path", _positive("keep.tol_path", self.tol_path))
        if self.tol_gap is not None:
            object.__setattr__(self, "tol_gap", _positive("keep.tol_gap", self.tol_gap))
        if self.tol_rate is not None:
            object.__setattr__(self, "tol_rate", _positive("keep.tol_rate", self.tol_rate))

    def to_dict(self) -> dict[str, Any]:
        """The ``[keep]`` table."""
        out: dict[str, Any] = {"final": self.final}
        if self.trajectories:
            out |= {"trajectories": list(self.trajectories), "every": self.every,
                    "dtype": self.dtype}  # fmt: skip
        out |= {"tail": self.tail, "tol_path": self.tol_path}
        if self.tol_gap is not None:
            out["tol_gap"] = self.tol_gap
        if self.tol_rate is not None:
            out["tol_rate"] = self.tol_rate
        return out


@dataclass(frozen=True)
class PlotSpec:
    """The figures ``platoon sweep --plot`` draws: ``metrics`` over the axes ``x`` and ``y``
    (a heat map; lines with their spread when ``y`` is empty), one row per value of
    ``facet``; empty names are chosen from the axes."""

    x: str = ""
    y: str = ""
    facet: str = ""
    metrics: tuple[str, ...] = ("converged_at", "max_gap_error", "order_settled")

    def to_dict(self) -> dict[str, Any]:
        """The ``[plot]`` table."""
        out: dict[str, Any] = {k: getattr(self, k) for k in ("x", "y", "facet") if getattr(self, k)}
        return out | {"metrics": list(self.metrics)}


@dataclass(frozen=True)
class Sweep:
    """A parameter study: rollouts of ``base`` (a Scenario, a built-in's name or a scenario
    file) with ``overrides`` applied (dotted fields, as in scenario files) and every
    combination of the ``axes`` (dotted field -> values: a list, or an
    :class:`~platoon.sweeps.axes.AxisSpec` / its table form such as ``{"linspace": [a, b, n]}``).

    The grid is the product of the axes. Random axes (``uniform``, ``loguniform``,
    ``integers``) are drawn from ``seed`` and the axis's name and zipped together into one
    random design of their common ``count`` (so ``kw`` and ``D`` drawn 64 times give 64
    points, not 64^2), which is then crossed with the other axes. Rollouts are numbered in
    row-major order over the axes, those that change a rollout's shape or kind (anything but
    the numbers :data:`ARRAY_AXES` lists) slowest. ``chunk`` rollouts make one task.
    """

    base: Scenario | str | os.PathLike[str]
    axes: Mapping[str, Any]
    name: str = "sweep"
    description: str = ""
    overrides: Mapping[str, Any] = field(default_factory=dict)
    keep: Keep = field(default_factory=Keep)
    chunk: int = DEFAULT_CHUNK
    seed: int = 0
    plot: PlotSpec = field(default_factory=PlotSpec)
    #: Where relative file names (a base scenario, its Stage world) are resolved.
    root: Path | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError("name", "must be a non-empty string")
        if not isinstance(self.description, str):
            raise ConfigError("description", f"must be a string, got {_show(self.description)}")
        base = self.base
        base_dir = self.root
        if isinstance(base, (str, os.PathLike)) and self.root is not None:
            p = Path(base)
            if not p.is_absolute() and (self.root / p).is_file():
                base = self.root / p
        if isinstance(base, (str, os.PathLike)) and Path(base).is_file():
            base_dir = Path(base).resolve().parent
        try:
            scenario = as_scenario(base, "Sweep")
        except ConfigError as e:
            field_ = "base" if e.field == "scenario" else e.field
            raise ConfigError(field_, e.message, origin=e.origin) from None
        except TypeError as e:
            raise ConfigError("base", str(e)) from None
        object.__setattr__(self, "root", base_dir)
        if not isinstance(self.overrides, Mapping):
            raise ConfigError("overrides", f"must be a table, got {_show(self.overrides)}")
        if self.overrides:
            scenario = _apply(scenario, dict(self.overrides), base_dir, "overrides")
        object.__setattr__(self, "base", scenario)
        if not isinstance(self.axes, Mapping) or not self.axes:
            raise ConfigError("axes", "needs at least one axis: a table of field = values")
        specs: dict[str, AxisSpec] = {}
        for name, value in self.axes.items():
            if not isinstance(name, str):
                raise ConfigError("axes", f"axis names are dotted fields, got {_show(name)}")
            _check_axis_name(name, scenario)
            specs[name] = axis_spec(name, value)
        _check_twins(specs)
        object.__setattr__(self, "axes", specs)
        if not isinstance(self.keep, Keep):
            raise ConfigError("keep", f"must be a Keep, got {type(self.keep).__name__}")
        object.__setattr__(self, "chunk", _int("chunk", self.chunk, 1, 10**9))
        object.__setattr__(self, "seed", _int("seed", self.seed, 0))
        if not isinstance(self.plot, PlotSpec):
            raise ConfigError("plot", f"must be a PlotSpec, got {type(self.plot).__name__}")
        counts = {n: s.size for n, s in specs.items() if s.random}
        if len(set(counts.values())) > 1:
            first = next(iter(counts))
            other = next(n for n, c in counts.items() if c != counts[first])
            raise ConfigError(
                axis_field(other),
                f"random axes are drawn together, so they need one count: {first} has "
                f"{counts[first]}, {other} has {counts[other]}",
            )
        total = math.prod(s.size for s in specs.values() if not s.random)
        total *= next(iter(counts.values()), 1)
        if total > MAX_ROLLOUTS:
            raise ConfigError("axes", f"give {total:.3g} rollouts, more than {MAX_ROLLOUTS:.0e}")
        for k in ("x", "y", "facet"):
            v = getattr(self.plot, k)
            if v and v not in specs:
                raise ConfigError(f"plot.{k}", f"{v!r} is not an axis{_suggest(v, list(specs))}")

    @property
    def scenario(self) -> Scenario:
        """The base scenario with the overrides applied."""
        assert isinstance(self.base, Scenario)
        return self.base

    @property
    def rollouts(self) -> int:
        """How many rollouts the sweep holds."""
        return self.plan().rollouts

    def plan(self) -> Plan:
        """The rollouts, numbered; every one checked (see :class:`Plan`), once per sweep."""
        got = self.__dict__.get("_plan")
        if got is None:
            got = Plan(self)
            object.__setattr__(self, "_plan", got)
        return got

    def to_dict(self) -> dict[str, Any]:
        """The sweep as TOML tables, its base scenario inline (resolved to a table)."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out |= {"chunk": self.chunk, "seed": self.seed}
        out["axes"] = {n: s.to_toml() for n, s in self.axes.items()}
        out["keep"] = self.keep.to_dict()
        out["plot"] = self.plot.to_dict()
        return out

    def to_toml(self) -> str:
        """The sweep as a document :func:`load_sweep` reads back, with ``base`` pointing at a
        ``base.toml`` written beside it (:func:`platoon.sweep` writes both)."""
        return dump_toml({"base": "base.toml", **self.to_dict()})

    def fingerprint(self) -> str:
        """A hash of what decides the rollouts and their numbering (not the name, the
        description or the plots): equal fingerprints, equal results."""
        data = {
            "base": self.scenario.to_dict(),
            "axes": [[n, s.to_toml()] for n, s in self.axes.items()],
            "keep": self.keep.to_dict(),
            "chunk": self.chunk,
            "seed": self.seed,
        }
        text = json.dumps(data, sort_keys=True, default=_plain)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return str(v)


# --------------------------------------------------------------------------- axis names


def _check_axis_name(name: str, base: Scenario) -> None:
    """An axis names a field of a scenario: a top-level one or ``table.key``."""
    where = axis_field(name)
    if name in ("name", "description"):
        raise ConfigError(where, "names the scenario; it changes no rollout")
    if name in ("robots.x", "robots.w"):
        raise ConfigError(
            where, "explicit states cannot be an axis; vary robots.seed of generated robots"
        )
    if "." not in name:
        if name not in _TOP:
            raise ConfigError(where, f"not a scenario field{_suggest(name, [*_TOP, *ARRAY_AXES])}")
        return
    table = name.split(".", 1)[0]
    if table not in (*_TABLES, *_ROBOT_TABLES):
        raise ConfigError(
            where, f"unknown table {_cut(table)!r}{_suggest(table, [*_TABLES, *_ROBOT_TABLES])}"
        )
    if name == "robots.seed" and base.robots.count is None:
        raise ConfigError(
            where,
            "the base scenario's robots are explicit (x and w): a seed changes nothing; "
            "give robots.count (and layout) in overrides or the base",
        )


def _check_twins(specs: Mapping[str, AxisSpec]) -> None:
    for name in specs:
        if name.endswith("_deg") and name[:-4] in specs:
            raise ConfigError(axis_field(name), f"give {name[:-4]} or {name}, not both")


def _apply(base: Scenario, changes: Mapping[str, Any], root: Path | None, prefix: str) -> Scenario:
    """``base`` with dotted fields set (``*_deg`` twins replacing their radians), checked as a
    scenario file is; errors name ``prefix`` and the field."""
    data = copy.deepcopy(base.to_dict())
    for key, value in changes.items():
        if isinstance(value, np.generic):
            value = value.item()
        table, _, k = key.rpartition(".")
        where: dict[str, Any] = data.setdefault(table, {}) if table else data
        if not isinstance(where, dict):
            raise ConfigError(f"{prefix}.{key}", f"{table} is not a table")
        twin = k[:-4] if k.endswith("_deg") else f"{k}_deg"
        where.pop(twin, None)
        where[k] = value
    try:
        return Scenario.from_dict(data, base=root)
    except ConfigError as e:
        shown = ", ".join(f"{k} = {_show(v)}" for k, v in changes.items())
        if prefix == "overrides":
            raise ConfigError(f"overrides.{e.field}", e.message, origin=e.origin) from None
        key = next((k for k in changes if _same_field(k, e.field)), next(iter(changes)))
        raise ConfigError(
            axis_field(key), f"{shown}: {e.field}: {e.message}", origin=e.origin
        ) from None


def _same_field(axis: str, field_: str) -> bool:
    bare = DEG_AXES.get(axis, axis)
    return field_ == bare or field_.startswith((bare + ".", bare + "["))


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class _Dim:
    """One dimension of the product: a grid axis, or the random design (several axes)."""

    names: tuple[str, ...]
    values: tuple[np.ndarray, ...]

    @property
    def size(self) -> int:
        return len(self.values[0])


class Plan:
    """A sweep's rollouts, numbered 0..B-1 in row-major order over its dimensions (shape axes
    slowest, then the others as written, the random design in place of its first axis), each
    rollout's parameters computed from its number when asked for (nothing per rollout is
    held). Built by :meth:`Sweep.plan`, which checks every rollout first."""

    def __init__(self, sweep: Sweep) -> None:
        self.sweep = sweep
        base = sweep.scenario
        specs = dict(sweep.axes)  # type: ignore[arg-type]
        values = {n: s.values(n, sweep.seed) for n, s in specs.items()}
        # Robot runs: the base's, or an axis of a robot table (a laser's samples on point
        # robots make them robots).
        robot = base.robot_mode is not None or any(n.split(".")[0] in _ROBOT_TABLES for n in specs)
        self.array_axes = tuple(
            n for n in specs if DEG_AXES.get(n, n) in ARRAY_AXES and _numeric(n, values[n])
        )
        shape_names = tuple(n for n in specs if n not in self.array_axes)
        random_names = tuple(n for n in specs if specs[n].random)
        dims: list[_Dim] = [_Dim((n,), (values[n],)) for n in shape_names if n not in random_names]
        shape_random = [n for n in random_names if n in shape_names]
        if shape_random:
            dims.append(_Dim(tuple(random_names), tuple(values[n] for n in random_names)))
        self.shape_dims = len(dims)
        placed = bool(shape_random)
        for n in self.array_axes:
            if n in random_names:
                if not placed:
                    dims.append(_Dim(random_names, tuple(values[n] for n in random_names)))
                    placed = True
            else:
                dims.append(_Dim((n,), (values[n],)))
        self.dims = tuple(dims)
        self.sizes = tuple(d.size for d in dims)
        self.rollouts = math.prod(self.sizes)
        #: Rollouts per combination of the shape axes (one batch each, at most).
        self.group_size = math.prod(self.sizes[self.shape_dims :])
        self.names = tuple(n for d in dims for n in d.names)
        self.robot_mode = robot
        # Radians of the *_deg axes, converted once per value as scenario files do.
        self._radians = {
            n: np.array([math.radians(v) for v in values[n].tolist()])
            for n in self.array_axes
            if n in DEG_AXES
        }
        self._bases: dict[int, Scenario] = {}
        self.chunks = math.ceil(self.rollouts / sweep.chunk)
        self._check()

    # ----------------------------------------------------------------- parameters

    def _indices(self, start: int, stop: int, dims: range) -> list[np.ndarray]:
        ids = np.arange(start, stop, dtype=np.int64)
        idx = np.unravel_index(ids, self.sizes) if self.sizes else ()
        return [idx[i] for i in dims]

    def params(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Each axis's value (as given: degrees for ``*_deg`` axes) for rollouts start..stop-1."""
        out: dict[str, np.ndarray] = {}
        for d, ix in zip(self.dims, self._indices(start, stop, range(len(self.dims))), strict=True):
            for n, v in zip(d.names, d.values, strict=True):
                out[n] = v[ix]
        return out

    def vary(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """:func:`platoon.simulate_batch`'s ``vary`` for rollouts start..stop-1 (one group):
        the array axes by their fields, in radians."""
        out: dict[str, np.ndarray] = {}
        dims = range(self.shape_dims, len(self.dims))
        for i, ix in zip(dims, self._indices(start, stop, dims), strict=True):
            d = self.dims[i]
            for n, v in zip(d.names, d.values, strict=True):
                if n in self.array_axes:
                    out[DEG_AXES.get(n, n)] = self._radians.get(n, v)[ix]
        return out

    def group_base(self, group: int) -> Scenario:
        """The base scenario of the ``group``-th combination of the shape axes."""
        got = self._bases.get(group)
        if got is None:
            start = group * self.group_size
            ix = self._indices(start, start + 1, range(self.shape_dims))
            changes = {}
            for d, i in zip(self.dims[: self.shape_dims], ix, strict=True):
                for n, v in zip(d.names, d.values, strict=True):
                    val = v[int(i[0])]
                    changes[n] = val.item() if isinstance(val, np.generic) else val
            got = (
                _apply(self.sweep.scenario, changes, self.sweep.root, "axes")
                if changes
                else self.sweep.scenario
            )
            if len(self._bases) < 4096:
                self._bases[group] = got
        return got

    def groups(self, start: int, stop: int) -> list[tuple[int, int, int]]:
        """(group, start, stop) for each group of rollouts start..stop-1."""
        out = []
        g = start // self.group_size
        while start < stop:
            end = min(stop, (g + 1) * self.group_size)
            out.append((g, start, end))
            start, g = end, g + 1
        return out

    def chunk_range(self, chunk: int) -> tuple[int, int]:
        """Rollouts start..stop-1 of chunk ``chunk``."""
        c = self.sweep.chunk
        return chunk * c, min((chunk + 1) * c, self.rollouts)

    # ----------------------------------------------------------------- checks

    def _check(self) -> None:
        """Checks every rollout before anything runs: each shape combination built as a
        scenario, the array axes of each group validated as simulate_batch validates them
        (in blocks), the seeds' initial states built once per seed."""
        groups = self.rollouts // self.group_size
        for g in range(groups):
            base = self.group_base(g)
            if "robots.seed" in self.array_axes:
                self._check_seeds(base)
            point = base.with_(robot_mode=None) if base.robot_mode is not None else base
            if point.target.estimation is not None:  # the arrays' checks are the shared mode's
                point = point.with_(target=dataclasses.replace(point.target, mode="shared",
                                                               estimation=None))  # fmt: skip
            for s in range(0, self.group_size, CHECK_BLOCK):
                lo = g * self.group_size + s
                hi = min(lo + CHECK_BLOCK, (g + 1) * self.group_size)
                vary = {k: v for k, v in self.vary(lo, hi).items() if k != "robots.seed"}
                if not vary:
                    continue
                try:
                    if _by_arrays(point, vary, hi - lo) is None:
                        for i in range(hi - lo):
                            _variant(point, vary, i)
                except ConfigError as e:
                    raise self._named(e, lo) from None

    def _check_seeds(self, base: Scenario) -> None:
        d = next(d for d in self.dims if "robots.seed" in d.names)
        seeds = d.values[d.names.index("robots.seed")]
        if seeds.dtype.kind not in "iu":
            raise ConfigError(axis_field("robots.seed"), "seeds must be integers")
        for seed in np.unique(seeds).tolist():
            if seed < 0:
                raise ConfigError(axis_field("robots.seed"), f"seeds must be >= 0, got {seed}")
            try:
                dataclasses.replace(base.robots, seed=seed).initial_state(base.path)
            except ConfigError as e:
                raise ConfigError(
                    axis_field("robots.seed"), f"robots.seed = {seed}: {e.field}: {e.message}"
                ) from None

    def _named(self, e: ConfigError, offset: int) -> ConfigError:
        """A batch's ConfigError (``vary[i].field``) as the axis's and the rollout's."""
        f = e.field
        i, rest = 0, f
        if f.startswith("vary[") and "]" in f:
            i = int(f[5 : f.index("]")])
            rest = f[f.index("]") + 2 :]
        rollout = offset + i
        params = self.params(rollout, rollout + 1)
        shown = ", ".join(f"{n} = {_show(v[0].item())}" for n, v in params.items())
        axes = [n for n in self.array_axes if _same_field(n, rest)]
        if not axes:
            table = rest.split(".")[0]
            axes = [n for n in self.array_axes if n.startswith(table + ".")] or list(self.names)
        return ConfigError(axis_field(axes[0]), f"rollout {rollout} ({shown}): {rest}: {e.message}")

    # ----------------------------------------------------------------- columns

    def param_types(self) -> dict[str, str]:
        """Each axis's column type: ``float64``, ``int64``, ``bool`` or ``string``."""
        out = {}
        for d in self.dims:
            for n, v in zip(d.names, d.values, strict=True):
                out[n] = {"f": "float64", "i": "int64", "b": "bool"}.get(v.dtype.kind, "string")
        return out

    def metric_names(self) -> tuple[str, ...]:
        """The per-rollout figures every chunk's table holds."""
        robots = ROBOT_FIELDS if self.robot_mode else ()
        return (*SUMMARY_FIELDS, *PROPERTY_FIELDS, *robots, "error")


def _numeric(name: str, values: np.ndarray) -> bool:
    if DEG_AXES.get(name, name) == "robots.seed":
        return values.dtype.kind in "iu"
    return values.dtype.kind in "iuf" and values.dtype != np.bool_


# --------------------------------------------------------------------------- files


def builtin_sweeps() -> list[str]:
    """Names of the sweeps that ship with platoon (``platoon sweep NAME``)."""
    root = resources.files("platoon") / "scenarios" / "sweeps"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


_KEYS = ("name", "description", "base", "chunk", "seed", "overrides", "axes", "keep", "plot")


def sweep_from_dict(data: Mapping[str, Any], root: Path | None = None) -> Sweep:
    """A sweep from its TOML tables (unknown keys rejected); ``root``: the folder relative
    file names are resolved against."""
    for k in data:
        if k not in _KEYS:
            raise ConfigError(
                str(k), f"unknown key{_suggest(str(k), _KEYS)} (allowed: {', '.join(_KEYS)})"
            )
    if "base" not in data:
        raise ConfigError("base", "is required: a built-in scenario's name or a scenario file")
    if "axes" not in data:
        raise ConfigError("axes", "the [axes] table is required")
    keep = dict(_table(data, "keep"))
    if "tol_gap_deg" in keep:
        if "tol_gap" in keep:
            raise ConfigError("keep.tol_gap_deg", "give tol_gap or tol_gap_deg, not both")
        from ..config._checks import _number

        keep["tol_gap"] = math.radians(_number("keep.tol_gap_deg", keep.pop("tol_gap_deg")))
    allowed = [f.name for f in dataclasses.fields(Keep)]
    for k in keep:
        if k not in allowed:
            raise ConfigError(
                f"keep.{k}",
                f"unknown key{_suggest(k, allowed)} (allowed: {', '.join(allowed)}, tol_gap_deg)",
            )
    plot = dict(_table(data, "plot"))
    for k in plot:
        if k not in ("x", "y", "facet", "metrics"):
            raise ConfigError(f"plot.{k}", "unknown key (allowed: x, y, facet, metrics)")
    for k in ("x", "y", "facet"):
        if k in plot and not isinstance(plot[k], str):
            raise ConfigError(f"plot.{k}", f"must be an axis's name, got {_show(plot[k])}")
    if "metrics" in plot:
        m = plot["metrics"]
        if (
            isinstance(m, str)
            or not isinstance(m, Sequence)
            or not all(isinstance(v, str) for v in m)
        ):
            raise ConfigError("plot.metrics", f"must be a list of column names, got {_show(m)}")
        plot["metrics"] = tuple(m)
    base = data["base"]
    if not isinstance(base, str):
        raise ConfigError(
            "base", f"must be a built-in scenario's name or a file, got {_show(base)}"
        )
    return Sweep(
        base=base,
        axes=_table(data, "axes"),
        name=data.get("name", "sweep"),
        description=data.get("description", ""),
        overrides=_table(data, "overrides"),
        keep=Keep(**keep),
        chunk=data.get("chunk", DEFAULT_CHUNK),
        seed=data.get("seed", 0),
        plot=PlotSpec(**plot),
        root=root,
    )


def _table(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    v = data.get(key, {})
    if not isinstance(v, Mapping):
        raise ConfigError(key, f"must be a table, got {_show(v)}")
    return v


def load_sweep(path_or_name: str | os.PathLike[str]) -> Sweep:
    """Reads a sweep file, or a built-in sweep by name (see :func:`builtin_sweeps`)."""
    if isinstance(path_or_name, Sweep):
        return path_or_name
    p = Path(path_or_name)
    try:
        is_file = p.is_file()
    except OSError:
        is_file = False
    if is_file:
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(str(p), f"cannot read: {e}") from None
        return sweep_from_dict(loads(text, str(p)), p.resolve().parent)
    name = str(path_or_name)
    names = builtin_sweeps()
    if name in names:
        res = resources.files("platoon") / "scenarios" / "sweeps" / f"{name}.toml"
        return sweep_from_dict(loads(res.read_text("utf-8"), f"built-in sweep {name}"))
    raise ConfigError(
        "sweep",
        f"no file or built-in sweep named '{_cut(name)}'{_suggest(name, names)} "
        f"(built-ins: {', '.join(names) or 'none'})",
    )
