"""The ordered equilibrium of the w-dynamics (issue 12, item 1) against independent truths:
analytic gaps, an independent NumPy law with finite differences, long simulations, and the
issue's measured values; the step check (item 5) against runs on either side of its bound."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import platoon
from platoon import _core
from platoon.equilibria import RK4_REAL_BOUND, largest_stable_dt
from platoon.metrics import sorted_gaps

DEG = math.pi / 180
TAU = 2 * math.pi


def _wrap(a: np.ndarray, period: float | None) -> np.ndarray:
    return a if period is None else a - period * np.round(a / period)


def rates(y: np.ndarray, sc: platoon.Scenario, design: str = "thesis", C: float | None = None):
    """F(y) of the w-dynamics written again in NumPy (robots on the path, frame of w*)."""
    c, s = sc.control, sc.spacing
    C = sc.coordination_gain if C is None else C
    period = sc.path.period

    def alpha(d):
        return _core.alpha(c.repulsion, np.atleast_1d(d).astype(float), r=s.r, r_top=s.r_top,
                           R=s.R, alpha_max=c.alpha_max)  # fmt: skip

    d = _wrap(y[:, None] - y[None, :], period)
    dist = np.abs(d)
    p = alpha(dist.ravel()).reshape(dist.shape)
    if design == "equal":
        a_opt = alpha(s.d_opt)[0]
        t = np.maximum(dist - s.d_opt, 0.0) / (s.R - s.d_opt)
        p = np.where(dist <= s.R, p - a_opt * (1 - t**2), 0.0)
    n = len(y)
    lower = np.arange(n)[:, None] < np.arange(n)[None, :]
    sign = np.where(d > 0, 1.0, np.where((d < 0) | lower, -1.0, 1.0))  # a tie: -1 for the lower
    np.fill_diagonal(p, 0.0)
    mu = (p * sign).sum(axis=1)
    to = np.abs(_wrap(y, period))
    if design == "equal":
        near = (dist <= s.R) & ~np.eye(n, dtype=bool)
        anchor = ~np.any(near & (to[None, :] < to[:, None]), axis=1)
    else:
        anchor = np.ones(n, dtype=bool)
    return c.kw * (c.D * mu - C * anchor * _wrap(y, period))


def fd_eigenvalues(y, sc, design="thesis", C=None, h=1e-7):
    n = len(y)
    J = np.empty((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        J[:, k] = (rates(y + e, sc, design, C) - rates(y - e, sc, design, C)) / (2 * h)
    return np.sort(np.linalg.eigvals(J).real), J


def circle(n: int, **control) -> platoon.Scenario:
    """The reference circle (30 deg spacing, Kw = D = 1, C auto) with n robots spread at random."""
    base = platoon.load_scenario("reference-circle-3")
    robots = platoon.Robots(count=n, layout="on_path", spread="random", seed=n)
    sc = base.with_(robots=robots, integrator="rk4", dt=0.05)
    if control:
        sc = sc.with_(control=platoon.Control(**{**_control_dict(sc), **control}))
    return sc


def _control_dict(sc):
    c = sc.control
    return dict(k=c.k, speed=c.speed, kw=c.kw, D=c.D, C=c.C, repulsion=c.repulsion,
                alpha_max=c.alpha_max)  # fmt: skip


@pytest.mark.parametrize("repulsion", ["bounded", "paper"])
@pytest.mark.parametrize("n", [2, 3])
def test_two_and_three_robots_under_auto_c_sit_at_d_opt(n, repulsion):
    eq = platoon.equilibrium(circle(n, repulsion=repulsion))
    np.testing.assert_allclose(eq.gaps, 30 * DEG, atol=1e-12)
    assert eq.stable and not eq.closed_ring and eq.d_opt_error < 1e-12
    assert eq.residual < 1e-12 and eq.eigenvalues.dtype == np.float64


def test_two_robots_balance_c_g_over_2_against_d_alpha_g():
    sc = circle(2, C=0.8, D=0.6)
    eq = platoon.equilibrium(sc)
    g = eq.gaps[0]
    a = _core.alpha("bounded", np.array([g]), r=15 * DEG, r_top=5 * DEG, R=45 * DEG)[0]
    assert 0.8 * g / 2 == pytest.approx(0.6 * a, abs=1e-12)
    np.testing.assert_allclose(eq.w, [-g / 2, g / 2], atol=1e-12)


def test_the_issue_measured_gaps():
    # Issue 12: 27.59/30.21 deg at N = 4, 22.21/31.47 at N = 10 (30 deg spacing).
    for n, lo, hi in [(4, 27.59, 30.21), (10, 22.21, 31.47)]:
        g = np.degrees(platoon.equilibrium(circle(n)).gaps)
        assert g.min() == pytest.approx(lo, abs=0.006) and g.max() == pytest.approx(hi, abs=0.006)


@pytest.mark.filterwarnings("ignore:20 robots at d_opt")  # crowded: the point of N = 20
@pytest.mark.parametrize("n", [4, 10, 20])
def test_long_rk4_simulation_reaches_the_predicted_gaps(n):
    sc = circle(n).with_(steps=20000, record_every=1000)
    eq = platoon.equilibrium(sc)
    traj = platoon.simulate(sc)
    final = sorted_gaps(traj.w[-1], TAU)
    np.testing.assert_allclose(np.sort(final), np.sort(eq.gaps), atol=1e-9, rtol=0)
    # The summary now calls such a run converged, and says how far the equilibrium is from d_opt.
    s = platoon.metrics.summary(traj)
    assert s.converged_at is not None and s.gap_reference == "equilibrium"
    assert s.equilibrium_error < 1e-9
    assert s.equilibrium_d_opt_error == pytest.approx(eq.d_opt_error)
    assert "equilibrium gaps" in str(s) and "of the equilibrium" in str(s)
    if n == 20:
        # 19 gaps near 18 deg leave about 18 deg between the ends: a ring that closes.
        assert eq.closed_ring


def test_an_open_path():
    sc = platoon.Scenario(
        name="line",
        path=platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.5)),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=1.0, C=0.3),
        spacing=platoon.Spacing(d_opt=0.6, r=0.3, r_top=0.05),
        robots=platoon.Robots(count=6, layout="on_path", spread="random", seed=3),
        steps=6000, dt=0.05, integrator="rk4", record_every=500,
    )  # fmt: skip
    eq = platoon.equilibrium(sc)
    assert not eq.closed_ring and eq.stable
    np.testing.assert_allclose(eq.gaps, eq.gaps[::-1], atol=1e-12)  # symmetric about w*
    assert abs(eq.w.mean()) < 1e-12
    traj = platoon.simulate(sc)
    np.testing.assert_allclose(
        np.sort(sorted_gaps(traj.w[-1], None)), np.sort(eq.gaps), atol=1e-9, rtol=0
    )
    np.testing.assert_allclose(rates(np.asarray(eq.w), sc), 0, atol=1e-12)


def test_a_ring_that_closes():
    # 12 robots at d_opt 30 deg under a weak pull (C = 0.02) fill the circle: the ends, 36.7 deg
    # apart, are neighbours across the wrap (the thesis' C at N = 20 closes its ring too, above).
    sc = circle(12, C=0.02).with_(steps=20000, record_every=2000)
    eq = platoon.equilibrium(sc)
    assert eq.closed_ring and eq.stable
    np.testing.assert_allclose(rates(np.asarray(eq.w), sc), 0, atol=1e-12)
    traj = platoon.simulate(sc)
    np.testing.assert_allclose(
        np.sort(sorted_gaps(traj.w[-1], TAU)), np.sort(eq.gaps), atol=1e-9, rtol=0
    )


@pytest.mark.parametrize("period", [TAU, None])
@pytest.mark.parametrize("n", [3, 6, 9])
def test_the_equal_design_spaces_at_d_opt_with_an_anchor_at_the_target(n, period):
    sc = circle(n)
    if period is None:
        sc = sc.with_(path=platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.0)))
    eq = platoon.equilibrium(sc, design="equal", C=0.5)
    np.testing.assert_allclose(eq.gaps, 30 * DEG, atol=1e-10)
    assert np.min(np.abs(eq.w)) < 1e-10 and eq.stable and eq.d_opt_error < 1e-10
    np.testing.assert_allclose(rates(np.asarray(eq.w), sc, "equal", 0.5), 0, atol=1e-12)
    ev, _ = fd_eigenvalues(np.asarray(eq.w), sc, "equal", 0.5)
    np.testing.assert_allclose(eq.eigenvalues, ev, atol=1e-5)


def test_the_equal_design_on_a_closed_ring_spaces_at_the_period_over_n():
    sc = circle(14)  # 14 x 30 deg > 360: the ring closes
    eq = platoon.equilibrium(sc, design="equal", C=0.5)
    assert eq.closed_ring
    np.testing.assert_allclose(eq.gaps, TAU / 14, atol=1e-10)


def test_the_equal_design_from_a_numpy_integration():
    # The w-dynamics integrated in NumPy (RK4) from the scenario's start end where the solver is.
    sc = circle(5)
    _, w0 = sc.initial_state
    y = np.sort(_wrap(w0 - sc.target.w0, TAU))
    for _ in range(6000):
        k1 = rates(y, sc, "equal", 0.5)
        k2 = rates(y + 0.025 * k1, sc, "equal", 0.5)
        k3 = rates(y + 0.025 * k2, sc, "equal", 0.5)
        k4 = rates(y + 0.05 * k3, sc, "equal", 0.5)
        y = y + 0.05 / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    eq = platoon.equilibrium(sc, design="equal", C=0.5)
    np.testing.assert_allclose(np.sort(sorted_gaps(y, TAU)), np.sort(eq.gaps), atol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(2, 12),
    kw=st.floats(0.2, 2.0),
    D=st.floats(0.3, 2.0),
    C=st.one_of(st.just("auto"), st.floats(0.05, 2.0)),
    repulsion=st.sampled_from(["bounded", "paper"]),
    d_opt_deg=st.floats(8.0, 40.0),
    closed=st.booleans(),
    design=st.sampled_from(["thesis", "equal"]),
)
def test_residual_and_eigenvalues_against_finite_differences(
    n, kw, D, C, repulsion, d_opt_deg, closed, design
):
    d = d_opt_deg * DEG
    path = platoon.Circle(radius=1.8) if closed else platoon.Line(point=(0, 0), direction=(1, 0))
    sc = platoon.Scenario(
        name="h", path=path,
        control=platoon.Control(k=2.0, speed=1.0, kw=kw, D=D, C=C, repulsion=repulsion),
        spacing=platoon.Spacing(d_opt=d, r=0.5 * d, r_top=0.15 * d),
        robots=platoon.Robots(count=n, layout="on_path", spread="random", seed=n),
        steps=10, dt=0.01,
    )  # fmt: skip
    gain = None if design == "thesis" else 0.7
    try:
        eq = platoon.equilibrium(sc, design=design, C=gain)
    except platoon.ConfigError as e:
        # Only a stated reason, never a wrong answer; the thesis' design always has one.
        assert design == "equal" and "equilibrium" in str(e)
        return
    y = np.asarray(eq.w)
    scale = kw * (sc.coordination_gain * d + D)
    assert np.abs(rates(y, sc, design, gain)).max() <= 1e-9 * scale
    assert np.all(np.diff(y) > 0)
    ev, J = fd_eigenvalues(y, sc, design, gain)
    np.testing.assert_allclose(eq.eigenvalues, ev, atol=1e-5 * max(1.0, np.abs(ev).max()))
    assert eq.symmetric and np.allclose(J, J.T, atol=1e-5 * max(1.0, np.abs(J).max()))
    assert eq.stable == bool(np.all(ev < -1e-9))


def test_errors_name_why():
    with pytest.raises(platoon.ConfigError, match="design"):
        platoon.equilibrium(circle(3), design="fair")  # type: ignore[arg-type]
    one = platoon.equilibrium(circle(1))
    assert one.gaps.size == 0 and abs(one.w[0]) < 1e-15
    with pytest.raises(platoon.ConfigError, match=r"robots\.count"):
        _core.equilibrium(np.zeros(0), w_star0=0.0, period=TAU, kw=1.0, D=1.0, C=1.0,
                          d_opt=0.5, repulsion="bounded", r=0.25, r_top=0.05, R=0.75)  # fmt: skip


def test_stable_step_bounds():
    assert largest_stable_dt(-4.0 + 0j, "euler") == 0.5
    assert largest_stable_dt(-4.0 + 0j, "rk4") == pytest.approx(RK4_REAL_BOUND / 4)
    # RK4's stability function at the bound and just past it.
    z = -RK4_REAL_BOUND
    assert abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) == pytest.approx(1.0, abs=1e-12)
    lam = -1 + 2j
    h = largest_stable_dt(lam, "rk4")
    amp = [abs(sum((x * lam) ** k / math.factorial(k) for k in range(5))) for x in (h, 1.01 * h)]
    assert amp[0] <= 1 + 1e-12 < amp[1]
    assert largest_stable_dt(1.0 + 0j, "euler") == math.inf


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_the_step_check_covers_the_w_dynamics_at_the_equilibrium(integrator):
    # Stiff gaps (D = 60): the largest stable step at the equilibrium, then runs just inside and
    # just past it from the equilibrium itself (plus a nudge): one settles, the other does not.
    sc = circle(6, D=60.0)
    eq = platoon.equilibrium(sc)
    lam, dt_max = eq.stiffest(integrator)
    bound = 2.0 if integrator == "euler" else RK4_REAL_BOUND
    assert dt_max == pytest.approx(bound / abs(lam))
    assert lam.real == pytest.approx(eq.eigenvalues.min())
    w0 = np.asarray(eq.w) + 1e-6 * np.arange(6)
    x0 = sc.path.eval(w0)[0]
    start = sc.with_(robots=platoon.Robots(x=x0, w=w0), steps=4000, record_every=4000,
                     integrator=integrator)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        inside = platoon.simulate(start.with_(dt=0.97 * dt_max))
    np.testing.assert_allclose(np.sort(sorted_gaps(inside.w[-1], TAU)), np.sort(eq.gaps), atol=1e-9)
    with pytest.warns(platoon.PlatoonWarning, match="unstable at the desired spacing") as rec:
        past = platoon.simulate(start.with_(dt=1.03 * dt_max))
    text = str(rec[0].message)
    assert f"{lam.real:.4g}" in text and f"{dt_max:.4g}" in text
    assert np.abs(np.sort(sorted_gaps(past.w[-1], TAU)) - np.sort(eq.gaps)).max() > 1e-3


def test_batch_summaries_judge_by_the_equilibrium_too():
    base = circle(4).with_(steps=4000)
    vary = {"control.kw": [0.8, 1.0, 1.2, 1.4, 1.6]}
    res = platoon.simulate_batch(base, vary=vary, record="summary")
    for b, sc in enumerate(res.scenarios):
        s = platoon.metrics.summary(platoon.simulate(sc))
        assert s.converged_at is not None
        assert res.summary["converged_at"][b] == pytest.approx(s.converged_at, abs=1e-9)


def test_kw_never_moves_the_gaps_and_d_only_through_c_over_d():
    # At phi = 0, Kw (D mu_i - C wrap(w_i - w*)) = 0: the gaps depend on C / D alone, and not
    # at all on D under C = "auto" (C proportional to D). Batches solve once per distinct set
    # of what moves them; this is the truth that rests on.
    ref = platoon.equilibrium(circle(5)).gaps
    for kw, d in ((0.3, 1.0), (2.0, 0.4), (1.0, 3.0)):
        np.testing.assert_allclose(platoon.equilibrium(circle(5, kw=kw, D=d)).gaps, ref, atol=1e-12)
    fixed = platoon.equilibrium(circle(5, C=0.2, D=1.0)).gaps
    np.testing.assert_allclose(platoon.equilibrium(circle(5, C=0.4, D=2.0, kw=3.0)).gaps, fixed,
                               atol=1e-12)  # fmt: skip
    assert np.abs(fixed - platoon.equilibrium(circle(5, C=0.4, D=1.0)).gaps).max() > 1e-3


@pytest.mark.parametrize(
    ("control", "vary"),
    [
        ({}, {"control.D": [0.5, 1.0, 2.0, 1.0], "control.kw": [1.0, 0.6, 1.4, 1.0]}),
        ({"C": 0.3}, {"control.D": [0.6, 1.0, 1.4, 1.0], "control.kw": [1.0, 1.0, 1.0, 1.5]}),
        (
            {},
            {
                "spacing.d_opt": np.radians([26.0, 30.0, 34.0, 30.0]),
                "control.D": [1.0, 1.0, 1.0, 2.0],
            },
        ),
    ],
)
def test_varied_batches_judge_each_rollout_by_its_own_equilibrium(control, vary):
    base = circle(5, **control).with_(steps=3000)
    res = platoon.simulate_batch(base, vary=vary, record="summary")
    converged = 0
    for b, sc in enumerate(res.scenarios):
        s = platoon.metrics.summary(platoon.simulate(sc))
        got = res.summary["converged_at"][b]
        assert (s.converged_at is None and np.isnan(got)) or got == pytest.approx(
            s.converged_at, abs=1e-9
        ), (b, got, s.converged_at)
        converged += s.converged_at is not None
    assert converged >= 2  # the verdicts compared are not all "not converged"


def test_the_figure():
    from platoon.plot import equilibrium_figure

    traj = platoon.simulate(circle(4).with_(steps=3000, record_every=300))
    fig = equilibrium_figure(traj)
    assert len(fig.axes) == 2
    line = fig.axes[0].lines[0]
    np.testing.assert_allclose(
        line.get_ydata(), np.degrees(platoon.equilibrium(traj.scenario).gaps)
    )
