"""The figures: what each one draws (lines, data, labels, legends), thinning, and the PNG files."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

import platoon
from platoon import plot
from platoon.metrics import nearest_gap

TAU = 2 * math.pi


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def traj2() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("reference-circle-3"))


@pytest.fixture(scope="module")
def traj3() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("knot-3d"))


@pytest.fixture(scope="module")
def traj_open() -> platoon.Trajectory:
    sc = platoon.Scenario.from_dict(
        {
            "name": "line-open",
            "steps": 200,
            "dt": 0.05,
            "path": {"type": "line", "point": [0.0, 1.0], "direction": [1.0, 0.5]},
            "spacing": {"d_opt": 0.5, "r": 0.25, "r_top": 0.05},
            "robots": {"x": [[0.0, 0.0], [1.0, 2.0], [-1.0, 1.0]], "w": [0.0, 1.0, 2.0]},
        }
    )
    return platoon.simulate(sc)


@pytest.fixture(scope="module")
def traj_long() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("reference-circle-2"), steps=20000)


def _synthetic(n: int, rows: int = 60) -> platoon.Trajectory:
    """A trajectory of ``n`` robots on the circle-11 path with made-up (but valid) arrays."""
    base = platoon.simulate(platoon.load_scenario("circle-11"), steps=rows - 1)
    rng = np.random.default_rng(1)
    w0 = np.linspace(-math.pi, math.pi, n, endpoint=False)
    w = w0[None, :] + 0.01 * np.arange(rows)[:, None]
    w = (w + math.pi) % TAU - math.pi
    f = base.scenario.path.eval(w.ravel())[0].reshape(rows, n, 2)
    err = rng.normal(0.0, 0.05, (rows, n, 2))
    return dataclasses.replace(
        base, x=f + err, w=w, repulsion=rng.normal(0.0, 1.0, (rows, n)), path_error=err
    )


def _robot_lines(ax) -> list:
    return [ln for ln in ax.get_lines() if ln.get_label().startswith("robot ")]


def _legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None, "expected a legend"
    return [t.get_text() for t in leg.get_texts()]


def _dashed(ax) -> list:
    return [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]


ALL_FIGURES = [plot.paths_figure, plot.repulsion_figure, plot.gaps_figure, plot.path_error_figure]


# --------------------------------------------------------------------------- every figure


@pytest.mark.parametrize("make", ALL_FIGURES, ids=lambda f: f.__name__)
@pytest.mark.parametrize("which", ["traj2", "traj3"])
def test_every_figure_is_a_titled_figure(make, which, request):
    traj = request.getfixturevalue(which)
    fig = make(traj)
    assert isinstance(fig, Figure)
    assert traj.scenario.name in fig.get_suptitle()
    assert fig.get_layout_engine() is not None or fig.get_tight_layout() is not None


# --------------------------------------------------------------------------- paths


def test_paths_figure_2d(traj2):
    fig = plot.paths_figure(traj2)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.name == "rectilinear"
    assert "[m]" in ax.get_xlabel() and ax.get_xlabel().startswith("x")
    assert "[m]" in ax.get_ylabel() and ax.get_ylabel().startswith("y")
    assert ax.get_aspect() == 1.0
    n = traj2.n_robots
    assert len(ax.get_lines()) == n + 1  # one per robot + the desired path
    robots = _robot_lines(ax)
    assert [ln.get_label() for ln in robots] == [f"robot {i}" for i in range(n)]
    for i, ln in enumerate(robots):
        xy = np.asarray(ln.get_xydata())
        np.testing.assert_allclose(xy[0], traj2.x[0, i])
        np.testing.assert_allclose(xy[-1], traj2.x[-1, i])
    (desired,) = _dashed(ax)
    assert desired.get_color() in ("black", "k", (0.0, 0.0, 0.0, 1.0))
    xy = np.asarray(desired.get_xydata())
    assert len(xy) >= 1000
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), 1.8, atol=1e-9, rtol=0)
    # One whole period: closed, and every direction around the circle is covered.
    np.testing.assert_allclose(xy[0], xy[-1], atol=1e-9)
    angles = np.sort(np.arctan2(xy[:, 1], xy[:, 0]))
    assert np.max(np.diff(angles)) < 0.01
    texts = _legend_texts(ax)
    assert all(f"robot {i}" in texts for i in range(n))
    assert {"desired path", "start", "end"} <= set(texts)
    # Start (open) and end (filled) markers of every robot.
    starts, ends = ax.collections
    np.testing.assert_allclose(starts.get_offsets(), traj2.x[0])
    np.testing.assert_allclose(ends.get_offsets(), traj2.x[-1])
    assert len(starts.get_facecolors()) == 0 or np.all(starts.get_facecolors()[:, 3] == 0)


def test_paths_figure_3d(traj3):
    fig = plot.paths_figure(traj3)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.name == "3d"
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    assert ax.get_zlabel() == "z [m]"
    n = traj3.n_robots
    assert len(ax.get_lines()) == n + 1
    robots = _robot_lines(ax)
    assert len(robots) == n
    for i, ln in enumerate(robots):
        xs, ys, zs = ln.get_data_3d()
        np.testing.assert_allclose([xs[-1], ys[-1], zs[-1]], traj3.x[-1, i])
    (desired,) = _dashed(ax)
    pts = np.column_stack(desired.get_data_3d())
    assert pts.shape[1] == 3 and len(pts) >= 1000
    # Every point of the dashed line lies on the knot: near a dense sampling of f.
    dense = traj3.scenario.path.eval(np.linspace(0, TAU, 8001))[0]
    nearest = np.concatenate(
        [
            np.sqrt(((chunk[:, None, :] - dense[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
            for chunk in np.array_split(pts, 10)
        ]
    )
    assert nearest.max() < 5e-3
    texts = _legend_texts(ax)
    assert all(f"robot {i}" in texts for i in range(n))


def test_paths_figure_open_path_covers_visited_w(traj_open):
    fig = plot.paths_figure(traj_open)
    ax = fig.axes[0]
    (desired,) = _dashed(ax)
    xy = np.asarray(desired.get_xydata())
    point, direction = np.array([0.0, 1.0]), np.array([1.0, 0.5])
    # On the line f = point + w direction, so w = (xy - point) . direction / |direction|^2 ...
    w = (xy - point) @ direction / (direction @ direction)
    np.testing.assert_allclose(xy, point + w[:, None] * direction, atol=1e-9)
    # ... over the robots' range of w with a margin on both sides, but not absurdly far.
    lo, hi = traj_open.w.min(), traj_open.w.max()
    assert w.min() < lo and w.max() > hi
    assert w.max() - w.min() < 2 * (hi - lo)


# --------------------------------------------------------------------------- repulsion


@pytest.mark.parametrize("which", ["traj2", "traj3"])
def test_repulsion_figure(which, request):
    traj = request.getfixturevalue(which)
    fig = plot.repulsion_figure(traj)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time [s]"
    assert "repulsion" in ax.get_ylabel() and "[rad/s]" in ax.get_ylabel()
    lines = ax.get_lines()
    assert len(lines) == traj.n_robots
    for i, ln in enumerate(lines):
        assert ln.get_label() == f"robot {i}"
        np.testing.assert_array_equal(ln.get_xdata(), traj.t)
        np.testing.assert_array_equal(ln.get_ydata(), traj.repulsion[:, i])
    assert _legend_texts(ax) == [f"robot {i}" for i in range(traj.n_robots)]


# --------------------------------------------------------------------------- gaps


def test_gaps_figure(traj2):
    fig = plot.gaps_figure(traj2)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time [s]"
    assert "gap" in ax.get_ylabel() and "[deg]" in ax.get_ylabel()
    n = traj2.n_robots
    assert len(ax.get_lines()) == n + 2  # robots + d_opt + R
    expected = np.degrees(nearest_gap(traj2.w, traj2.period))
    for i, ln in enumerate(_robot_lines(ax)):
        assert ln.get_label() == f"robot {i}"
        np.testing.assert_allclose(ln.get_ydata(), expected[:, i], rtol=1e-12)
    by_label = {ln.get_label(): ln for ln in ax.get_lines()}
    d_opt, r_big = by_label["d_opt"], by_label["R"]
    assert d_opt.get_linestyle() == "--"
    np.testing.assert_allclose(d_opt.get_ydata(), 30.0)  # d_opt_deg = 30 in the scenario
    assert r_big.get_linestyle() == ":"
    np.testing.assert_allclose(r_big.get_ydata(), math.degrees(traj2.scenario.spacing.R))
    texts = _legend_texts(ax)
    assert [f"robot {i}" for i in range(n)] == texts[:n]
    assert {"d_opt", "R"} <= set(texts)


def test_gaps_figure_3d_run(traj3):
    ax = plot.gaps_figure(traj3).axes[0]
    assert len(_robot_lines(ax)) == traj3.n_robots
    d_opt = next(ln for ln in ax.get_lines() if ln.get_label() == "d_opt")
    np.testing.assert_allclose(d_opt.get_ydata(), 20.0)  # knot-3d: d_opt_deg = 20


def test_gaps_figure_one_robot(traj2):
    one = dataclasses.replace(
        traj2,
        x=traj2.x[:, :1],
        w=traj2.w[:, :1],
        repulsion=traj2.repulsion[:, :1],
        path_error=traj2.path_error[:, :1],
    )
    fig = plot.gaps_figure(one)
    assert isinstance(fig, Figure)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "one robot: no neighbours" in texts
    assert not any(ax.get_lines() for ax in fig.axes)


# --------------------------------------------------------------------------- path error


@pytest.mark.parametrize("which", ["traj2", "traj3"])
def test_path_error_figure(which, request):
    traj = request.getfixturevalue(which)
    fig = plot.path_error_figure(traj)
    dim, n = traj.dim, traj.n_robots
    assert len(fig.axes) == dim
    names = "xyz"
    for j, ax in enumerate(fig.axes):
        assert ax.get_ylabel() == f"error in {names[j]} [m]"
        lines = ax.get_lines()
        assert len(lines) == n
        for i, ln in enumerate(lines):
            np.testing.assert_array_equal(ln.get_ydata(), traj.path_error[:, i, j])
        assert ax.get_shared_x_axes().joined(ax, fig.axes[0])
    assert fig.axes[-1].get_xlabel() == "time [s]"
    # Stacked top to bottom in axis order.
    tops = [ax.get_position().y0 for ax in fig.axes]
    assert tops == sorted(tops, reverse=True)
    # The per-robot legend appears once.
    assert _legend_texts(fig.axes[0]) == [f"robot {i}" for i in range(n)]
    assert all(ax.get_legend() is None for ax in fig.axes[1:])


# --------------------------------------------------------------------------- size limits


def test_thin_rows():
    for rows, cap in [
        (1, 5000),
        (5000, 5000),
        (5001, 5000),
        (20001, 5000),
        (123457, 5000),
        (10, 3),
    ]:
        idx = plot.thin_rows(rows, cap)
        assert len(idx) <= cap
        assert idx[0] == 0 and idx[-1] == rows - 1
        assert np.all(np.diff(idx) > 0)
        steps = np.diff(idx[:-1])
        assert steps.size == 0 or np.all(steps == steps[0])
        if rows <= cap:
            np.testing.assert_array_equal(idx, np.arange(rows))
        else:
            assert len(idx) > cap // 2  # thinned, not decimated to nothing


def test_long_run_is_thinned_but_keeps_the_final_row(traj_long):
    assert len(traj_long) == 20001
    for make in ALL_FIGURES:
        fig = make(traj_long)
        for ax in fig.axes:
            for ln in _robot_lines(ax):
                i = int(ln.get_label().split()[1])
                if make is plot.paths_figure:
                    xy = np.asarray(ln.get_xydata())
                    assert 1000 < len(xy) <= 5000
                    np.testing.assert_array_equal(xy[-1], traj_long.x[-1, i])
                else:
                    x = np.asarray(ln.get_xdata())
                    assert 1000 < len(x) <= 5000
                    assert x[0] == traj_long.t[0] and x[-1] == traj_long.t[-1]
    rep = plot.repulsion_figure(traj_long).axes[0].get_lines()[1]
    assert rep.get_ydata()[-1] == traj_long.repulsion[-1, 1]


def test_many_robots_subset_and_colormap():
    traj = _synthetic(120)
    for make in ALL_FIGURES:
        fig = make(traj)
        assert "50 of 120 robots" in fig.get_suptitle()
        data_axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        colorbars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        assert len(colorbars) == 1, make.__name__
        for ax in data_axes:
            lines = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
            assert len(lines) == 50
            leg = ax.get_legend()
            texts = [t.get_text() for t in leg.get_texts()] if leg else []
            assert not any(t.startswith("robot ") for t in texts)
    # The paths figure still marks every robot's start and end.
    ax = plot.paths_figure(traj).axes[0]
    assert [len(c.get_offsets()) for c in ax.collections] == [120, 120]


def test_robot_legend_limit():
    assert plot.paths_figure(_synthetic(12)).axes[0].get_legend() is not None
    texts = _legend_texts(plot.repulsion_figure(_synthetic(12)).axes[0])
    assert texts == [f"robot {i}" for i in range(12)]
    assert plot.repulsion_figure(_synthetic(13)).axes[0].get_legend() is None


# --------------------------------------------------------------------------- files


def test_save_figures(traj2, tmp_path):
    out = tmp_path / "nested" / "figs"
    paths = plot.save_figures(traj2, out)
    assert [p.name for p in paths] == ["paths.png", "repulsion.png", "gaps.png", "path_error.png"]
    for p in paths:
        assert p.parent == out and p.is_file()
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 5000


def test_save_figures_3d(traj3, tmp_path):
    paths = plot.save_figures(traj3, tmp_path)
    assert len(paths) == 4
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_no_pyplot_state(traj2, tmp_path):
    """Importing and using the module neither imports pyplot nor leaves figures open."""
    code = (
        "import sys, platoon, platoon.plot as p;"
        "t = platoon.simulate(platoon.load_scenario('reference-circle-2'), steps=50);"
        f"p.save_figures(t, {str(tmp_path)!r});"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plot.save_figures(traj2, tmp_path)
    assert plt.get_fignums() == before
