"""The figures of a run: paths, w over time, repulsion, neighbour gaps, path error, the world.

Every function returns a standalone :class:`matplotlib.figure.Figure` drawn with the Agg
canvas; nothing goes through pyplot, so no global state changes and no figures are left open.
Long runs are thinned to at most :data:`MAX_POINTS` points per line (uniform stride, the last
row always kept) and runs with many robots show at most :data:`MAX_ROBOT_LINES` robots' lines.

Robots are told apart by a legend, colour and line style when there are few (at most
:data:`MAX_LEGEND_ROBOTS`), and by colour alone when there are many: a colormap of each robot's
rank along the path at the end of the run (neighbours in the final platoon get neighbouring
colours), with a colour bar and no per-robot legend; the legend of the reference lines then
sits above the axes, clear of the colour bar and the data.

Magnitudes that converge (the path error, the gap error) are drawn on log axes, where the
metres of the start and the centimetres or less of the steady state both read; the repulsion,
which is signed, gets a symlog axis whose linear part holds the second half of the run,
so that the spikes of the first seconds are compressed instead of squashing the steady state.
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
from matplotlib.ticker import MaxNLocator

from .config import Body
from .metrics import circular_order, nearest_gap, norm
from .trajectory import Trajectory, atomic_write, write_error

#: Most points drawn per line; longer runs are thinned with a uniform stride.
MAX_POINTS = 5000
#: Most robots drawn as separate lines; larger platoons show a subset evenly spread in rank.
MAX_ROBOT_LINES = 50
#: Up to this many robots get a per-robot legend; more are coloured by a colormap instead.
MAX_LEGEND_ROBOTS = 12
#: Points on the dashed desired path.
PATH_SAMPLES = 4001
#: Resolution of the PNG files written by :func:`save_figures`.
DPI = 120
#: A signed quantity whose early spikes exceed its settled range this many times gets a symlog
#: axis (see :func:`spike_threshold`); runs shorter than SPIKE_SECONDS (s) never do.
SPIKE_RATIO = 2.0
SPIKE_SECONDS = 2.0
#: Most robot-rows sorted to find when the order stopped changing (rows are thinned to fit).
ORDER_ROBOT_ROWS = 2_000_000
#: Most robot-rows sorted for the gaps figure (every robot's neighbours need every robot): large
#: platoons' gap lines get fewer rows (10^4 robots: 400), never fewer than MIN_GAP_ROWS.
GAP_ROBOT_ROWS = 4_000_000
MIN_GAP_ROWS = 200
#: The gaps of platoons up to this size settle at d_opt itself, the reference of the gap error;
#: longer chains compress towards their middle, and their final gaps are the reference.
D_OPT_ROBOTS = 3

_AXIS_NAMES = ("x", "y", "z")
_CMAP = "viridis"
#: Line styles cycled over robots (few robots), so that lines lying on each other still show.
_LINESTYLES = ("-", "--", "-.", ":")
_RANK_LABEL = "rank along the path at the end"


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


def final_ranks(traj: Trajectory) -> np.ndarray:
    """Each robot's rank (N,) in the order along the path at the last row (circular order
    starting after the largest gap on a closed path, as :func:`platoon.metrics.circular_order`)."""
    order = circular_order(traj.w[-1:], traj.period)[0]
    ranks = np.empty(traj.n_robots, dtype=np.int64)
    ranks[order] = np.arange(traj.n_robots)
    return ranks


def shown_robots(traj: Trajectory) -> np.ndarray:
    """The robots drawn as lines: all of few robots; of many, :data:`MAX_ROBOT_LINES` evenly
    spread in final rank (so the colours span the colormap), listed by rank."""
    n = traj.n_robots
    if n <= MAX_ROBOT_LINES:
        return np.arange(n)
    order = np.argsort(final_ranks(traj), kind="stable")
    return order[pick_robots(n)]


def robot_colors(traj: Trajectory) -> np.ndarray:
    """One RGBA colour per robot (N, 4): qualitative by index for a legend (few robots), the
    colormap of the final rank for many."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba_array

    n = traj.n_robots
    if n <= MAX_LEGEND_ROBOTS:
        # tab10, then two dark ones from tab20b (not black: the reference lines are black).
        tab10 = colormaps["tab10"]
        palette = [tab10(i) for i in range(10)] + ["#393b79", "#8c6d31"]
        return to_rgba_array([palette[i % len(palette)] for i in range(n)])
    return np.asarray(colormaps[_CMAP](final_ranks(traj) / max(n - 1, 1)))


def _few(traj: Trajectory) -> bool:
    return traj.n_robots <= MAX_LEGEND_ROBOTS


def _line_style(traj: Trajectory, colors: np.ndarray, i: int) -> dict[str, Any]:
    """Keyword arguments of robot ``i``'s line: its colour; with few robots a label and a line
    style of its own, with many a thin solid line."""
    if _few(traj):
        return {
            "color": colors[i],
            "linestyle": _LINESTYLES[i % len(_LINESTYLES)],
            "linewidth": 1.2,
            "label": f"robot {i}",
        }
    return {"color": colors[i], "linestyle": "-", "linewidth": 0.7, "alpha": 0.85}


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


def _positive(a: np.ndarray) -> np.ndarray:
    """``a`` for a log axis: clipped as :func:`_shown`, with zeros (no error at all, which a log
    axis cannot place) as NaN, left out of the line."""
    a = np.array(_shown(a), dtype=np.float64)
    with np.errstate(invalid="ignore"):
        a[~(a > 0)] = np.nan
    return a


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


def _data_grid(
    fig: Figure, traj: Trajectory, rows: int, cols: int, sharex: bool = True
) -> tuple[list[list[Axes]], Axes | None]:
    """A ``rows`` x ``cols`` grid of data axes and, for many robots, a narrow colour bar
    column at the right (its axes, or None)."""
    many = not _few(traj)
    gs = GridSpec(rows, cols + many, figure=fig, width_ratios=(*[40] * cols, 1) if many else None)
    grid: list[list[Axes]] = []
    first: Axes | None = None
    for r in range(rows):
        line = []
        for c in range(cols):
            ax = fig.add_subplot(gs[r, c], sharex=first if sharex else None)
            first = first or ax
            line.append(ax)
        grid.append(line)
    cax = fig.add_subplot(gs[:, cols]) if many else None
    return grid, cax


def _finish(
    fig: Figure,
    traj: Trajectory,
    what: str,
    shown: int | None,
    axes: Sequence[Axes] = (),
    cax: Axes | None = None,
    lines: bool = False,
) -> Figure:
    """Title, legend and colour bar, layout.

    Few robots: one legend of the robots and the reference lines, outside the data at the
    right. Many robots: the colour bar of the final rank in ``cax`` and a one-row legend of
    the reference lines above the last axes (never at the right, where the colour bar is)."""
    fig.suptitle(_title(traj, what, shown, lines))
    if cax is not None:
        sm = ScalarMappable(norm=Normalize(0, traj.n_robots - 1), cmap=_CMAP)
        fig.colorbar(sm, cax=cax, label=_RANK_LABEL)
        cax.set_label("<colorbar>")  # as colorbars made with ``ax=`` are labelled
    handles: list[Any] = []
    labels: list[str] = []
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    if handles and axes:
        if _few(traj):
            axes[-1].legend(
                handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                fontsize="small", borderaxespad=0.0,
            )  # fmt: skip
        else:
            axes[-1].legend(
                handles, labels, loc="lower right", bbox_to_anchor=(1.0, 1.01),
                ncol=len(handles), fontsize="small", borderaxespad=0.0, frameon=False,
            )  # fmt: skip
    fig.tight_layout()
    return fig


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


def wrap(a: np.ndarray, period: float | None) -> np.ndarray:
    """``a`` wrapped to (-period/2, period/2] (unchanged on an open path: ``period`` None)."""
    if period is None:
        return np.asarray(a, dtype=np.float64)
    half = period / 2
    return half - np.mod(half - np.asarray(a, dtype=np.float64), period)


def w_offsets(
    traj: Trajectory, rows: np.ndarray | None = None, robots: np.ndarray | None = None
) -> np.ndarray:
    """w_i - w* (S, N) at ``rows`` of ``robots`` (default all), rad, wrapped to
    (-period/2, period/2] on a closed path: where each robot sits relative to the target."""
    rows = np.arange(len(traj)) if rows is None else rows
    w = traj.w[rows] if robots is None else traj.w[np.ix_(rows, robots)]
    return wrap(w - traj.w_star[rows, None], traj.period)


def _break_wraps(
    t: np.ndarray, y: np.ndarray, period: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """``t``, ``y`` with a NaN put between rows where a wrapped ``y`` jumps across the ends of
    its interval, so that the line breaks there instead of crossing the axes."""
    if period is None or len(y) < 2:
        return t, y
    jumps = np.nonzero(np.abs(np.diff(y)) > period / 2)[0] + 1
    if not jumps.size:
        return t, y
    return np.insert(t.astype(np.float64), jumps, np.nan), np.insert(y, jumps, np.nan)


def order_fixed_since(traj: Trajectory) -> float | None:
    """The time from which the robots' order along the path stays as at the end (who follows
    whom, circularly on a closed path), to the resolution of rows thinned to
    :data:`ORDER_ROBOT_ROWS` robot-rows; None when the order changes at the last row."""
    n = traj.n_robots
    if n < 2 or len(traj) < 2:
        return float(traj.t[0])
    rows = thin_rows(len(traj), max(2, min(MAX_POINTS, ORDER_ROBOT_ROWS // n)))
    w = traj.w[rows]
    period = traj.period
    if period is not None:
        w = np.mod(w, period)
    order = np.argsort(w, axis=1, kind="stable")
    if period is None:
        same = np.all(order == order[-1], axis=1)
    else:
        succ = np.empty_like(order)
        np.put_along_axis(succ, order, np.roll(order, -1, axis=1), axis=1)
        same = np.all(succ == succ[-1], axis=1)
    differs = np.nonzero(~same)[0]
    if not differs.size:
        return float(traj.t[0])
    last = differs[-1]
    return None if last == len(rows) - 1 else float(traj.t[rows[last + 1]])


def gap_reference(traj: Trajectory) -> tuple[np.ndarray, str]:
    """The equilibrium nearest-neighbour gap of each robot (N,), rad, that the gap error is
    measured from, and its name: d_opt for platoons of at most :data:`D_OPT_ROBOTS` robots
    (they settle there: the built-in 2- and 3-robot circles end within 1e-10 deg of it); for
    longer chains, which compress towards their middle (circle-11 ends between 7.25 and 10.6
    deg for a d_opt of 10), each robot's nearest gap at the last row, the settled values."""
    if traj.n_robots <= D_OPT_ROBOTS:
        return np.full(traj.n_robots, traj.scenario.spacing.d_opt), "d_opt"
    return nearest_gap(traj.w[-1:], traj.period)[0], "final gap"


def median_path_error(traj: Trajectory, rows: np.ndarray | None = None) -> np.ndarray:
    """The median over all robots of |x - f(w)| (m) at ``rows`` (default all), computed in
    blocks of rows so that a large platoon needs no (S, N) temporary."""
    rows = np.arange(len(traj)) if rows is None else rows
    out = np.empty(len(rows))
    step = max(1, 4_000_000 // max(1, traj.n_robots * traj.dim))
    for k in range(0, len(rows), step):
        block = rows[k : k + step]
        out[k : k + step] = np.median(norm(traj.path_error[block], axis=2), axis=1)
    return out


def spike_threshold(t: np.ndarray, y: np.ndarray) -> float | None:
    """The linear range of a symlog axis for ``y`` (rows, lines) over time ``t``: the largest
    |y| over the second half of the run (the settled regime), when the transient's spikes
    exceed it :data:`SPIKE_RATIO`-fold; None (a linear axis) when they do not, or when the run
    is too short (under :data:`SPIKE_SECONDS`) or the second half is all zero."""
    if len(t) < 4 or t[-1] - t[0] < SPIKE_SECONDS:
        return None
    a = np.abs(_shown(np.asarray(y, dtype=np.float64)))
    late = t >= t[0] + 0.5 * (t[-1] - t[0])
    settled = float(np.nanmax(a[late], initial=0.0))
    peak = float(np.nanmax(a, initial=0.0))
    if not settled > 0 or not peak > SPIKE_RATIO * settled:
        return None
    return settled


# --------------------------------------------------------------------------- figures


@_quiet_overflow
def paths_figure(traj: Trajectory) -> Figure:
    """The robots' paths (start: open circle, end: filled dot) over the dashed desired path;
    3-D axes for a 3-D path."""
    dim, n = traj.dim, traj.n_robots
    three_d = dim == 3
    fig = _new_figure((8.0, 6.5) if three_d else (8.0, 6.0))
    ax: Any = fig.add_subplot(projection="3d") if three_d else fig.add_subplot()
    colors = robot_colors(traj)
    rows = thin_rows(len(traj))
    robots = shown_robots(traj)

    f = _desired_path(traj)
    for i in robots:
        ax.plot(*_shown(traj.x[rows, i, :]).T, **_line_style(traj, colors, i))
    # Drawn after (over) the robots' lines so that it stays visible once they have converged.
    ax.plot(*f.T, color="black", linestyle="--", linewidth=1.0, label="desired path", zorder=2.5)
    # Start and end of every robot (all of them, even when only a subset's lines are drawn).
    start, end = _shown(traj.x[0]), _shown(traj.x[-1])
    size = 36 if n <= MAX_ROBOT_LINES else 10
    ax.scatter(*start.T, facecolors="none", edgecolors=colors, marker="o", s=size, zorder=3)
    # Black rims tell few dots apart; on thousands they would hide the colours.
    rim = "black" if n <= MAX_ROBOT_LINES else "none"
    ax.scatter(*end.T, c=colors, marker="o", s=size, edgecolors=rim, linewidths=0.4, zorder=4)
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
    # Few robots: outside on the right in 2-D (tight_layout ignores 3-D axes' outside artists,
    # so there the legend goes into the axes' empty upper-left corner). Many: the colour bar
    # is below, and the legend of the desired path and markers goes above the axes.
    if _few(traj):
        ax.legend(
            handles=[handles[-1], *handles[:-1], *proxies],
            loc="upper left",
            bbox_to_anchor=(0.0, 1.0) if three_d else (1.02, 1.0),
            fontsize="small",
            borderaxespad=0.0,
        )
    else:
        ax.legend(
            handles=[handles[-1], *proxies], loc="lower right", bbox_to_anchor=(1.0, 1.01),
            ncol=3, fontsize="small", borderaxespad=0.0, frameon=False,
        )  # fmt: skip
        sm = ScalarMappable(norm=Normalize(0, n - 1), cmap=_CMAP)
        fig.colorbar(sm, ax=ax, label=_RANK_LABEL, location="bottom", fraction=0.05, pad=0.1)
    return _finish(fig, traj, "robots' paths", len(robots), (), lines=True)


def _time_series(
    traj: Trajectory, size: tuple[float, float]
) -> tuple[Figure, Any, Any, Any, np.ndarray, np.ndarray, np.ndarray]:
    """A figure of one axes over time for the robots shown: the figure, its axes, the colour
    bar's axes (or None), the robots' colours, the rows and robots drawn, and their times."""
    fig = _new_figure(size)
    grid, cax = _data_grid(fig, traj, 1, 1)
    rows = thin_rows(len(traj))
    return fig, grid[0][0], cax, robot_colors(traj), rows, shown_robots(traj), traj.t[rows]


@_quiet_overflow
def w_figure(traj: Trajectory) -> Figure:
    """Where each robot sits relative to the target: w_i - w* over time (rad), wrapped to
    (-period/2, period/2] on a closed path (a line breaks where it wraps), with the time from
    which the order along the path stays fixed. Many robots are coloured by final rank, so the
    order emerging shows as the colours sorting themselves."""
    fig, ax, cax, colors, rows, robots, t = _time_series(traj, (9.0, 4.5))
    period = traj.period
    rel = _shown(w_offsets(traj, rows, robots))
    for k, i in enumerate(robots):
        ax.plot(*_break_wraps(t, rel[:, k], period), **_line_style(traj, colors, i))
    ax.axhline(0.0, color="black", linewidth=0.8, label="w* (the target)")
    fixed = order_fixed_since(traj)
    if fixed is not None and fixed > traj.t[0]:
        ax.axvline(fixed, color="0.35", linestyle=":", linewidth=1.5,
                   label=f"order fixed from t = {fixed:.4g} s")  # fmt: skip
    if period is not None:
        ax.set_ylim(-period / 2, period / 2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("w - w* [rad]" + (", wrapped" if period is not None else ""))
    ax.grid(True, alpha=0.3)
    return _finish(fig, traj, "w relative to the target w*", len(robots), [ax], cax)


@_quiet_overflow
def repulsion_figure(traj: Trajectory) -> Figure:
    """The repulsion term Kw D mu_i of each robot over time; on a symlog axis, linear over the
    range of the run's second half, when the start's spikes exceed that (:func:`spike_threshold`)."""
    fig, ax, cax, colors, rows, robots, t = _time_series(traj, (9.0, 4.5))
    rep = _shown(traj.repulsion[np.ix_(rows, robots)])
    for k, i in enumerate(robots):
        ax.plot(t, rep[:, k], **_line_style(traj, colors, i))
    linthresh = spike_threshold(t, rep)
    if linthresh is not None:
        from matplotlib.ticker import FormatStrFormatter, SymmetricalLogLocator

        ax.set_yscale("symlog", linthresh=linthresh, linscale=2.0)
        ax.yaxis.set_major_locator(
            SymmetricalLogLocator(base=10, linthresh=linthresh, subs=(1.0, 2.0, 5.0))
        )
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.axhspan(-linthresh, linthresh, color="0.5", alpha=0.06, linewidth=0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(
        "repulsion Kw D mu [rad/s]"
        + (f"\n(symlog: linear within ±{linthresh:.3g})" if linthresh is not None else "")
    )
    ax.grid(True, alpha=0.3)
    return _finish(fig, traj, "repulsion", len(robots), [ax], cax)


@_quiet_overflow
def gaps_figure(traj: Trajectory) -> Figure:
    """Each robot's distance in w to its nearest neighbour over time, in degrees, against
    d_opt (dashed) and the neighbourhood radius R (dotted); beside it, on a log axis, its
    distance from the equilibrium gap (:func:`gap_reference`). Rows are thinned to
    :data:`GAP_ROBOT_ROWS` robot-rows (at least :data:`MIN_GAP_ROWS` rows)."""
    n = traj.n_robots
    if n < 2:
        fig = _new_figure((9.0, 4.5))
        ax = fig.add_subplot()
        ax.text(0.5, 0.5, "one robot: no neighbours", ha="center", va="center",
                transform=ax.transAxes, fontsize="large")  # fmt: skip
        ax.set_axis_off()
        return _finish(fig, traj, "nearest-neighbour gaps", None)
    fig = _new_figure((13.0, 4.5))
    grid, cax = _data_grid(fig, traj, 1, 2)
    ax, err_ax = grid[0]
    colors = robot_colors(traj)
    rows = thin_rows(len(traj), min(MAX_POINTS, max(MIN_GAP_ROWS, GAP_ROBOT_ROWS // n)))
    robots = shown_robots(traj)
    t = traj.t[rows]
    near = nearest_gap(traj.w[rows], traj.period)[:, robots]
    gaps = _shown(np.degrees(near))
    ref, ref_name = gap_reference(traj)
    err = _positive(np.degrees(np.abs(near - ref[robots])))
    for k, i in enumerate(robots):
        style = _line_style(traj, colors, i)
        ax.plot(t, gaps[:, k], **style)
        err_ax.plot(t, err[:, k], **style)
    sp = traj.scenario.spacing
    ax.axhline(np.degrees(sp.d_opt), color="black", linestyle="--", linewidth=1.2, label="d_opt")
    if sp.R is not None:
        ax.axhline(np.degrees(sp.R), color="gray", linestyle=":", linewidth=1.5, label="R")
    ax.set_ylabel("nearest-neighbour gap in w [deg]")
    err_ax.set_yscale("log")
    err_ax.set_ylabel(f"|gap - {ref_name}| [deg]")
    for a in (ax, err_ax):
        a.set_xlabel("time [s]")
        a.grid(True, alpha=0.3)
    err_ax.grid(True, which="minor", alpha=0.1)
    if ref_name == "final gap" and not _gaps_settled(traj, ref):
        err_ax.text(0.02, 0.02, "gaps still changing at the end: the final gaps are no "
                    "equilibrium", transform=err_ax.transAxes, fontsize="small", color="0.3")  # fmt: skip
    return _finish(fig, traj, "nearest-neighbour gaps", len(robots), [ax, err_ax], cax)


def _gaps_settled(traj: Trajectory, final: np.ndarray, tail: float = 0.2) -> bool:
    """Whether every nearest gap at the start of the last ``tail`` of rows is within 2% of
    d_opt of its final value (``final``; the tolerance of :func:`platoon.metrics.summary`)."""
    first_tail = min(len(traj) - 1, int(len(traj) * (1 - tail)))
    then = nearest_gap(traj.w[first_tail : first_tail + 1], traj.period)[0]
    return bool(np.all(np.abs(then - final) <= 0.02 * traj.scenario.spacing.d_opt))


@_quiet_overflow
def path_error_figure(traj: Trajectory) -> Figure:
    """The distance to the path |x - f(w)| of each robot over time on a log axis (thin lines)
    and its median over all robots (bold black)."""
    n = traj.n_robots
    fig, ax, cax, colors, rows, robots, t = _time_series(traj, (9.0, 4.8))
    err = _positive(norm(traj.path_error[np.ix_(rows, robots)], axis=2))
    for k, i in enumerate(robots):
        style = _line_style(traj, colors, i)
        style["linewidth"] = min(style["linewidth"], 0.9)
        ax.plot(t, err[:, k], **style)
    median = median_path_error(traj, rows)
    ax.plot(t, _positive(median), color="black", linewidth=2.4, zorder=3,
            label=f"median of {n} robots (final {median[-1]:.3g} m)")  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to the path |x - f(w)| [m]")
    ax.grid(True, alpha=0.3)
    ax.grid(True, which="minor", alpha=0.1)
    return _finish(fig, traj, "path error", len(robots), [ax], cax, lines=True)


FIGURES: dict[str, Callable[[Trajectory], Figure]] = {
    "paths": paths_figure,
    "w": w_figure,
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


def _poses(traj: Trajectory) -> np.ndarray:
    """The robots' poses (S, N, 3) as drawn: the recorded ones, or positions with heading 0."""
    pose = (
        traj.pose
        if traj.pose is not None
        else np.concatenate([traj.x, np.zeros((*traj.x.shape[:2], 1))], axis=2)
    )
    return _shown(pose)


@_quiet_overflow
def world_figure(traj: Trajectory) -> Figure:
    """The world of a robot run: obstacles, the desired path, each robot's path with its start
    and end pose, and a cross where a robot collided."""
    mode = traj.scenario.robot_mode
    fig = _new_figure((8.0, 6.5))
    grid, cax = _data_grid(fig, traj, 1, 1)
    ax = grid[0][0]
    _obstacle_patches(ax, mode.obstacles if mode is not None else ())
    path = _desired_path(traj)
    ax.plot(path[:, 0], path[:, 1], "k--", linewidth=1.0, label="desired path", zorder=3)
    rows = thin_rows(len(traj))
    pose = _poses(traj)
    colors = robot_colors(traj)
    robots = shown_robots(traj)
    for i in robots:
        ax.plot(pose[rows, i, 0], pose[rows, i, 1], zorder=2, **_line_style(traj, colors, i))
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
    return _finish(fig, traj, "world", len(robots), [ax], cax)


def _body_outline(body: Body, x: float, y: float, th: float) -> np.ndarray:
    """The outline (K, 2) of a robot's body at pose (x, y, th): a box's corners (the first edge
    along the heading) or a disc's polygon (48 points)."""
    if body.type == "disc":
        radius = float(body.radius or 0.0)
        a = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
        return np.column_stack([x + radius * np.cos(a), y + radius * np.sin(a)])
    hx, hy = (0.5 * float(v) for v in body.size or (0.0, 0.0))
    c, s_ = math.cos(th), math.sin(th)
    local = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)])
    return np.column_stack([x + c * local[:, 0] - s_ * local[:, 1],
                            y + s_ * local[:, 0] + c * local[:, 1]])  # fmt: skip


@_quiet_overflow
def scan_figure(traj: Trajectory, row: int = -1) -> Figure:
    """One recorded laser scan of every robot (the last by default) over the obstacles: each
    robot's body at its pose (patches with gid ``"body"``), its heading (an arrow, gid
    ``"heading"``), its field of view (a translucent fan from the laser through every beam's
    end, out to the hits or, for beams that saw nothing, to the farthest hit of the scan, gid
    ``"fov"``) and the hit points."""
    from matplotlib.patches import FancyArrow
    from matplotlib.patches import Polygon as PolyPatch

    mode = traj.scenario.robot_mode
    fig = _new_figure((8.0, 6.5))
    grid, cax = _data_grid(fig, traj, 1, 1)
    ax = grid[0][0]
    _obstacle_patches(ax, mode.obstacles if mode is not None else ())
    laser = mode.laser if mode is not None else None
    scan, scan_t, poses = traj.scan, traj.scan_t, traj.pose
    if scan is None or scan_t is None or poses is None or len(scan_t) == 0 or laser is None:
        ax.text(
            0.5,
            0.5,
            "no scans recorded (laser.record_scan_every = 0)",
            ha="center",
            transform=ax.transAxes,
        )
        return _finish(fig, traj, "laser scan", None, (), cax)
    assert mode is not None  # a laser means a robot run
    body = mode.robot.body
    t = float(scan_t[row])
    k = int(np.clip(np.searchsorted(traj.t, t), 0, len(traj) - 1))
    samples = scan.shape[2]
    rel = (
        np.zeros(1)
        if samples == 1
        else -0.5 * laser.fov + np.arange(samples) * laser.fov / (samples - 1)
    )
    robots = shown_robots(traj)
    ranges = scan[row][robots].astype(np.float64)
    hits = ranges < laser.range_max
    reach = float(ranges[hits].max()) if hits.any() else min(laser.range_max, 2.0)
    size = 2 * float(body.radius or 0.0) if body.type == "disc" else max(body.size or (0.0,))
    colors = robot_colors(traj)
    for j, i in enumerate(robots):
        x, y, th = (float(v) for v in _shown(poses[k, i]))
        mx, my, mth = laser.mount
        ox = x + math.cos(th) * mx - math.sin(th) * my
        oy = y + math.sin(th) * mx + math.cos(th) * my
        r, hit = ranges[j], hits[j]
        a = th + mth + rel
        fan = np.where(hit, r, reach)
        fov = np.vstack([[ox, oy], np.column_stack([ox + fan * np.cos(a), oy + fan * np.sin(a)])])
        ax.add_patch(PolyPatch(fov, closed=True, facecolor=colors[i], alpha=0.12,
                               edgecolor="none", zorder=1.5, gid="fov"))  # fmt: skip
        ax.plot(ox + r[hit] * np.cos(a[hit]), oy + r[hit] * np.sin(a[hit]), ".",
                markersize=1.5, color=colors[i], zorder=2)  # fmt: skip
        ax.add_patch(PolyPatch(_body_outline(body, x, y, th), closed=True, facecolor=colors[i],
                               edgecolor="black", linewidth=0.8, zorder=4, gid="body",
                               label=f"robot {i}" if _few(traj) else None))  # fmt: skip
        length = 1.5 * size
        ax.add_patch(FancyArrow(x, y, length * math.cos(th), length * math.sin(th),
                                width=0.12 * size, head_width=0.5 * size, head_length=0.5 * size,
                                length_includes_head=True, color="black", zorder=5,
                                gid="heading"))  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    what = f"laser scan at t = {t:.1f} s ({math.degrees(laser.fov):.0f} deg field of view)"
    return _finish(fig, traj, what, len(robots), [ax], cax)


def figures_of(traj: Trajectory) -> dict[str, Callable[[Trajectory], Figure]]:
    """The figures a run gets, by file name without ``.png``: :data:`FIGURES`, and for robot
    runs ``world`` and (when scans were recorded) ``scan``."""
    figures = dict(FIGURES)
    if traj.pose is not None:
        figures["world"] = world_figure
        if traj.scan is not None and len(traj.scan):
            figures["scan"] = scan_figure
    return figures


def save_figures(traj: Trajectory, directory: str | Path) -> list[Path]:
    """Writes ``paths.png``, ``w.png``, ``repulsion.png``, ``gaps.png`` and ``path_error.png``
    into ``directory`` (created if needed), and for robot runs ``world.png`` and (when scans
    were recorded) ``scan.png``; returns their paths. A failed write (a full disk) raises
    :class:`platoon.SimulationError` naming the file and leaves no half file."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise write_error(d, e) from e
    out = []
    for name, make in figures_of(traj).items():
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


# --------------------------------------------------------------------------- sweeps

#: Metrics computed from a sweep's columns: the fraction of rollouts that converged.
DERIVED_METRICS = ("converged",)
#: Labels of the summary columns in sweep figures.
METRIC_LABELS = {
    "converged_at": "convergence time [s] (median)",
    "converged": "fraction converged",
    "order_settled": "fraction ordered",
    "max_gap_error": "final spacing error |gap - d_opt| [rad] (median)",
    "final_path_error": "final path error [m] (median)",
    "tail_path_error": "tail path error [m] (median)",
    "final_gap_min": "smallest final gap [rad] (median)",
    "final_gap_max": "largest final gap [rad] (median)",
    "w_rate": "rate of w [rad/s] (median)",
    "min_w_gap": "smallest gap in w over the run [rad] (median)",
    "rate_error": "rate error |dw/dt - s| [rad/s] (median)",
    "path_pass": "fraction: path convergence [1] holds",
    "rate_pass": "fraction: equal rates [2] hold",
    "spacing_pass": "fraction: gaps in (r, R) [3] hold",
    "separation_pass": "fraction: separation in w > r [4] holds",
    "separation_top_pass": "fraction: separation in w > r_top holds",
    "order_pass": "fraction: order kept",
}
#: Cells of a heat map get their value written in them up to this many cells.
ANNOTATE_CELLS = 150


def _sweep_columns(table: Any) -> dict[str, np.ndarray]:
    """A sweep's table as numpy columns: a pyarrow Table, a pandas DataFrame, a mapping of
    arrays, a :class:`platoon.sweeps.SweepResult` or a sweep directory."""
    if isinstance(table, (str, Path)):
        from .sweeps import read_table

        table = read_table(table)
    if hasattr(table, "table") and callable(table.table) and hasattr(table, "out"):
        table = table.table()
    if hasattr(table, "column_names") and hasattr(table, "column"):  # pyarrow
        return {n: table.column(n).to_numpy() for n in table.column_names}
    if hasattr(table, "columns") and hasattr(table, "to_numpy"):  # pandas
        return {str(n): table[n].to_numpy() for n in table.columns}
    if isinstance(table, dict):
        return {str(k): np.asarray(v) for k, v in table.items()}
    raise TypeError(
        "sweep_figure() takes a pyarrow Table, a pandas DataFrame, a dict of arrays, a "
        f"SweepResult or a sweep directory, not {type(table).__name__}"
    )


def _metric_values(cols: dict[str, np.ndarray], metric: str) -> tuple[np.ndarray, str]:
    """The values a cell aggregates, and how: ``mean`` for fractions, else ``median``."""
    from .errors import ConfigError

    if metric == "converged":
        return np.isfinite(cols["converged_at"]).astype(float), "mean"
    if metric not in cols:
        raise ConfigError("metric", f"unknown column {metric!r}{_suggest_col(metric, cols)}")
    v = cols[metric]
    if v.dtype == np.bool_:
        return v.astype(float), "mean"
    if v.dtype == object:  # a pass/fail column with checks that did not apply (None)
        return np.array([np.nan if x is None else float(x) for x in v]), "mean"
    v = v.astype(float)
    if metric == "converged_at":  # not converged: later than any time, so medians stay honest
        v = np.where(np.isnan(v), np.inf, v)
    return v, "median"


def _suggest_col(name: str, cols: dict[str, np.ndarray]) -> str:
    from .config import _suggest

    return _suggest(name, [*cols, *DERIVED_METRICS])


def _groups(keys: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """The distinct values of each key column and each row's cell index (row-major)."""
    uniq, inv = [], []
    for k in keys:
        u, i = np.unique(k, return_inverse=True)
        uniq.append(u)
        inv.append(i.reshape(-1))
    cell = np.ravel_multi_index(inv, [len(u) for u in uniq]) if keys else np.zeros(0, int)
    return uniq, cell


def _cell_stats(values: np.ndarray, cell: np.ndarray, cells: int, how: str) -> np.ndarray:
    """``how`` (mean or median) of ``values`` per cell, NaN for empty cells; medians of
    cells that are mostly infinite (not converged) are inf."""
    out = np.full(cells, np.nan)
    order = np.argsort(cell, kind="stable")
    sc, sv = cell[order], values[order]
    bounds = np.searchsorted(sc, np.arange(cells + 1))
    for c in range(cells):
        part = sv[bounds[c] : bounds[c + 1]]
        if how == "mean":
            part = part[~np.isnan(part)]  # checks that did not apply
        if part.size:
            out[c] = part.mean() if how == "mean" else np.median(part)
    return out


def _fmt_cell(v: float) -> str:
    if not np.isfinite(v):
        return "n.c." if v > 0 else ""
    return f"{v:.2g}" if abs(v) < 0.01 or abs(v) >= 1000 else f"{v:.3g}"


@_quiet_overflow
def sweep_figure(
    table: Any,
    x: str,
    y: str | None = None,
    metric: str | Sequence[str] = "converged_at",
    *,
    facet: str | None = None,
    title: str | None = None,
) -> Figure:
    """A sweep's figure: heat maps of ``metric`` (one or several columns) over the axes ``x``
    and ``y``, each cell the median over the rollouts that share its values (the seeds; the
    mean for fractions: ``order_settled``, ``converged``), or with ``y`` None, lines of the
    median against ``x`` with the spread over the other rollouts (25-75% band, 5-95% lighter).
    ``facet``: one row of panels per value (lines: one line per value). Convergence times of
    cells where most rollouts did not converge read ``n.c.``. ``table``: a pyarrow Table, a
    pandas DataFrame, a dict of arrays, a SweepResult or a sweep directory."""
    from .errors import ConfigError

    cols = _sweep_columns(table)
    metrics = [metric] if isinstance(metric, str) else list(metric)
    for name, what in ((x, "x"), (y, "y"), (facet, "facet")):
        if name is not None and name not in cols:
            raise ConfigError(what, f"unknown column {name!r}{_suggest_col(name, cols)}")
    if not metrics:
        raise ConfigError("metric", "needs at least one column")
    vals = {m: _metric_values(cols, m) for m in metrics}
    facets = [None] if facet is None else list(np.unique(cols[facet]))
    if y is None:
        fig = _new_figure((5.2 * len(metrics), 3.8))
        axes = [fig.add_subplot(1, len(metrics), i + 1) for i in range(len(metrics))]
        for ax, m in zip(axes, metrics, strict=True):
            v, how = vals[m]
            for k, f in enumerate(facets):
                rows = np.ones(len(v), bool) if facet is None else cols[facet] == f
                (xs,), cell = _groups([cols[x][rows]])
                med = _cell_stats(v[rows], cell, len(xs), how)
                color = f"C{k}"
                label = None if f is None else f"{facet} = {f}"
                ax.plot(xs, np.where(np.isfinite(med), med, np.nan), "-o", ms=3, color=color,
                        label=label)  # fmt: skip
                if how == "median":
                    for lo, hi, alpha in ((25, 75, 0.3), (5, 95, 0.12)):
                        band = np.array(
                            [np.percentile(v[rows][cell == c], [lo, hi]) for c in range(len(xs))]
                        )
                        band = np.where(np.isfinite(band), band, np.nan)
                        ax.fill_between(xs, band[:, 0], band[:, 1], color=color, alpha=alpha,
                                        lw=0)  # fmt: skip
            ax.set_xlabel(x)
            ax.set_ylabel(METRIC_LABELS.get(m, m).replace(" (median)", ""))
            if how == "median":
                pos = v[np.isfinite(v) & (v > 0)]
                if pos.size and pos.max() > 100 * pos.min():
                    ax.set_yscale("log")
            ax.grid(alpha=0.3)
            if facet is not None:
                ax.legend(fontsize="small")
        fig.suptitle(title or f"median and spread (25-75%, 5-95%) over the other axes vs {x}")
        fig.tight_layout()
        return fig
    fig = _new_figure((4.6 * len(metrics), 3.6 * len(facets)))
    for r, f in enumerate(facets):
        rows = np.ones(len(cols[x]), bool) if facet is None else cols[facet] == f
        (xs, ys), cell = _groups([cols[y][rows], cols[x][rows]])
        for c, m in enumerate(metrics):
            ax = fig.add_subplot(len(facets), len(metrics), r * len(metrics) + c + 1)
            v, how = vals[m]
            grid = _cell_stats(v[rows], cell, len(xs) * len(ys), how).reshape(len(xs), len(ys))
            shown = np.where(np.isfinite(grid), grid, np.nan)
            finite = shown[np.isfinite(shown)]
            from matplotlib.colors import LogNorm

            norm: Any = Normalize(0.0, 1.0) if how == "mean" else None
            if (
                how == "median"
                and finite.size
                and (finite > 0).all()
                and finite.max() > 30 * finite.min()
            ):
                norm = LogNorm(finite.min(), finite.max())
            cmap = _CMAP if how == "median" else "cividis"
            im = ax.imshow(shown, origin="lower", aspect="auto", cmap=cmap, norm=norm,
                           interpolation="nearest")  # fmt: skip
            nc = np.isinf(grid)
            if nc.any():
                ax.imshow(np.where(nc, 1.0, np.nan), origin="lower", aspect="auto",
                          cmap="Greys", vmin=0, vmax=2.5, interpolation="nearest")  # fmt: skip
            if grid.size <= ANNOTATE_CELLS:
                for (iy, ix), val in np.ndenumerate(grid):
                    ax.text(ix, iy, _fmt_cell(val), ha="center", va="center", fontsize=6,
                            color="w" if np.isfinite(val) else "k")  # fmt: skip
            ax.set_xticks(range(len(ys)), [f"{t:.3g}" if isinstance(t, float) else str(t)
                                           for t in ys], fontsize=7, rotation=45)  # fmt: skip
            ax.set_yticks(range(len(xs)), [f"{t:.3g}" if isinstance(t, float) else str(t)
                                           for t in xs], fontsize=7)  # fmt: skip
            ax.set_xlabel(x)
            ax.set_ylabel(y)
            label = METRIC_LABELS.get(m, m)
            ax.set_title(label if f is None else f"{facet} = {f}: {label}", fontsize=8)
            fig.colorbar(im, ax=ax)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def save_sweep_figures(
    out: str | Path,
    *,
    x: str | None = None,
    y: str | None = None,
    facet: str | None = None,
    metrics: Sequence[str] | None = None,
) -> list[Path]:
    """Writes a sweep directory's figures into ``out/figures/`` (one PNG per metric, and
    ``study.png`` with them all): the axes and metrics of the sweep's ``[plot]`` table, or
    chosen from its axes (the first two with more than one value, robots.seed left for the
    spread, a third small one as the facet)."""
    from .sweeps import read_manifest, read_table

    m = read_manifest(out)
    spec = m.get("plot", {})
    axes = [n for n in m["order"] if n != "robots.seed" and m["axes"][n]["size"] > 1]
    x = x or spec.get("x") or (axes[0] if axes else "rollout")
    rest = [a for a in axes if a != x]
    y = y if y is not None else spec.get("y") or (rest[0] if rest else None)
    rest = [a for a in rest if a != y]
    if facet is None:
        facet = spec.get("facet") or (rest[0] if rest and m["axes"][rest[0]]["size"] <= 4 else None)
    metrics = list(metrics or spec.get("metrics") or ["converged_at", "max_gap_error"])
    table = read_table(out)
    d = Path(out) / "figures"
    try:
        d.mkdir(exist_ok=True)
    except OSError as e:
        raise write_error(d, e) from e
    written = []
    named = [(f"{mm}.png", [mm]) for mm in metrics]
    if len(metrics) > 1:
        named.append(("study.png", metrics))
    for name, ms in named:
        fig = sweep_figure(table, x, y, ms, facet=facet, title=m.get("description") or None)
        try:
            p = d / name
            with atomic_write(p) as fh:
                fig.savefig(fh, dpi=DPI, format="png")
            written.append(p)
        finally:
            fig.clear()
    return written


# --------------------------------------------------------------------------- equilibrium


def equilibrium_figure(traj: Trajectory, eq: Any = None) -> Figure:
    """Predicted against simulated gaps: the ordered equilibrium's gaps
    (:func:`platoon.equilibrium`, solved for ``traj``'s scenario unless ``eq`` is given) and
    the run's final recorded gaps (:func:`platoon.metrics.sorted_gaps`), in platoon order, in
    degrees, with d_opt dashed; beside them |simulated - predicted| on a log axis."""
    from .equilibria import equilibrium
    from .metrics import sorted_gaps

    eq = equilibrium(traj.scenario) if eq is None else eq
    d_opt = traj.scenario.spacing.d_opt
    sim = sorted_gaps(traj.w[-1], traj.period)
    pred = np.asarray(eq.gaps)
    fig = _new_figure((12.0, 4.5))
    ax, err_ax = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    k = np.arange(1, len(pred) + 1)
    ax.plot(k, np.degrees(pred), "o-", color="C0", label=f"equilibrium ({eq.design})")
    if len(sim) == len(pred):
        # The same gaps may be listed from either end (a mirror image): match the nearer.
        flip = np.abs(sim[::-1] - pred).max() < np.abs(sim - pred).max()
        sim = sim[::-1] if flip else sim
        ax.plot(k, np.degrees(sim), "x", color="C3", markersize=9, label="simulated (final row)")
        err = _positive(np.degrees(np.abs(sim - pred)))
        err_ax.semilogy(k, err, "s", color="C3")
        err_ax.set_title(
            f"max {np.nanmax(np.degrees(np.abs(sim - pred))):.3g} deg", fontsize="small"
        )
    ax.axhline(np.degrees(d_opt), color="black", linestyle="--", linewidth=1.2, label="d_opt")
    ax.set_xlabel("gap (platoon order)")
    ax.set_ylabel("gap in w [deg]")
    err_ax.set_xlabel("gap (platoon order)")
    err_ax.set_ylabel("|simulated - predicted| [deg]")
    # Gaps equal to within rounding would get an offset axis (1e-11 + 3e1): a degree either
    # side of the gaps at least, plain numbers, and whole gap numbers along x.
    shown = np.degrees(np.concatenate([pred, sim, [d_opt]]))
    lo, hi = float(np.nanmin(shown)), float(np.nanmax(shown))
    pad = max(1.0, 0.1 * (hi - lo))
    ax.set_ylim(lo - pad, hi + pad)
    ax.ticklabel_format(axis="y", useOffset=False)
    for a in (ax, err_ax):
        a.grid(True, alpha=0.3)
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize="small")
    ring = ", closed ring" if eq.closed_ring else ""
    stable = "stable" if eq.stable else "NOT stable"
    off = f"{np.degrees(eq.d_opt_error):.3g} deg from d_opt"
    fig.suptitle(_title(traj, f"equilibrium gaps ({stable}{ring}; {off})"))
    fig.tight_layout()
    return fig


def save_equilibrium_figure(traj: Trajectory, directory: str | Path) -> list[Path]:
    """Writes ``equilibrium.png`` (:func:`equilibrium_figure`) into ``directory`` for a
    point-robot run of 2 to ``metrics.EQUILIBRIUM_ROBOTS`` robots whose equilibrium is found;
    returns the files written (none otherwise)."""
    from .metrics import equilibrium_of

    eq = equilibrium_of(traj)
    if eq is None:
        return []
    fig = equilibrium_figure(traj, eq)
    p = Path(directory) / "equilibrium.png"
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"), atomic_write(p) as fh:
            fig.savefig(fh, dpi=DPI, format="png")
    finally:
        fig.clear()
    return [p]
