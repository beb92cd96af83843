"""The expanded tree turned into a :class:`StageWorld`: values read, units applied, roles split."""

from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, PlatoonWarning
from .bitmap import _read_bitmap
from .colors import _x11_color
from .lexer import _describe, _Lexer, _resolve_path, _Tok, _Warnings, is_file, shown
from .macros import _Expander, _Node, _suggest
from .model import (
    _ZERO_POSE,
    RGBA,
    StageBlock,
    StageFloorplan,
    StageLaser,
    StageMarker,
    StageObstacle,
    StagePose,
    StageRobot,
    StageSize,
    StageWindow,
    StageWorld,
    _compose,
    _norm_angle,
)
from .parser import _Define, _Parser, _Prop

_GLOBAL_PROPS = frozenset(
    {
        "resolution",
        "interval_sim",
        "interval_real",
        "quit_time",
        "threads",
        "speedup",
        "paused",
        "show_clock",
        "show_clock_interval",
        "name",
        "unit_length",
        "unit_angle",
    }
)
_MODEL_PROPS = frozenset(
    {
        "pose",
        "size",
        "origin",
        "color",
        "color_rgba",
        "obstacle_return",
        "ranger_return",
        "update_interval",
        "bitmap",
        "boundary",
        "stack_children",
        "name",
        "gui_nose",
        "gui_grid",
        "gui_outline",
        "gui_move",
        "blob_return",
        "fiducial_return",
        "fiducial_key",
        "gripper_return",
        "mass",
        "friction",
        "ctrl",
        "say",
        "alwayson",
        "noblocks",
        "map_resolution",
        "watts",
        "watts_give",
        "watts_take",
        "joules",
        "joules_capacity",
        "kjoules",
        "debug",
        "laser_return",
    }
)
_POSITION_PROPS = _MODEL_PROPS | {
    "drive",
    "velocity_bounds",
    "acceleration_bounds",
    "localization",
    "odom_error",
    "localization_origin",
    "velocity",
    "wheelbase",
}
_SENSOR_PROPS = frozenset(
    {"pose", "size", "range", "fov", "samples", "noise", "color", "color_rgba", "resolution"}
)
_LEGACY_RANGE = frozenset({"range_min", "range_max"})
_STAGE3_RANGER = re.compile(r"(ssize|sview|spose|scount|view)(\[\d+\])?\Z")
_BLOCK_PROPS = frozenset({"points", "z", "color"})
_POINT_RE = re.compile(r"point\[(\d+)\]\Z")
_DRIVES = ("diff", "omni", "car")
_MAX_POINTS = 100_000  # per block; each one a point[i] line of the world file


def _g(*values: float) -> str:
    """Numbers as messages write them, %g: 1e+308, not 309 digits; 0.35, not 0.35000000000000003."""
    return " ".join(f"{v:g}" for v in values)


def _locs(props: dict[str, _Prop]) -> dict[str, str]:
    """Each property's name -> FILE:LINE:COL of its value (the ``where`` of the public types)."""
    return {name: p.value_loc for name, p in props.items()}


def _laser_locs(s: _Node, ranger: _Node) -> dict[str, str]:
    # Keyed like StageLaser's fields: the ranger's pose, origin, ... and the sensor's fov,
    # samples, range, noise by name; a sensor( ... )'s own properties also as "sensor.NAME"
    # (its pose and size are sensor_pose and sensor_size).
    if s is ranger:  # the ranger is its own sensor (Stage 2/3 laser, lenient mode)
        return _locs(ranger.props)
    where = {k: v for k, v in _locs(ranger.props).items() if k in _MODEL_PROPS}
    own = _locs(s.props)
    where.update((k, v) for k, v in own.items() if k not in _MODEL_PROPS)
    where.update((f"sensor.{k}", v) for k, v in own.items())
    return where


class _Builder:
    def __init__(self, source: Path, strict: bool, warn: _Warnings) -> None:
        self.source = source
        self.strict = strict
        self.warn = warn
        self.length = 1.0
        self.angle = math.pi / 180
        self.counts: dict[tuple[int, str], int] = {}
        self.robots: list[StageRobot] = []
        self.obstacles: list[StageObstacle] = []
        self.markers: list[StageMarker] = []
        self.floorplans: list[StageFloorplan] = []
        self.window: StageWindow | None = None

    # ---- value readers (Stage stores strings and converts when read)

    def _float(self, t: _Tok, name: str) -> float:
        try:
            v = float(t.text)
        except ValueError:
            raise ConfigError(t.loc, f"{name!r} expects a number, got {_describe(t)}") from None
        if not math.isfinite(v):
            raise ConfigError(t.loc, f"{name!r} must be finite, got {t.text}")
        return v

    def _single(self, p: _Prop) -> _Tok:
        if p.bracket is not None:
            raise ConfigError(p.bracket.loc, f"{p.name!r} expects a single value, not a tuple")
        return p.values[0]

    def num(self, props: dict[str, _Prop], name: str, default: float, scale: float = 1.0) -> float:
        p = props.get(name)
        return default if p is None else self._float(self._single(p), name) * scale

    def int_(self, props: dict[str, _Prop], name: str, default: int) -> int:
        p = props.get(name)
        return default if p is None else int(self._float(self._single(p), name))  # atoi truncates

    def text(self, props: dict[str, _Prop], name: str, default: str) -> str:
        p = props.get(name)
        return default if p is None else self._single(p).text

    def tup(
        self,
        props: dict[str, _Prop],
        name: str,
        labels: str,
        default: Sequence[float],
        scales: Sequence[float],
    ) -> tuple[float, ...]:
        p = props.get(name)
        if p is None:
            return tuple(default)
        n = len(scales)
        if p.bracket is None:
            raise ConfigError(p.values[0].loc, f"{name!r} expects a tuple [{labels}]")
        if len(p.values) < n:
            raise ConfigError(
                p.bracket.loc, f"{name!r} needs {n} values [{labels}], got {len(p.values)}"
            )
        if len(p.values) > n:
            self.warn.add(
                p.values[n].loc, f"{name!r} takes {n} values [{labels}]; the extra ones are ignored"
            )
        return tuple(self._float(t, name) * s for t, s in zip(p.values, scales, strict=False))

    def pose(self, props: dict[str, _Prop], name: str = "pose") -> StagePose:
        L, A = self.length, self.angle
        x, y, z, a = self.tup(props, name, "x y z yaw", (0, 0, 0, 0), (L, L, L, A))
        return StagePose(x, y, z, _norm_angle(a))

    def size(self, props: dict[str, _Prop], default: Sequence[float]) -> StageSize:
        L = self.length
        s = self.tup(props, "size", "x y z", default, (L, L, L))
        if min(s) < 0:
            raise ConfigError(props["size"].bracket.loc, f"size must be >= 0, got [{_g(*s)}]")  # type: ignore[union-attr]
        return StageSize(*s)

    def color(self, props: dict[str, _Prop], default: RGBA) -> tuple[str, RGBA]:
        name = self.text(props, "color", "")
        rgba = default
        if name == "random":
            rgba = (0.5, 0.5, 0.5, 1.0)
        elif name:
            rgb = _x11_color(name)
            if rgb is None:
                self.warn.add(
                    props["color"].values[0].loc,
                    f"unknown colour {name!r} (not an X11 rgb.txt name); Stage shows it red",
                )
                rgb = (1.0, 0.0, 0.0)
            rgba = (*rgb, 1.0)
        if "color_rgba" in props:
            rgba = self.tup(props, "color_rgba", "r g b a", rgba, (1, 1, 1, 1))  # type: ignore[assignment]
        return name, rgba

    def check_props(
        self, node: _Node, known: frozenset[str], what: str, pattern: re.Pattern[str] | None = None
    ) -> None:
        for name, p in node.props.items():
            if name in known or (pattern is not None and pattern.match(name)):
                continue
            if _STAGE3_RANGER.match(name):
                why = "is Stage 3 ranger syntax that Stage 4.3 does not read; use sensor( ... )"
            else:
                why = f"is not a property of {what}{_suggest(name, sorted(known))}"
            self.warn.add(p.tok.loc, f"unknown property {name!r}: {why}; ignored")

    # ---- globals

    def read_globals(self, props: dict[str, _Prop]) -> dict[str, object]:
        ul = self.text(props, "unit_length", "m")
        ua = self.text(props, "unit_angle", "degrees")
        lengths = {"m": 1.0, "cm": 0.01, "mm": 0.001}
        if ul not in lengths:
            self.warn.add(
                props["unit_length"].values[0].loc,
                f"unit_length {ul!r} is not 'm', 'cm' or 'mm'; using metres",
            )
        self.length = lengths.get(ul, 1.0)
        if ua not in ("degrees", "radians"):
            self.warn.add(
                props["unit_angle"].values[0].loc,
                f"unit_angle {ua!r} is not 'degrees' or 'radians'; using degrees",
            )
        self.angle = 1.0 if ua == "radians" else math.pi / 180
        for name, p in props.items():
            if name not in _GLOBAL_PROPS:
                self.warn.add(
                    p.tok.loc,
                    f"unknown global property {name!r}{_suggest(name, sorted(_GLOBAL_PROPS))}; "
                    "ignored",
                )
        resolution = self.num(props, "resolution", 0.02)
        interval_sim = self.num(props, "interval_sim", 100.0) / 1000
        for name, v in (("resolution", resolution), ("interval_sim", interval_sim)):
            if v <= 0:
                raise ConfigError(props[name].values[0].loc, f"{name} must be > 0")
        threads = self.int_(props, "threads", 1)
        if threads < 1:
            raise ConfigError(props["threads"].values[0].loc, "threads must be >= 1")
        real = props.get("interval_real")
        return {
            "name": self.text(props, "name", str(self.source)),
            "resolution": resolution,
            "interval_sim": interval_sim,
            "interval_real": None if real is None else self.num(props, "interval_real", 0) / 1000,
            "quit_time": self.num(props, "quit_time", 0.0),
            "threads": threads,
            "speedup": self.num(props, "speedup", 1.0),
            "paused": self.int_(props, "paused", 0) != 0,
            "unit_length": ul,
            "unit_angle": ua,
        }

    # ---- models

    def _name(self, node: _Node, parent_name: str | None, parent_id: int) -> str:
        key = (parent_id, node.type)
        n = self.counts.get(key, 0)
        self.counts[key] = n + 1
        generated = f"{node.type}:{n}" if parent_name is None else f"{parent_name}.{node.type}:{n}"
        return self.text(node.props, "name", generated)

    def _blocks(self, node: _Node, size: StageSize) -> list[StageBlock]:
        raw: list[tuple[list[tuple[float, float]], tuple[float, float], _Node]] = []
        for b in node.children:
            if b.type != "block":
                continue
            self.check_props(b, _BLOCK_PROPS, "block", _POINT_RE)
            npts = self.int_(b.props, "points", 0)
            if npts > _MAX_POINTS:  # each missing point[i] is (0, 0): a typo would never end
                raise ConfigError(
                    b.props["points"].value_loc,
                    f"a block takes at most {_MAX_POINTS:,} points, got {npts:g}",
                )
            pts: list[tuple[float, float]] = []
            for i in range(npts):
                key = f"point[{i}]"
                if key not in b.props:
                    self.warn.add(b.tok.loc, f"block has points {npts} but no {key}; (0, 0) used")
                x, y = self.tup(b.props, key, "x y", (0, 0), (self.length, self.length))
                pts.append((x, y))
            for name, p in b.props.items():
                m = _POINT_RE.match(name)
                if m and int(m[1]) >= npts:
                    self.warn.add(p.tok.loc, f"{name} is beyond points {npts}; ignored")
            zr = self.tup(b.props, "z", "zmin zmax", (0, 0), (self.length, self.length))
            if len(pts) < 3:
                self.warn.add(b.tok.loc, f"block with {len(pts)} points is not a polygon; ignored")
                continue
            raw.append((pts, (zr[0], zr[1]), b))
        if not raw:
            return []
        allp = np.array([p for r in raw for p in r[0]])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        span = hi - lo
        if span.min() <= 0:
            self.warn.add(raw[0][2].tok.loc, "blocks have zero width or depth; using the size box")
            return []
        zmax = max(r[1][1] for r in raw)
        if zmax <= 0:
            self.warn.add(raw[0][2].tok.loc, "blocks have no height (give z [zmin zmax])")
        zscale = size.z / zmax if zmax > 0 else 0.0
        scale = np.array([size.x, size.y]) / span
        centre = (lo + hi) / 2
        out: list[StageBlock] = []
        for pts, zr, b in raw:
            q = (np.array(pts) - centre) * scale
            x, y = q[:, 0], q[:, 1]
            if float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) < 0:
                q = q[::-1]  # Stage normalises the winding to counter-clockwise
            out.append(
                StageBlock(
                    points=tuple((float(a), float(c)) for a, c in q),
                    z=(zr[0] * zscale, zr[1] * zscale),
                    raw_points=tuple(pts),
                    raw_z=zr,
                    source=b.tok.loc,
                    where=_locs(b.props),
                )
            )
        return out

    def _ranger_return(self, node: _Node) -> float:
        if "ranger_return" in node.props or "laser_return" not in node.props:
            return self.num(node.props, "ranger_return", 1.0)
        p = node.props["laser_return"]
        if self.strict:
            self.warn.add(p.tok.loc, "'laser_return' is Stage 3 syntax that Stage 4.3 ignores")
            return 1.0
        v = self.num(node.props, "laser_return", 1.0)
        self.warn.add(p.tok.loc, "'laser_return' is Stage 3 syntax; read as ranger_return")
        return v if v > 0 else -1.0

    def walk(
        self,
        node: _Node,
        parent: _Node | None,
        parent_name: str | None,
        parent_pose: StagePose,
        lift: float,
        in_robot: bool,
    ) -> None:
        t = node.type
        if t == "window":
            if parent is not None:
                self.warn.add(node.tok.loc, "'window' inside a model is ignored")
            elif self.window is None:
                self._window(node)
            return
        if t in ("block", "sensor"):
            if parent is None or (t == "sensor" and parent.type not in ("ranger", "laser")):
                self.warn.add(
                    node.tok.loc,
                    f"{t!r} outside a {'model' if t == 'block' else 'ranger'} is ignored",
                )
            return
        if t in ("ranger", "laser"):
            if parent is None or parent.type != "position":
                self.warn.add(
                    node.tok.loc,
                    f"{node.tok.text!r} is not a direct child of a position model, so no robot "
                    "carries it (stage_ros's rule); ignored",
                )
            return  # read, and named, by its robot
        name = self._name(node, parent_name, id(parent) if parent is not None else 0)
        local = self.pose(node.props)
        pose = _compose(parent_pose, local._replace(z=local.z + lift))
        size = self.size(node.props, (0.4, 0.4, 1.0))
        if t == "position":
            self.robots.append(self._robot(node, name, pose, size))
            in_robot = True
        elif t == "model":
            self.check_props(node, _MODEL_PROPS, "a model")
            if not in_robot:  # models inside a robot move with it: not static obstacles
                self._static(node, name, pose, size)
        stack = self.int_(node.props, "stack_children", 1) != 0
        for child in node.children:
            self.walk(child, node, name, pose, size.z if stack else 0.0, in_robot)

    def _common(self, node: _Node, name: str, pose: StagePose, size: StageSize) -> dict[str, Any]:
        cname, rgba = self.color(node.props, (1.0, 0.0, 0.0, 1.0))
        return {
            "name": name,
            "macro": node.macro,
            "pose": pose,
            "size": size,
            "origin": self.pose(node.props, "origin"),
            "color": cname,
            "rgba": rgba,
            "obstacle_return": self.int_(node.props, "obstacle_return", 1) != 0,
            "ranger_return": self._ranger_return(node),
            "source": node.tok.loc,
            "where": _locs(node.props),
        }

    def _static(self, node: _Node, name: str, pose: StagePose, size: StageSize) -> None:
        common = self._common(node, name, pose, size)
        bitmap = self.text(node.props, "bitmap", "")
        if bitmap:
            where = node.props["bitmap"].values[0].loc
            src = Path(node.props["bitmap"].values[0].file)
            path = _resolve_path(
                bitmap, self.source.parent, src, where, "bitmap", self.strict, self.warn
            )
            path = Path(os.path.abspath(path))
            grid = _read_bitmap(path, where)
            if not grid.any():
                self.warn.add(where, f"bitmap {bitmap!r} has no dark (occupied) pixels")
            self.floorplans.append(
                StageFloorplan(
                    **common,
                    blocks=[],
                    bitmap=path,
                    boundary=self.int_(node.props, "boundary", 0) != 0,
                    grid=grid,
                )
            )
            return
        blocks = self._blocks(node, size)
        if common["obstacle_return"]:
            self.obstacles.append(StageObstacle(**common, blocks=blocks))
        else:
            self.markers.append(StageMarker(**common, blocks=blocks))

    def _robot(self, node: _Node, name: str, pose: StagePose, size: StageSize) -> StageRobot:
        self.check_props(node, _POSITION_PROPS, "a position model")
        common = self._common(node, name, pose, size)
        drive = self.text(node.props, "drive", "diff")
        if drive not in _DRIVES:
            self.warn.add(
                node.props["drive"].values[0].loc,
                f"drive {drive!r} is not one of {', '.join(_DRIVES)}{_suggest(drive, _DRIVES)}; "
                "using 'diff' as Stage does",
            )
            drive = "diff"
        loc = self.text(node.props, "localization", "gps")
        if loc not in ("gps", "odom"):
            self.warn.add(
                node.props["localization"].values[0].loc,
                f"localization {loc!r} is not 'gps' or 'odom'; using 'gps'",
            )
            loc = "gps"
        if self.text(node.props, "bitmap", ""):
            self.warn.add(
                node.props["bitmap"].tok.loc, "bitmap robot bodies are not read; using the size box"
            )
        L, A = self.length, self.angle
        vb = self.tup(
            node.props,
            "velocity_bounds",
            "xmin xmax ymin ymax zmin zmax amin amax",
            (-1, 1, -1, 1, -1, 1, -math.pi / 2, math.pi / 2),
            (L, L, L, L, L, L, A, A),
        )
        oe = self.tup(node.props, "odom_error", "x y z a", (0.03, 0.03, 0.0, 0.05), (1, 1, 1, 1))
        stack = self.int_(node.props, "stack_children", 1) != 0
        lasers: list[StageLaser] = []
        for child in node.children:
            if child.type in ("ranger", "laser"):
                lasers += self._lasers(child, node, name, size.z if stack else 0.0)
        return StageRobot(
            **common,
            blocks=self._blocks(node, size),
            drive=drive,  # type: ignore[arg-type]
            lasers=lasers,
            velocity_bounds=vb,
            localization=loc,
            odom_error=oe,  # type: ignore[arg-type]
            wheelbase=self.num(node.props, "wheelbase", 1.0, L),
        )

    def _lasers(self, node: _Node, robot: _Node, robot_name: str, lift: float) -> list[StageLaser]:
        name = self._name(node, robot_name, id(robot))
        legacy = node.type == "laser"
        sensors = [c for c in node.children if c.type == "sensor"]
        own = [k for k in node.props if k in _SENSOR_PROPS - _MODEL_PROPS or k in _LEGACY_RANGE]
        self_sensor = legacy or (not sensors and bool(own) and not self.strict)
        known = _MODEL_PROPS | _SENSOR_PROPS | _LEGACY_RANGE if self_sensor else _MODEL_PROPS
        self.check_props(node, known, "a ranger (put fov, samples and range in its sensor)")
        rpose = self.pose(node.props)
        origin = self.pose(node.props, "origin")
        base = _compose(rpose._replace(z=rpose.z + lift), origin)
        for c in node.children:
            if c.type not in ("sensor", "block"):
                self.warn.add(c.tok.loc, f"{c.type!r} inside ranger {name!r} is ignored")
        # (node, (range min, range max, fov in radians)) per sensor, with that kind's defaults
        sources: list[tuple[_Node, tuple[float, float, float]]] = []
        if legacy:  # Stage 3 laser: the model is its own sensor, with Stage 3's defaults
            sources.append((node, (0.0, 8.0, math.pi)))
        elif sensors:
            sources += [(s, (0.0, 5.0, 0.1)) for s in sensors]
        elif self_sensor:
            self.warn.add(
                node.tok.loc,
                f"ranger {name!r} has no sensor( ... ); its {', '.join(own)} are read as one "
                "sensor (Stage 4.3 would give it none)",
            )
            sources.append((node, (0.0, 5.0, 0.1)))
        else:
            self.warn.add(node.tok.loc, f"ranger {name!r} has no sensor( ... ), so no laser")
        if len(sensors) > 1:
            self.warn.add(
                sensors[1].tok.loc,
                f"ranger {name!r} has {len(sensors)} sensors; stage_ros uses only the first",
            )
        out = []
        for i, (s, (rmin0, rmax0, fov0)) in enumerate(sources):
            out.append(self._sensor(s, node, name, i, rpose, origin, base, (rmin0, rmax0, fov0)))
        return out

    def _sensor(
        self,
        s: _Node,
        ranger: _Node,
        name: str,
        index: int,
        rpose: StagePose,
        origin: StagePose,
        base: StagePose,
        defaults: tuple[float, float, float],
    ) -> StageLaser:
        L, A = self.length, self.angle
        own = s is not ranger
        if own:
            self.check_props(s, _SENSOR_PROPS, "a sensor")
        props = s.props
        spose = self.pose(props) if own else _ZERO_POSE
        ssize = (
            StageSize(*self.tup(props, "size", "x y z", (0.02, 0.02, 0.02), (L, L, L)))
            if own
            else StageSize(0.02, 0.02, 0.02)
        )
        rmin, rmax = defaults[0], defaults[1]
        legacy = [props[k] for k in ("range_min", "range_max") if k in props]
        if legacy:
            if self.strict:
                for p in legacy:
                    self.warn.add(
                        p.tok.loc, f"{p.name!r} is older Stage syntax; Stage 4.3 ignores it"
                    )
            else:
                rmin = self.num(props, "range_min", rmin, L)
                rmax = self.num(props, "range_max", rmax, L)
                for p in legacy:
                    self.warn.add(
                        p.tok.loc,
                        f"{p.name!r} is older Stage syntax (Stage 4.3: range [min max]); read",
                    )
        if "range" in props:
            rmin, rmax = self.tup(props, "range", "min max", (rmin, rmax), (L, L))
        fov = self.num(props, "fov", defaults[2], A)
        samples = self.int_(props, "samples", 180 if ranger.type == "laser" else 1)
        noise = self.tup(props, "noise", "const prop angular", (0, 0, 0), (1, 1, A))
        where = s.tok.loc
        if samples < 1:
            raise ConfigError(
                props["samples"].values[0].loc, f"samples must be >= 1, got {samples:g}"
            )
        if fov < 0:
            raise ConfigError(props["fov"].values[0].loc, "fov must be >= 0")
        if not 0 <= rmin <= rmax or rmax <= 0:
            rp = props.get("range")
            raise ConfigError(
                rp.bracket.loc if rp is not None and rp.bracket is not None else where,
                f"range must satisfy 0 <= min <= max, max > 0; got [{_g(rmin, rmax)}]",
            )
        mount = _compose(base, spose._replace(z=spose.z + ssize.z / 2))
        return StageLaser(
            name=name,
            macro=ranger.macro,
            pose=rpose,
            origin=origin,
            sensor_index=index,
            sensor_pose=spose,
            sensor_size=ssize,
            mount=mount,
            fov=fov,
            samples=samples,
            range_min=rmin,
            range_max=rmax,
            noise=noise,  # type: ignore[arg-type]
            source=where,
            where=_laser_locs(s, ranger),
        )

    def _window(self, node: _Node) -> None:
        p = node.props
        w, h = self.tup(p, "size", "width height", (400, 300), (1, 1))
        cx, cy = self.tup(p, "center", "x y", (0, 0), (self.length, self.length))
        pitch, yaw = self.tup(p, "rotate", "pitch yaw", (0, 0), (self.angle, self.angle))
        self.window = StageWindow(
            size=(int(w), int(h)),
            center=(cx, cy),
            rotate=(pitch, yaw),
            scale=self.num(p, "scale", 1.0),
            where=_locs(p),
        )


# --------------------------------------------------------------------------- entry point


def load_world(path: str | os.PathLike[str], *, strict: bool = False) -> StageWorld:
    """Read a Stage ``.world`` file (and its includes) into a :class:`StageWorld`.

    Raises ConfigError (field ``FILE:LINE:COL``) on bad input; ``strict`` applies Stage's own rules.
    """
    source = Path(path)
    warn = _Warnings()
    if not is_file(source):
        raise ConfigError(shown(str(source)), "world file not found")
    lexer = _Lexer(source, strict, warn)
    toks = lexer.lex_file(source, (), str(source))
    items = _Parser(toks).parse()
    names = {it.name.text for it in items if isinstance(it, _Define)}
    globals_, nodes = _Expander(strict, warn, names).run(items)
    builder = _Builder(source, strict, warn)
    settings = builder.read_globals(globals_)
    settings["where"] = _locs(globals_)
    for node in nodes:
        builder.walk(node, None, None, _ZERO_POSE, 0.0, False)
    messages = warn.sorted(lexer.files)
    for m in messages:
        warnings.warn(m, PlatoonWarning, stacklevel=2)
    return StageWorld(
        source=source,
        window=builder.window,
        robots=builder.robots,
        obstacles=builder.obstacles,
        markers=builder.markers,
        floorplans=builder.floorplans,
        includes=list(lexer.files),
        warnings=messages,
        **settings,  # type: ignore[arg-type]
    )
