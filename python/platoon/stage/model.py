"""The public types a loaded world is made of: poses, sizes, models, lasers, the world."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from ..errors import ConfigError
from .bitmap import _bbox, _floorplan_boxes

Drive = Literal["diff", "omni", "car"]
RGBA = tuple[float, float, float, float]

# --------------------------------------------------------------------------- public types


class StagePose(NamedTuple):
    """A pose: x, y, z in metres and yaw in radians."""

    x: float
    y: float
    z: float
    yaw: float


class StageSize(NamedTuple):
    """A box size in metres."""

    x: float
    y: float
    z: float


_ZERO_POSE = StagePose(0.0, 0.0, 0.0, 0.0)


def _norm_angle(a: float) -> float:
    # Stage's normalize(): only angles outside [-pi, pi] are wrapped.
    return math.remainder(a, math.tau) if abs(a) > math.pi else a


def _compose(a: StagePose, b: StagePose) -> StagePose:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return StagePose(
        a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, a.z + b.z, _norm_angle(a.yaw + b.yaw)
    )


def _transform(pose: StagePose, pts: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    rot = np.array([[c, -s], [s, c]])
    return pts @ rot.T + np.array([pose.x, pose.y])


@dataclass(frozen=True, kw_only=True)
class StageBlock:
    """One ``block`` polygon, scaled as Stage does (the body's blocks fit ``size``), CCW."""

    points: tuple[tuple[float, float], ...]  # body frame (relative to pose + origin), metres
    z: tuple[float, float]  # scaled z range, metres above the body's base
    raw_points: tuple[tuple[float, float], ...]  # as written (times unit_length)
    raw_z: tuple[float, float]
    source: str  # FILE:LINE:COL of the block entity
    # property name -> FILE:LINE:COL of its value (see the package doc); not compared
    where: dict[str, str] = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True, kw_only=True)
class StageLaser:
    """One ranger ``sensor``, with the values resolved after macro inheritance (radians, metres)."""

    name: str  # the ranger model's name
    macro: str | None  # the macro the ranger was made from, e.g. "topurg"
    pose: StagePose  # the ranger's pose in the robot's frame, as written
    origin: StagePose  # the ranger's origin
    sensor_index: int  # position among the ranger's sensors (stage_ros uses only 0)
    sensor_pose: StagePose  # the sensor's pose in the ranger's frame
    sensor_size: StageSize
    mount: StagePose  # ray origin in the robot's frame (stacked on the body, + sensor size.z/2)
    fov: float
    samples: int
    range_min: float
    range_max: float
    noise: tuple[float, float, float]  # const variance, proportional, angular (rad)
    source: str
    # property name -> FILE:LINE:COL of its value (see the package doc); not compared
    where: dict[str, str] = field(default_factory=dict, compare=False, repr=False)

    @property
    def angle_min(self) -> float:
        """First ray's angle relative to the sensor, -fov/2."""
        return -self.fov / 2

    @property
    def angle_max(self) -> float:
        """Last ray's angle relative to the sensor, +fov/2."""
        return self.fov / 2

    @property
    def angle_increment(self) -> float:
        """Angle between rays, fov/(samples-1); 0 for one sample."""
        return self.fov / (self.samples - 1) if self.samples > 1 else 0.0


@dataclass(frozen=True, kw_only=True)
class StageModel:
    """What every Stage model has: global pose, size, body offset, colour, returns, blocks."""

    name: str  # the ``name`` property, or Stage's generated ``type:N`` / ``parent.type:N``
    macro: str | None  # the macro the instance was made from (Stage forgets it; we keep it)
    pose: StagePose  # global pose (parents composed), yaw in radians
    size: StageSize
    origin: StagePose  # offset of the body from ``pose``
    color: str  # the colour name as written ("" when only color_rgba is given)
    rgba: RGBA
    obstacle_return: bool
    ranger_return: float  # < 0: invisible to rangers
    blocks: list[StageBlock]  # empty: the body is the ``size`` box
    source: str  # FILE:LINE:COL of the instance
    # property name -> FILE:LINE:COL of its value (see the package doc); not compared
    where: dict[str, str] = field(default_factory=dict, compare=False, repr=False)

    @property
    def body_pose(self) -> StagePose:
        """Where the body sits: ``pose`` composed with ``origin``."""
        return _compose(self.pose, self.origin)

    def footprint(self) -> list[np.ndarray]:
        """The body's polygons in the world frame, each (N, 2): the blocks, else the size box."""
        bp = self.body_pose
        if self.blocks:
            return [_transform(bp, np.asarray(b.points, dtype=float)) for b in self.blocks]
        hx, hy = self.size.x / 2, self.size.y / 2
        box = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return [_transform(bp, box)]


@dataclass(frozen=True, kw_only=True)
class StageRobot(StageModel):
    """A ``position`` model (stage_ros makes each one a robot) with its lasers."""

    drive: Drive
    lasers: list[StageLaser]  # sensors of the rangers that are direct children, in file order
    velocity_bounds: tuple[float, ...]  # xmin xmax ymin ymax zmin zmax (m/s) amin amax (rad/s)
    localization: str  # "gps" or "odom"
    odom_error: tuple[float, float, float, float]
    wheelbase: float


@dataclass(frozen=True, kw_only=True)
class StageObstacle(StageModel):
    """A static model robots collide with (``obstacle_return`` 1, Stage's default)."""


@dataclass(frozen=True, kw_only=True)
class StageMarker(StageModel):
    """A static model nothing collides with (``obstacle_return 0``); rangers may still see it."""


@dataclass(frozen=True, kw_only=True)
class StageFloorplan(StageModel):
    """A model whose body is a bitmap; the dark pixels' bounding box is stretched to ``size``."""

    bitmap: Path
    boundary: bool
    grid: np.ndarray = field(repr=False, compare=False)  # occupied pixels, rows top to bottom

    def occupied_grid(self) -> np.ndarray:
        """Occupied pixels (first channel <= 127, alpha ignored) as bool (rows, cols), row 0 on top."""
        return self.grid

    @property
    def pixel_size(self) -> tuple[float, float]:
        """World size (dx, dy) of one pixel after Stage's stretch; (0, 0) for an empty bitmap."""
        bb = _bbox(self.grid)
        if bb is None:
            return (0.0, 0.0)
        r0, r1, c0, c1 = bb
        return (self.size.x / (c1 - c0), self.size.y / (r1 - r0))

    def local_rectangles(self) -> np.ndarray:
        """Boxes (x_min, y_min, x_max, y_max) covering the occupied pixels, in the body frame.

        ConfigError (at the ``bitmap`` value) if they are more than ``bitmap.MAX_BOXES`` (10^6).
        """
        bb = _bbox(self.grid)
        if bb is None:
            return np.zeros((0, 4))
        r0, r1, c0, c1 = bb
        where = self.where.get("bitmap", self.source)
        px = _floorplan_boxes(self.grid, self.bitmap, where)  # rows [a, b), cols [c, d)
        px = px.astype(float)
        sx, sy = self.size.x, self.size.y
        nr, nc = r1 - r0, c1 - c0
        out = np.empty((len(px), 4))
        out[:, 0] = sx * ((px[:, 2] - c0) / nc - 0.5)
        out[:, 2] = sx * ((px[:, 3] - c0) / nc - 0.5)
        out[:, 3] = sy * (0.5 - (px[:, 0] - r0) / nr)
        out[:, 1] = sy * (0.5 - (px[:, 1] - r0) / nr)
        return out

    def rectangles(self) -> np.ndarray:
        """World-frame boxes (M, 4) = (x_min, y_min, x_max, y_max) exactly covering the dark pixels.

        Runs of pixels per row are merged with identical runs of the following rows, at most
        ``bitmap.MAX_BOXES`` (10^6) boxes (else ConfigError). Yaw must be a multiple of 90 degrees
        (else ConfigError; use :meth:`local_rectangles` and ``body_pose``).
        """
        return self._to_world(self.local_rectangles())

    def boundary_rectangles(self) -> np.ndarray:
        """The four 0.01 m walls of ``boundary 1`` inside the edges of the size box; else (0, 4)."""
        if not self.boundary:
            return np.zeros((0, 4))
        hx, hy, e = self.size.x / 2, self.size.y / 2, 0.01
        local = np.array(
            [
                [-hx, -hy, hx, -hy + e],
                [-hx, hy - e, hx, hy],
                [-hx, -hy, -hx + e, hy],
                [hx - e, -hy, hx, hy],
            ]
        )
        return self._to_world(local)

    def _to_world(self, local: np.ndarray) -> np.ndarray:
        bp = self.body_pose
        k = round(bp.yaw / (math.pi / 2))
        if abs(bp.yaw - k * math.pi / 2) > 1e-9:
            raise ConfigError(
                self.source,
                f"floorplan {self.name!r} is rotated by {math.degrees(bp.yaw):g} deg, so its boxes "
                "are not axis-aligned in the world; use local_rectangles() with body_pose",
            )
        c, s = ((1, 0), (0, 1), (-1, 0), (0, -1))[k % 4]
        xs = local[:, [0, 2, 2, 0]]
        ys = local[:, [1, 1, 3, 3]]
        wx, wy = c * xs - s * ys, s * xs + c * ys
        out = np.stack([wx.min(1), wy.min(1), wx.max(1), wy.max(1)], axis=1)
        return out + np.array([bp.x, bp.y, bp.x, bp.y])


@dataclass(frozen=True, kw_only=True)
class StageWindow:
    """The GUI ``window`` entity (display only): could set a viewer's initial camera."""

    size: tuple[int, int]  # pixels
    center: tuple[float, float]  # metres
    rotate: tuple[float, float]  # pitch, yaw in radians
    scale: float  # pixels per metre
    # property name -> FILE:LINE:COL of its value (see the package doc); not compared
    where: dict[str, str] = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True, kw_only=True)
class StageWorld:
    """A loaded Stage world: global settings and the models, split by role."""

    source: Path
    name: str
    resolution: float  # metres per raytrace cell
    interval_sim: float  # seconds of simulated time per step
    interval_real: float | None  # seconds (older Stage; None when absent)
    quit_time: float  # simulated seconds, 0 = never
    threads: int
    speedup: float  # multiple of real time; -1 = as fast as possible
    paused: bool
    unit_length: str
    unit_angle: str
    window: StageWindow | None
    robots: list[StageRobot]
    obstacles: list[StageObstacle]
    markers: list[StageMarker]
    floorplans: list[StageFloorplan]
    includes: list[Path]  # every file read, the world first
    warnings: list[str]  # the PlatoonWarning messages, also emitted
    # property name -> FILE:LINE:COL of its value (see the package doc); not compared
    where: dict[str, str] = field(default_factory=dict, compare=False, repr=False)
