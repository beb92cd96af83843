"""Path specs: one frozen dataclass per ``[path] type``, built (and so validated) in Rust."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from .. import _core
from ..errors import ConfigError
from ._checks import _choice, _init, _key, _number, _PicklesFields, _show, _take, _vector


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
    period: float | None = None  # type: ignore[assignment]  # closed when set
    constants: Mapping[str, float] = field(default_factory=dict)
    type: ClassVar[str] = "expression"


PATH_TYPES: dict[str, type[PathSpec]] = {
    cls.type: cls
    for cls in (Circle, Ellipse, Lissajous, LissajousCurve, Line, Helix, Lissajous3d, Expression)
}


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
            kwargs[k] = {str(n): _number(_key("path.constants", str(n)), c) for n, c in v.items()}
        elif k in ("x", "y", "z", "dx", "dy", "dz"):
            if not isinstance(v, str):
                raise ConfigError(f"path.{k}", f"must be an expression string, got {_show(v)}")
        else:
            kwargs[k] = _number(f"path.{k}", v)
    return _init(cls, "path", kwargs)
