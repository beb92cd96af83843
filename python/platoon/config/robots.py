"""The robot mode's configuration: ``[robot]``, ``[orchestration]``, ``[laser]``, ``[world]``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ._checks import _int, _number, _take, _vector

CONTROLLERS = ("turn_then_go", "smooth", "field")
MODES = ("goal_barrier", "continuous")
FEEDBACK = ("planned", "measured")
EVENT_KINDS = ("goal", "arrived", "obstacle", "resumed", "stall", "collision")

__all__ = [
    "CONTROLLERS",
    "EVENT_KINDS",
    "FEEDBACK",
    "MODES",
    "Laser",
    "RobotMode",
    "core_args",
    "event_table",
    "initial_poses",
    "parse",
]


@dataclass(frozen=True)
class Laser:
    """A laser every robot carries: field of view ``fov`` (rad, ``fov_deg`` in TOML),
    ``samples`` beams, ranges [``range_min``, ``range_max``] m, Gaussian ``noise_std`` m with
    ``seed``, ``mount`` (x, y, theta) on the robot. Default: the reference's 180 deg, 1081, 30 m."""

    fov: float = math.pi
    samples: int = 1081
    range_min: float = 0.0
    range_max: float = 30.0
    noise_std: float = 0.0
    seed: int = 0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("fov", "range_min", "range_max", "noise_std"):
            object.__setattr__(self, name, _number(f"laser.{name}", getattr(self, name)))
        object.__setattr__(self, "samples", _int("laser.samples", self.samples, 0))
        object.__setattr__(self, "seed", _int("laser.seed", self.seed, 0))
        object.__setattr__(self, "mount", _vector("laser.mount", self.mount, 3))

    def to_core(self) -> dict[str, Any]:
        """The dict the core takes."""
        return {
            "fov": self.fov, "samples": self.samples, "range_min": self.range_min,
            "range_max": self.range_max, "noise_std": self.noise_std, "seed": self.seed,
            "mount": list(self.mount),
        }  # fmt: skip


@dataclass(frozen=True)
class RobotMode:
    """Differential-drive robots under the planner: ``controller`` ("turn_then_go", "smooth",
    "field") with ``params``; ``body`` (``{"type": "box", "size": [0.15, 0.15]}``, Stage's
    "erratic", or ``{"type": "disc", "radius": r}``); velocity ``limits``; ``control_period``
    s; ``odometry`` noise; orchestration ``mode`` ("goal_barrier" or "continuous") and
    ``feedback`` ("planned" or "measured"); a ``laser`` (or None); static ``obstacles``
    (dicts as in ``platoon._core.World``); ``stall`` robots that would move into something;
    ``theta`` initial headings (rad); scans recorded every ``record_scan_every`` rows (0: none)."""

    controller: str = "turn_then_go"
    params: Mapping[str, float] = field(default_factory=dict)
    body: Mapping[str, Any] = field(default_factory=lambda: {"type": "box", "size": [0.15, 0.15]})
    limits: Mapping[str, float] = field(default_factory=dict)
    control_period: float = 0.1
    odometry: Mapping[str, float] = field(default_factory=dict)
    mode: str = "goal_barrier"
    feedback: str = "planned"
    laser: Laser | None = field(default_factory=Laser)
    obstacles: tuple[Mapping[str, Any], ...] = ()
    stall: bool = True
    theta: tuple[float, ...] | None = None
    record_scan_every: int = 0
    stage: str | None = None

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                "robot.controller",
                f"unknown controller {self.controller!r}; allowed: {', '.join(CONTROLLERS)}",
            )
        if self.mode not in MODES:
            raise ConfigError(
                "orchestration.mode", f"unknown mode {self.mode!r}; allowed: {', '.join(MODES)}"
            )
        if self.feedback not in FEEDBACK:
            raise ConfigError(
                "orchestration.feedback",
                f"unknown feedback {self.feedback!r}; allowed: {', '.join(FEEDBACK)}",
            )
        if not isinstance(self.record_scan_every, int) or self.record_scan_every < 0:
            raise ConfigError("laser.record_scan_every", "must be an integer >= 0")

    def core_body(self) -> dict[str, Any]:
        """The body as the core takes it (boxes by half extents)."""
        b = dict(self.body)
        if b.get("type") == "box" and "size" in b:
            size = b.pop("size")
            try:
                b["half_extents"] = [0.5 * float(size[0]), 0.5 * float(size[1])]
            except (TypeError, ValueError, IndexError):
                raise ConfigError("robot.body.size", "must be [sx, sy] in m") from None
        return b

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The ``[robot]``, ``[orchestration]``, ``[laser]`` and ``[world]`` tables."""
        robot: dict[str, Any] = {
            "controller": self.controller, "control_period": self.control_period,
            "body": dict(self.body), "stall": self.stall,
        }  # fmt: skip
        for k in ("params", "limits", "odometry"):
            if getattr(self, k):
                robot[k] = dict(getattr(self, k))
        if self.theta is not None:
            robot["theta"] = list(self.theta)
        out = {"robot": robot, "orchestration": {"mode": self.mode, "feedback": self.feedback}}
        if self.laser is not None:
            lz = self.laser.to_core()
            lz["record_scan_every"] = self.record_scan_every
            out["laser"] = lz
        world: dict[str, Any] = {}
        if self.stage:
            world["stage"] = self.stage
        if self.obstacles:
            world["obstacles"] = [dict(o) for o in self.obstacles]
        if world:
            out["world"] = world
        return out


def parse(tables: Mapping[str, Any], base: Path | None) -> tuple[RobotMode, dict[str, Any]]:
    """Builds the robot mode from its TOML tables; returns it and what a Stage world (if any)
    says of the robots: ``{"x": (N, 2), "theta": (N,)}`` or an empty dict."""
    robot = _take(dict(tables.get("robot") or {}), "robot", [
        "model", "controller", "params", "body", "limits", "control_period", "odometry", "stall", "theta",
    ])  # fmt: skip
    model = robot.pop("model", "unicycle")
    if model != "unicycle":
        raise ConfigError(
            "robot.model", f"unknown model {model!r}; allowed: 'unicycle' (differential drive)"
        )
    orch = _take(dict(tables.get("orchestration") or {}), "orchestration", ["mode", "feedback"])
    laser_t = tables.get("laser")
    world = _take(dict(tables.get("world") or {}), "world", ["stage", "obstacles"])
    kwargs: dict[str, Any] = {**robot, **orch}
    if "control_period" in kwargs:
        kwargs["control_period"] = _number("robot.control_period", kwargs["control_period"])
    if "theta" in kwargs:
        kwargs["theta"] = tuple(
            _number(f"robot.theta[{i}]", v) for i, v in enumerate(kwargs["theta"])
        )
    from_world: dict[str, Any] = {}
    obstacles = list(world.get("obstacles", []))
    laser: Laser | None = Laser()
    if "stage" in world:
        from ..stage import load_world

        stage = Path(world["stage"])
        if not stage.is_absolute() and base is not None:
            stage = base / stage
        w = load_world(stage)
        kwargs["stage"] = str(stage)
        kwargs.setdefault("control_period", w.interval_sim)  # Stage's simulation step
        for o in w.obstacles:
            for poly in o.footprint():
                obstacles.append({"type": "polygon", "points": np.asarray(poly).tolist()})
        for fp in w.floorplans:
            for x0, y0, x1, y1 in fp.rectangles():
                obstacles.append({
                    "type": "box", "center": [(x0 + x1) / 2, (y0 + y1) / 2],
                    "half_extents": [(x1 - x0) / 2, (y1 - y0) / 2], "angle": 0.0,
                })  # fmt: skip
        if w.robots:
            from_world = {
                "x": np.array([[r.pose.x, r.pose.y] for r in w.robots]),
                "theta": np.array([r.pose.yaw for r in w.robots]),
            }
            r0 = w.robots[0]
            kwargs.setdefault("body", {"type": "box", "size": [r0.size.x, r0.size.y]})
            if r0.lasers:
                l0 = r0.lasers[0]
                laser = Laser(
                    fov=l0.fov, samples=l0.samples, range_min=l0.range_min, range_max=l0.range_max
                )
    record_scan_every = 0
    if laser_t is False or (isinstance(laser_t, Mapping) and laser_t.get("enabled") is False):
        laser = None
    elif isinstance(laser_t, Mapping):
        lt = _take(dict(laser_t), "laser", [
            "fov", "samples", "range_min", "range_max", "noise_std", "seed", "mount", "record_scan_every", "enabled",
        ], ["fov"])  # fmt: skip
        lt.pop("enabled", None)
        record_scan_every = int(lt.pop("record_scan_every", 0))
        base_laser = laser or Laser()
        laser = Laser(**{**base_laser.__dict__, **lt})
    kwargs["obstacles"] = tuple(obstacles)
    return RobotMode(laser=laser, record_scan_every=record_scan_every, **kwargs), from_world


def core_args(mode: RobotMode) -> dict[str, Any]:
    """Keyword arguments of ``platoon._core.RobotSimulation`` for this robot mode."""
    return {
        "obstacles": [dict(o) for o in mode.obstacles],
        "body": mode.core_body(),
        "laser": mode.laser.to_core() if mode.laser is not None else None,
        "controller": mode.controller,
        "controller_params": dict(mode.params) or None,
        "limits": dict(mode.limits) or None,
        "control_period": mode.control_period,
        "mode": mode.mode,
        "feedback": mode.feedback,
        "odometry": dict(mode.odometry) or None,
        "stall": mode.stall,
    }


def initial_poses(mode: RobotMode, x0: np.ndarray) -> np.ndarray:
    """Robots' initial poses (N, 3): the scenario's positions with ``theta`` (default 0)."""
    n = x0.shape[0]
    theta = np.zeros(n) if mode.theta is None else np.asarray(mode.theta, dtype=np.float64)
    if theta.shape != (n,):
        raise ConfigError("robot.theta", f"needs {n} headings, got {theta.size}")
    return np.column_stack([x0, theta])


def event_table(t: np.ndarray, robot: np.ndarray, kind: np.ndarray) -> dict[str, np.ndarray]:
    """The event table as arrays, with the kinds' names."""
    return {
        "t": t,
        "robot": robot,
        "kind": kind,
        "names": np.array(EVENT_KINDS)[kind] if len(kind) else np.array([], dtype="<U9"),
    }
