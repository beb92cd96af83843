"""The figures: what each one draws (lines, data, scales, labels, legends, colour bars), thinning,
and the PNG files."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrow, Polygon

import platoon
from platoon import plot
from platoon.metrics import circular_order, nearest_gap, norm

TAU = 2 * math.pi


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def traj2() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("reference-circle-3"))


@pytest.fixture(scope="module")
def traj3() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("knot-3d"))


@pytest.fixture(scope="module")
def traj11() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("circle-11"))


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


@pytest.fixture(scope="module")
def traj_robots() -> platoon.Trajectory:
    """reference-robots-3 as built in (scans every 10th recorded row), shortened."""
    return platoon.simulate(platoon.load_scenario("reference-robots-3"), steps=1000)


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


def _by_label(ax, start: str):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith(start)]
    return line


def _legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None, "expected a legend"
    return [t.get_text() for t in leg.get_texts()]


def _all_legend_texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]


def _data_axes(fig) -> list:
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _colorbars(fig) -> list:
    return [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]


ALL_FIGURES = [
    plot.paths_figure,
    plot.w_figure,
    plot.repulsion_figure,
    plot.gaps_figure,
    plot.path_error_figure,
]
TIME_FIGURES = [plot.w_figure, plot.repulsion_figure, plot.gaps_figure, plot.path_error_figure]


# --------------------------------------------------------------------------- every figure


@pytest.mark.parametrize("make", ALL_FIGURES, ids=lambda f: f.__name__)
@pytest.mark.parametrize("which", ["traj2", "traj3", "traj_open"])
def test_every_figure_is_a_titled_figure(make, which, request):
    traj = request.getfixturevalue(which)
    fig = make(traj)
    assert isinstance(fig, Figure)
    assert traj.scenario.name in fig.get_suptitle()
    assert fig.get_layout_engine() is not None or fig.get_tight_layout() is not None


def test_few_robots_differ_in_line_style_too(traj2):
    """Lines lying on each other (robots 1 and 2 are each other's nearest neighbours, so their
    gap lines coincide) still show: each robot has its own line style as well as colour."""
    for make in TIME_FIGURES:
        for ax in _data_axes(make(traj2)):
            lines = _robot_lines(ax)
            if lines:
                assert len({ln.get_linestyle() for ln in lines}) == 3, make.__name__
                assert len({tuple(np.round(ln.get_color(), 6)) for ln in lines}) == 3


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
    desired = _by_label(ax, "desired path")
    assert desired.get_linestyle() == "--"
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
    pts = np.column_stack(_by_label(ax, "desired path").get_data_3d())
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
    xy = np.asarray(_by_label(fig.axes[0], "desired path").get_xydata())
    point, direction = np.array([0.0, 1.0]), np.array([1.0, 0.5])
    # On the line f = point + w direction, so w = (xy - point) . direction / |direction|^2 ...
    w = (xy - point) @ direction / (direction @ direction)
    np.testing.assert_allclose(xy, point + w[:, None] * direction, atol=1e-9)
    # ... over the robots' range of w with a margin on both sides, but not absurdly far.
    lo, hi = traj_open.w.min(), traj_open.w.max()
    assert w.min() < lo and w.max() > hi
    assert w.max() - w.min() < 2 * (hi - lo)


# --------------------------------------------------------------------------- w


def test_wrap_is_half_open_and_keeps_values_inside():
    p = TAU
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 1.0 + 4 * p, -1.0 - 2 * p, 1e6])
    got = plot.wrap(a, p)
    assert np.all(got > -math.pi) and np.all(got <= math.pi)
    np.testing.assert_allclose(got[:6], [0.0, math.pi, math.pi, math.pi, 1.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(np.cos(got), np.cos(a), atol=1e-9)
    np.testing.assert_array_equal(plot.wrap(a, None), a)


def test_w_figure_draws_the_wrapped_offsets_from_the_target(traj2):
    fig = plot.w_figure(traj2)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "time [s]"
    assert ax.get_ylabel().startswith("w - w* [rad]")
    assert ax.get_ylim() == pytest.approx((-math.pi, math.pi))
    expected = traj2.w - traj2.w_star[:, None]
    expected = math.pi - np.mod(math.pi - expected, TAU)  # (-pi, pi]
    lines = _robot_lines(ax)
    assert [ln.get_label() for ln in lines] == [f"robot {i}" for i in range(3)]
    for i, ln in enumerate(lines):
        y, x = np.asarray(ln.get_ydata()), np.asarray(ln.get_xdata())
        keep = ~np.isnan(y)
        np.testing.assert_allclose(y[keep], expected[:, i], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(x[keep], traj2.t)
        # A line breaks (a NaN) exactly where its wrapped value jumps across +-pi.
        assert (~keep).sum() == (np.abs(np.diff(expected[:, i])) > math.pi).sum()
    target = _by_label(ax, "w* (the target)")
    np.testing.assert_array_equal(target.get_ydata(), [0.0, 0.0])


def test_w_figure_breaks_lines_where_they_wrap():
    traj = _synthetic(20, rows=400)  # w advances 0.01 per row: robots cross the seam at +-pi
    ax = plot.w_figure(traj).axes[0]
    expected = plot.w_offsets(traj)
    broken = 0
    for ln in ax.get_lines():
        y = np.asarray(ln.get_ydata())
        if len(y) < 100:
            continue  # w* and the order line
        keep = ~np.isnan(y)
        assert np.all(np.abs(np.diff(y[keep][np.isfinite(y[keep])])) <= TAU)
        broken += (~keep).sum()
        finite = y[keep]
        assert np.all(finite > -math.pi - 1e-12) and np.all(finite <= math.pi + 1e-12)
    jumps = (np.abs(np.diff(expected[:, plot.shown_robots(traj)], axis=0)) > math.pi).sum()
    assert broken == jumps > 0


def test_w_figure_marks_when_the_order_stops_changing(traj2):
    ax = plot.w_figure(traj2).axes[0]
    line = _by_label(ax, "order fixed from t =")
    fixed = plot.order_fixed_since(traj2)
    assert fixed is not None and fixed > 0
    np.testing.assert_array_equal(line.get_xdata(), [fixed, fixed])
    # From that row on, everyone has the same successor as at the end; the row before differs.
    k = int(np.searchsorted(traj2.t, fixed))
    order = circular_order(traj2.w, traj2.period)
    succ = {tuple(np.roll(o, -1)[np.argsort(o)]) for o in order[k:]}
    assert len(succ) == 1
    before = order[k - 1]
    assert tuple(np.roll(before, -1)[np.argsort(before)]) not in succ


def test_order_fixed_since_on_an_open_path(traj_open):
    fixed = plot.order_fixed_since(traj_open)
    assert fixed is not None
    k = int(np.searchsorted(traj_open.t, fixed))
    order = np.argsort(traj_open.w, axis=1)
    assert np.all(order[k:] == order[-1])
    assert k == 0 or not np.array_equal(order[k - 1], order[-1])


# --------------------------------------------------------------------------- repulsion


@pytest.mark.parametrize("which", ["traj2", "traj3"])
def test_repulsion_figure(which, request):
    traj = request.getfixturevalue(which)
    fig = plot.repulsion_figure(traj)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time [s]"
    assert "repulsion" in ax.get_ylabel() and "[rad/s]" in ax.get_ylabel()
    lines = _robot_lines(ax)
    assert len(lines) == traj.n_robots
    for i, ln in enumerate(lines):
        assert ln.get_label() == f"robot {i}"
        np.testing.assert_array_equal(ln.get_xdata(), traj.t)
        np.testing.assert_array_equal(ln.get_ydata(), traj.repulsion[:, i])
    assert _legend_texts(ax) == [f"robot {i}" for i in range(traj.n_robots)]


def test_repulsion_spikes_get_a_symlog_axis_linear_over_the_settled_range(traj2):
    """reference-circle-3 starts with spikes of +-1 rad/s and settles at +-0.2: the axis is
    linear within the second half's largest value and logarithmic beyond, so the spikes do not
    squash the steady state."""
    ax = plot.repulsion_figure(traj2).axes[0]
    assert ax.get_yscale() == "symlog"
    half = traj2.t >= traj2.t[-1] / 2
    settled = np.abs(traj2.repulsion[half]).max()
    assert np.abs(traj2.repulsion).max() > 2 * settled
    assert ax.yaxis.get_transform().linthresh == pytest.approx(settled, rel=1e-12)
    assert f"±{settled:.3g}" in ax.get_ylabel()


def test_repulsion_without_spikes_stays_linear():
    traj = _synthetic(5, rows=200)
    flat = dataclasses.replace(traj, repulsion=np.full_like(traj.repulsion, 0.3))
    assert plot.repulsion_figure(flat).axes[0].get_yscale() == "linear"
    t = np.linspace(0, 10, 101)
    assert plot.spike_threshold(t, np.where(t < 1, 5.0, 1.0)[:, None]) == 1.0
    assert plot.spike_threshold(t, np.where(t < 1, 1.5, 1.0)[:, None]) is None
    assert plot.spike_threshold(t, np.where(t < 1, 5.0, 0.0)[:, None]) is None
    assert plot.spike_threshold(t[:5] / 10, np.ones((5, 1))) is None  # too short to tell


# --------------------------------------------------------------------------- gaps


def test_gaps_figure(traj2):
    fig = plot.gaps_figure(traj2)
    assert len(fig.axes) == 2
    ax, err_ax = fig.axes
    assert ax.get_position().x1 < err_ax.get_position().x0  # side by side
    for a in (ax, err_ax):
        assert a.get_xlabel() == "time [s]"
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
    texts = _all_legend_texts(fig)
    assert [f"robot {i}" for i in range(n)] == texts[:n]
    assert {"d_opt", "R"} <= set(texts)


def test_gap_error_is_on_a_log_axis_from_d_opt_for_three_robots(traj2):
    err_ax = plot.gaps_figure(traj2).axes[1]
    assert err_ax.get_yscale() == "log"
    assert err_ax.get_ylabel() == "|gap - d_opt| [deg]"
    ref, name = plot.gap_reference(traj2)
    assert name == "d_opt"
    np.testing.assert_array_equal(ref, traj2.scenario.spacing.d_opt)
    expected = np.degrees(np.abs(nearest_gap(traj2.w, traj2.period) - math.radians(30)))
    for i, ln in enumerate(_robot_lines(err_ax)):
        y = np.asarray(ln.get_ydata())
        positive = expected[:, i] > 0
        np.testing.assert_allclose(y[positive], expected[positive, i], rtol=1e-9)
        assert np.isnan(y[~positive]).all()  # an exact zero has no place on a log axis
    # The log axis shows the settling: from degrees at the start to far below 1e-6 deg.
    ys = np.concatenate([ln.get_ydata() for ln in _robot_lines(err_ax)])
    assert np.nanmax(ys) > 10 and np.nanmin(ys) < 1e-6


def test_gap_error_of_a_long_chain_is_from_its_final_gaps(traj11):
    """Eleven robots do not settle at d_opt (the chain compresses towards its middle): the
    reference is each robot's nearest gap at the end."""
    ref, name = plot.gap_reference(traj11)
    assert name == "final gap"
    final = nearest_gap(traj11.w[-1:], traj11.period)[0]
    np.testing.assert_array_equal(ref, final)
    assert np.degrees(final).min() < 7.5 and np.degrees(final).max() > 10.5  # d_opt is 10 deg
    err_ax = plot.gaps_figure(traj11).axes[1]
    assert err_ax.get_ylabel() == "|gap - final gap| [deg]"
    assert not err_ax.texts  # it settled: no note
    expected = np.degrees(np.abs(nearest_gap(traj11.w, traj11.period) - final))
    for i, ln in enumerate(_robot_lines(err_ax)):
        y = np.asarray(ln.get_ydata())
        keep = ~np.isnan(y)
        np.testing.assert_allclose(y[keep], expected[keep, i], rtol=1e-9)


def test_gap_error_notes_a_run_that_has_not_settled(traj11):
    early = dataclasses.replace(
        traj11, **{k: getattr(traj11, k)[:150] for k in platoon.trajectory.ARRAYS}
    )
    texts = [t.get_text() for t in plot.gaps_figure(early).axes[1].texts]
    assert texts == ["gaps still changing at the end: the final gaps are no equilibrium"]


def test_gaps_figure_3d_run(traj3):
    ax = plot.gaps_figure(traj3).axes[0]
    assert len(_robot_lines(ax)) == traj3.n_robots
    np.testing.assert_allclose(_by_label(ax, "d_opt").get_ydata(), 20.0)  # knot-3d: 20 deg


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
def test_path_error_is_the_distance_on_a_log_axis_with_the_median(which, request):
    traj = request.getfixturevalue(which)
    fig = plot.path_error_figure(traj)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    assert ax.get_ylabel() == "distance to the path |x - f(w)| [m]"
    assert ax.get_xlabel() == "time [s]"
    dist = np.sqrt((traj.path_error**2).sum(axis=2))  # (S, N), m
    lines = _robot_lines(ax)
    assert len(lines) == traj.n_robots
    for i, ln in enumerate(lines):
        y, on = np.asarray(ln.get_ydata()), dist[:, i] > 0  # knot-3d starts on the path
        np.testing.assert_allclose(y[on], dist[on, i], rtol=1e-12)
        assert np.isnan(y[~on]).all()
        assert ln.get_linewidth() < 1.0  # thin
    median = _by_label(ax, "median of")
    y, on = np.asarray(median.get_ydata()), np.median(dist, axis=1) > 0
    np.testing.assert_allclose(y[on], np.median(dist, axis=1)[on], rtol=1e-12)
    assert on[1:].all()
    np.testing.assert_array_equal(median.get_xdata(), traj.t)
    assert median.get_linewidth() > 2 * max(ln.get_linewidth() for ln in lines)  # bold
    assert median.get_color() in ("black", "k")
    assert f"final {np.median(dist[-1]):.3g} m" in median.get_label()
    assert _legend_texts(ax)[: traj.n_robots] == [f"robot {i}" for i in range(traj.n_robots)]


def test_path_error_reads_both_the_start_and_the_steady_error(traj2):
    """The issue's complaint: on a linear axis the 4-5 m start swamped the 2.9 cm steady error.
    On the log axis both lie well inside the limits, decades apart."""
    ax = plot.path_error_figure(traj2).axes[0]
    lo, hi = ax.get_ylim()
    steady = plot.median_path_error(traj2)[-1]
    assert steady == pytest.approx(2.889e-2, rel=1e-3)  # docs/design.md's number
    assert lo < steady and hi > 4.0
    assert math.log10(hi / lo) > 2


def test_median_is_over_all_robots_not_the_drawn_ones():
    traj = _synthetic(200)
    ax = plot.path_error_figure(traj).axes[0]
    dist = norm(traj.path_error, axis=2)
    median = _by_label(ax, "median of 200 robots")
    np.testing.assert_allclose(median.get_ydata(), np.median(dist, axis=1), rtol=1e-12)
    drawn = np.median(dist[:, plot.shown_robots(traj)], axis=1)
    assert not np.allclose(median.get_ydata(), drawn)
    np.testing.assert_allclose(plot.median_path_error(traj), np.median(dist, axis=1), rtol=1e-12)


def test_robots_starting_on_the_path_leave_out_the_zero(traj2):
    zero = dataclasses.replace(traj2, path_error=np.where(traj2.t[:, None, None] == 0, 0.0,
                                                          traj2.path_error))  # fmt: skip
    ax = plot.path_error_figure(zero).axes[0]
    for ln in ax.get_lines():
        y = np.asarray(ln.get_ydata())
        assert np.isnan(y[0]) and np.all(y[1:] > 0)


# --------------------------------------------------------------------------- legend or colour bar


def test_few_robots_get_a_legend_outside_and_no_colour_bar(traj2):
    for make in ALL_FIGURES:
        fig = make(traj2)
        fig.canvas.draw()
        assert not _colorbars(fig), make.__name__
        texts = _all_legend_texts(fig)
        assert [t for t in texts if t.startswith("robot ")] == [f"robot {i}" for i in range(3)]
        if make is not plot.paths_figure:
            (leg,) = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
            right = max(ax.get_window_extent().x1 for ax in fig.axes)
            assert leg.get_window_extent().x0 >= right  # beside the data, not over it


def test_many_robots_get_a_colour_bar_and_no_legend_over_it():
    """At 200 robots the legend used to cover the colour bar: now the colour bar (of the final
    rank) is alone at the side and the legend of the reference lines sits above the axes."""
    traj = _synthetic(200)
    for make in ALL_FIGURES:
        fig = make(traj)
        fig.canvas.draw()
        (cbar,) = _colorbars(fig)
        assert cbar.get_ylabel() or cbar.get_xlabel()
        assert plot._RANK_LABEL in (cbar.get_ylabel(), cbar.get_xlabel())
        assert not any(t.startswith("robot ") for t in _all_legend_texts(fig)), make.__name__
        box = cbar.get_window_extent()
        for ax in _data_axes(fig):
            assert not ax.get_window_extent().overlaps(box)
            leg = ax.get_legend()
            if leg is None:
                continue
            lbox = leg.get_window_extent()
            assert not lbox.overlaps(box), make.__name__
            assert lbox.y0 >= ax.get_window_extent().y1 - 1, make.__name__  # above the data


def test_many_robots_are_coloured_by_final_rank():
    traj = _synthetic(200)
    ranks = plot.final_ranks(traj)
    np.testing.assert_array_equal(np.sort(ranks), np.arange(200))
    order = circular_order(traj.w[-1:], traj.period)[0]
    np.testing.assert_array_equal(ranks[order], np.arange(200))
    colors = plot.robot_colors(traj)
    from matplotlib import colormaps

    np.testing.assert_allclose(colors, colormaps["viridis"](ranks / 199))
    # The drawn subset spans the ranks evenly, first and last included.
    shown = plot.shown_robots(traj)
    assert len(shown) == 50 and ranks[shown][0] == 0 and ranks[shown][-1] == 199
    ax = plot.w_figure(traj).axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
    np.testing.assert_allclose([ln.get_color() for ln in lines], colors[shown])


def test_many_robots_subset_and_colormap():
    traj = _synthetic(120)
    for make in ALL_FIGURES:
        fig = make(traj)
        assert "50 of 120 robots" in fig.get_suptitle()
        assert len(_colorbars(fig)) == 1, make.__name__
        for ax in _data_axes(fig):
            lines = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-" and ln.get_alpha()]
            assert len(lines) == 50, make.__name__
    # The paths figure still marks every robot's start and end.
    ax = plot.paths_figure(traj).axes[0]
    assert [len(c.get_offsets()) for c in ax.collections] == [120, 120]


def test_robot_legend_limit():
    assert plot.paths_figure(_synthetic(12)).axes[0].get_legend() is not None
    texts = _legend_texts(plot.repulsion_figure(_synthetic(12)).axes[0])
    assert texts == [f"robot {i}" for i in range(12)]
    assert not any(
        t.startswith("robot") for t in _all_legend_texts(plot.repulsion_figure(_synthetic(13)))
    )


# --------------------------------------------------------------------------- robot runs


def test_reference_robots_3_records_scans_and_gets_scan_png(traj_robots, tmp_path):
    assert traj_robots.scenario.robot_mode.laser.record_scan_every == 10
    assert traj_robots.scan.shape == (11, 3, 1081)  # 101 recorded rows, a scan every 10th
    names = [p.name for p in plot.save_figures(traj_robots, tmp_path)]
    assert names == ["paths.png", "w.png", "repulsion.png", "gaps.png", "path_error.png",
                     "world.png", "scan.png"]  # fmt: skip


def test_scan_figure_draws_bodies_headings_and_fields_of_view(traj_robots):
    fig = plot.scan_figure(traj_robots)
    (ax,) = fig.axes
    mode = traj_robots.scenario.robot_mode
    k = int(np.searchsorted(traj_robots.t, traj_robots.scan_t[-1]))
    pose = traj_robots.pose[k]
    bodies = [p for p in ax.patches if p.get_gid() == "body"]
    headings = [p for p in ax.patches if p.get_gid() == "heading"]
    fans = [p for p in ax.patches if p.get_gid() == "fov"]
    assert len(bodies) == len(headings) == len(fans) == 3
    sx, sy = mode.robot.body.size
    for i, (body, arrow, fan) in enumerate(zip(bodies, headings, fans, strict=True)):
        assert isinstance(body, Polygon) and isinstance(arrow, FancyArrow)
        corners = body.get_xy()[:4]
        np.testing.assert_allclose(corners.mean(axis=0), pose[i, :2], atol=1e-12)
        sides = np.hypot(*np.diff(np.vstack([corners, corners[:1]]), axis=0).T)
        np.testing.assert_allclose(sorted(sides), sorted([sx, sx, sy, sy]), rtol=1e-9)
        # The box is turned with the robot: its first edge points along the heading.
        edge = corners[1] - corners[0]
        assert math.atan2(edge[1], edge[0]) == pytest.approx(
            math.remainder(pose[i, 2], TAU), abs=1e-9
        )
        assert body.get_label() == f"robot {i}"
        # The fan starts at the laser (mounted at the centre) and spans the field of view.
        xy = fan.get_xy()
        np.testing.assert_allclose(xy[0], pose[i, :2], atol=1e-12)
        d = xy[1:-1] - pose[i, :2]
        ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        assert ang[-1] - ang[0] == pytest.approx(mode.laser.fov, abs=1e-6)
        assert math.remainder(ang[0] - (pose[i, 2] - mode.laser.fov / 2), TAU) == pytest.approx(
            0, abs=1e-6
        )
        # The arrow leaves the body's centre along the heading: its tip is 1.5 body sizes out.
        d = arrow.get_xy() - pose[i, :2]
        tip = d[np.argmax(np.hypot(d[:, 0], d[:, 1]))]
        assert np.hypot(*tip) == pytest.approx(1.5 * max(sx, sy), rel=1e-9)
        assert math.atan2(tip[1], tip[0]) == pytest.approx(
            math.remainder(pose[i, 2], TAU), abs=1e-9
        )
    # The hit points: one dot per beam that hit (here the other robots' bodies), at its range.
    dots = [ln for ln in ax.get_lines() if ln.get_marker() == "."]
    assert len(dots) == 3
    ranges = traj_robots.scan[-1].astype(float)
    for i, ln in enumerate(dots):
        hit = ranges[i] < mode.laser.range_max
        d = np.hypot(ln.get_xdata() - pose[i, 0], ln.get_ydata() - pose[i, 1])
        np.testing.assert_allclose(d, ranges[i][hit], rtol=1e-9)
    assert (ranges < mode.laser.range_max).any()
    assert "180 deg field of view" in fig.get_suptitle()


def test_scan_figure_says_when_nothing_was_recorded(traj_robots):
    none = dataclasses.replace(traj_robots, scan=None, scan_t=None)
    fig = plot.scan_figure(none)
    assert "no scans recorded" in fig.axes[0].texts[0].get_text()
    assert "scan" not in plot.figures_of(none) and "world" in plot.figures_of(none)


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
                    x = x[~np.isnan(x)]
                    assert 1000 < len(x) <= 5000
                    assert x[0] == traj_long.t[0] and x[-1] == traj_long.t[-1]
    rep = _robot_lines(plot.repulsion_figure(traj_long).axes[0])[1]
    assert rep.get_ydata()[-1] == traj_long.repulsion[-1, 1]


def test_figures_of_a_run_that_blew_up_draw_without_warnings(traj2, tmp_path):
    """Huge but finite values everywhere (pyproject turns RuntimeWarnings into errors)."""
    big = 1.5e308
    blown = dataclasses.replace(
        traj2,
        x=traj2.x * (big / np.abs(traj2.x).max()),
        w=traj2.w * 1e300,
        repulsion=traj2.repulsion * 1e307,
        path_error=traj2.path_error * (big / np.abs(traj2.path_error).max()),
    )
    names = [p.name for p in plot.save_figures(blown, tmp_path)]
    assert names == ["paths.png", "w.png", "repulsion.png", "gaps.png", "path_error.png"]
    assert "diverged" in plot.w_figure(blown).get_suptitle()


# --------------------------------------------------------------------------- files


def test_save_figures(traj2, tmp_path):
    out = tmp_path / "nested" / "figs"
    paths = plot.save_figures(traj2, out)
    assert [p.name for p in paths] == [
        "paths.png", "w.png", "repulsion.png", "gaps.png", "path_error.png"
    ]  # fmt: skip
    for p in paths:
        assert p.parent == out and p.is_file()
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 5000


def test_save_figures_3d(traj3, tmp_path):
    paths = plot.save_figures(traj3, tmp_path)
    assert len(paths) == 5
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
