"""Animations of a run: the platoon moving along its path, as MP4, GIF or HTML (jshtml).

A frame shows the desired path, the virtual target f(w*), the robots (points in numeric mode;
bodies with headings in robot mode, with their goals, the world's obstacles and, on request,
their laser hits and beams), a trail of the last ``trail`` seconds behind each robot, and the
time. Platoons of more than :data:`LARGE` robots are one scatter coloured by each robot's rank
along w - w* (no bodies, no trails), which stays fast at 10^4 robots. 3-D paths are drawn as
their x-y projection (the title says so): a 3-D axes cannot be blitted and draws far slower.

Frame ``k`` shows the recorded row at or before ``t0 + k * speed / fps`` (the last frame the
final row); the time shown is that row's. Frames are drawn on one Agg figure (no pyplot): the
static parts once, then per frame only the moving artists over a copy of that background
(blitting). MP4 goes through the ffmpeg binary of ``imageio-ffmpeg`` (the ``video`` extra), GIF
through Pillow, HTML through matplotlib's ``to_jshtml``; the last two need no extra.
"""

from __future__ import annotations

import base64
import math
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.animation import FuncAnimation, HTMLWriter
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection, PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .errors import ConfigError
from .plot import MAX_LEGEND_ROBOTS, PLOT_LIMIT, _desired_path, _obstacle_patches, robot_colors
from .trajectory import Trajectory, atomic_write, write_error

#: Frames per second unless asked otherwise, and the range allowed (ffmpeg's MP4 muxer
#: refuses frames of hours).
DEFAULT_FPS = 20.0
MIN_FPS, MAX_FPS = 0.1, 1000.0
#: Without ``speed``, a run lasts at most this many seconds of video (a shorter run plays in
#: real time: speed = max(1, duration / this)).
DEFAULT_LENGTH = 20.0
#: Without ``trail``, trails last this fraction of a lap of the target on a closed path (of
#: the run otherwise, or at most).
DEFAULT_TRAIL = 0.1
#: Above this many robots, robots are a scatter coloured by rank in w (no bodies, no trails).
LARGE = 200
#: Most robots drawn in a frame; larger platoons show an evenly spread subset.
MAX_DRAWN = 50_000
#: Most points per trail (a uniform stride over the trail's rows).
MAX_TRAIL_POINTS = 200
#: Most laser beams drawn per robot (every hit point is drawn); beams only up to 12 robots.
MAX_BEAMS = 90
#: Most frames one animation may have.
MAX_FRAMES = 100_000
#: Default frame size in pixels (width, height).
DEFAULT_SIZE = (800, 600)
#: GIF frames last whole centiseconds and browsers slow down frames shorter than 2 cs.
GIF_MAX_FPS = 50.0
#: The file types written, by extension.
FORMATS = (".mp4", ".gif", ".html")
#: What to install for MP4.
VIDEO_EXTRA = "pip install 'platoon[video]'"

_DPI = 100.0
_CMAP = "viridis"


# --------------------------------------------------------------------------- options


def _positive(name: str, value: Any, *, zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``zero``), or a ConfigError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v) or v < 0 or (v == 0 and not zero):
        bound = ">= 0" if zero else "> 0"
        raise ConfigError(name, f"must be a finite number {bound}, got {value!r}")
    return v


def _fps(fps: Any) -> float:
    """``fps`` checked: a number from :data:`MIN_FPS` to :data:`MAX_FPS`."""
    v = _positive("fps", fps)
    if not MIN_FPS <= v <= MAX_FPS:
        raise ConfigError("fps", f"must be from {MIN_FPS:g} to {MAX_FPS:g}, got {v:g}")
    return v


@dataclass(frozen=True)
class Timing:
    """When each frame is: ``fps`` frames per second of video showing ``speed`` simulated
    seconds per second; ``times`` (F,) the frames' times, ``rows`` (F,) the recorded row each
    shows (the last at or before its time)."""

    fps: float
    speed: float
    times: np.ndarray
    rows: np.ndarray

    @property
    def frames(self) -> int:
        """Number of frames F = ceil(fps x duration / speed) + 1."""
        return int(self.times.shape[0])


def frame_timing(traj: Trajectory, fps: float = DEFAULT_FPS, speed: float | None = None) -> Timing:
    """The frames of an animation of ``traj``: ceil(fps x duration / speed) + 1 of them, at
    ``t0 + k speed / fps`` (the last at the end of the run). ``speed`` (simulated seconds per
    second) defaults to max(1, duration / :data:`DEFAULT_LENGTH`), rounded up to two digits."""
    fps = _fps(fps)
    t = np.asarray(traj.t, dtype=float)
    t0, t1 = float(t[0]), float(t[-1])
    duration = max(t1 - t0, 0.0)
    speed = _default_speed(duration) if speed is None else _positive("speed", speed)
    ideal = fps * duration / speed
    if ideal > MAX_FRAMES:
        raise ConfigError(
            "speed",
            f"{speed:g} at {fps:g} fps asks for {math.ceil(ideal) + 1} frames of a "
            f"{duration:g} s run; at most {MAX_FRAMES}: raise the speed or lower the fps",
        )
    # The tolerance keeps 99.99999 frames from rounding up to an extra one.
    n = math.ceil(ideal - 1e-9) + 1 if duration > 0 else 1
    times = np.minimum(t0 + np.arange(n) * (speed / fps), t1)
    times[-1] = t1
    eps = 1e-9 * max(1.0, abs(t1))
    rows = np.clip(np.searchsorted(t, times + eps, side="right") - 1, 0, len(t) - 1)
    return Timing(fps=fps, speed=speed, times=times, rows=rows)


def _default_speed(duration: float) -> float:
    """max(1, duration / DEFAULT_LENGTH), rounded up to two significant digits (4.995 -> 5)."""
    x = duration / DEFAULT_LENGTH
    if x <= 1:
        return 1.0
    step = 10.0 ** (math.floor(math.log10(x)) - 1)
    return round(math.ceil(x / step - 1e-9) * step, 12)


def _size(size: Sequence[int]) -> tuple[int, int]:
    ok = (
        isinstance(size, Sequence)
        and len(size) == 2
        and all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) for s in size)
        and all(64 <= s <= 7680 and s % 2 == 0 for s in size)
    )
    if not ok:
        raise ConfigError(
            "size", f"must be (width, height) in pixels, even, 64 to 7680, got {size!r}"
        )
    return int(size[0]), int(size[1])


def default_trail(traj: Trajectory) -> float:
    """Seconds of trail unless asked: a tenth of the target's lap (period / |s|) on a closed
    path, at most a tenth of the run, at least four recorded rows."""
    t = np.asarray(traj.t, dtype=float)
    duration = float(t[-1] - t[0])
    s = abs(float(traj.scenario.control.speed))
    lap = traj.period / s if traj.period is not None and s > 0 else math.inf
    # At least four recorded rows, so that sparsely recorded runs show a trail at all.
    rows = 4 * float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return min(max(DEFAULT_TRAIL * min(lap, duration), rows), duration)


# --------------------------------------------------------------------------- the scene


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _finite_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Per-column min and max of the finite rows of ``a`` (K, 2), clipped to PLOT_LIMIT."""
    a = a[np.isfinite(a).all(axis=1)]
    if not a.size:
        return None
    a = np.clip(a, -PLOT_LIMIT, PLOT_LIMIT)
    return a.min(axis=0), a.max(axis=0)


class Scene:
    """The figure of an animation and its moving artists; :meth:`update` sets them to a frame,
    :meth:`render` yields every frame's pixels. ``figure``, ``ax``: the Agg figure and its axes;
    ``timing``: the frames; ``colors`` (N, 4): each robot's RGBA colour (rank colours vary by
    frame for large platoons, see :meth:`robot_colors`); ``drawn``: the robots drawn."""

    def __init__(
        self,
        traj: Trajectory,
        timing: Timing,
        *,
        trail: float | None = None,
        scans: bool = False,
        size: Sequence[int] = DEFAULT_SIZE,
    ) -> None:
        self.traj, self.timing = traj, timing
        width, height = _size(size)
        self.trail = default_trail(traj) if trail is None else _positive("trail", trail, zero=True)
        mode = traj.scenario.robot_mode
        n = traj.n_robots
        self.large = n > LARGE
        self.robot = traj.pose is not None and not self.large
        self.drawn = (
            np.arange(n)
            if n <= MAX_DRAWN
            else np.unique(np.round(np.linspace(0, n - 1, MAX_DRAWN)).astype(np.int64))
        )
        if scans and (traj.scan is None or traj.scan_t is None or not len(traj.scan_t)):
            raise ConfigError(
                "scans", "this run recorded no scans (laser.record_scan_every = 0 or no laser)"
            )
        self.scans = scans and mode is not None and mode.laser is not None
        self.goals = (
            traj.goal is not None
            and mode is not None
            and mode.orchestration.mode != "continuous"  # there goal holds the field's velocity
        )
        # The figures' colours: by index for a few robots, by final rank for more.
        self.colors = robot_colors(traj) if not self.large else None

        fig = Figure(figsize=((width + 0.01) / _DPI, (height + 0.01) / _DPI), dpi=_DPI)
        FigureCanvasAgg(fig)
        self.figure = fig
        right = 0.86 if self.large else 0.97
        fig.subplots_adjust(left=0.09, right=right, bottom=0.14, top=0.92)
        ax = fig.add_subplot()
        self.ax = ax
        self._static(mode)
        self.artists: list[Artist] = self._moving()
        #: Whether :meth:`render`'s last frame was drawn (False: the one before, repeated).
        self.redrawn = True

    # ..................................................................... static parts

    def _xy(
        self, row: int | slice | np.ndarray, robots: np.ndarray | slice = slice(None)
    ) -> np.ndarray:
        """Positions (…, 2) of ``robots`` at ``row``: the poses' x, y in robot mode."""
        src = self.traj.pose if self.traj.pose is not None else self.traj.x
        return np.asarray(src[row, robots, :2], dtype=float)

    def _static(self, mode: Any) -> None:
        traj, ax = self.traj, self.ax
        obstacles = mode.obstacles if mode is not None else ()
        _obstacle_patches(ax, obstacles)
        with np.errstate(over="ignore", invalid="ignore"):
            path = _desired_path(traj)[:, :2]
        self.path_xy = path
        ax.plot(path[:, 0], path[:, 1], color="black", linestyle="--", linewidth=1.0, zorder=2)
        # Limits over everything a frame may show: the path, the robots at every frame's row,
        # the goals, the obstacles.
        boxes = [_finite_bounds(path)]
        for row in np.unique(self.timing.rows):
            boxes.append(_finite_bounds(self._xy(int(row), self.drawn)))
            if self.goals:
                assert traj.goal is not None
                boxes.append(_finite_bounds(np.asarray(traj.goal[int(row)], dtype=float)))
        for patch in ax.patches:
            boxes.append(
                _finite_bounds(
                    np.asarray(
                        patch.get_path().transformed(patch.get_patch_transform()).vertices,
                        dtype=float,
                    )
                )
            )
        for line in ax.lines[1:]:
            boxes.append(_finite_bounds(np.asarray(line.get_xydata(), dtype=float)))
        found = [b for b in boxes if b is not None]
        if found:
            lo = np.min([b[0] for b in found], axis=0)
            hi = np.max([b[1] for b in found], axis=0)
        else:
            lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
        pad = 0.05 * max(float(np.max(hi - lo)), 1e-9) + self._body_radius()
        lo, hi = lo - pad, hi + pad
        # Equal scales: the limits grow to the axes box's shape, so the aspect changes nothing.
        box = ax.get_position()
        width, height = self.figure.get_size_inches()
        shape = (box.width * width) / (box.height * height)
        span = np.maximum(hi - lo, [shape * (hi[1] - lo[1]), (hi[0] - lo[0]) / shape])
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[0] - 0.5 * span[0], mid[0] + 0.5 * span[0])
        ax.set_ylim(mid[1] - 0.5 * span[1], mid[1] + 0.5 * span[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
        notes = [f"{traj.n_robots} robots"]
        if len(self.drawn) < traj.n_robots:
            notes.append(f"{len(self.drawn)} drawn")
        if self.large:
            notes.append("coloured by rank along w - w*")
        if traj.dim == 3:
            notes.append("x-y projection")
        if not traj.complete:
            notes.append("interrupted run")
        fig = self.figure
        fig.suptitle(f"{traj.scenario.name}: {'; '.join(notes)}")
        handles: list[Artist] = [
            Line2D([], [], color="black", linestyle="--", linewidth=1.0, label="desired path"),
            Line2D([], [], color="black", marker="*", linestyle="none", markersize=10,
                   markerfacecolor="gold", label="target f(w*)"),
        ]  # fmt: skip
        if self.goals:
            handles.append(Line2D([], [], color="0.3", marker="x", linestyle="none", label="goals"))
        if obstacles:
            handles.append(Patch(facecolor="0.55", edgecolor="0.25", label="obstacles"))
        if self.scans:
            handles.append(
                Line2D([], [], color="0.3", marker=".", linestyle="none", label="laser hits")
            )
        fig.legend(handles=handles, loc="lower center", ncols=len(handles), fontsize="small",
                   frameon=False)  # fmt: skip
        if self.large:
            from matplotlib.cm import ScalarMappable

            cax = fig.add_axes((0.89, 0.14, 0.025, 0.78))
            sm = ScalarMappable(norm=Normalize(0, traj.n_robots - 1), cmap=_CMAP)
            fig.colorbar(sm, cax=cax, label="rank along w - w*")

    def _body_radius(self) -> float:
        mode = self.traj.scenario.robot_mode
        if not self.robot or mode is None:
            return 0.0
        body = mode.robot.body
        if body.type == "box":
            assert body.size is not None
            return 0.5 * math.hypot(*body.size)
        return float(body.radius or 0.0)

    # ..................................................................... moving parts

    def _moving(self) -> list[Artist]:
        """The artists a frame changes, in drawing order (the order of their zorders)."""
        ax, n = self.ax, self.traj.n_robots
        out: list[Artist] = []
        self.trails: LineCollection | None = None
        if not self.large and self.trail > 0:
            self.trails = LineCollection([], colors=self.colors, linewidths=1.2, alpha=0.8,
                                         zorder=3)  # fmt: skip
            out.append(ax.add_collection(self.trails, autolim=False))
        self.beams: LineCollection | None = None
        self.hits: PathCollection | None = None
        if self.scans:
            if n <= MAX_LEGEND_ROBOTS:
                self.beams = LineCollection([], linewidths=0.4, alpha=0.25, zorder=3.5)
                out.append(ax.add_collection(self.beams, autolim=False))
            self.hits = ax.scatter([], [], s=2.0, linewidths=0, zorder=4)
            out.append(self.hits)
        self.target = ax.scatter([], [], s=160, marker="*", c="gold", edgecolors="black",
                                 linewidths=0.8, zorder=4.5)  # fmt: skip
        out.append(self.target)
        self.goal_marks: PathCollection | None = None
        if self.goals:
            self.goal_marks = ax.scatter(np.zeros(n), np.zeros(n), s=40, marker="x",
                                         c=self.colors, zorder=5)  # fmt: skip
            out.append(self.goal_marks)
        self.bodies: PolyCollection | None = None
        self.headings: LineCollection | None = None
        if self.robot:
            self.bodies = PolyCollection([], facecolors=self.colors, edgecolors="black",
                                         linewidths=0.6, zorder=6)  # fmt: skip
            out.append(ax.add_collection(self.bodies, autolim=False))
            self.headings = LineCollection([], colors="black", linewidths=1.2, zorder=6.5)
            out.append(ax.add_collection(self.headings, autolim=False))
        if self.large:
            # Marker area shrinks with the platoon so that 10^4 robots do not merge into a band.
            s = float(np.clip(4e4 / len(self.drawn), 2.0, 16.0))
            self.dots = ax.scatter(np.zeros(len(self.drawn)), np.zeros(len(self.drawn)),
                                   c=np.zeros(len(self.drawn)), cmap=_CMAP,
                                   norm=Normalize(0, n - 1), s=s, linewidths=0, zorder=7)  # fmt: skip
        elif self.robot:
            # A dot at each centre keeps robots visible when their bodies are a few pixels.
            self.dots = ax.scatter(np.zeros(n), np.zeros(n), s=14, c=self.colors, linewidths=0,
                                   zorder=7)  # fmt: skip
        else:
            self.dots = ax.scatter(np.zeros(n), np.zeros(n), s=64, c=self.colors,
                                   edgecolors="black", linewidths=0.6, zorder=7)  # fmt: skip
        out.append(self.dots)
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, ha="left", va="top",
                             zorder=10, bbox={"facecolor": "white", "alpha": 0.8,
                                              "edgecolor": "none"})  # fmt: skip
        out.append(self.clock)
        return out

    def rank(self, row: int) -> np.ndarray:
        """Each robot's rank (0..N-1) at ``row`` in the order of w - w* (wrapped on a closed
        path, so the seam is opposite the target)."""
        w = np.asarray(self.traj.w[row], dtype=float)
        rel = w - float(self.traj.w_star[row])
        if self.traj.period is not None:
            rel = _wrap(rel * (2 * math.pi / self.traj.period))
        order = np.argsort(rel, kind="stable")
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        return rank

    def robot_colors(self, k: int) -> np.ndarray:
        """The RGBA colour (N, 4) of every robot at frame ``k``."""
        if self.colors is not None:
            return self.colors
        from matplotlib import colormaps

        rank = self.rank(int(self.timing.rows[k]))
        return np.asarray(colormaps[_CMAP](Normalize(0, self.traj.n_robots - 1)(rank)))

    def scan_index(self, k: int) -> int:
        """The recorded scan frame ``k`` shows (the last at or before its row), or -1."""
        if not self.scans:
            return -1
        assert self.traj.scan_t is not None
        t = float(self.traj.t[int(self.timing.rows[k])])
        eps = 1e-9 * max(1.0, abs(t))
        return int(np.searchsorted(self.traj.scan_t, t + eps, side="right")) - 1

    def update(self, k: int) -> list[Artist]:
        """Sets the moving artists to frame ``k``; returns them."""
        traj = self.traj
        row = int(self.timing.rows[k])
        with np.errstate(over="ignore", invalid="ignore"):
            xy = self._xy(row, self.drawn)
            self.dots.set_offsets(xy)
            if self.large:
                self.dots.set_array(self.rank(row)[self.drawn])
            target = traj.scenario.path.eval(np.array([float(traj.w_star[row])]))[0][:, :2]
            self.target.set_offsets(target)
            if self.trails is not None:
                self._update_trails(row)
            if self.goal_marks is not None:
                assert traj.goal is not None
                self.goal_marks.set_offsets(np.asarray(traj.goal[row], dtype=float))
            if self.bodies is not None:
                self._update_bodies(row)
            if self.scans:
                self._update_scans(self.scan_index(k))
        self.clock.set_text(f"t = {float(traj.t[row]):.1f} s ({self.timing.speed:g}x)")
        return self.artists

    def _update_trails(self, row: int) -> None:
        assert self.trails is not None
        t = self.traj.t
        first = int(np.searchsorted(t, float(t[row]) - self.trail, side="left"))
        rows = np.arange(first, row + 1)
        if len(rows) > MAX_TRAIL_POINTS:
            rows = rows[:: -math.ceil(len(rows) / MAX_TRAIL_POINTS)][::-1]  # keeps the row
        pts = np.clip(self._xy(rows), -PLOT_LIMIT, PLOT_LIMIT)  # (K, N, 2)
        self.trails.set_segments(list(pts.transpose(1, 0, 2)))

    def _update_bodies(self, row: int) -> None:
        assert self.bodies is not None and self.headings is not None
        assert self.traj.pose is not None
        mode = self.traj.scenario.robot_mode
        assert mode is not None
        pose = np.asarray(self.traj.pose[row], dtype=float)
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        body = mode.robot.body
        if body.type == "box":
            assert body.size is not None
            hx, hy = 0.5 * body.size[0], 0.5 * body.size[1]
            local = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)])
            front = hx
        else:
            r = float(body.radius or 0.0)
            a = np.linspace(0, 2 * math.pi, 24, endpoint=False)
            local = np.column_stack([r * np.cos(a), r * np.sin(a)])
            front = r
        u, v = local[:, 0], local[:, 1]
        verts = np.stack(
            [pose[:, :1] + c[:, None] * u - s[:, None] * v,
             pose[:, 1:2] + s[:, None] * u + c[:, None] * v], axis=2,
        )  # fmt: skip
        self.bodies.set_verts(list(np.clip(verts, -PLOT_LIMIT, PLOT_LIMIT)))
        # The heading starts off the centre, which keeps the robot's colour there.
        d = np.column_stack([c, s])
        start = pose[:, :2] + 0.4 * front * d
        end = pose[:, :2] + 1.8 * front * d
        self.headings.set_segments(
            list(np.clip(np.stack([start, end], axis=1), -PLOT_LIMIT, PLOT_LIMIT))
        )

    def _update_scans(self, k: int) -> None:
        assert self.hits is not None
        traj = self.traj
        mode = traj.scenario.robot_mode
        if k < 0 or mode is None or mode.laser is None:
            self.hits.set_offsets(np.zeros((0, 2)))
            if self.beams is not None:
                self.beams.set_segments([])
            return
        assert traj.scan is not None and traj.scan_t is not None and traj.pose is not None
        laser = mode.laser
        # The pose the scan was taken at: the row of the scan's time, as scan_figure does.
        row = int(np.clip(np.searchsorted(traj.t, float(traj.scan_t[k])), 0, len(traj) - 1))
        robots = self.drawn if len(self.drawn) <= LARGE else self.drawn[:: len(self.drawn) // LARGE]
        pose = np.asarray(traj.pose[row, robots], dtype=float)
        ranges = np.asarray(traj.scan[k, robots], dtype=float)  # (M, samples)
        samples = ranges.shape[1]
        rel = (
            np.zeros(1)
            if samples == 1
            else -0.5 * laser.fov + np.arange(samples) * laser.fov / (samples - 1)
        )
        mx, my, mth = laser.mount
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        ox = pose[:, 0] + c * mx - s * my
        oy = pose[:, 1] + s * mx + c * my
        a = pose[:, 2:3] + mth + rel[None, :]
        px, py = ox[:, None] + ranges * np.cos(a), oy[:, None] + ranges * np.sin(a)
        hit = ranges < laser.range_max
        pts = np.column_stack([px[hit], py[hit]])
        self.hits.set_offsets(pts)
        if self.colors is not None:
            owner = np.broadcast_to(np.arange(len(robots))[:, None], hit.shape)[hit]
            self.hits.set_facecolor(self.colors[robots][owner])  # type: ignore[arg-type]
        else:
            self.hits.set_facecolor("0.3")
        if self.beams is not None:
            # Beams that hit something, to their hit (a missed beam would cross the whole view).
            pick = np.zeros(samples, dtype=bool)
            pick[np.round(np.linspace(0, samples - 1, min(samples, MAX_BEAMS))).astype(int)] = True
            shown = hit & pick[None, :]
            who = np.broadcast_to(np.arange(len(robots))[:, None], hit.shape)[shown]
            segs = np.stack(
                [np.column_stack([ox[who], oy[who]]), np.column_stack([px[shown], py[shown]])],
                axis=1,
            )
            self.beams.set_segments(list(np.clip(segs, -PLOT_LIMIT, PLOT_LIMIT)))
            assert self.colors is not None
            self.beams.set_color(self.colors[robots][who])  # type: ignore[arg-type]

    # ..................................................................... rendering

    @property
    def pixel_size(self) -> tuple[int, int]:
        """(width, height) of a frame in pixels."""
        w, h = self.figure.canvas.get_width_height()
        return int(w), int(h)

    def render(self) -> Iterator[memoryview]:
        """Every frame's RGBA pixels (height, width, 4), drawn by blitting: the static parts
        are drawn once, each frame restores them and draws the moving artists on top. The view
        is the canvas' buffer, valid until the next frame; a frame that shows the same row as
        the one before is not drawn again."""
        canvas = self.figure.canvas
        assert isinstance(canvas, FigureCanvasAgg)
        for a in self.artists:
            a.set_animated(True)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            canvas.draw()  # everything but the animated artists
            background = canvas.copy_from_bbox(self.figure.bbox)
            last: tuple[int, int] | None = None
            for k in range(self.timing.frames):
                key = (int(self.timing.rows[k]), self.scan_index(k))
                self.redrawn = key != last
                if self.redrawn:
                    canvas.restore_region(background)
                    for a in self.update(k):
                        self.ax.draw_artist(a)
                    last = key
                yield canvas.buffer_rgba()


# --------------------------------------------------------------------------- animations


class PlatoonAnimation(FuncAnimation):
    """A :class:`matplotlib.animation.FuncAnimation` of a run (blitted, Agg canvas); ``scene``
    is its :class:`Scene`, :meth:`write` writes it as MP4, GIF or HTML. In Jupyter,
    ``IPython.display.HTML(anim.to_jshtml())`` shows it."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        #: The file :meth:`write` last wrote, or None.
        self.written: Path | None = None
        self._rendered = False
        self._jshtml: dict[tuple[float, str], str] = {}
        super().__init__(
            scene.figure,
            scene.update,
            frames=scene.timing.frames,
            init_func=lambda: scene.update(0),
            interval=1000.0 / scene.timing.fps,
            blit=True,
            cache_frame_data=False,
        )

    def write(self, out: str | Path) -> Path:
        """Writes the animation to ``out`` (.mp4 needs the ``video`` extra; .gif, .html do
        not); returns the path. A failed write raises :class:`platoon.SimulationError` naming
        the file and leaves no half file."""
        sc = self.scene
        path = check_out(out, sc.timing.fps)
        if path.suffix.lower() == ".html":
            _write_html(self, path)
        else:
            # A fresh scene: drawing this one's canvas would start the FuncAnimation's timer.
            fresh = Scene(sc.traj, sc.timing, trail=sc.trail, scans=sc.scans,
                          size=sc.pixel_size)  # fmt: skip
            _write_video(fresh, path)
        self.written, self._rendered = path, True
        return path

    def to_jshtml(
        self, fps: float | None = None, embed_frames: bool = True, default_mode: str | None = None
    ) -> str:
        """matplotlib's jshtml (a JavaScript player with every frame embedded as a PNG; Jupyter
        shows it with ``IPython.display.HTML``), its frames blitted from a fresh scene and
        encoded by Pillow: several times faster than matplotlib's own, which draws each frame
        twice (once for the animation, once for ``savefig``). ``fps`` defaults to the
        animation's, ``default_mode`` to ``"loop"``; no frame is dropped at
        ``animation.embed_limit``. ``embed_frames=False`` is matplotlib's own."""
        if not embed_frames:
            return str(super().to_jshtml(fps, embed_frames, default_mode))  # type: ignore[arg-type]
        sc = self.scene
        fps = sc.timing.fps if fps is None else _fps(fps)
        mode = default_mode or "loop"
        if (fps, mode) not in self._jshtml:
            fresh = Scene(sc.traj, sc.timing, trail=sc.trail, scans=sc.scans,
                          size=sc.pixel_size)  # fmt: skip
            self._jshtml[fps, mode] = _jshtml(fresh, fps, mode)
            self._rendered = True
        return self._jshtml[fps, mode]

    def __del__(self) -> None:
        # matplotlib warns about animations deleted unrendered; one written out is not.
        if not self._rendered:
            super().__del__()


def animate(
    traj: Trajectory,
    *,
    fps: float = DEFAULT_FPS,
    speed: float | None = None,
    trail: float | None = None,
    scans: bool = False,
    size: Sequence[int] = DEFAULT_SIZE,
) -> PlatoonAnimation:
    """An animation of ``traj``: ``fps`` frames per second of video, ``speed`` simulated
    seconds per second (default max(1, duration / 20 s)), trails of ``trail`` s (default a tenth
    of the run; 0: none), laser hits and beams with ``scans`` (the run must have recorded
    scans), frames of ``size`` pixels. Bad values raise :class:`platoon.ConfigError`."""
    timing = frame_timing(traj, fps, speed)
    return PlatoonAnimation(Scene(traj, timing, trail=trail, scans=scans, size=size))


def save(
    traj: Trajectory,
    out: str | Path,
    *,
    fps: float = DEFAULT_FPS,
    speed: float | None = None,
    trail: float | None = None,
    scans: bool = False,
    size: Sequence[int] = DEFAULT_SIZE,
) -> Path:
    """Writes an animation of ``traj`` (options as :func:`animate`) to ``out``: ``.mp4``
    (H.264 through imageio-ffmpeg's ffmpeg: the ``video`` extra), ``.gif`` (Pillow) or
    ``.html`` (matplotlib's jshtml, self-contained); returns the path."""
    path = check_out(out, fps)
    timing = frame_timing(traj, fps, speed)
    if path.suffix.lower() == ".html":
        anim = PlatoonAnimation(Scene(traj, timing, trail=trail, scans=scans, size=size))
        _write_html(anim, path)
        anim.written = path
        return path
    _write_video(Scene(traj, timing, trail=trail, scans=scans, size=size), path)
    return path


def video_available() -> bool:
    """Whether MP4 can be written: the ``video`` extra (imageio-ffmpeg and its ffmpeg)."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return False
    return True


def default_name() -> str:
    """``animation.mp4`` with the ``video`` extra, else ``animation.gif``."""
    return "animation.mp4" if video_available() else "animation.gif"


def check_out(out: str | Path, fps: float = DEFAULT_FPS) -> Path:
    """``out`` as a Path if an animation at ``fps`` can be written there: a known extension,
    the ``video`` extra for MP4, at most 50 fps for GIF, an existing folder; else a
    ConfigError naming ``out`` (or ``fps``)."""
    path = Path(out)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise ConfigError("out", f"must end in {', '.join(FORMATS)}, got {str(out)!r}")
    fps = _fps(fps)
    if ext == ".gif" and fps > GIF_MAX_FPS:
        raise ConfigError(
            "fps",
            f"must be <= {GIF_MAX_FPS:g} for a GIF (frames last whole centiseconds and "
            f"browsers slow down shorter ones), got {fps:g}",
        )
    if ext == ".mp4" and not video_available():
        raise ConfigError(
            "out",
            f"writing MP4 needs the video extra (imageio-ffmpeg): {VIDEO_EXTRA}; "
            "or write a .gif or .html, which need no extra",
        )
    if path.parent != Path() and not path.parent.is_dir():
        raise ConfigError("out", f"{path.parent} is not a directory")
    return path


def _write_video(scene: Scene, path: Path) -> None:
    """MP4 or GIF of ``scene``'s frames, written to a temporary file then moved into place."""
    tmp = path.with_name(f".{path.stem}.part{path.suffix}")
    try:
        if path.suffix.lower() == ".mp4":
            _write_mp4(scene, tmp)
        else:
            _write_gif(scene, tmp)
        tmp.replace(path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        # imageio-ffmpeg's errors carry ffmpeg's command line and output (already on stderr).
        reason = e if e.errno is not None else OSError(str(e).splitlines()[0])
        raise write_error(path, reason) from e
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_mp4(scene: Scene, path: Path) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        str(path),
        scene.pixel_size,
        pix_fmt_in="rgba",
        fps=scene.timing.fps,
        codec="libx264",
        quality=8,
        macro_block_size=1,  # sizes are even, as yuv420p needs
        ffmpeg_log_level="error",
        output_params=["-preset", "veryfast", "-movflags", "+faststart"],
    )
    writer.send(None)  # starts ffmpeg
    try:
        for buf in scene.render():
            writer.send(buf)  # written to ffmpeg's pipe before the next frame is drawn
    finally:
        writer.close()


def _gif_durations(frames: int, fps: float) -> list[int]:
    """Milliseconds of each frame, whole centiseconds that add up to frames / fps."""
    ends = np.round(np.arange(1, frames + 1) * (100.0 / fps)) * 10
    return [int(d) for d in np.diff(ends, prepend=0.0)]


def _write_gif(scene: Scene, path: Path) -> None:
    from PIL import Image

    w, h = scene.pixel_size

    def frames() -> Iterator[Image.Image]:
        for buf in scene.render():
            im = Image.frombuffer("RGBA", (w, h), bytes(buf), "raw", "RGBA", 0, 1)
            yield im.convert("RGB").quantize(
                256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
            )

    it = frames()
    first = next(it)
    # Pillow takes the rest lazily and merges identical consecutive frames (their durations
    # add up), so a GIF of a sparsely recorded run has fewer, longer frames.
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=it,  # type: ignore[arg-type]
        duration=_gif_durations(scene.timing.frames, scene.timing.fps),
        loop=0,
    )


class _BufferHTMLWriter(HTMLWriter):
    """matplotlib's jshtml writer, taking each frame from the canvas' pixels as they are (the
    blitted frame) rather than from a new ``savefig``; a repeated frame reuses its PNG."""

    def __init__(self, scene: Scene, fps: float, default_mode: str) -> None:
        super().__init__(
            fps=fps,  # type: ignore[arg-type]  # a float works: the interval is 1000 // fps
            embed_frames=True,
            default_mode=default_mode,
            embed_limit=1e9,
        )
        self.scene = scene
        self._last = ""

    def grab_frame(self, **savefig_kwargs: Any) -> None:
        """Appends the canvas' current pixels as a PNG frame."""
        frames = getattr(self, "_saved_frames", None)
        if savefig_kwargs or frames is None:  # not as this module drives it
            super().grab_frame(**savefig_kwargs)
            return
        if self.scene.redrawn or not self._last:
            from PIL import Image

            canvas = self.fig.canvas
            assert isinstance(canvas, FigureCanvasAgg)
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            f = BytesIO()
            # 256 colours: a third of the bytes of RGB (plots have few colours), no dithering.
            frame = Image.fromarray(rgb).quantize(
                256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
            )
            frame.save(f, format="png")
            self._last = base64.encodebytes(f.getvalue()).decode("ascii")
        frames.append(self._last)


def _jshtml(scene: Scene, fps: float, default_mode: str) -> str:
    """The jshtml of ``scene``'s frames, as :meth:`matplotlib.animation.Animation.to_jshtml`
    writes it."""
    writer = _BufferHTMLWriter(scene, fps, default_mode)
    with tempfile.TemporaryDirectory() as tmp:
        html = Path(tmp, "animation.html")
        writer.setup(scene.figure, html, dpi=scene.figure.dpi)
        for _ in scene.render():
            writer.grab_frame()
        writer.finish()
        return html.read_text(encoding="utf-8")


def _write_html(anim: PlatoonAnimation, path: Path) -> None:
    sc = anim.scene
    body = anim.to_jshtml(fps=sc.timing.fps, default_mode="loop")
    page = (
        '<!DOCTYPE html>\n<html><head><meta charset="utf-8">'
        f"<title>{sc.traj.scenario.name}</title></head>\n<body>\n{body}\n</body></html>\n"
    )
    with atomic_write(path) as fh:
        fh.write(page.encode("utf-8"))
