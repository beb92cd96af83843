"""Metrics against brute force and hand-made cases."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

import platoon
from platoon.metrics import circular_order, nearest_gap, sorted_gaps

TAU = 2 * math.pi


def _brute_gaps(w, period):
    """All pairwise forward distances; the N - 1 platoon gaps are the consecutive ones."""
    s = sorted(w)
    if period is None:
        return sorted(b - a for a, b in itertools.pairwise(s))
    circ = [b - a for a, b in itertools.pairwise(s)] + [s[0] + period - s[-1]]
    circ.remove(max(circ))
    return sorted(circ)


@pytest.mark.parametrize("period", [TAU, None])
def test_sorted_gaps_against_brute_force(period):
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = rng.integers(2, 9)
        w = rng.uniform(-math.pi, math.pi, n)
        ours = np.sort(sorted_gaps(w, period))
        np.testing.assert_allclose(ours, _brute_gaps(list(w), period), atol=1e-14)


def test_gaps_across_the_seam():
    w = np.array([math.pi - 0.1, -math.pi + 0.2, -math.pi + 0.5])
    np.testing.assert_allclose(sorted_gaps(w, TAU), [0.3, 0.3], atol=1e-14)
    np.testing.assert_allclose(nearest_gap(w[None, :], TAU)[0], [0.3, 0.3, 0.3], atol=1e-14)
    order = circular_order(w[None, :], TAU)[0]
    assert list(order) == [0, 1, 2]  # the platoon runs through +-pi in this order


def test_summary_of_the_reference_run():
    traj = platoon.simulate(platoon.load_scenario("reference-circle-3"))
    s = platoon.metrics.summary(traj)
    assert s.robots == 3 and s.steps == 999
    assert s.order_settled and sorted(s.final_order) == [0, 1, 2]
    np.testing.assert_allclose(s.final_gaps, math.radians(30), atol=1e-9)
    assert s.w_rate == pytest.approx(-1.0, abs=1e-4)
    assert 0.028 < s.final_path_error < 0.030  # Euler's steady error at T = 0.1
    # Converged: from then on errors stay within tolerance, just before they did not.
    i = int(np.searchsorted(traj.t, s.converged_at))
    err = np.linalg.norm(traj.path_error, axis=2).max(axis=1)
    gap_err = np.abs(sorted_gaps(traj.w, TAU) - math.radians(30)).max(axis=1)
    assert np.all(err[i:] < s.tolerance_path) and np.all(gap_err[i:] < s.tolerance_gap)
    assert err[i - 1] >= s.tolerance_path or gap_err[i - 1] >= s.tolerance_gap
    text = str(s)
    assert "30.000, 30.000 deg" in text and "settled" in text


@pytest.mark.parametrize("period", [TAU, None])
def test_nearest_gap_against_brute_force(period):
    rng = np.random.default_rng(2)
    w = rng.uniform(-math.pi, math.pi, (7, 80))
    w[3, 5] = w[3, 6]  # a tie
    if period is not None:
        w[4] += TAU * rng.integers(-2, 3, 80)  # unwrapped values must not matter
    d = w[:, :, None] - w[:, None, :]
    if period is not None:
        d -= period * np.round(d / period)
    d = np.abs(d)
    d[:, np.arange(80), np.arange(80)] = np.inf
    np.testing.assert_allclose(nearest_gap(w, period), d.min(axis=2), atol=1e-12)
    assert np.isnan(nearest_gap(w[:, :1], period)).all()


_BOXED_IN = """
name = "boxed-in"
steps = 600
dt = 0.1
integrator = "euler"
record_every = 10
[path]
type = "circle"
radius = 1.8
[control]
k = 3.0
speed = -1.0
kw = 1.0
D = 1.0
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]   # the reference's robots; robot 0 sits in a box of four walls
x = [[-2.0, -2.0], [-3.5, 4.0], [2.0, 3.75]]
w = [0.5, 1.0, 1.5]
[robot]
controller = "turn_then_go"
control_period = 0.1
theta = [0.0, 0.0, 0.0]
[orchestration]
mode = "goal_barrier"
[world]
obstacles = [
  { type = "box", center = [-2.0, -1.6], half_extents = [0.5, 0.05] },
  { type = "box", center = [-2.0, -2.4], half_extents = [0.5, 0.05] },
  { type = "box", center = [-1.6, -2.0], half_extents = [0.05, 0.5] },
  { type = "box", center = [-2.4, -2.0], half_extents = [0.05, 0.5] },
]
"""


def _robots_rate(traj, tail=0.2):
    """The robots' mean angular rate around the circle over the tail, from their poses."""
    first = min(len(traj) - 1, int(len(traj) * (1 - tail)))
    a = np.unwrap(np.arctan2(traj.pose[first:, :, 1], traj.pose[first:, :, 0]), axis=0)
    return float(np.mean(a[-1] - a[0]) / (traj.t[-1] - traj.t[first]))


def test_a_stalled_robot_run_is_stuck_not_settled(tmp_path):
    # Robot 0 cannot leave its box: the goal barrier waits for it forever and the planner's w
    # never moves after the first round. This printed "order settled" and "rate of w -1.0000
    # rad/s (target -1.0000)".
    f = tmp_path / "boxed.toml"
    f.write_text(_BOXED_IN)
    traj = platoon.simulate(platoon.load_scenario(f))
    s = platoon.metrics.summary(traj)
    assert s.stuck and 0 in s.stuck_robots
    assert not s.order_settled and s.converged_at is None
    assert s.stalls + s.waits > 0
    goals = traj.events["t"][traj.events["names"] == "goal"]
    assert s.barrier_frozen == pytest.approx(traj.t[-1] - goals.max()) and s.barrier_frozen > 50
    assert s.w_rate == pytest.approx(0.0, abs=1e-3) and s.planner_w_rate == pytest.approx(0.0)
    text = str(s)
    assert "settled" not in text and "frozen, robots stuck" in text
    assert "converged           no: robots stuck" in text
    assert "barrier frozen for the last" in text and "stalls" in text and "waits" in text
    assert "+0.0000 rad/s along the path" in text


def test_robot_runs_measure_the_rate_of_w_from_the_robots():
    # The goal barrier paces the platoon: w* advances s dt per round, not s per second.
    traj = platoon.simulate(platoon.load_scenario("reference-robots-3"))
    s = platoon.metrics.summary(traj)
    assert not s.stuck and s.stuck_robots == () and s.order_settled
    assert s.w_rate == pytest.approx(_robots_rate(traj), abs=2e-3)
    assert -0.5 < s.w_rate < -0.05  # well short of s = -1 rad/s
    assert s.planner_w_rate == pytest.approx(s.w_rate, abs=0.02)
    assert s.barrier_frozen < 2 and s.stalls == 0
    assert "settled" in str(s) and "stuck" not in str(s)


def test_waits_for_obstacles_are_counted(reference_dir, tmp_path):
    # The reference's weakness (see test_robots): robot 0 stops for robot 1 again and again.
    f = tmp_path / "simple.toml"
    f.write_text(
        f'name = "simple"\nsteps = 4000\ndt = 0.1\nrecord_every = 20\n'
        f'[path]\ntype = "circle"\nradius = 1.6\n[control]\nspeed = 1.0\n'
        f"[spacing]\nd_opt_deg = 30\nr_deg = 15\nr_top_deg = 5\n[robots]\nw = [0.5, 1.0]\n"
        f'[world]\nstage = "{reference_dir / "simple.world"}"\n'
    )
    traj = platoon.simulate(platoon.load_scenario(f))
    s = platoon.metrics.summary(traj)
    names = list(traj.events["names"])
    assert s.waits == names.count("obstacle") > 50
    assert 0 < s.wait_time < 2 * float(traj.t[-1])


def _scaled(traj, factor):
    return dataclasses.replace(traj, x=traj.x * factor, path_error=traj.path_error * factor)


@pytest.mark.parametrize(("name", "factor"), [("reference-circle-3", 1e306), ("knot-3d", 1e305)])
def test_huge_but_finite_runs_are_diverged_without_overflow(name, factor):
    # An Euler run that explodes can stay finite (x reaching 3e301 with k = 30): the summary
    # squared it (np.linalg.norm) into inf with overflow warnings, and said nothing of it.
    # RuntimeWarnings are errors in this suite (pyproject.toml).
    traj = _scaled(platoon.simulate(platoon.load_scenario(name), steps=300), factor)
    assert np.isfinite(traj.path_error).all() and np.abs(traj.x).max() > 1e300
    s = platoon.metrics.summary(traj)
    worst = max(math.hypot(*v) for v in traj.path_error[-1])
    assert s.final_path_error == pytest.approx(worst, rel=1e-12) and math.isfinite(worst)
    assert s.diverged and not s.order_settled and s.converged_at is None
    text = str(s)
    assert "DIVERGED (> 1e+06 m)" in text and "settled" not in text
    assert "converged           no: the run diverged" in text


def test_safe_norm():
    from platoon.metrics import norm

    v = np.array([[3.0, 4.0, 12.0], [1e300, 1e300, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(norm(v), [13.0, math.sqrt(2) * 1e300, 0.0], rtol=1e-15)
    np.testing.assert_allclose(norm(v[:, :2]), [5.0, math.sqrt(2) * 1e300, 0.0], rtol=1e-15)
    assert not platoon.metrics.summary(platoon.simulate(platoon.load_scenario("knot-3d"))).diverged


@pytest.mark.parametrize("name", ["reference-circle-3", "knot-3d"])
def test_figures_of_a_run_that_blew_up_give_no_overflow_warnings(tmp_path, name):
    # Near the largest float, matplotlib's autoscaling (2-D) and 3-D aspect overflowed.
    from platoon.plot import save_figures

    traj = platoon.simulate(platoon.load_scenario(name), steps=300)
    traj = dataclasses.replace(traj, x=traj.x * (1.5e308 / np.abs(traj.x).max()))
    assert np.isfinite(traj.x).all() and np.abs(traj.x).max() > 1e308
    files = save_figures(traj, tmp_path)
    assert [f.name for f in files] == [
        "paths.png",
        "w.png",
        "repulsion.png",
        "gaps.png",
        "path_error.png",
    ]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)
    assert not list(tmp_path.glob("*.part"))
