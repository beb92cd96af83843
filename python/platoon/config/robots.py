"""The robot mode's sections: ``[robot]``, ``[orchestration]``, ``[laser]`` and ``[world]``.

Each section, and each part of one (the controller, the body, the limits, the odometry, every
obstacle), is a frozen dataclass that checks types and structure when it is built: a wrong one
is a :class:`ConfigError` whose ``field`` is the dotted TOML key. The numbers the core depends
on (gains, limits, ranges, shapes) are checked by the core, once, in its wording: the laser and
the obstacles when they are built, the rest when the scenario is (:meth:`RobotMode.check`, which
needs the planner's dt and the robots' poses). A value that came from a Stage world keeps where
it came from: its error says ``laser.fov (from simple.world:12:5): must be > 0, got 0``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from .. import _core
from ..errors import ConfigError
from ._checks import (
    _bool,
    _choice,
    _init,
    _int,
    _integer,
    _located,
    _mapping,
    _PicklesFields,
    _points,
    _real,
    _renamed,
    _show,
    _take,
    _vector,
)

ControllerName = Literal["turn_then_go", "smooth", "field"]
ModeName = Literal["goal_barrier", "continuous"]
FeedbackName = Literal["planned", "measured"]
BodyType = Literal["box", "disc"]
MinRangeRule = Literal["clamp", "stage"]

CONTROLLERS = ("turn_then_go", "smooth", "field")
MODES = ("goal_barrier", "continuous")
FEEDBACK = ("planned", "measured")
BODY_TYPES = ("box", "disc")
MIN_RANGE_RULES = ("clamp", "stage")
EVENT_KINDS = ("goal", "arrived", "obstacle", "resumed", "stall", "collision")
#: Stage's "erratic" robot, the default body: a 0.15 m x 0.15 m box.
ERRATIC_SIZE = (0.15, 0.15)
#: The odometry's seed reaches the core as a float: integers up to 2^53 stay exact.
MAX_ODOMETRY_SEED = 2**64 - 1

__all__ = [
    "BODY_TYPES",
    "CONTROLLERS",
    "CONTROLLER_TYPES",
    "EVENT_KINDS",
    "FEEDBACK",
    "LASER_WORDS",
    "MODES",
    "OBSTACLE_TYPES",
    "Body",
    "BoxObstacle",
    "Controller",
    "ConvexObstacle",
    "DiscObstacle",
    "FieldFollow",
    "Laser",
    "Limits",
    "Obstacle",
    "Odometry",
    "Orchestration",
    "PolygonObstacle",
    "PolylineObstacle",
    "Robot",
    "RobotMode",
    "Smooth",
    "TurnThenGo",
    "World",
    "core_args",
    "event_table",
    "initial_poses",
    "parse",
    "pick_sensor",
]


def _set_fields(obj: Any) -> dict[str, Any]:
    """The fields of ``obj`` that are set (not None), as TOML-ready values."""
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is not None:
            out[f.name] = (
                [list(p) if isinstance(p, tuple) else p for p in v] if isinstance(v, tuple) else v
            )
    return out


def _section(cls: type, prefix: str, value: Any, angles: Sequence[str] = ()) -> Any:
    """``value`` as a ``cls``: itself, or built from a table of its fields."""
    if isinstance(value, cls):
        return value
    table = _mapping(prefix, value)
    return _init(cls, prefix, _take(table, prefix, [f.name for f in fields(cls)], angles))


# --------------------------------------------------------------------------- [robot]


@dataclass(frozen=True)
class Controller:
    """Base of the controllers; each subclass is one ``robot.controller`` type. A parameter
    left unset (None) takes the core's default, listed in each subclass."""

    type: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                object.__setattr__(self, f.name, self._check(f.name, v))

    def _check(self, name: str, value: Any) -> Any:
        return _real(f"robot.controller.{name}", value)

    def params(self) -> dict[str, float]:
        """The parameters that are set, as the core takes them."""
        return {k: float(v) for k, v in _set_fields(self).items()}

    def to_dict(self) -> str | dict[str, Any]:
        """The ``robot.controller`` value: its name, or a table when parameters are set."""
        set_ = _set_fields(self)
        return {"type": self.type, **set_} if set_ else self.type


@dataclass(frozen=True)
class TurnThenGo(Controller):
    """The reference robot node: turn in place while the heading error exceeds
    ``angle_tolerance`` (rad, default 0.1) at ``turn_rate`` (rad/s, 0.5), then drive at
    ``speed`` (m/s, 0.5); arrived within ``arrive_tolerance`` (m, 0.1); a laser range below
    ``stop_range`` (m, 0.5) stops the robot for ``wait`` s (5)."""

    angle_tolerance: float | None = None
    turn_rate: float | None = None
    speed: float | None = None
    arrive_tolerance: float | None = None
    stop_range: float | None = None
    wait: float | None = None
    type: ClassVar[str] = "turn_then_go"


@dataclass(frozen=True)
class Smooth(Controller):
    """v and omega together: speed ``min(speed, k_rho d) max(0, cos a)^cos_power`` (defaults
    0.5 m/s, 5 1/s, 1), turn rate ``k_alpha a`` (3 1/s), slowed between ``slow_range`` and
    ``stop_range`` (m, 0.5 each); ``arrive_tolerance`` (m, 0.1), ``wait`` (s, 5) as
    turn_then_go's."""

    speed: float | None = None
    k_rho: float | None = None
    k_alpha: float | None = None
    cos_power: float | None = None
    arrive_tolerance: float | None = None
    stop_range: float | None = None
    slow_range: float | None = None
    wait: float | None = None
    type: ClassVar[str] = "smooth"


@dataclass(frozen=True)
class FieldFollow(Controller):
    """No goals: track the DGVF velocity at the robot's pose, turning at ``heading_gain`` per
    radian of heading error (1/s, default 2), driving at ``speed_gain`` times the field's
    magnitude (1), with the field's turning rate fed forward (``feedforward``, true); a laser
    range below ``stop_range`` (m, 0: never) holds the speed at 0."""

    heading_gain: float | None = None
    speed_gain: float | None = None
    feedforward: bool | None = None
    stop_range: float | None = None
    type: ClassVar[str] = "field"

    def _check(self, name: str, value: Any) -> Any:
        if name == "feedforward":
            return _bool("robot.controller.feedforward", value)
        return super()._check(name, value)


CONTROLLER_TYPES: dict[str, type[Controller]] = {
    cls.type: cls for cls in (TurnThenGo, Smooth, FieldFollow)
}


def _controller(value: Any) -> Controller:
    if isinstance(value, Controller):
        return value
    if isinstance(value, str):
        return CONTROLLER_TYPES[_choice("robot.controller", value, CONTROLLERS)]()
    if not isinstance(value, Mapping):
        raise ConfigError(
            "robot.controller",
            f"must be a controller's name ({', '.join(CONTROLLERS)}) or a table with its type "
            f"and parameters, got {_show(value)}",
        )
    if "type" not in value:
        raise ConfigError(
            "robot.controller.type", f"is required; allowed: {', '.join(CONTROLLERS)}"
        )
    cls = CONTROLLER_TYPES[_choice("robot.controller.type", value["type"], CONTROLLERS)]
    rest = {k: v for k, v in value.items() if k != "type"}
    return _init(
        cls, "robot.controller", _take(rest, "robot.controller", [f.name for f in fields(cls)])
    )


@dataclass(frozen=True)
class Body:
    """A robot's footprint: ``"box"`` of ``size`` (sx, sy) m (default Stage's "erratic",
    0.15 x 0.15) or ``"disc"`` of ``radius`` m."""

    type: BodyType = "box"
    size: tuple[float, float] | None = None
    radius: float | None = None

    def __post_init__(self) -> None:
        _choice("robot.body.type", self.type, BODY_TYPES)
        if self.type == "box":
            if self.radius is not None:
                raise ConfigError("robot.body.radius", "is for discs; a box takes size = [sx, sy]")
            # The sizes' values are the core's to check (robot.body.size[i]).
            size = ERRATIC_SIZE if self.size is None else _vector("robot.body.size", self.size, 2)
            object.__setattr__(self, "size", size)
        else:
            if self.size is not None:
                raise ConfigError("robot.body.size", "is for boxes; a disc takes radius")
            if self.radius is None:
                raise ConfigError("robot.body.radius", "is required for a disc")
            object.__setattr__(self, "radius", _real("robot.body.radius", self.radius))

    def to_core(self) -> dict[str, Any]:
        """The body as the core takes it."""
        if self.type == "box":
            assert self.size is not None
            return {"type": "box", "size": list(self.size)}
        return {"type": "disc", "radius": self.radius}

    def to_dict(self) -> dict[str, Any]:
        """The ``robot.body`` table."""
        if self.type == "box":
            assert self.size is not None
            return {"type": "box", "size": list(self.size)}
        return {"type": "disc", "radius": self.radius}


@dataclass(frozen=True)
class Limits:
    """What the drive can do: speeds ``v_min`` (default 0, <= 0) to ``v_max`` (0.5) m/s,
    ``|omega| <= omega_max`` (1 rad/s), rates ``accel_max`` m/s^2, ``alpha_max`` rad/s^2,
    ``jerk_max`` m/s^3 (unlimited: inf). Unset (None): the core's default."""

    v_min: float | None = None
    v_max: float | None = None
    omega_max: float | None = None
    accel_max: float | None = None
    alpha_max: float | None = None
    jerk_max: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                object.__setattr__(self, f.name, _real(f"robot.limits.{f.name}", v))

    def to_core(self) -> dict[str, float]:
        """The limits that are set."""
        return _set_fields(self)


@dataclass(frozen=True)
class Odometry:
    """Relative Gaussian errors of the wheel odometry, ``std_v`` and ``std_omega`` (>= 0,
    default 0: exact), drawn from ``seed``; the controllers see the drifting estimate."""

    std_v: float | None = None
    std_omega: float | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("std_v", "std_omega"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _real(f"robot.odometry.{name}", v))
        if self.seed is not None:
            seed = _int("robot.odometry.seed", self.seed, 0, MAX_ODOMETRY_SEED)
            object.__setattr__(self, "seed", seed)

    def to_core(self) -> dict[str, float]:
        """The odometry's set fields as the core takes them."""
        return {k: v if k == "seed" else float(v) for k, v in _set_fields(self).items()}

    def to_dict(self) -> dict[str, Any]:
        """The ``robot.odometry`` table."""
        return _set_fields(self)


@dataclass(frozen=True)
class Robot:
    """The ``[robot]`` table: the ``controller`` (a name, or a :class:`Controller` with its
    parameters), the ``body``, the drive's ``limits``, ``control_period`` s (Stage's
    interval_sim; <= the planner's dt), ``odometry`` noise, ``stall`` (a robot that would move
    into something stays put) and initial headings ``theta`` (rad, one per robot; default 0).
    Tables (mappings) are accepted for the parts and checked as in a TOML file."""

    controller: Controller = field(default_factory=TurnThenGo)
    body: Body = field(default_factory=Body)
    limits: Limits = field(default_factory=Limits)
    control_period: float = 0.1
    odometry: Odometry = field(default_factory=Odometry)
    stall: bool = True
    theta: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller", _controller(self.controller))
        object.__setattr__(self, "body", _section(Body, "robot.body", self.body))
        object.__setattr__(self, "limits", _section(Limits, "robot.limits", self.limits))
        object.__setattr__(self, "odometry", _section(Odometry, "robot.odometry", self.odometry))
        cp = _real("robot.control_period", self.control_period)
        object.__setattr__(self, "control_period", cp)
        object.__setattr__(self, "stall", _bool("robot.stall", self.stall))
        if self.theta is not None:
            object.__setattr__(self, "theta", _vector("robot.theta", self.theta))

    def to_dict(self) -> dict[str, Any]:
        """The ``[robot]`` table."""
        out: dict[str, Any] = {
            "controller": self.controller.to_dict(),
            "control_period": self.control_period,
            "body": self.body.to_dict(),
            "stall": self.stall,
        }
        if limits := self.limits.to_core():
            out["limits"] = limits
        if odometry := self.odometry.to_dict():
            out["odometry"] = odometry
        if self.theta is not None:
            out["theta"] = list(self.theta)
        return out


ROBOT_KEYS = tuple(f.name for f in fields(Robot))


# --------------------------------------------------------------------------- [orchestration]


@dataclass(frozen=True)
class Orchestration:
    """How the planner drives the robots: ``mode`` ``"goal_barrier"`` (when every robot has
    arrived the DGVF advances one step and hands out new goals: the reference) or
    ``"continuous"`` (with the ``field`` controller); ``feedback`` ``"planned"`` (the planner's
    own states) or ``"measured"`` (the robots' true poses feed the DGVF)."""

    mode: ModeName = "goal_barrier"
    feedback: FeedbackName = "planned"

    def __post_init__(self) -> None:
        _choice("orchestration.mode", self.mode, MODES)
        _choice("orchestration.feedback", self.feedback, FEEDBACK)


# --------------------------------------------------------------------------- [laser]


@dataclass(frozen=True)
class Laser:
    """A laser every robot carries: field of view ``fov`` (rad, ``fov_deg`` in TOML),
    ``samples`` beams, ranges [``range_min``, ``range_max``] m, Gaussian ``noise_std`` m with
    ``seed``, ``mount`` (x, y, theta) on the robot; scans recorded every ``record_scan_every``
    recorded rows (0: none). ``min_range_rule``: a hit closer than ``range_min`` reads
    ``range_min`` (``"clamp"``) or its true distance, as Stage reports it (``"stage"``, the
    default for a laser taken from a Stage world). Default: the reference's 180 deg, 1081
    beams, 30 m."""

    fov: float = math.pi
    samples: int = 1081
    range_min: float = 0.0
    range_max: float = 30.0
    noise_std: float = 0.0
    seed: int = 0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    record_scan_every: int = 0
    min_range_rule: MinRangeRule = "clamp"

    def __post_init__(self) -> None:
        _choice("laser.min_range_rule", self.min_range_rule, MIN_RANGE_RULES)
        for name in ("fov", "range_min", "range_max", "noise_std"):
            object.__setattr__(self, name, _real(f"laser.{name}", getattr(self, name)))
        object.__setattr__(self, "samples", _integer("laser.samples", self.samples))
        object.__setattr__(self, "seed", _integer("laser.seed", self.seed))
        object.__setattr__(self, "mount", _vector("laser.mount", self.mount, 3, finite=False))
        every = _int("laser.record_scan_every", self.record_scan_every, 0)
        object.__setattr__(self, "record_scan_every", every)
        # The core checks the values (fov in (0, 2 pi], samples >= 1, ranges, noise).
        _core.World([], [], np.zeros((0, 3)), laser=self.to_core())

    def to_core(self) -> dict[str, Any]:
        """The dict the core takes."""
        return {
            "fov": self.fov, "samples": self.samples, "range_min": self.range_min,
            "range_max": self.range_max, "noise_std": self.noise_std, "seed": self.seed,
            "mount": list(self.mount), "min_range_rule": self.min_range_rule,
        }  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """The ``[laser]`` table."""
        return {**self.to_core(), "record_scan_every": self.record_scan_every}


LASER_KEYS = tuple(f.name for f in fields(Laser))


def _laser(value: Any, base: Laser | None = None) -> Laser | None:
    """The ``[laser]`` table as a Laser (None for ``false`` or ``enabled = false``); keys it
    leaves out come from ``base`` (a Stage world's ranger) or the defaults, as does the whole
    laser when the table is absent (None)."""
    if value is None:
        return base if base is not None else Laser()
    if value is False or isinstance(value, Laser):
        return value or None
    table = _mapping("laser", value)
    if "enabled" in table and not _bool("laser.enabled", table.pop("enabled")):
        return None
    kwargs = _take(table, "laser", LASER_KEYS, ["fov"])
    defaults = {} if base is None else {f.name: getattr(base, f.name) for f in fields(Laser)}
    return _init(Laser, "laser", {**defaults, **kwargs})


# --------------------------------------------------------------------------- [world]


@dataclass(frozen=True)
class Obstacle:
    """Base of the static obstacles; each subclass is one ``world.obstacles[i].type``. Their
    numbers are checked by the core when the :class:`World` is built.

    ``contact`` (Stage's ``obstacle_return``): robots touch it (contacts, stalls, collisions,
    the start check). ``visible`` (Stage's ``ranger_return >= 0``): lasers and rays see it."""

    contact: bool = field(default=True, kw_only=True)
    visible: bool = field(default=True, kw_only=True)
    type: ClassVar[str] = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "contact", _bool("obstacle.contact", self.contact))
        object.__setattr__(self, "visible", _bool("obstacle.visible", self.visible))

    def to_dict(self) -> dict[str, Any]:
        """The obstacle as a table (and as the core takes it); the flags only when false."""
        d = {"type": self.type, **_set_fields(self)}
        for flag in ("contact", "visible"):
            if d[flag]:
                del d[flag]
        return d


@dataclass(frozen=True)
class BoxObstacle(Obstacle):
    """A box of ``half_extents`` (hx, hy) m about ``center``, turned by ``angle`` rad."""

    center: tuple[float, float]
    half_extents: tuple[float, float]
    angle: float = 0.0
    type: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "center", _vector("obstacle.center", self.center, 2, finite=False))
        he = _vector("obstacle.half_extents", self.half_extents, 2, finite=False)
        object.__setattr__(self, "half_extents", he)
        object.__setattr__(self, "angle", _real("obstacle.angle", self.angle))


@dataclass(frozen=True)
class DiscObstacle(Obstacle):
    """A disc of ``radius`` m about ``center``."""

    center: tuple[float, float]
    radius: float
    type: ClassVar[str] = "disc"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "center", _vector("obstacle.center", self.center, 2, finite=False))
        object.__setattr__(self, "radius", _real("obstacle.radius", self.radius))


@dataclass(frozen=True)
class ConvexObstacle(Obstacle):
    """A convex polygon through ``points`` (either orientation)."""

    points: tuple[tuple[float, float], ...]
    type: ClassVar[str] = "convex"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "points", _points("obstacle.points", self.points))


@dataclass(frozen=True)
class PolygonObstacle(Obstacle):
    """A simple polygon through ``points``, convex or not (ear-clipped by the core)."""

    points: tuple[tuple[float, float], ...]
    type: ClassVar[str] = "polygon"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "points", _points("obstacle.points", self.points))


@dataclass(frozen=True)
class PolylineObstacle(Obstacle):
    """Walls along ``points``, back to the first when ``closed``."""

    points: tuple[tuple[float, float], ...]
    closed: bool = False
    type: ClassVar[str] = "polyline"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "points", _points("obstacle.points", self.points))
        object.__setattr__(self, "closed", _bool("obstacle.closed", self.closed))


OBSTACLE_TYPES: dict[str, type[Obstacle]] = {
    cls.type: cls
    for cls in (BoxObstacle, DiscObstacle, ConvexObstacle, PolygonObstacle, PolylineObstacle)
}


def _obstacle(value: Any, i: int) -> Obstacle:
    prefix = f"world.obstacles[{i}]"
    if isinstance(value, Obstacle):
        return value
    table = _mapping(prefix, value)
    if "type" not in table:
        raise ConfigError(f"{prefix}.type", f"is required; allowed: {', '.join(OBSTACLE_TYPES)}")
    cls = OBSTACLE_TYPES[_choice(f"{prefix}.type", table.pop("type"), list(OBSTACLE_TYPES))]
    kwargs = _take(table, prefix, [f.name for f in fields(cls)])
    with _renamed("obstacle", prefix):
        return _init(cls, "obstacle", kwargs)


def _where(obj: Any, *props: str) -> str:
    """Where a Stage object's property was written (``file:line:col``), else the object."""
    where = getattr(obj, "where", None) or {}
    for p in props:
        if where.get(p):
            return str(where[p])
    return str(getattr(obj, "source", "the Stage world"))


def _where_shape(obj: Any, props: Sequence[str]) -> str:
    """Where the properties that place and size a Stage model were written."""
    where = getattr(obj, "where", None) or {}
    found = [f"{where[p]} {p}" for p in props if where.get(p)]
    return ", ".join(found) if found else str(getattr(obj, "source", "the Stage world"))


@dataclass(frozen=True)
class World(_PicklesFields):
    """The ``[world]`` table: a Stage ``stage`` file (its obstacles, floorplan bitmaps as merged
    boxes and their ``boundary 1`` walls; a scenario file also takes its robots, bodies and
    laser) and/or ``obstacles`` (:class:`Obstacle` objects or their tables); ``laser`` names
    the Stage sensor the laser comes from (see :func:`pick_sensor`; None: its rule). Every
    obstacle is checked by the core when the world is built; those from the Stage file name
    where they were written."""

    stage: str | None = None
    obstacles: tuple[Obstacle, ...] = ()
    laser: str | None = None

    def __post_init__(self) -> None:
        if self.laser is not None:
            if not isinstance(self.laser, str) or not self.laser:
                raise ConfigError(
                    "world.laser",
                    "must name one of the Stage robots' rangers (its name, its macro, or "
                    f"'ranger:J', with [K] for sensor K), got {_show(self.laser)}",
                )
            if self.stage is None:
                raise ConfigError("world.laser", "picks a ranger of the Stage world: needs stage")
        if self.stage is not None:
            if not isinstance(self.stage, (str, os.PathLike)) or not os.fspath(self.stage):
                raise ConfigError(
                    "world.stage",
                    f"must be the name of a Stage .world file, got {_show(self.stage)}",
                )
            object.__setattr__(self, "stage", str(os.fspath(self.stage)))
        obstacles = self.obstacles
        if isinstance(obstacles, (str, bytes, Mapping)) or not isinstance(obstacles, Sequence):
            raise ConfigError(
                "world.obstacles", f"must be a list of obstacle tables, got {_show(obstacles)}"
            )
        object.__setattr__(
            self, "obstacles", tuple(_obstacle(o, i) for i, o in enumerate(obstacles))
        )
        with _located(self.origins):
            _core.World([o.to_dict() for o in self.all_obstacles], [], np.zeros((0, 3)))

    @cached_property
    def stage_world(self) -> Any:
        """The Stage world read from ``stage`` (a :class:`platoon.stage.StageWorld`), or None."""
        if self.stage is None:
            return None
        from ..stage import load_world
        from ..stage.lexer import is_file, shown

        if not is_file(Path(self.stage)):
            raise ConfigError("world.stage", f"world file not found: {shown(self.stage)}")
        return load_world(Path(self.stage))

    @cached_property
    def _from_stage(self) -> tuple[tuple[Obstacle, str], ...]:
        """The Stage world's obstacles, each with where it was written."""
        sw = self.stage_world
        if sw is None:
            return ()
        out: list[tuple[Obstacle, str]] = []
        # Stage's flags: obstacle_return 0 (markers, map.inc's floorplan) is no contact;
        # ranger_return < 0, or a body the laser's rays pass over or under, is invisible to
        # it. A piece with neither flag does nothing here and is left out.
        s = self.sensor
        ray_z = None if s is None else sw.robots[0].pose.z + s.mount.z
        for o in (*sw.obstacles, *sw.markers):
            where = _where_shape(o, ("pose", "size"))
            base = o.body_pose.z
            zs = [(base + b.z[0], base + b.z[1]) for b in o.blocks] or [(base, base + o.size.z)]
            for poly, z in zip(o.footprint(), zs, strict=True):
                flags = _stage_flags(o, ray_z, z)
                if flags is None:
                    continue
                points = [(float(x), float(y)) for x, y in np.asarray(poly)]
                out.append((PolygonObstacle(points=tuple(points), **flags), where))
        for fp in sw.floorplans:
            base = fp.body_pose.z
            flags = _stage_flags(fp, ray_z, (base, base + fp.size.z))
            if flags is None:
                continue
            where = _where_shape(fp, ("bitmap", "pose", "size"))
            walls = _where_shape(fp, ("boundary", "pose", "size"))
            # Stage's boundary 1: four 0.01 m walls inside the size box's edges, after the map.
            rects = [(r, where) for r in fp.rectangles()]
            rects += [(r, walls) for r in fp.boundary_rectangles()]
            for (x0, y0, x1, y1), at in rects:
                # Halves first: (x0 + x1) / 2 overflows for a floorplan placed at 1e308.
                box = BoxObstacle(
                    center=(0.5 * x0 + 0.5 * x1, 0.5 * y0 + 0.5 * y1),
                    half_extents=(0.5 * x1 - 0.5 * x0, 0.5 * y1 - 0.5 * y0),
                    **flags,
                )
                out.append((box, at))
        return tuple(out)

    @cached_property
    def sensor(self) -> Any:
        """The Stage ranger sensor the laser comes from (a :class:`platoon.stage.StageLaser` of
        the first robot), or None: ``laser`` when set, else :func:`pick_sensor`'s choice."""
        sw = self.stage_world
        if sw is None or not sw.robots:
            if self.laser is not None:
                raise ConfigError("world.laser", f"{self.stage} has no robots to carry it")
            return None
        return pick_sensor(sw.robots[0].lasers, self.laser)

    @property
    def sensor_summary(self) -> str | None:
        """Which Stage sensor the laser comes from, in words (None without one)."""
        s = self.sensor
        if s is None:
            return None
        macro = f" ({s.macro})" if s.macro else ""
        m = s.mount
        return (
            f"{s.name}{macro} sensor {s.sensor_index}: {s.samples} beams over "
            f"{math.degrees(s.fov):g} deg, range [{s.range_min:g}, {s.range_max:g}] m, "
            f"mount [{m.x:g}, {m.y:g}, {math.degrees(m.yaw):g} deg]"
        )

    @property
    def all_obstacles(self) -> tuple[Obstacle, ...]:
        """Every obstacle: ``obstacles``, then the Stage world's (as the core numbers them)."""
        return self.obstacles + tuple(o for o, _ in self._from_stage)

    @property
    def origins(self) -> dict[str, str]:
        """Where each obstacle from the Stage world was written, by its field."""
        k = len(self.obstacles)
        return {f"world.obstacles[{k + j}]": w for j, (_, w) in enumerate(self._from_stage)}

    def to_dict(self) -> dict[str, Any]:
        """The ``[world]`` table (the Stage world's obstacles stay in its file)."""
        out: dict[str, Any] = {}
        if self.stage is not None:
            out["stage"] = self.stage
        if self.laser is not None:
            out["laser"] = self.laser
        if self.obstacles:
            out["obstacles"] = [o.to_dict() for o in self.obstacles]
        return out


#: Words in a ranger's model or macro name that say it is a laser scanner (``topurg``: the
#: Hokuyo URG; ``lms``, ``sick``: SICK's; ``hokuyo``), not a sonar or an IR ring.
LASER_WORDS = ("laser", "lms", "sick", "hokuyo", "urg")


def _stage_flags(model: Any, ray_z: float | None, z: tuple[float, float]) -> dict[str, bool] | None:
    """A Stage piece's obstacle flags: ``contact`` is ``obstacle_return``, ``visible`` is
    Stage's ranger test: ``ranger_return >= 0`` and the rays' height ``ray_z`` (None: no
    laser, not tested) within the piece's z range ``z``; None when it has neither."""
    seen = model.ranger_return >= 0 and (ray_z is None or z[0] <= ray_z <= z[1])
    flags = {"contact": bool(model.obstacle_return), "visible": seen}
    return flags if any(flags.values()) else None


def _laser_like(s: Any) -> bool:
    names = f"{s.name.rsplit('.', 1)[-1]} {s.macro or ''}".lower()
    return any(w in names for w in LASER_WORDS)


def pick_sensor(sensors: Sequence[Any], choice: str | None = None) -> Any:
    """The Stage sensor (of one robot's ``lasers``) that is its laser scan: ``choice`` when
    given (a ranger's name, its last part such as ``ranger:1``, or its macro; ``[K]`` after it
    picks sensor K, default 0, the one stage_ros publishes), else the sensor of a ranger whose
    name or macro says laser (:data:`LASER_WORDS`) with the most samples, else the sensor with
    the most samples; ties go to the first in the file. None if there are none."""
    if choice is None:
        if not sensors:
            return None
        pool = [s for s in sensors if _laser_like(s)] or list(sensors)
        return max(pool, key=lambda s: s.samples)  # max keeps the first of equals
    name, index = choice, 0
    if choice.endswith("]") and "[" in choice:
        name, _, k = choice[:-1].rpartition("[")
        if not k.isdigit():
            raise ConfigError("world.laser", f"[K] must be a sensor's number, got {choice!r}")
        index = int(k)
    matched = [
        s for s in sensors if name in (s.name, s.name.rsplit(".", 1)[-1], s.macro)
    ]  # fmt: skip
    if not matched:
        names = sorted({s.name.rsplit(".", 1)[-1] + (f" ({s.macro})" if s.macro else "")
                        for s in sensors})  # fmt: skip
        raise ConfigError(
            "world.laser",
            f"no ranger {name!r} on the first Stage robot; it has: "
            + (", ".join(names) if names else "none"),
        )
    rangers = list(dict.fromkeys(s.name for s in matched))
    if len(rangers) > 1:
        raise ConfigError(
            "world.laser", f"{name!r} names {len(rangers)} rangers ({', '.join(rangers)}); "
            "use one's name, e.g. ranger:J",
        )  # fmt: skip
    for s in matched:
        if s.sensor_index == index:
            return s
    raise ConfigError(
        "world.laser", f"ranger {rangers[0]!r} has {len(matched)} sensors, no sensor [{index}]"
    )


WORLD_KEYS = tuple(f.name for f in fields(World))

# --------------------------------------------------------------------------- the robot mode


@dataclass(frozen=True)
class RobotMode(_PicklesFields):
    """Differential-drive robots under the planner: the ``robot`` (controller, body, limits,
    control period, odometry, stall, headings), the ``orchestration``, the ``laser`` every
    robot carries (None: none) and the ``world``. Tables are accepted for each and checked as
    in a TOML file (``laser = False`` or ``{"enabled": False}``: no laser)."""

    robot: Robot = field(default_factory=Robot)
    orchestration: Orchestration = field(default_factory=Orchestration)
    laser: Laser | None = field(default_factory=Laser)
    world: World = field(default_factory=World)

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            robot = _take(_mapping("robot", self.robot), "robot", ROBOT_KEYS)
            object.__setattr__(self, "robot", Robot(**robot))
        object.__setattr__(
            self, "orchestration", _section(Orchestration, "orchestration", self.orchestration)
        )
        if self.laser is not None:
            object.__setattr__(self, "laser", _laser(self.laser))
        if not isinstance(self.world, World):
            world = _take(_mapping("world", self.world), "world", WORLD_KEYS)
            object.__setattr__(self, "world", World(**world))

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """Every obstacle of the world (the Stage world's included)."""
        return self.world.all_obstacles

    @property
    def record_scan_every(self) -> int:
        """Recorded rows between recorded scans (0: none, and without a laser)."""
        return self.laser.record_scan_every if self.laser is not None else 0

    def origins(self, x0: np.ndarray | None = None) -> dict[str, str]:
        """Where the values that came from the Stage world were written, by field: those that
        still equal the world's (``x0``: the robots' start positions, for ``robots.pose``)."""
        out = dict(self.world.origins)
        sw = self.world.stage_world
        if sw is None:
            return out
        if self.robot.control_period == sw.interval_sim:
            out["robot.control_period"] = _where(sw, "interval_sim")
        robots = list(sw.robots)
        if robots:
            r0 = robots[0]
            if self.robot.body.size == (r0.size.x, r0.size.y):
                out["robot.body"] = _where(r0, "size")
            sensor = self.world.sensor
            if sensor is not None and self.laser is not None:
                out |= _laser_origins(sensor, self.laser)
        if x0 is not None:
            for i, r in enumerate(robots[: len(x0)]):
                if (float(x0[i][0]), float(x0[i][1])) == (r.pose.x, r.pose.y):
                    out[f"robots.pose[{i}]"] = _where(r, "pose")
        return out

    def check(self, planner: Any, x0: np.ndarray) -> Any:
        """Has the core check every value against the planner (its dt) and the robots' start
        positions ``x0``, as a run would: a ConfigError naming the field, and where a value
        from the Stage world was written. Returns the simulation built (on the default
        threads), ready to run."""
        poses = initial_poses(self, x0)
        with _located(self.origins(x0)):
            return _core.RobotSimulation(planner, np.ascontiguousarray(poses), **core_args(self))

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The ``[robot]``, ``[orchestration]``, ``[laser]`` and ``[world]`` tables."""
        out: dict[str, dict[str, Any]] = {
            "robot": self.robot.to_dict(),
            "orchestration": {
                "mode": self.orchestration.mode,
                "feedback": self.orchestration.feedback,
            },
            "laser": self.laser.to_dict() if self.laser is not None else {"enabled": False},
        }
        if world := self.world.to_dict():
            out["world"] = world
        return out


def _laser_origins(ranger: Any, laser: Laser) -> dict[str, str]:
    """The laser's fields that still equal the Stage ranger's, with where it wrote them."""
    m = ranger.mount
    stage = {"mount": (m.x, m.y, m.yaw)}
    return {
        k: w for k, w in _ranger_origins(ranger).items()
        if getattr(laser, k[6:]) == stage.get(k[6:], getattr(ranger, k[6:], None))
    }  # fmt: skip


def parse(tables: Mapping[str, Any], base: Path | None) -> tuple[RobotMode, dict[str, Any]]:
    """Builds the robot mode from its TOML tables; ``base`` is the folder a relative Stage file
    is read from. A Stage world fills in what the tables leave out (the control period, the
    body, the laser); also returns what it says of the robots: ``{"x": (N, 2), "theta": (N,)}``
    or an empty dict."""
    world_t = _take(_mapping("world", tables.get("world", {})), "world", WORLD_KEYS)
    stage = world_t.get("stage")
    if isinstance(stage, str) and stage and base is not None and not Path(stage).is_absolute():
        world_t["stage"] = str(base / stage)
    world = World(**world_t)
    robot_t = _take(
        _mapping("robot", tables.get("robot", {})), "robot", (*ROBOT_KEYS, "model", "params")
    )
    model = robot_t.pop("model", "unicycle")
    if model != "unicycle":
        raise ConfigError(
            "robot.model", f"unknown model {_show(model)}; allowed: 'unicycle' (differential drive)"
        )
    if "params" in robot_t:
        raise ConfigError(
            "robot.params",
            "the controller's parameters go in its table: "
            'controller = { type = "smooth", speed = 0.3 }',
        )
    laser_t = tables.get("laser")
    from_world: dict[str, Any] = {}
    ranger: Laser | None = None
    origins: dict[str, str] = {}  # of the values taken from the Stage world
    sw = world.stage_world
    if sw is not None:
        if "control_period" not in robot_t:
            robot_t["control_period"] = sw.interval_sim  # Stage's simulation step
            origins["robot.control_period"] = _where(sw, "interval_sim")
        if sw.robots:
            from_world = {
                "x": np.array([[r.pose.x, r.pose.y] for r in sw.robots]),
                "theta": np.array([r.pose.yaw for r in sw.robots]),
            }
            r0 = sw.robots[0]
            if "body" not in robot_t:
                robot_t["body"] = {"type": "box", "size": [r0.size.x, r0.size.y]}
                origins["robot.body"] = _where(r0, "size")
            l0 = world.sensor
            if l0 is not None:
                at = _ranger_origins(l0)
                m = l0.mount
                with _located(at):
                    ranger = Laser(
                        fov=l0.fov, samples=l0.samples, range_min=l0.range_min,
                        range_max=l0.range_max, mount=(m.x, m.y, m.yaw),
                        min_range_rule="stage",  # Stage does not clamp to range.min
                    )  # fmt: skip
                given = (
                    {k.removesuffix("_deg") for k in laser_t}
                    if isinstance(laser_t, Mapping)
                    else ()
                )
                origins |= {k: v for k, v in at.items() if k.split(".")[1] not in given}
    with _located(origins):
        robot = Robot(**robot_t)
        laser = _laser(laser_t, ranger)
    orchestration = tables.get("orchestration", {})
    mode = RobotMode(robot=robot, orchestration=orchestration, laser=laser, world=world)
    return mode, from_world


def _ranger_origins(ranger: Any) -> dict[str, str]:
    """Where a Stage ranger wrote the values a Laser takes from it."""
    return {
        "laser.fov": _where(ranger, "fov"),
        "laser.samples": _where(ranger, "samples"),
        "laser.range_min": _where(ranger, "range_min", "range"),
        "laser.range_max": _where(ranger, "range_max", "range"),
        "laser.mount": _where(ranger, "sensor.pose", "pose", "origin"),
    }


def core_args(mode: RobotMode) -> dict[str, Any]:
    """Keyword arguments of ``platoon._core.RobotSimulation`` for this robot mode."""
    robot = mode.robot
    return {
        "obstacles": [o.to_dict() for o in mode.obstacles],
        "body": robot.body.to_core(),
        "laser": mode.laser.to_core() if mode.laser is not None else None,
        "controller": robot.controller.type,
        "controller_params": robot.controller.params() or None,
        "limits": robot.limits.to_core() or None,
        "control_period": robot.control_period,
        "mode": mode.orchestration.mode,
        "feedback": mode.orchestration.feedback,
        "odometry": robot.odometry.to_core() or None,
        "stall": robot.stall,
    }


def initial_poses(mode: RobotMode, x0: np.ndarray) -> np.ndarray:
    """Robots' initial poses (N, 3): the scenario's positions with ``theta`` (default 0)."""
    n = x0.shape[0]
    theta = mode.robot.theta
    if theta is None:
        return np.column_stack([x0, np.zeros(n)])
    if len(theta) != n:
        raise ConfigError("robot.theta", f"needs {n} headings (one per robot), got {len(theta)}")
    return np.column_stack([x0, np.asarray(theta, dtype=np.float64)])


def event_table(t: np.ndarray, robot: np.ndarray, kind: np.ndarray) -> dict[str, np.ndarray]:
    """The event table as arrays, with the kinds' names."""
    return {
        "t": t,
        "robot": robot,
        "kind": kind,
        "names": np.array(EVENT_KINDS)[kind] if len(kind) else np.array([], dtype="<U9"),
    }
