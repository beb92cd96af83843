"""The DGVF law: repulsion, the automatic coordination gain, integrators and stability."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

import platoon
from platoon import _core

DEG = math.pi / 180


def test_bounded_repulsion_at_breakpoints():
    r, rt, R = 0.4, 0.2, 1.5
    s = np.array([0.0, 0.2, 0.4, 0.4 + 1e-12, 0.8, 1.5 - 1e-12, 1.5, 1.5 + 1e-12, 3.0])
    a = _core.alpha("bounded", s, r=r, r_top=rt, R=R)
    expect = [1, 1, 1, 1, (R - 0.8) * (r - rt) / ((0.8 - rt) * (R - r)), 0, 0, 0, 0]
    np.testing.assert_allclose(a, expect, atol=1e-10)
    # Monotone non-increasing in s.
    grid = np.linspace(0, 2, 2001)
    assert np.all(np.diff(_core.alpha("bounded", grid, r=r, r_top=rt, R=R)) <= 1e-15)


def test_paper_repulsion_is_capped_where_the_original_is_undefined():
    r, R, cap = 0.4, 1.5, 10.0
    s = np.array([0.0, 0.4, 0.45, 0.9, 1.5, 2.0])
    a = _core.alpha("paper", s, r=r, r_top=0.0, R=R, alpha_max=cap)
    orig = 1 / (0.9 - r) - 1 / (R - r)
    np.testing.assert_allclose(
        a, [cap, cap, min(cap, 1 / 0.05 - 1 / 1.1), orig, 0.0, 0.0], atol=1e-12
    )


def _pair_or_triple(n, *, d_opt, integrator, repulsion="bounded", speed=1.0):
    w = np.array([0.3, 1.2, 2.4][:n])
    return platoon.Scenario(
        name=f"eq-{n}",
        path=platoon.Circle(radius=1.6),
        control=platoon.Control(k=3.0, speed=speed, kw=0.5, D=1.0, repulsion=repulsion),
        spacing=platoon.Spacing(d_opt=d_opt, r=0.5 * d_opt, r_top=0.1 * d_opt),
        robots=platoon.Robots(x=np.column_stack([2 * np.cos(w), 2 * np.sin(w)]), w=w),
        steps=6000,
        dt=0.05,
        integrator=integrator,
    )


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize(
    ("d_opt", "repulsion"), [(30 * DEG, "bounded"), (45 * DEG, "bounded"), (30 * DEG, "paper")]
)
def test_auto_gain_settles_the_platoon_at_d_opt(n, integrator, d_opt, repulsion):
    traj = platoon.simulate(
        _pair_or_triple(n, d_opt=d_opt, integrator=integrator, repulsion=repulsion)
    )
    gaps = platoon.metrics.sorted_gaps(traj.w[-1], 2 * math.pi)
    assert gaps.shape == (n - 1,)
    np.testing.assert_allclose(gaps, d_opt, atol=1e-6)
    # The platoon moves with its target: every robot's w advances at s.
    assert platoon.metrics.summary(traj).w_rate == pytest.approx(1.0, abs=1e-6)


def test_rk4_steady_path_error_on_the_reference_circle():
    sc = platoon.load_scenario("reference-circle-3")  # a = 1.8, Kw = 1, T = 0.1
    tail = slice(-300, None)
    rk4 = platoon.simulate(sc, integrator="rk4")
    euler = platoon.simulate(sc, integrator="euler")
    e_rk4 = np.linalg.norm(rk4.path_error[tail], axis=2).max()
    e_euler = np.linalg.norm(euler.path_error[tail], axis=2).max()
    assert e_rk4 < 5e-5
    assert 2.8e-2 < e_euler < 3.0e-2


@pytest.mark.parametrize(("integrator", "order"), [("euler", 1), ("rk4", 4)])
def test_convergence_order(integrator, order):
    # Started off the path with gaps inside (r, R) that stay there: the field is smooth along
    # the run. (Robots crossing in w flip sign(w_i - w_k), and alpha has kinks at r and R: there
    # the right-hand side is not smooth and no integrator keeps its order.)
    w = np.array([0.0, 0.6, 1.15])
    x = np.column_stack([2.3 * np.cos(w), 2.3 * np.sin(w)])
    sc = platoon.load_scenario("reference-circle-3").with_(robots=platoon.Robots(x=x, w=w))
    horizon = 3.0

    def final(dt, method):
        t = platoon.simulate(sc.with_(dt=dt, steps=round(horizon / dt), integrator=method))
        gaps = np.diff(t.w, axis=1)
        assert sc.spacing.r < gaps.min() and gaps.max() < sc.spacing.R
        return t

    truth = final(0.0005, "rk4")
    errs = []
    for dt in (0.04, 0.02, 0.01):
        t = final(dt, integrator)
        errs.append(max(np.abs(t.x[-1] - truth.x[-1]).max(), np.abs(t.w[-1] - truth.w[-1]).max()))
    for coarse, fine in itertools.pairwise(errs):
        assert coarse / fine == pytest.approx(2**order, rel=0.1)


def _circle_scenario(radius, dt, k=3.0):
    return (
        platoon.load_scenario("reference-circle-2")
        .with_(path=platoon.Circle(radius=radius), dt=dt, steps=400)
        .with_(control=platoon.Control(k=k, speed=1.0, kw=0.5, D=1.0))
    )


def test_euler_stability_warning_at_the_threshold():
    # dt k (1 + a^2) = 2 at dt = 2 / (3 * 3.56) = 0.18726 for a = 1.6, k = 3.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        platoon.simulate(_circle_scenario(1.6, 0.187))
        platoon.simulate(_circle_scenario(1.6, 0.5).with_(integrator="rk4"))  # Euler only
    with pytest.warns(
        platoon.PlatoonWarning, match=r"unstable.*0\.188 \* 3 \* \(1 \+ 1\.6\^2\) = 2\.00"
    ):
        platoon.simulate(_circle_scenario(1.6, 0.188))
    # The thesis' "cloud of points": radius 4.6 with the k = 3 of the 1.6 m circle.
    with pytest.warns(platoon.PlatoonWarning, match="unstable"):
        cloud = platoon.simulate(_circle_scenario(4.6, 0.1))
    assert np.linalg.norm(cloud.path_error[-50:], axis=2).max() > 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fine = platoon.simulate(_circle_scenario(1.6, 0.1))
    assert np.linalg.norm(fine.path_error[-50:], axis=2).max() < 0.05


def test_crowded_path_warns_but_runs():
    sc = platoon.Scenario(
        name="crowded",
        path=platoon.Circle(radius=2.0),
        spacing=platoon.Spacing(d_opt=30 * DEG, r=15 * DEG, r_top=5 * DEG),
        robots=platoon.Robots(count=13, layout="on_path"),
        steps=10,
    )
    with pytest.warns(platoon.PlatoonWarning, match="13 robots at d_opt"):
        traj = platoon.simulate(sc)
    assert traj.w.shape == (11, 13)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        platoon.simulate(sc.with_(robots=platoon.Robots(count=12, layout="on_path")))


def test_open_path_platoon_orders_along_a_line():
    sc = platoon.Scenario(
        name="line",
        path=platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.5)),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=1.0),
        spacing=platoon.Spacing(d_opt=0.6, r=0.3, r_top=0.05),
        robots=platoon.Robots(x=[[0.0, 1.0], [0.5, -1.0], [-1.0, 0.0]], w=[0.0, 0.1, -0.05]),
        steps=3000,
        dt=0.05,
        integrator="rk4",
    )
    traj = platoon.simulate(sc)
    np.testing.assert_allclose(platoon.metrics.sorted_gaps(traj.w[-1], None), 0.6, atol=1e-6)
    # No wrapping on an open path: w* grew without bound.
    assert traj.w_star[-1] == pytest.approx(0.5 * 150.0, rel=1e-12)


def _dense(n, D, dt=0.05):
    gap = 2 * math.pi / n
    return platoon.Scenario(
        name="dense",
        path=platoon.Circle(radius=2.0),
        control=platoon.Control(k=1.5, speed=1.0, kw=0.8, D=D),
        spacing=platoon.Spacing(d_opt=0.9 * gap, r=0.5 * gap, r_top=0.1 * gap),
        robots=platoon.Robots(count=n, layout="on_path"),
        steps=300,
        dt=dt,
    )


def test_spacing_instability_warning():
    # D = 1 with gaps of 0.7 degrees: the gaps' dynamics are far too stiff for Euler at 0.05 s,
    # and the order scrambles; D scaled with d_opt keeps them tame.
    n = 500
    with pytest.warns(platoon.PlatoonWarning, match="unstable at the desired spacing"):
        stiff = platoon.simulate(_dense(n, D=1.0))
    gap = 2 * math.pi / n
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tame = platoon.simulate(_dense(n, D=0.9 * gap))
    assert platoon.metrics.summary(tame).order_settled
    assert not platoon.metrics.summary(stiff).order_settled


def test_rate_of_w_survives_coarse_recording():
    sc = platoon.load_scenario("reference-circle-3").with_(steps=2000, record_every=97)
    s = platoon.metrics.summary(platoon.simulate(sc))  # rows 9.7 rad of w apart
    assert s.w_rate == pytest.approx(-1.0, abs=1e-4)
