"""Scenarios: frozen, validated dataclasses, convertible to and from TOML.

A scenario is validated once, when it is built; every error is a :class:`ConfigError` naming the
field (dotted as in the TOML file) and what is allowed. Angles are radians; in TOML files every
angle field also accepts a ``*_deg`` twin (``d_opt_deg = 30``).
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from . import _core
from .errors import ConfigError

Integrator = Literal["euler", "rk4"]
RepulsionName = Literal["bounded", "paper"]

INTEGRATORS = ("euler", "rk4")
REPULSIONS = ("bounded", "paper")


# --------------------------------------------------------------------------- value checks


def _suggest(name: str, allowed: Sequence[str]) -> str:
    lowered = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.6)
    return f"; did you mean '{lowered[close[0]]}'?" if close else ""


def _number(field_: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(field_, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(field_, f"must be a finite number, got {v}")
    return v


def _positive(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v <= 0:
        raise ConfigError(field_, f"must be > 0, got {v}")
    return v


def _non_negative(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v < 0:
        raise ConfigError(field_, f"must be >= 0, got {v}")
    return v


def _int(field_: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(field_, f"must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ConfigError(field_, f"must be an integer >= {minimum}, got {value}")
    return int(value)


def _choice(field_: str, value: Any, allowed: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        hint = _suggest(value, allowed) if isinstance(value, str) else ""
        allowed_s = ", ".join(f"'{a}'" for a in allowed)
        raise ConfigError(field_, f"unknown value {value!r}; allowed: {allowed_s}{hint}")
    return value


def _vector(field_: str, value: Any, length: int | None = None) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(field_, f"must be a list of numbers, got {value!r}")
    out = tuple(_number(f"{field_}[{i}]", v) for i, v in enumerate(value))
    if length is not None and len(out) != length:
        raise ConfigError(field_, f"needs {length} numbers, got {len(out)}")
    return out


def _array(field_: str, value: Any, ndim: int) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(field_, "must be an array of numbers of equal-length rows") from None
    if a.ndim != ndim:
        raise ConfigError(field_, f"must be {ndim}-dimensional, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(field_, "must contain only finite numbers (found NaN or inf)")
    a.setflags(write=False)
    return a


class _PicklesFields:
    """Pickles (and deep-copies) without the values cached on the instance (each
    ``cached_property``: Rust objects, arrays and memos derived from the fields), which are
    rebuilt on first use after loading: so scenarios travel to worker processes."""

    def __getstate__(self) -> dict[str, Any]:
        cls = type(self)
        return {
            k: v
            for k, v in self.__dict__.items()
            if not isinstance(getattr(cls, k, None), cached_property)
        }


# --------------------------------------------------------------------------- paths


@dataclass(frozen=True)
class PathSpec(_PicklesFields):
    """Base of the path specs; each subclass is one ``[path] type``."""

    type: ClassVar[str] = ""
    angles: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict[str, Any]:
        """The ``[path]`` table: ``type`` plus every field that is set."""
        out: dict[str, Any] = {"type": self.type}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or (isinstance(v, Mapping) and not v):
                continue
            out[f.name] = (
                list(v) if isinstance(v, tuple) else (dict(v) if isinstance(v, Mapping) else v)
            )
        return out

    @cached_property
    def core(self) -> _core.Path:
        """The built Rust path (validated)."""
        return _core.Path(self.to_dict())

    @property
    def dim(self) -> int:
        """Dimension of the path's space."""
        return int(self.core.dim)

    @property
    def period(self) -> float | None:
        """Period in w of a closed path, None for an open one."""
        return self.core.period

    def __post_init__(self) -> None:
        self.core  # noqa: B018  (builds and validates in Rust; errors name the field)

    def eval(self, w: Any) -> tuple[np.ndarray, np.ndarray]:
        """f(w) and f'(w) at every w, each of shape (len(w), dim)."""
        return self.core.eval(np.ascontiguousarray(np.atleast_1d(w), dtype=np.float64))


@dataclass(frozen=True)
class Circle(PathSpec):
    """Circle f = c + radius (cos w, sin w), closed with period 2 pi."""

    radius: float
    center: tuple[float, float] = (0.0, 0.0)
    type: ClassVar[str] = "circle"


@dataclass(frozen=True)
class Ellipse(PathSpec):
    """Ellipse f = c + Rot(rotation) (a cos w, b sin w), closed."""

    a: float
    b: float
    center: tuple[float, float] = (0.0, 0.0)
    rotation: float = 0.0
    type: ClassVar[str] = "ellipse"
    angles: ClassVar[tuple[str, ...]] = ("rotation",)


@dataclass(frozen=True)
class Lissajous(PathSpec):
    """The reference's figure eight f = c + (a cos w, a sin w cos w) / (1 + b sin^2 w), closed."""

    a: float
    b: float
    center: tuple[float, float] = (0.0, 0.0)
    type: ClassVar[str] = "lissajous"


@dataclass(frozen=True)
class LissajousCurve(PathSpec):
    """Lissajous curve f = c + (A sin(p w + delta), B sin(q w)), integer p and q, closed."""

    A: float
    B: float
    p: float
    q: float
    delta: float = 0.0
    center: tuple[float, float] = (0.0, 0.0)
    type: ClassVar[str] = "lissajous_curve"
    angles: ClassVar[tuple[str, ...]] = ("delta",)


@dataclass(frozen=True)
class Line(PathSpec):
    """Straight line f = point + w direction in 2-D or 3-D, open."""

    point: tuple[float, ...]
    direction: tuple[float, ...]
    type: ClassVar[str] = "line"


@dataclass(frozen=True)
class Helix(PathSpec):
    """Helix f = c + (r cos w, r sin w, pitch w / 2 pi) around the z axis, open."""

    radius: float
    pitch: float
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    type: ClassVar[str] = "helix"


@dataclass(frozen=True)
class Lissajous3d(PathSpec):
    """Lissajous knot f_j = c_j + amplitude_j cos(frequency_j w + phase_j), closed."""

    amplitude: tuple[float, float, float]
    frequency: tuple[float, float, float]
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    type: ClassVar[str] = "lissajous3d"


@dataclass(frozen=True)
class Expression(PathSpec):
    """A path whose coordinates are expressions in ``w``; derivatives by automatic
    differentiation unless ``dx``/``dy``/``dz`` give them; closed when ``period`` is set."""

    x: str
    y: str
    z: str | None = None
    dx: str | None = None
    dy: str | None = None
    dz: str | None = None
    period: float | None = None  # type: ignore[assignment]  (closed when set)
    constants: Mapping[str, float] = field(default_factory=dict)
    type: ClassVar[str] = "expression"


PATH_TYPES: dict[str, type[PathSpec]] = {
    cls.type: cls
    for cls in (Circle, Ellipse, Lissajous, LissajousCurve, Line, Helix, Lissajous3d, Expression)
}


# --------------------------------------------------------------------------- scenario parts


@dataclass(frozen=True)
class Control:
    """Gains of the DGVF law.

    ``k``: path gain, one for all axes or one per axis (> 0). ``speed``: rate s of the virtual
    target, rad/s (its sign is the direction of travel). ``kw``: scale of coordination and
    repulsion (>= 0). ``D``: repulsion gain (>= 0). ``C``: coordination gain (>= 0) or ``"auto"``
    for the thesis relation that balances attraction and repulsion at ``d_opt``.
    ``repulsion``: ``"bounded"`` (thesis eq. 2.8) or ``"paper"`` (eq. 2.7, capped at
    ``alpha_max``).
    """

    k: float | tuple[float, ...] = 3.0
    speed: float = 1.0
    kw: float = 0.5
    D: float = 1.0
    C: float | Literal["auto"] = "auto"
    repulsion: RepulsionName = "bounded"
    alpha_max: float = 10.0

    def __post_init__(self) -> None:
        if isinstance(self.k, (Sequence, np.ndarray)) and not isinstance(self.k, str):
            ks = _vector("control.k", self.k)
            if not ks:
                raise ConfigError("control.k", "needs at least one gain")
            for i, kj in enumerate(ks):
                _positive(f"control.k[{i}]", kj)
            object.__setattr__(self, "k", ks)
        else:
            object.__setattr__(self, "k", _positive("control.k", self.k))
        object.__setattr__(self, "speed", _number("control.speed", self.speed))
        object.__setattr__(self, "kw", _non_negative("control.kw", self.kw))
        object.__setattr__(self, "D", _non_negative("control.D", self.D))
        if self.C != "auto":
            if isinstance(self.C, str):
                raise ConfigError("control.C", f"must be a number >= 0 or 'auto', got {self.C!r}")
            object.__setattr__(self, "C", _non_negative("control.C", self.C))
        _choice("control.repulsion", self.repulsion, REPULSIONS)
        object.__setattr__(self, "alpha_max", _positive("control.alpha_max", self.alpha_max))

    def k_per_axis(self, dim: int) -> tuple[float, ...]:
        """The path gains, one per axis."""
        if isinstance(self.k, tuple):
            if len(self.k) == 1:
                return self.k * dim
            if len(self.k) != dim:
                raise ConfigError(
                    "control.k", f"needs 1 or {dim} gains (the path's dimension), got {len(self.k)}"
                )
            return self.k
        return (float(self.k),) * dim


@dataclass(frozen=True)
class Spacing:
    """Spacing in the virtual coordinate, radians: desired gap ``d_opt``, strongest repulsion
    at ``r``, the bounded form's floor ``r_top`` and the neighbourhood radius ``R``
    (default 1.5 d_opt). Requires 0 <= r_top < r < d_opt < R."""

    d_opt: float
    r: float
    r_top: float
    R: float | None = None

    angles: ClassVar[tuple[str, ...]] = ("d_opt", "r", "r_top", "R")

    def __post_init__(self) -> None:
        d = _positive("spacing.d_opt", self.d_opt)
        r = _positive("spacing.r", self.r)
        r_top = _non_negative("spacing.r_top", self.r_top)
        big_r = 1.5 * d if self.R is None else _positive("spacing.R", self.R)
        object.__setattr__(self, "d_opt", d)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "r_top", r_top)
        object.__setattr__(self, "R", big_r)
        if r_top >= r:
            raise ConfigError("spacing.r_top", f"must be < r = {_rad(r)}, got {_rad(r_top)}")
        if r >= big_r:
            raise ConfigError("spacing.r", f"must be < R = {_rad(big_r)}, got {_rad(r)}")
        if not r < d < big_r:
            raise ConfigError(
                "spacing.d_opt", f"must lie in (r, R) = ({_rad(r)}, {_rad(big_r)}), got {_rad(d)}"
            )


def _rad(v: float) -> str:
    return f"{v:.6g} rad ({math.degrees(v):.4g} deg)"


@dataclass(frozen=True)
class Target:
    """The virtual target: its initial coordinate ``w0`` (rad); it moves at ``control.speed``."""

    w0: float = 0.0
    angles: ClassVar[tuple[str, ...]] = ("w0",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "w0", _number("target.w0", self.w0))


LAYOUTS = ("on_path", "random")
SPREADS = ("even", "random")


@dataclass(frozen=True)
class Robots:
    """Initial states: explicit ``x`` (N rows of dim numbers) and ``w`` (N numbers), or
    generated: ``count`` robots with ``seed``, ``layout`` ``"on_path"`` (on the path at w spread
    ``"even"``ly or at ``"random"`` over ``w_range``) or ``"random"`` (x uniform in ``box``, one
    [lo, hi] per axis, w uniform over ``w_range``). ``w_range`` defaults to one period of a
    closed path, [0, 2 pi] on an open one."""

    x: np.ndarray | None = None
    w: np.ndarray | None = None
    count: int | None = None
    seed: int = 0
    layout: str = "on_path"
    spread: str = "even"
    w_range: tuple[float, float] | None = None
    box: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        explicit = self.x is not None or self.w is not None
        if explicit:
            if self.count is not None:
                raise ConfigError("robots.count", "give either x and w, or count, not both")
            if self.x is None or self.w is None:
                missing = "robots.x" if self.x is None else "robots.w"
                raise ConfigError(missing, "explicit robots need both x and w")
            x = _array("robots.x", self.x, 2)
            w = _array("robots.w", self.w, 1)
            if x.shape[0] != w.shape[0]:
                raise ConfigError(
                    "robots.x", f"has {x.shape[0]} rows but robots.w has {w.shape[0]} numbers"
                )
            if w.shape[0] == 0:
                raise ConfigError("robots.w", "needs at least one robot")
            object.__setattr__(self, "x", x)
            object.__setattr__(self, "w", w)
            return
        if self.count is None:
            raise ConfigError("robots", "give explicit x and w, or count")
        object.__setattr__(self, "count", _int("robots.count", self.count, 1))
        object.__setattr__(self, "seed", _int("robots.seed", self.seed, 0))
        _choice("robots.layout", self.layout, LAYOUTS)
        _choice("robots.spread", self.spread, SPREADS)
        if self.w_range is not None:
            lo, hi = _vector("robots.w_range", self.w_range, 2)
            if not lo < hi:
                raise ConfigError("robots.w_range", f"needs lo < hi, got [{lo}, {hi}]")
            object.__setattr__(self, "w_range", (lo, hi))
        if self.box is not None:
            if isinstance(self.box, (str, bytes)) or not isinstance(self.box, Sequence):
                raise ConfigError("robots.box", "must be a list of [lo, hi] pairs, one per axis")
            rows = tuple(_vector(f"robots.box[{i}]", b, 2) for i, b in enumerate(self.box))
            for i, (lo, hi) in enumerate(rows):
                if not lo < hi:
                    raise ConfigError(f"robots.box[{i}]", f"needs lo < hi, got [{lo}, {hi}]")
            object.__setattr__(self, "box", rows)

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(self.w.shape[0]) if self.w is not None else int(self.count or 0)

    def initial_state(self, path: PathSpec) -> tuple[np.ndarray, np.ndarray]:
        """Initial positions (N, dim) and virtual coordinates (N,) on ``path``."""
        dim = path.dim
        if self.x is not None and self.w is not None:
            if self.x.shape[1] != dim:
                raise ConfigError(
                    "robots.x",
                    f"rows need {dim} coordinates (the path is {dim}-D), got {self.x.shape[1]}",
                )
            return self.x, self.w
        n = int(self.count or 0)
        rng = np.random.default_rng(self.seed)
        period = path.period
        if self.w_range is not None:
            lo, hi = self.w_range
        elif period is not None:
            lo, hi = -period / 2, period / 2
        else:
            lo, hi = 0.0, 2 * math.pi
        closed_full = period is not None and self.w_range is None
        if self.layout == "on_path" and self.spread == "even":
            w = np.linspace(lo, hi, n, endpoint=not closed_full or n == 1)
        else:
            w = rng.uniform(lo, hi, n)
        if self.layout == "on_path":
            x = path.eval(w)[0]
        else:
            box = self.box or ((-5.0, 5.0),) * dim
            if len(box) != dim:
                raise ConfigError("robots.box", f"needs {dim} [lo, hi] pairs, got {len(box)}")
            lows = np.array([b[0] for b in box])
            highs = np.array([b[1] for b in box])
            x = rng.uniform(lows, highs, (n, dim))
        return np.ascontiguousarray(x), np.ascontiguousarray(w)

    def to_dict(self) -> dict[str, Any]:
        """The ``[robots]`` table."""
        if self.x is not None and self.w is not None:
            return {"x": self.x.tolist(), "w": self.w.tolist()}
        out: dict[str, Any] = {
            "count": self.count,
            "seed": self.seed,
            "layout": self.layout,
            "spread": self.spread,
        }
        if self.w_range is not None:
            out["w_range"] = list(self.w_range)
        if self.box is not None:
            out["box"] = [list(b) for b in self.box]
        return out


# --------------------------------------------------------------------------- the scenario


@dataclass(frozen=True)
class Scenario(_PicklesFields):
    """A whole run: path, gains, spacing, target, robots and stepping.

    ``steps`` steps of ``dt`` seconds with ``integrator`` (``"euler"``, the reference's step,
    or ``"rk4"``), recording every ``record_every``-th state (row 0 is the initial state, the
    last row the final one).
    """

    name: str
    path: PathSpec
    spacing: Spacing
    robots: Robots
    control: Control = field(default_factory=Control)
    target: Target = field(default_factory=Target)
    steps: int = 1000
    dt: float = 0.1
    integrator: Integrator = "euler"
    record_every: int = 1
    description: str = ""
    robot_mode: Any = None  # platoon.robots.RobotMode: robots, world, laser (robot runs)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError("name", "must be a non-empty string")
        if not isinstance(self.path, PathSpec):
            raise ConfigError("path", f"must be a path spec, got {type(self.path).__name__}")
        object.__setattr__(self, "steps", _int("steps", self.steps, 1))
        object.__setattr__(self, "dt", _positive("dt", self.dt))
        _choice("integrator", self.integrator, INTEGRATORS)
        object.__setattr__(self, "record_every", _int("record_every", self.record_every, 1))
        self.control.k_per_axis(self.path.dim)
        self.initial_state  # noqa: B018  (dimension checks)
        if self.robot_mode is not None and self.path.dim != 2:
            raise ConfigError(
                "path", f"robots drive on the plane: the path must be 2-D, not {self.path.dim}-D"
            )

    @cached_property
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Initial positions (N, dim) and virtual coordinates (N,)."""
        return self.robots.initial_state(self.path)

    @cached_property
    def _memo(self) -> dict[str, Any]:
        """What runs derive from this scenario (frozen, so computed once): filled by
        :mod:`platoon.simulate`, so that repeated small runs skip the checks and conversions."""
        return {}

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return int(self.initial_state[1].shape[0])

    @property
    def dim(self) -> int:
        """Dimension of the path's space."""
        return self.path.dim

    @cached_property
    def coordination_gain(self) -> float:
        """C as used: given, or resolved from the thesis relation."""
        if self.control.C != "auto":
            return float(self.control.C)
        s = self.spacing
        return _core.auto_coordination_gain(
            self.control.repulsion,
            r=s.r,
            r_top=s.r_top,
            R=s.R,
            d_opt=s.d_opt,
            D=self.control.D,
            robots=self.n_robots,
            alpha_max=self.control.alpha_max,
        )

    def with_(self, **changes: Any) -> Scenario:
        """A copy with top-level fields replaced (validated again)."""
        return replace(self, **changes)

    def to_dict(self, *, resolved: bool = False) -> dict[str, Any]:
        """The scenario as TOML-ready tables; ``resolved`` writes C and R out as numbers."""
        c = self.control
        control: dict[str, Any] = {
            "k": list(c.k) if isinstance(c.k, tuple) else c.k,
            "speed": c.speed,
            "kw": c.kw,
            "D": c.D,
            "C": self.coordination_gain if resolved else c.C,
            "repulsion": c.repulsion,
        }
        if c.repulsion == "paper":
            control["alpha_max"] = c.alpha_max
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out |= {
            "steps": self.steps,
            "dt": self.dt,
            "integrator": self.integrator,
            "record_every": self.record_every,
            "path": self.path.to_dict(),
            "control": control,
            "spacing": {
                "d_opt": self.spacing.d_opt,
                "r": self.spacing.r,
                "r_top": self.spacing.r_top,
                "R": self.spacing.R,
            },
            "target": {"w0": self.target.w0},
            "robots": self.robots.to_dict(),
        }
        if self.robot_mode is not None:
            out |= self.robot_mode.to_tables()
        return out

    def to_toml(self, *, resolved: bool = False) -> str:
        """The scenario as a TOML document (see ``docs/scenario.md``)."""
        return dump_toml(self.to_dict(resolved=resolved))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base: Path | None = None) -> Scenario:
        """Builds a scenario from TOML tables, rejecting unknown keys; ``base`` is the folder
        that relative file names (a Stage world) are resolved against."""
        return _scenario_from_dict(data, base)

    @classmethod
    def from_toml(
        cls, text: str, *, source: str = "<string>", base: Path | None = None
    ) -> Scenario:
        """Parses a TOML document; malformed TOML is a ConfigError naming line and column."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(source, f"malformed TOML: {e}") from None
        return _scenario_from_dict(data, base)


# --------------------------------------------------------------------------- writing TOML


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON escapes are valid TOML basic strings
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        if v and isinstance(v[0], (list, tuple)):  # a matrix: one row per line
            return "[\n" + "".join(f"    {_toml_value(row)},\n" for row in v) + "]"
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dump_toml(data: Mapping[str, Any]) -> str:
    """Writes scenario tables as compact TOML: scalars first, then one ``[table]`` each."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items() if not _is_table(v)]
    for k, v in data.items():
        if _is_table(v):
            lines += ["", f"[{_toml_key(k)}]"]
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


# --------------------------------------------------------------------------- parsing tables

_TOP = ("name", "description", "steps", "dt", "integrator", "record_every")
_TABLES = ("path", "control", "spacing", "target", "robots")
_ROBOT_TABLES = ("robot", "orchestration", "laser", "world")


def _table(data: Mapping[str, Any], key: str, required: bool) -> dict[str, Any]:
    v = data.get(key)
    if v is None:
        if required:
            raise ConfigError(key, f"the [{key}] table is required")
        return {}
    if not isinstance(v, Mapping):
        raise ConfigError(key, f"must be a table, got {v!r}")
    return dict(v)


def _take(
    table: Mapping[str, Any], prefix: str, allowed: Sequence[str], angles: Sequence[str] = ()
) -> dict[str, Any]:
    """Checks keys against ``allowed`` (plus ``*_deg`` twins of ``angles``), converting degrees."""
    out: dict[str, Any] = {}
    keys = list(allowed) + [f"{a}_deg" for a in angles]
    for k, v in table.items():
        if k not in keys:
            raise ConfigError(
                f"{prefix}.{k}" if prefix else k,
                f"unknown key{_suggest(k, keys)} (allowed: {', '.join(keys)})",
            )
        if k.endswith("_deg") and k[:-4] in angles:
            base = k[:-4]
            if base in table:
                raise ConfigError(f"{prefix}.{k}", f"give {base} or {k}, not both")
            out[base] = math.radians(_number(f"{prefix}.{k}", v))
        else:
            out[k] = v
    return out


def _init(cls: type, prefix: str, kwargs: dict[str, Any]) -> Any:
    try:
        return cls(**kwargs)
    except TypeError as e:
        required = [
            f.name
            for f in fields(cls)
            if f.name not in kwargs and f.default is MISSING and f.default_factory is MISSING
        ]
        if required:
            raise ConfigError(f"{prefix}.{required[0]}", "is required") from None
        raise ConfigError(prefix, str(e)) from None


def _path_from_dict(table: Mapping[str, Any]) -> PathSpec:
    kind = table.get("type")
    if kind is None:
        raise ConfigError("path.type", f"is required; allowed: {', '.join(PATH_TYPES)}")
    _choice("path.type", kind, list(PATH_TYPES))
    cls = PATH_TYPES[kind]
    names = [f.name for f in fields(cls)]
    kwargs = _take({k: v for k, v in table.items() if k != "type"}, "path", names, cls.angles)
    for k, v in list(kwargs.items()):
        if isinstance(v, list):
            kwargs[k] = _vector(f"path.{k}", v)
        elif k == "constants":
            if not isinstance(v, Mapping):
                raise ConfigError("path.constants", "must be a table of name = number")
            kwargs[k] = {str(n): _number(f"path.constants.{n}", c) for n, c in v.items()}
        elif k in ("x", "y", "z", "dx", "dy", "dz"):
            if not isinstance(v, str):
                raise ConfigError(f"path.{k}", f"must be an expression string, got {v!r}")
        else:
            kwargs[k] = _number(f"path.{k}", v)
    return _init(cls, "path", kwargs)


def _scenario_from_dict(data: Mapping[str, Any], base: Path | None = None) -> Scenario:
    for k in data:
        if k not in _TOP and k not in _TABLES and k not in _ROBOT_TABLES:
            allowed = (*_TOP, *_TABLES, *_ROBOT_TABLES)
            raise ConfigError(
                k, f"unknown key{_suggest(k, allowed)} (allowed: {', '.join(allowed)})"
            )
    if "name" not in data:
        raise ConfigError("name", "is required")
    path = _path_from_dict(_table(data, "path", True))
    control = _init(
        Control,
        "control",
        _take(_table(data, "control", False), "control", [f.name for f in fields(Control)]),
    )
    spacing = _init(
        Spacing,
        "spacing",
        _take(_table(data, "spacing", True), "spacing", Spacing.angles, Spacing.angles),
    )
    target = _init(Target, "target", _take(_table(data, "target", False), "target", ["w0"], ["w0"]))
    rob = _take(_table(data, "robots", True), "robots", [f.name for f in fields(Robots)])
    robot_mode = None
    if any(t in data for t in _ROBOT_TABLES):
        from .robots import parse

        robot_mode, from_world = parse({t: data[t] for t in _ROBOT_TABLES if t in data}, base)
        if from_world and "x" not in rob and "count" not in rob:
            rob["x"] = from_world["x"]
            if robot_mode.theta is None:
                robot_mode = replace(robot_mode, theta=tuple(float(v) for v in from_world["theta"]))
    robots = _init(Robots, "robots", rob)
    top = {k: data[k] for k in _TOP if k in data}
    return Scenario(
        path=path, control=control, spacing=spacing, target=target, robots=robots,
        robot_mode=robot_mode, **top,
    )  # fmt: skip


# --------------------------------------------------------------------------- loading


def builtin_scenarios() -> list[str]:
    """Names of the scenarios that ship with platoon."""
    root = resources.files("platoon") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Loads a scenario from a TOML file, or a built-in one by name (see ``platoon scenarios``)."""
    p = Path(path_or_name)
    if p.is_file():
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(str(p), f"cannot read: {e}") from None
        return Scenario.from_toml(text, source=str(p), base=p.resolve().parent)
    name = str(path_or_name)
    names = builtin_scenarios()
    if name in names:
        text = (resources.files("platoon") / "scenarios" / f"{name}.toml").read_text("utf-8")
        return Scenario.from_toml(text, source=f"built-in {name}")
    raise ConfigError(
        "scenario",
        f"no file or built-in scenario named '{name}'{_suggest(name, names)} "
        f"(built-ins: {', '.join(names)})",
    )
