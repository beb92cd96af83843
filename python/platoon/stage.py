"""Stage world files (``.world``) read into plain, typed, frozen dataclasses; no Rust needed.

The rules are rtv/Stage 4.3.0's, as written up in ``shared/STAGE.md``: the lexer and grammar of
``Worldfile``, macros (``define``) with inheritance, ``include``, units, Stage's defaults, block
scaling and the bitmap rule (the bounding box of the dark pixels is stretched to ``size``). Angles
come out in radians, lengths in metres, intervals in seconds. Errors are :class:`ConfigError` with
``FILE:LINE:COL`` as the field; what Stage would ignore gives a :class:`PlatoonWarning`.

By default the loader is lenient where Stage's quirks only bite: numbers may have exponents,
``include`` and ``bitmap`` paths fall back to the including file's folder, Stage 2/3 names
(``laser``, ``range_max``, ``laser_return``) are read with a warning, an undefined ``floorplan`` is
a plain ``model`` and unknown model types are skipped with a warning. ``strict=True`` does as
Stage does instead.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import string
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from .errors import ConfigError, PlatoonWarning

__all__ = [
    "StageBlock",
    "StageFloorplan",
    "StageLaser",
    "StageMarker",
    "StageModel",
    "StageObstacle",
    "StagePose",
    "StageRobot",
    "StageSize",
    "StageWindow",
    "StageWorld",
    "load_world",
]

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
        """Boxes (x_min, y_min, x_max, y_max) covering the occupied pixels, in the body frame."""
        bb = _bbox(self.grid)
        if bb is None:
            return np.zeros((0, 4))
        r0, r1, c0, c1 = bb
        px = _merge_runs(self.grid).astype(float)  # rows [a, b), cols [c, d)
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

        Runs of pixels per row are merged with identical runs of the following rows. Yaw must be a
        multiple of 90 degrees (else ConfigError; use :meth:`local_rectangles` and ``body_pose``).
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


# --------------------------------------------------------------------------- bitmaps


def _bbox(grid: np.ndarray) -> tuple[int, int, int, int] | None:
    rows = np.flatnonzero(grid.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(grid.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _merge_runs(grid: np.ndarray) -> np.ndarray:
    """Pixel boxes (row0, row1, col0, col1), ends exclusive: row runs, then equal runs stacked."""
    h, w = grid.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = grid
    d = np.diff(padded, axis=1)
    sr, sc = np.nonzero(d == 1)
    _, ec = np.nonzero(d == -1)
    boxes: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}
    last = -2
    i, n = 0, len(sr)
    while i < n:
        r = int(sr[i])
        j = i
        while j < n and sr[j] == r:
            j += 1
        runs = {(int(a), int(b)) for a, b in zip(sc[i:j], ec[i:j], strict=True)}
        for run in [k for k in open_ if r != last + 1 or k not in runs]:
            boxes.append((open_.pop(run), last + 1, *run))
        for run in runs:
            open_.setdefault(run, r)
        last, i = r, j
    boxes.extend((start, last + 1, *run) for run, start in open_.items())
    boxes.sort()
    return np.array(boxes, dtype=np.int64).reshape(-1, 4)


def _read_bitmap(path: Path, where: str) -> np.ndarray:
    """Occupied pixels of an image: first channel byte <= 127 (FLTK's decode; alpha ignored)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("L", "LA", "La", "RGB", "RGBA", "RGBa", "RGBX"):
                first = np.asarray(im.getchannel(0), dtype=np.int64)
            elif mode == "I" or mode.startswith("I;16"):
                first = np.clip(np.asarray(im, dtype=np.int64), 0, 65535) >> 8  # strip 16 bits
            elif mode == "F":
                first = np.clip(np.asarray(im, dtype=np.float64), 0, 255).astype(np.int64)
            elif mode in ("1", "P", "PA"):
                first = np.asarray(im.convert("RGBA").getchannel(0), dtype=np.int64)
            else:
                first = np.asarray(im.convert("RGB").getchannel(0), dtype=np.int64)
    except Exception as e:  # any decoder failure is bad input, not a crash
        raise ConfigError(where, f"bitmap {str(path)!r} is not a readable image: {e}") from e
    grid = first <= 127
    if grid.ndim != 2:
        raise ConfigError(where, f"bitmap {str(path)!r} is not a 2-D image")
    grid.setflags(write=False)
    return grid


# --------------------------------------------------------------------------- colours

# X11 rgb.txt values where they differ from CSS (matplotlib's CSS4 table covers the rest).
_X11_OVERRIDES = {
    "gray": (190, 190, 190),
    "grey": (190, 190, 190),
    "green": (0, 255, 0),
    "maroon": (176, 48, 96),
    "purple": (160, 32, 240),
}


def _x11_color(name: str) -> tuple[float, float, float] | None:
    key = name.replace(" ", "").lower()
    m = re.fullmatch(r"gr[ae]y(\d{1,3})", key)
    if m and int(m[1]) <= 100:
        v = int(int(m[1]) * 2.55 + 0.5) / 255
        return (v, v, v)
    if key in _X11_OVERRIDES:
        r, g, b = _X11_OVERRIDES[key]
        return (r / 255, g / 255, b / 255)
    from matplotlib import colors as mcolors

    hexv = mcolors.CSS4_COLORS.get(key)
    return mcolors.to_rgb(hexv) if hexv else None


# --------------------------------------------------------------------------- lexer

_WORD_CHARS = frozenset(string.ascii_letters + string.digits + ".-_[]")
_NUM_CHARS = frozenset("+-.0123456789")
_NUM_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INDEXED_RE = re.compile(r"[A-Za-z][A-Za-z0-9._-]*\[\d+\]\Z")
_CHAR_HINTS = {
    ",": " (separate tuple values with blanks, not commas)",
    ";": " (statements need no terminator)",
    "=": " (write 'name value', without '=')",
    "{": " (entities use '(' and ')')",
    "}": " (entities use '(' and ')')",
    "'": " (strings use double quotes)",
}


class _Tok(NamedTuple):
    kind: str  # word num str ( ) [ ] eol eof
    text: str
    file: str
    line: int
    col: int

    @property
    def loc(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


def _describe(t: _Tok) -> str:
    return {
        "eol": "the end of the line",
        "eof": "the end of the file",
        "word": f"the word {t.text!r}",
        "num": f"the number {t.text}",
        "str": f'the string "{t.text}"',
    }.get(t.kind, f"{t.text!r}")


class _Warnings:
    def __init__(self) -> None:
        self.items: dict[str, tuple[str, int, int]] = {}  # message -> (file, line, col)

    def add(self, where: str, message: str) -> None:
        file, line, col = [*where.rsplit(":", 2), "0", "0"][:3]
        ok = line.isdigit() and col.isdigit()
        key = (file, int(line), int(col)) if ok else (where, 0, 0)
        self.items.setdefault(f"{where}: {message}", key)

    def sorted(self, files: Sequence[Path]) -> list[str]:
        """Messages in file order (the world, then includes as read), then line and column."""
        order = {str(f): i for i, f in reversed(list(enumerate(files)))}
        return sorted(
            self.items, key=lambda m: (order.get(self.items[m][0], -1), *self.items[m][1:])
        )


def _resolve_path(
    name: str, top_dir: Path, from_file: Path, where: str, what: str, strict: bool, warn: _Warnings
) -> Path:
    """Stage's rule: relative to the top-level world's folder, then STAGEPATH with the basename."""
    p = Path(name)
    cands: list[Path] = []
    if p.is_absolute():
        cands.append(p)
    else:
        cands.append(top_dir / p)
        if not strict and from_file.parent != top_dir:
            cands.append(from_file.parent / p)
    cands += [Path(d) / p.name for d in os.environ.get("STAGEPATH", "").split(os.pathsep) if d]
    found = [c for c in cands if c.is_file()]
    if not found:
        looked = ", ".join(str(c) for c in cands)
        raise ConfigError(where, f"{what} {name!r} not found (looked for {looked})")
    both = len(cands) > 1 and not p.is_absolute() and cands[0] in found and cands[1] in found
    if both and not cands[0].samefile(cands[1]):
        warn.add(
            where,
            f"{what} {name!r} is read from {cands[0]} (relative to the top-level world, as "
            f"Stage does), not from {cands[1]} beside the including file",
        )
    return Path(os.path.normpath(found[0]))


class _Lexer:
    def __init__(self, top: Path, strict: bool, warn: _Warnings) -> None:
        self.top_dir = top.parent
        self.strict = strict
        self.warn = warn
        self.files: list[Path] = []

    def lex_file(self, path: Path, stack: tuple[Path, ...], where: str) -> list[_Tok]:
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ConfigError(where, f"cannot read {str(path)!r}: {e.strerror or e}") from e
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = data.decode("latin-1")
        self.files.append(path)
        return self._lex(text, path, stack)

    def _lex(self, text: str, path: Path, stack: tuple[Path, ...]) -> list[_Tok]:
        fname = str(path)
        toks: list[_Tok] = []
        n = len(text)
        i = lstart = 1 if text.startswith("\ufeff") else 0
        line = 1
        while i < n:
            c = text[i]
            col = i - lstart + 1
            if c in " \t":
                i += 1
            elif c in "\r\n":
                toks.append(_Tok("eol", "", fname, line, col))
                i += 2 if i + 1 < n and text[i + 1] in "\r\n" and text[i + 1] != c else 1
                line += 1
                lstart = i
            elif c == "#":
                while i < n and text[i] not in "\r\n":
                    i += 1
            elif c == '"':
                j = i + 1
                while j < n and text[j] not in '"\r\n':
                    j += 1
                if j >= n or text[j] != '"':
                    raise ConfigError(
                        f"{fname}:{line}:{col}",
                        "unterminated string: a string must be closed by '\"' on the same line",
                    )
                toks.append(_Tok("str", text[i + 1 : j], fname, line, col))
                i = j + 1
            elif c in "()[]":
                toks.append(_Tok(c, c, fname, line, col))
                i += 1
            elif c.isascii() and c.isalpha():
                j = i + 1
                while j < n and text[j] in _WORD_CHARS:
                    j += 1
                word = text[i:j]
                tok = _Tok("word", word, fname, line, col)
                if word == "include":
                    i = self._include(text, j, tok, toks, path, stack, line, lstart)
                    continue
                if ("[" in word or "]" in word) and not _INDEXED_RE.match(word):
                    raise ConfigError(
                        tok.loc,
                        f"syntax error: {word!r} is not a name (a name may only end in [index]); "
                        "put a blank between a property name and its '['",
                    )
                toks.append(tok)
                i = j
            elif c in _NUM_CHARS:
                j = i + 1
                while j < n and text[j] in _NUM_CHARS:
                    j += 1
                if re.match(r"[eE][+-]?\d", text[j : j + 3]):
                    if self.strict:
                        raise ConfigError(
                            f"{fname}:{line}:{col}",
                            f"syntax error: Stage reads no exponents ({text[i : j + 3]}...); "
                            "write the number out",
                        )
                    j += 2 if text[j + 1] in "+-" else 1
                    while j < n and text[j].isdigit():
                        j += 1
                num = text[i:j]
                if not _NUM_RE.match(num):
                    raise ConfigError(f"{fname}:{line}:{col}", f"malformed number {num!r}")
                toks.append(_Tok("num", num, fname, line, col))
                i = j
            else:
                raise ConfigError(
                    f"{fname}:{line}:{col}",
                    f"syntax error: unexpected character {c!r}{_CHAR_HINTS.get(c, '')}",
                )
        toks.append(_Tok("eol", "", fname, line, n - lstart + 1))
        return toks

    def _include(
        self,
        text: str,
        j: int,
        tok: _Tok,
        toks: list[_Tok],
        path: Path,
        stack: tuple[Path, ...],
        line: int,
        lstart: int,
    ) -> int:
        n = len(text)
        k = j
        while k < n and text[k] in " \t":
            k += 1
        if k == j or k >= n or text[k] != '"':
            raise ConfigError(
                tok.loc, 'include needs a blank and a quoted path: include "file.inc"'
            )
        e = k + 1
        while e < n and text[e] not in '"\r\n':
            e += 1
        where = f"{tok.file}:{line}:{k - lstart + 1}"
        if e >= n or text[e] != '"':
            raise ConfigError(where, "unterminated string: the include path must be closed by '\"'")
        name = text[k + 1 : e]
        target = _resolve_path(
            name, self.top_dir, path, where, "include file", self.strict, self.warn
        )
        if any(target.resolve() == s.resolve() for s in (*stack, path)):
            raise ConfigError(where, f"include cycle: {name!r} includes itself")
        if len(stack) > 32:
            raise ConfigError(where, "includes nested too deeply")
        toks.extend(self.lex_file(target, (*stack, path), where))
        while e < n and text[e] not in "\r\n":  # Stage discards the rest of the line
            e += 1
        return e


# --------------------------------------------------------------------------- parser


@dataclass(slots=True)
class _Prop:
    tok: _Tok  # the name
    values: list[_Tok]
    bracket: _Tok | None  # the '[' of a tuple; None for a single value

    @property
    def name(self) -> str:
        return self.tok.text


@dataclass(slots=True)
class _Ent:
    tok: _Tok  # the type or macro word
    items: list[_Prop | _Ent]


@dataclass(slots=True)
class _Define:
    name: _Tok
    parent: _Tok
    items: list[_Prop | _Ent]


_MAX_DEPTH = 64


class _Parser:
    def __init__(self, toks: list[_Tok]) -> None:
        last = toks[-1]
        self.toks = [*toks, _Tok("eof", "", last.file, last.line, last.col)]
        self.i = 0

    def parse(self) -> list[_Prop | _Ent | _Define]:
        return self._body(None, 0)

    def _skip_eols(self, j: int) -> int:
        while self.toks[j].kind == "eol":
            j += 1
        return j

    def _body(self, opener: _Tok | None, depth: int) -> list[_Prop | _Ent | _Define]:
        items: list[_Prop | _Ent | _Define] = []
        while True:
            t = self.toks[self.i]
            if t.kind == "eol":
                self.i += 1
                continue
            if t.kind == "eof":
                if opener is not None:
                    raise ConfigError(
                        opener.loc, "unbalanced parentheses: this '(' is never closed"
                    )
                return items
            if t.kind == ")":
                if opener is None:
                    raise ConfigError(t.loc, "unbalanced parentheses: ')' without a matching '('")
                self.i += 1
                return items
            if t.kind != "word":
                raise ConfigError(
                    t.loc, f"syntax error: expected a property or a model, got {_describe(t)}"
                )
            if t.text == "define":
                if opener is not None:
                    raise ConfigError(t.loc, "'define' is only allowed at the top level")
                items.append(self._define(t))
                continue
            nxt = self.toks[self.i + 1]
            if nxt.kind in ("num", "str", "["):
                self.i += 1
                items.append(self._value(t))
                continue
            j = self._skip_eols(self.i + 1)
            if self.toks[j].kind == "(":
                if depth >= _MAX_DEPTH:
                    raise ConfigError(t.loc, "models nested too deeply")
                self.i = j + 1
                body = self._body(self.toks[j], depth + 1)
                items.append(_Ent(t, body))  # type: ignore[arg-type]
                continue
            if nxt.kind == "word":
                raise ConfigError(
                    nxt.loc,
                    f'syntax error: a value must be a number, a "string" or a [tuple]; '
                    f'quote it ({t.text} "{nxt.text}") or add "(" for a model',
                )
            raise ConfigError(
                t.loc,
                f"syntax error: {t.text!r} needs a value on the same line, or '(' for a model; "
                f"got {_describe(nxt)}",
            )

    def _value(self, name: _Tok) -> _Prop:
        t = self.toks[self.i]
        self.i += 1
        if t.kind != "[":
            return _Prop(name, [t], None)
        values: list[_Tok] = []
        while True:
            u = self.toks[self.i]
            if u.kind == "]":
                self.i += 1
                return _Prop(name, values, t)
            if u.kind in ("num", "str"):
                values.append(u)
                self.i += 1
                continue
            if u.kind in ("eol", "eof"):
                raise ConfigError(
                    t.loc,
                    f"unclosed tuple: the '[' of {name.text!r} needs its ']' on the same line",
                )
            raise ConfigError(
                u.loc,
                f'syntax error in the tuple of {name.text!r}: only numbers and "strings", '
                f"got {_describe(u)}",
            )

    def _word(self, what: str) -> _Tok:
        self.i = self._skip_eols(self.i)
        t = self.toks[self.i]
        if t.kind != "word":
            raise ConfigError(t.loc, f"syntax error: expected {what}, got {_describe(t)}")
        self.i += 1
        return t

    def _define(self, t: _Tok) -> _Define:
        self.i += 1
        name = self._word("a macro name after 'define'")
        parent = self._word(f"the parent type of macro {name.text!r}")
        self.i = self._skip_eols(self.i)
        op = self.toks[self.i]
        if op.kind != "(":
            raise ConfigError(
                op.loc,
                f"syntax error: expected '(' to open define {name.text}, got {_describe(op)}",
            )
        self.i += 1
        body = self._body(op, 1)
        return _Define(name, parent, body)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- macro expansion

_MODEL_TYPES = frozenset(
    {
        "model",
        "position",
        "ranger",
        "camera",
        "fiducial",
        "blobfinder",
        "blinkenlight",
        "bumper",
        "gripper",
        "actuator",
        "lightindicator",
    }
)
_BUILTINS = _MODEL_TYPES | {"window", "block", "sensor"}
# Lenient mode only: Stage 2/3 or convention names read as a built-in (Stage 4.3 stops on them).
_LEGACY_TYPES = {
    "laser": ("laser", "Stage 2/3 type 'laser' (Stage 4.3: ranger with a sensor( ... ))"),
    "floorplan": ("model", "'floorplan' is not built in (define it or include map.inc)"),
}
_MAX_NODES = 200_000


def _suggest(name: str, choices: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, sorted(choices), n=1, cutoff=0.75)
    return f"; did you mean {close[0]!r}?" if close else ""


@dataclass(slots=True, eq=False)
class _Node:
    type: str
    tok: _Tok
    macro: str | None
    props: dict[str, _Prop] = field(default_factory=dict)
    children: list[_Node] = field(default_factory=list)


class _Expander:
    def __init__(self, strict: bool, warn: _Warnings, all_defines: set[str]) -> None:
        self.strict = strict
        self.warn = warn
        self.macros: dict[str, _Define] = {}
        self.all_defines = all_defines
        self.count = 0

    def run(self, items: list[_Prop | _Ent | _Define]) -> tuple[dict[str, _Prop], list[_Node]]:
        globals_: dict[str, _Prop] = {}
        nodes: list[_Node] = []
        for it in items:
            if isinstance(it, _Define):
                first = self.macros.get(it.name.text)
                if first is None:
                    self.macros[it.name.text] = it
                else:
                    self.warn.add(
                        it.name.loc,
                        f"macro {it.name.text!r} is already defined at {first.name.loc}; "
                        "this second define is ignored (the first wins, as in Stage)",
                    )
            elif isinstance(it, _Prop):
                globals_[it.name] = it
            else:
                node = self.instantiate(it, 0)
                if node is not None:
                    nodes.append(node)
        for d in self.macros.values():  # a define with an unknown parent is an error even unused
            self._chain(d.name)
        return globals_, nodes

    def _chain(self, word: _Tok) -> tuple[str, list[_Define]] | None:
        chain: list[_Define] = []
        name = word.text
        while name in self.macros:
            d = self.macros[name]
            if d in chain:
                loop = " -> ".join([c.name.text for c in chain] + [name])
                raise ConfigError(d.name.loc, f"macro inheritance cycle: {loop}")
            chain.append(d)
            name = d.parent.text
        chain.reverse()
        if name in _BUILTINS:
            return name, chain
        at = chain[0].parent if chain else word
        if name in _LEGACY_TYPES and not self.strict:
            root, why = _LEGACY_TYPES[name]
            self.warn.add(at.loc, f"{why}; read as {root!r}")
            return root, chain
        if chain:
            known = sorted(_BUILTINS | set(self.macros))
            raise ConfigError(
                at.loc,
                f"define {chain[0].name.text}: unknown parent type {name!r} (neither a built-in "
                f"Stage type nor a macro){_suggest(name, known)}",
            )
        return None

    def instantiate(self, ent: _Ent, depth: int) -> _Node | None:
        if depth > _MAX_DEPTH:
            raise ConfigError(ent.tok.loc, "models nested too deeply (a macro that uses itself?)")
        self.count += 1
        if self.count > _MAX_NODES:
            raise ConfigError(ent.tok.loc, f"more than {_MAX_NODES} entities after macro expansion")
        res = self._chain(ent.tok)
        if res is None:
            word = ent.tok.text
            if word in self.all_defines:
                hint = "; it is defined further down, and Stage needs the define before its use"
            else:
                hint = _suggest(word, sorted(_BUILTINS | set(self.macros)))
            msg = f"unknown model type {word!r}{hint}"
            if self.strict:
                raise ConfigError(ent.tok.loc, msg)
            self.warn.add(ent.tok.loc, msg + "; ignored with its contents")
            return None
        root, chain = res
        node = _Node(root, ent.tok, ent.tok.text if chain else None)
        for body in [*(d.items for d in chain), ent.items]:
            for it in body:
                if isinstance(it, _Prop):
                    node.props[it.name] = it
                else:
                    child = self.instantiate(it, depth + 1)
                    if child is not None:
                        node.children.append(child)
        return node


# --------------------------------------------------------------------------- building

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
            raise ConfigError(props["size"].bracket.loc, f"size must be >= 0, got {list(s)}")  # type: ignore[union-attr]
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
                props["samples"].values[0].loc, f"samples must be >= 1, got {samples}"
            )
        if fov < 0:
            raise ConfigError(props["fov"].values[0].loc, "fov must be >= 0")
        if not 0 <= rmin <= rmax or rmax <= 0:
            rp = props.get("range")
            raise ConfigError(
                rp.bracket.loc if rp is not None and rp.bracket is not None else where,
                f"range must satisfy 0 <= min <= max, max > 0; got [{rmin} {rmax}]",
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
        )


# --------------------------------------------------------------------------- entry point


def load_world(path: str | os.PathLike[str], *, strict: bool = False) -> StageWorld:
    """Read a Stage ``.world`` file (and its includes) into a :class:`StageWorld`.

    Raises ConfigError (field ``FILE:LINE:COL``) on bad input; ``strict`` applies Stage's own rules.
    """
    source = Path(path)
    warn = _Warnings()
    if not source.is_file():
        raise ConfigError(str(source), "world file not found")
    lexer = _Lexer(source, strict, warn)
    toks = lexer.lex_file(source, (), str(source))
    items = _Parser(toks).parse()
    names = {it.name.text for it in items if isinstance(it, _Define)}
    globals_, nodes = _Expander(strict, warn, names).run(items)
    builder = _Builder(source, strict, warn)
    settings = builder.read_globals(globals_)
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
