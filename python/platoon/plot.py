"""The thesis' figures of a run: paths, repulsion, neighbour gaps and path error.

Every function returns a standalone :class:`matplotlib.figure.Figure` drawn with the Agg
canvas; nothing goes through pyplot, so no global state changes and no figures are left open.
Long runs are thinned to at most :data:`MAX_POINTS` points per line (uniform stride, the last
row always kept) and runs with many robots show at most :data:`MAX_ROBOT_LINES` robots' lines.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.gridspec import GridSpec
from matplotlib.lines import Line2D

from .metrics import nearest_gap
from .trajectory import Trajectory, atomic_write, write_error

#: Most points drawn per line; longer runs are thinned with a uniform stride.
MAX_POINTS = 5000
#: Most robots drawn as separate lines; larger platoons show an evenly chosen subset.
MAX_ROBOT_LINES = 50
#: Up to this many robots get a per-robot legend; more are coloured by a colormap instead.
MAX_LEGEND_ROBOTS = 12
#: Points on the dashed desired path.
PATH_SAMPLES = 4001
#: Resolution of the PNG files written by :func:`save_figures`.
DPI = 120

_AXIS_NAMES = ("x", "y", "z")
_CMAP = "viridis"


# --------------------------------------------------------------------------- helpers


def thin_rows(rows: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``max_points`` rows out of ``rows``: a uniform stride from row 0,
    with the last row always included."""
    if rows <= max_points:
        return np.arange(rows)
    if max_points < 2:
        return np.array([rows - 1])
    step = math.ceil((rows - 1) / (max_points - 2))
    idx = np.arange(0, rows, step)
    if idx[-1] != rows - 1:
        idx = np.append(idx, rows - 1)
    return idx


def pick_robots(n: int, max_robots: int = MAX_ROBOT_LINES) -> np.ndarray:
    """Indices of at most ``max_robots`` robots out of ``n``, evenly spread (first and last kept)."""
    if n <= max_robots:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_robots)).astype(int))


def _colors(n: int) -> list[Any]:
    """One colour per robot: qualitative for a legend, a colormap for many robots."""
    from matplotlib import colormaps

    if n <= MAX_LEGEND_ROBOTS:
        # tab10, then two dark ones from tab20b (not black: the reference lines are black).
        tab10 = colormaps["tab10"]
        palette = [tab10(i) for i in range(10)] + ["#393b79", "#8c6d31"]
        return [palette[i % len(palette)] for i in range(n)]
    cmap = colormaps[_CMAP]
    return [cmap(i / (n - 1)) for i in range(n)]


def _quiet_overflow(make: Callable[..., Figure]) -> Callable[..., Figure]:
    """Builds the figure with numpy's floating-point warnings off: the huge but finite values
    of a run that blew up make matplotlib's scaling arithmetic overflow, harmlessly."""

    @functools.wraps(make)
    def quiet(*args: Any, **kwargs: Any) -> Figure:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return make(*args, **kwargs)

    return quiet


#: Coordinates are drawn clipped to +-this (m): near 1e308 matplotlib's axis margins overflow,
#: and 3-D projections turn singular past about 1e150; a run this far out has no shape left.
PLOT_LIMIT = 1e100


def _shown(a: np.ndarray) -> np.ndarray:
    """``a`` as drawn: clipped to +-:data:`PLOT_LIMIT` (a copy only where it is exceeded)."""
    with np.errstate(invalid="ignore"):
        if np.nanmax(np.abs(a), initial=0.0) <= PLOT_LIMIT:
            return a
    return np.clip(a, -PLOT_LIMIT, PLOT_LIMIT)


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _title(traj: Trajectory, what: str, shown: int | None = None, lines: bool = False) -> str:
    title = f"{traj.scenario.name}: {what}"
    notes = []
    if shown is not None and shown < traj.n_robots:
        notes.append(f"{'lines of ' if lines else ''}{shown} of {traj.n_robots} robots shown")
    if not traj.complete:
        notes.append("interrupted run")
    if np.nanmax(np.abs(traj.x[-1]), initial=0.0) > PLOT_LIMIT:
        notes.append(f"diverged: drawn within {PLOT_LIMIT:g} m")
    return title + (f" ({'; '.join(notes)})" if notes else "")


def _finish(
    fig: Figure,
    traj: Trajectory,
    what: str,
    shown: int | None,
    legend_axes: Axes | None,
    colorbar_axes: Axes | Sequence[Axes] | None = None,
    cax: Axes | None = None,
    colorbar_location: str = "right",
    lines: bool = False,
) -> Figure:
    """Title, the per-robot legend (few robots) or a colorbar of robot index (many), layout."""
    fig.suptitle(_title(traj, what, shown, lines))
    many = traj.n_robots > MAX_LEGEND_ROBOTS
    if many and (cax is not None or colorbar_axes is not None):
        sm = ScalarMappable(norm=Normalize(0, traj.n_robots - 1), cmap=_CMAP)
        if cax is not None:
            fig.colorbar(sm, cax=cax, label="robot index")
            cax.set_label("<colorbar>")  # as colorbars made with ``ax=`` are labelled
        else:
            fig.colorbar(
                sm,
                ax=colorbar_axes,
                label="robot index",
                location=colorbar_location,
                fraction=0.05,
                pad=0.1 if colorbar_location == "bottom" else 0.02,
            )
    if legend_axes is not None:
        handles, _ = legend_axes.get_legend_handles_labels()
        if handles:
            legend_axes.legend(
                loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", borderaxespad=0.0
            )
    fig.tight_layout()
    return fig


def _robot_label(traj: Trajectory, i: int) -> str | None:
    return f"robot {i}" if traj.n_robots <= MAX_LEGEND_ROBOTS else None


def _desired_path(traj: Trajectory) -> np.ndarray:
    """The desired path f(w), (PATH_SAMPLES, dim): one period of a closed path, or the w range
    the robots visited plus a 10% margin on an open one."""
    period = traj.period
    if period is not None:
        w = np.linspace(-period / 2, period / 2, PATH_SAMPLES)
    else:
        finite = traj.w[np.isfinite(traj.w)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
        margin = 0.1 * (hi - lo) if hi > lo else 1.0
        w = np.linspace(lo - margin, hi + margin, PATH_SAMPLES)
    return traj.scenario.path.eval(w)[0]


# --------------------------------------------------------------------------- figures


@_quiet_overflow
def paths_figure(traj: Trajectory) -> Figure:
    """The robots' paths (start: open circle, end: filled dot) over the dashed desired path;
    3-D axes for a 3-D path."""
    dim, n = traj.dim, traj.n_robots
    three_d = dim == 3
    fig = _new_figure((8.0, 6.5) if three_d else (8.0, 6.0))
    ax: Any = fig.add_subplot(projection="3d") if three_d else fig.add_subplot()
    colors = _colors(n)
    rows = thin_rows(len(traj))
    robots = pick_robots(n)

    f = _desired_path(traj)
    for i in robots:
        ax.plot(*_shown(traj.x[rows, i, :]).T, color=colors[i], linewidth=1.0,
                label=_robot_label(traj, i))  # fmt: skip
    # Drawn after (over) the robots' lines so that it stays visible once they have converged.
    ax.plot(*f.T, color="black", linestyle="--", linewidth=1.0, label="desired path", zorder=2.5)
    # Start and end of every robot (all of them, even when only a subset's lines are drawn).
    start, end = _shown(traj.x[0]), _shown(traj.x[-1])
    size = 36 if n <= MAX_ROBOT_LINES else 10
    ax.scatter(*start.T, facecolors="none", edgecolors=colors, marker="o", s=size, zorder=3)
    ax.scatter(*end.T, c=colors, marker="o", s=size, edgecolors="black", linewidths=0.4, zorder=4)
    # Legend entries for the markers (proxies, not drawn on the axes).
    proxies = [
        Line2D([], [], linestyle="none", marker="o", markerfacecolor="none",
               markeredgecolor="gray", label="start"),
        Line2D([], [], linestyle="none", marker="o", markerfacecolor="gray",
               markeredgecolor="black", label="end"),
    ]  # fmt: skip
    handles, _ = ax.get_legend_handles_labels()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if three_d:
        ax.set_zlabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim" if not three_d else "box")
    ax.grid(True, alpha=0.3)
    # Outside on the right in 2-D; tight_layout ignores 3-D axes' outside artists, so there
    # the legend goes into the axes' empty upper-left corner.
    ax.legend(
        handles=[handles[-1], *handles[:-1], *proxies],
        loc="upper left",
        bbox_to_anchor=(0.0, 1.0) if three_d else (1.02, 1.0),
        fontsize="small",
        borderaxespad=0.0,
    )
    return _finish(
        fig,
        traj,
        "robots' paths",
        len(robots),
        None,
        colorbar_axes=ax,
        colorbar_location="bottom",
        lines=True,
    )


@_quiet_overflow
def repulsion_figure(traj: Trajectory) -> Figure:
    """The repulsion term Kw D mu_i of each robot over time."""
    n = traj.n_robots
    fig = _new_figure((9.0, 4.5))
    ax = fig.add_subplot()
    colors = _colors(n)
    rows = thin_rows(len(traj))
    robots = pick_robots(n)
    t = traj.t[rows]
    for i in robots:
        ax.plot(t, traj.repulsion[rows, i], color=colors[i], linewidth=1.0,
                label=_robot_label(traj, i))  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("repulsion Kw D mu [rad/s]")
    ax.grid(True, alpha=0.3)
    return _finish(fig, traj, "repulsion", len(robots), ax, colorbar_axes=ax)


@_quiet_overflow
def gaps_figure(traj: Trajectory) -> Figure:
    """Each robot's distance in w to its nearest neighbour over time, in degrees, against
    d_opt (dashed) and the neighbourhood radius R (dotted)."""
    n = traj.n_robots
    fig = _new_figure((9.0, 4.5))
    ax = fig.add_subplot()
    if n < 2:
        ax.text(0.5, 0.5, "one robot: no neighbours", ha="center", va="center",
                transform=ax.transAxes, fontsize="large")  # fmt: skip
        ax.set_axis_off()
        return _finish(fig, traj, "nearest-neighbour gaps", None, None)
    colors = _colors(n)
    rows = thin_rows(len(traj))
    robots = pick_robots(n)
    t = traj.t[rows]
    gaps = _shown(np.degrees(nearest_gap(traj.w[rows], traj.period)[:, robots]))
    for k, i in enumerate(robots):
        ax.plot(t, gaps[:, k], color=colors[i], linewidth=1.0, label=_robot_label(traj, i))
    sp = traj.scenario.spacing
    ax.axhline(np.degrees(sp.d_opt), color="black", linestyle="--", linewidth=1.2, label="d_opt")
    if sp.R is not None:
        ax.axhline(np.degrees(sp.R), color="gray", linestyle=":", linewidth=1.5, label="R")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("nearest-neighbour gap in w [deg]")
    ax.grid(True, alpha=0.3)
    return _finish(fig, traj, "nearest-neighbour gaps", len(robots), ax, colorbar_axes=ax)


@_quiet_overflow
def path_error_figure(traj: Trajectory) -> Figure:
    """The path error x - f(w) per axis over time: one subplot per axis, shared time axis."""
    n, dim = traj.n_robots, traj.dim
    many = n > MAX_LEGEND_ROBOTS
    fig = _new_figure((9.0, 2.4 * dim + 1.0))
    if many:
        gs = GridSpec(dim, 2, figure=fig, width_ratios=(40, 1))
        cax = fig.add_subplot(gs[:, 1])
    else:
        gs = GridSpec(dim, 1, figure=fig)
        cax = None
    axes: list[Axes] = []
    for j in range(dim):
        axes.append(fig.add_subplot(gs[j, 0], sharex=axes[0] if axes else None))
    colors = _colors(n)
    rows = thin_rows(len(traj))
    robots = pick_robots(n)
    t = traj.t[rows]
    for j, ax in enumerate(axes):
        for i in robots:
            ax.plot(t, _shown(traj.path_error[rows, i, j]), color=colors[i], linewidth=1.0,
                    label=_robot_label(traj, i) if j == 0 else None)  # fmt: skip
        ax.set_ylabel(f"error in {_AXIS_NAMES[j]} [m]")
        ax.grid(True, alpha=0.3)
        if j < dim - 1:
            ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time [s]")
    return _finish(fig, traj, "path error", len(robots), axes[0], cax=cax)


FIGURES: dict[str, Callable[[Trajectory], Figure]] = {
    "paths": paths_figure,
    "repulsion": repulsion_figure,
    "gaps": gaps_figure,
    "path_error": path_error_figure,
}


def _obstacle_patches(ax: Axes, obstacles: Sequence[Any]) -> None:
    from matplotlib.patches import Circle as DiscPatch
    from matplotlib.patches import Polygon as PolyPatch

    style = {"facecolor": "0.55", "edgecolor": "0.25", "linewidth": 0.5, "zorder": 1}
    for o in (ob.to_dict() for ob in obstacles):  # platoon.config.robots.Obstacle objects
        kind = o.get("type")
        if kind == "box":
            (cx, cy), (hx, hy) = o["center"], o["half_extents"]
            a = float(o.get("angle", 0.0))
            c, s_ = math.cos(a), math.sin(a)
            corners = [
                (cx + c * u - s_ * v, cy + s_ * u + c * v)
                for u, v in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
            ]
            ax.add_patch(PolyPatch(corners, closed=True, **style))
        elif kind == "disc":
            ax.add_patch(DiscPatch(o["center"], o["radius"], **style))
        elif kind in ("convex", "polygon"):
            ax.add_patch(PolyPatch(o["points"], closed=True, **style))
        elif kind == "polyline":
            pts = np.asarray(o["points"], dtype=float)
            if o.get("closed"):
                pts = np.vstack([pts, pts[:1]])
            ax.plot(pts[:, 0], pts[:, 1], color="0.25", linewidth=2, zorder=1)


@_quiet_overflow
def world_figure(traj: Trajectory) -> Figure:
    """The world of a robot run: obstacles, the desired path, each robot's path with its start
    and end pose, and a cross where a robot collided."""
    mode = traj.scenario.robot_mode
    fig = _new_figure((8.0, 6.5))
    ax = fig.add_subplot(1, 1, 1)
    _obstacle_patches(ax, mode.obstacles if mode is not None else ())
    path = _desired_path(traj)
    ax.plot(path[:, 0], path[:, 1], "k--", linewidth=1.0, label="desired path", zorder=3)
    rows = thin_rows(len(traj))
    pose = (
        traj.pose
        if traj.pose is not None
        else np.concatenate([traj.x, np.zeros((*traj.x.shape[:2], 1))], axis=2)
    )
    pose = _shown(pose)
    colors = _colors(traj.n_robots)
    for i in pick_robots(traj.n_robots):
        ax.plot(
            pose[rows, i, 0],
            pose[rows, i, 1],
            color=colors[i],
            linewidth=1.0,
            label=_robot_label(traj, i),
            zorder=2,
        )
        for p, fill in ((pose[0, i], "none"), (pose[-1, i], colors[i])):
            ax.plot(p[0], p[1], "o", mfc=fill, mec=colors[i], zorder=4)
            ax.annotate("", xy=(p[0] + 0.25 * math.cos(p[2]), p[1] + 0.25 * math.sin(p[2])), xytext=(p[0], p[1]),
                        arrowprops={"arrowstyle": "->", "color": colors[i]}, zorder=4)  # fmt: skip
    if traj.events is not None and len(traj.events["t"]):
        hit = traj.events["names"] == "collision"
        if hit.any():
            idx = np.clip(np.searchsorted(traj.t, traj.events["t"][hit]), 0, len(traj) - 1)
            pts = pose[idx, traj.events["robot"][hit].astype(int)]
            ax.plot(pts[:, 0], pts[:, 1], "rx", markersize=8, label="collision", zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    return _finish(fig, traj, "world", len(pick_robots(traj.n_robots)), ax, colorbar_axes=ax)


@_quiet_overflow
def scan_figure(traj: Trajectory, row: int = -1) -> Figure:
    """One recorded laser scan of every robot (the last by default), as hit points in the world
    around the robots' poses, over the obstacles."""
    mode = traj.scenario.robot_mode
    fig = _new_figure((8.0, 6.5))
    ax = fig.add_subplot(1, 1, 1)
    _obstacle_patches(ax, mode.obstacles if mode is not None else ())
    if traj.scan is None or traj.scan_t is None or len(traj.scan_t) == 0 or mode.laser is None:
        ax.text(
            0.5,
            0.5,
            "no scans recorded (laser.record_scan_every = 0)",
            ha="center",
            transform=ax.transAxes,
        )
        return _finish(fig, traj, "laser scan", None, None)
    laser = mode.laser
    t = float(traj.scan_t[row])
    k = int(np.clip(np.searchsorted(traj.t, t), 0, len(traj) - 1))
    samples = traj.scan.shape[2]
    rel = (
        np.zeros(1)
        if samples == 1
        else -0.5 * laser.fov + np.arange(samples) * laser.fov / (samples - 1)
    )
    colors = _colors(traj.n_robots)
    for i in pick_robots(traj.n_robots):
        x, y, th = traj.pose[k, i]
        mx, my, mth = laser.mount
        ox, oy = (
            x + math.cos(th) * mx - math.sin(th) * my,
            y + math.sin(th) * mx + math.cos(th) * my,
        )
        r = traj.scan[row, i].astype(float)
        hit = r < laser.range_max
        a = th + mth + rel
        ax.plot(
            ox + r[hit] * np.cos(a[hit]),
            oy + r[hit] * np.sin(a[hit]),
            ".",
            markersize=1.5,
            color=colors[i],
        )
        ax.plot(x, y, "o", color=colors[i], label=_robot_label(traj, i))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    fig = _finish(fig, traj, f"laser scan at t = {t:.1f} s", len(pick_robots(traj.n_robots)), ax)
    return fig


def save_figures(traj: Trajectory, directory: str | Path) -> list[Path]:
    """Writes ``paths.png``, ``repulsion.png``, ``gaps.png`` and ``path_error.png`` into
    ``directory`` (created if needed), and for robot runs ``world.png`` and (when scans were
    recorded) ``scan.png``; returns their paths. A failed write (a full disk) raises
    :class:`platoon.SimulationError` naming the file and leaves no half file."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise write_error(d, e) from e
    out = []
    figures = dict(FIGURES)
    if traj.pose is not None:
        figures["world"] = world_figure
        if traj.scan is not None:
            figures["scan"] = scan_figure
    for name, make in figures.items():
        fig = make(traj)
        try:
            p = d / f"{name}.png"
            with (
                np.errstate(over="ignore", invalid="ignore", divide="ignore"),
                atomic_write(p) as fh,
            ):
                fig.savefig(fh, dpi=DPI, format="png")
            out.append(p)
        finally:
            fig.clear()
    return out
