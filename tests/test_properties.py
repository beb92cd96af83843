"""The paper's claims checked on runs (platoon.metrics.properties), against brute force over the
trajectory arrays, on deliberately broken laws, through the CLI and in batch summaries."""

from __future__ import annotations

import importlib
import itertools
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import platoon
from platoon import properties as props_mod  # the function (platoon.properties is re-exported)
from platoon.cli import main
from platoon.metrics import properties

PROPS = importlib.import_module("platoon.properties")
PROPERTY_FIELDS = PROPS.PROPERTY_FIELDS


def _run(name: str, **changes: object) -> platoon.Trajectory:
    sc = platoon.load_scenario(name)
    return platoon.simulate(sc.with_(**changes) if changes else sc)


def _brute_wrap(a: np.ndarray, p: float) -> np.ndarray:
    return np.mod(a + p / 2, p) - p / 2


def _brute_since(ok: list[bool], t: np.ndarray) -> float | None:
    """The first time from which ``ok`` held to the end, by a loop from the end."""
    if not ok[-1]:
        return None
    k = len(ok) - 1
    while k > 0 and ok[k - 1]:
        k -= 1
    return float(t[k])


def test_platoon_properties_is_the_function():
    assert props_mod is properties and platoon.metrics.Properties is platoon.Properties


def test_reference_runs_pass_what_they_achieve_and_fail_what_they_do_not():
    p = properties(_run("reference-circle-2"))
    assert p.passed and not p.failures
    assert [c.passed for c in p.checks] == [True, True, True, True, None, True, True]
    assert "not given" in p.separation_space.note
    assert "d_opt" in p.equilibrium.note
    text = str(p)
    assert "FAIL" not in text and text.count("PASS") == 6 and "n/a" in text
    # 30 deg gaps against r = 15 deg, R = 45 deg: the margin is 15 deg either side.
    assert p.spacing.margin == pytest.approx(math.radians(15), abs=1e-6)
    # Three robots: ordered and spaced, but two pass within r of each other at the start
    # (issue 12), above r_top.
    q = properties(_run("reference-circle-3"))
    assert [c.name for c in q.failures] == ["separation_w"]
    assert q.r_top < q.min_w_gap < q.r and "above r_top" in q.separation_w.note
    assert str(q).splitlines()[0] == "properties          FAILED: separation in w [4]"


def test_margins_and_times_equal_brute_force_over_the_arrays():
    traj = _run("circle-11", steps=400)
    sc, t, w = traj.scenario, traj.t, traj.w
    p = properties(traj)
    period = traj.period
    assert period is not None
    n = traj.n_robots
    # Separation: every pair, wrapped, every row.
    pairs = np.stack(
        [
            np.abs(_brute_wrap(w[:, i] - w[:, k], period))
            for i, k in itertools.combinations(range(n), 2)
        ],
        axis=1,
    )
    row_min = pairs.min(axis=1)
    assert p.min_w_gap == pytest.approx(row_min.min(), abs=1e-12)
    assert p.separation_w.margin == pytest.approx(row_min.min() - sc.spacing.r, abs=1e-12)
    assert p.separation_w.passed == bool(row_min.min() > sc.spacing.r)
    assert p.separation_w.since == _brute_since(list(row_min > sc.spacing.r), t)
    # Path: the largest error, by np.linalg.norm.
    err = np.linalg.norm(traj.path_error, axis=2).max(axis=1)
    assert p.path.value == pytest.approx(err[-1], rel=1e-12)
    assert p.path.since == _brute_since(list(err < 5e-2), t)
    # Order: who follows whom, as tuples of successors.
    succ = []
    for row in w:
        order = sorted(range(n), key=lambda i: (row[i], i))
        succ.append(tuple(order[(order.index(i) + 1) % n] for i in range(n)))
    last = max((k for k in range(1, len(succ)) if succ[k] != succ[k - 1]), default=0)
    assert p.order.value == float(t[last])
    # Rate: unwrapped w - w* over the tail, against the target's.
    first = min(len(t) - 1, int(len(t) * 0.8))
    rel = np.unwrap(w[first:] - traj.w_star[first:, None], axis=0, period=period)
    rate = np.abs((rel[-1] - rel[0]) / (t[-1] - t[first])).max()
    assert p.rate.value == pytest.approx(rate, abs=1e-9)
    # Spacing: the consecutive gaps with the outside stretch dropped, against (r, R).
    srt = np.sort(w, axis=1)
    circ = np.concatenate([np.diff(srt, axis=1), srt[:, :1] + period - srt[:, -1:]], axis=1)
    kept = np.sort(circ, axis=1)[:, :-1]
    inside = (kept.min(axis=1) > sc.spacing.r) & (kept.max(axis=1) < sc.spacing.R)
    assert p.spacing.since == _brute_since(list(inside), t)
    m = min(kept[-1].min() - sc.spacing.r, sc.spacing.R - kept[-1].max())
    assert p.spacing.margin == pytest.approx(m, abs=1e-12)
    # N = 11 under the thesis' rule: the final gaps against platoon.equilibrium's, as sorted
    # values (the solver is independent of the stepping: a Newton solve of the w-dynamics).
    eq = platoon.equilibrium(sc)
    e = np.abs(np.sort(kept[-1]) - np.sort(np.asarray(eq.gaps))[: n - 1]).max()
    assert p.equilibrium.value == pytest.approx(e, abs=1e-12)
    assert "platoon.equilibrium" in p.equilibrium.note


def test_equilibrium_given_is_compared_and_checked():
    traj = _run("reference-circle-3")
    final = platoon.metrics.sorted_gaps(traj.w[-1], traj.period)
    p = properties(traj, expected_gaps=final + 1e-4)
    assert p.equilibrium.passed and p.equilibrium.value == pytest.approx(1e-4, rel=1e-6)
    far = properties(traj, expected_gaps=final + 0.1)
    assert far.equilibrium.passed is False and far.equilibrium.margin < 0
    with pytest.raises(platoon.ConfigError, match="expected_gaps"):
        properties(traj, expected_gaps=np.zeros(5))
    for bad in ({"tol_path": 0.0}, {"tol_rate": -1.0}, {"tol_gap": math.nan}, {"tail": 0.0}):
        with pytest.raises(platoon.ConfigError, match=next(iter(bad))):
            properties(traj, **bad)
    with pytest.raises(platoon.ConfigError, match="body_radius"):
        properties(traj, body_radius=-0.1)


def _broken(**control: float) -> platoon.Properties:
    """The properties of reference-circle-2 (which passes them all) under changed gains."""
    c = {"k": 3.0, "kw": 0.5, "D": 1.0, "speed": 1.0, **control}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        return properties(_run("reference-circle-2", control=platoon.Control(**c)))


def test_repulsion_off_fails_separation():
    # D = 0 with a fixed C: both robots are pulled to w*, nothing keeps them apart.
    p = _broken(D=0.0, C=1.0)
    assert p.separation_w.passed is False and p.separation_w.margin < -0.25
    assert p.min_w_gap < 1e-4 and p.spacing.passed is False
    assert p.path.passed and p.rate.passed  # what the repulsion does not touch still holds
    assert "separation in w [4]" in str(p).splitlines()[0]


def test_coordination_off_fails_the_equilibrium():
    # kw = 0: nothing pulls the w's to the target or apart; the transient leaves them far off.
    p = _broken(kw=0.0)
    assert p.equilibrium.passed is False and p.equilibrium.margin < -1.0
    assert p.spacing.passed is False
    assert p.path.passed and p.separation_w.passed


def test_huge_step_fails_path_convergence():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        traj = _run("reference-circle-2", dt=0.6, steps=100)
    p = properties(traj)
    assert p.path.passed is False and p.path.since is None and p.path.margin < -1.0
    assert "path convergence [1]" in str(p).splitlines()[0]


def test_stiff_coordination_fails_the_rate():
    # Kw C dt = 3, past Euler's 2: the w-dynamics ring instead of settling, and the robots'
    # rates are far from the target's.
    p = _broken(kw=30.0, C=1.0)
    assert p.rate.passed is False and p.rate.value > 1.0


@pytest.mark.parametrize("name", platoon.builtin_scenarios())
def test_every_builtin_run_prints_the_properties(name, tmp_path, capsys):
    status = main(["run", name, "--steps", "12", "--out", str(tmp_path), "--no-plots"])
    out = capsys.readouterr().out
    assert status == 0
    table = out[out.index("properties  ") :]
    for claim in ("path convergence [1]", "separation in w [4]", "order formed and kept"):
        assert claim in table
    assert "PASS" in table or "FAIL" in table
    # Robot mode has bodies; point robots say so.
    robot = platoon.load_scenario(name).robot_mode is not None
    assert ("not given" in table) != robot


def test_robot_bodies_are_checked_in_space():
    traj = _run("reference-robots-3", steps=200)
    p = properties(traj)
    xy = traj.pose[:, :, :2]
    d = min(
        np.linalg.norm(xy[:, i] - xy[:, k], axis=1).min()
        for i, k in itertools.combinations(range(3), 2)
    )
    clear = math.hypot(0.15, 0.15)  # two circumscribed discs of the 0.15 m box
    assert p.separation_space.value == pytest.approx(d, rel=1e-12)
    assert p.separation_space.margin == pytest.approx(d - clear, rel=1e-9)
    assert p.separation_space.passed == bool(d > clear)
    # A point run with a body given is checked on its positions.
    q = properties(_run("reference-circle-3"), body_radius=0.1)
    assert q.separation_space.passed is not None


@pytest.mark.parametrize(("name", "robots"), [("reference-circle-3", 3), ("lissajous-3", 3)])
def test_batch_summaries_equal_properties_of_the_same_rollouts(name, robots):
    seeds = [1, 2, 3, 4, 5]

    def robots_of(seed: int) -> platoon.Robots:
        return platoon.Robots(count=robots, seed=seed, layout="random", box=((-3, 3), (-3, 3)))

    base = platoon.load_scenario(name).with_(steps=300, robots=robots_of(0))
    res = platoon.simulate_batch(base, vary={"robots.seed": seeds}, record="summary")
    _same_as_properties(res, [base.with_(robots=robots_of(s)) for s in seeds])


def test_batch_summaries_equal_properties_on_the_general_loop():
    # Five robots: past the lanes' four, stepped by the general loop; and an open path.
    box = ((-4.0, 4.0), (-4.0, 4.0))
    base = platoon.load_scenario("circle-11").with_(steps=250)
    scs = [
        base.with_(robots=platoon.Robots(count=5, seed=s, layout="random", box=box))
        for s in (7, 8, 9)
    ]
    res = platoon.simulate_batch(scs, record="summary")
    _same_as_properties(res, scs)
    line = platoon.Scenario(
        name="line",
        path=platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.5)),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=1.0),
        spacing=platoon.Spacing(d_opt=0.6, r=0.3, r_top=0.05),
        robots=platoon.Robots(x=[[0.0, 1.0], [0.5, -1.0], [-1.0, 0.0]], w=[0.0, 0.1, -0.05]),
        steps=400,
        dt=0.05,
    )
    lines = [line, line.with_(robots=platoon.Robots(x=line.robots.x, w=[0.0, 0.5, -0.5]))]
    _same_as_properties(platoon.simulate_batch(lines, record="summary"), lines)


def _same_as_properties(res: platoon.BatchResult, scs: list[platoon.Scenario]) -> None:
    flags = {
        "path_pass": "path", "rate_pass": "rate", "spacing_pass": "spacing",
        "separation_pass": "separation_w", "order_pass": "order",
    }  # fmt: skip
    times = {
        "path_since": "path", "separation_since": "separation_w", "spacing_since": "spacing",
        "rate_since": "rate",
    }  # fmt: skip
    seen = set()
    assert len(set(res.summary["min_w_gap"].tolist())) == len(scs)  # different rollouts
    for b, sc in enumerate(scs):
        p = properties(platoon.simulate(sc))
        s = {k: v[b] for k, v in res.summary.items()}
        assert s["min_w_gap"] == p.min_w_gap
        assert s["rate_error"] == p.rate.value
        assert s["order_since"] == p.order.value
        assert bool(s["separation_top_pass"]) == (p.min_w_gap > p.r_top)
        for k, name in flags.items():
            assert bool(s[k]) == getattr(p, name).passed, (b, k)
            seen.add((k, bool(s[k])))
        for k, name in times.items():
            since = getattr(p, name).since
            assert (math.isnan(s[k]) and since is None) or s[k] == since, (b, k, s[k], since)
        # Properties.row(), which sweeps of one-by-one rollouts write, gives the batch's columns.
        row = p.row()
        for k in PROPERTY_FIELDS:
            want, got = row[k], s[k]
            if want is None:
                continue
            same = got == want or (math.isnan(float(got)) and math.isnan(float(want)))
            assert same, (b, k, got, want)
            seen.add((k, "row"))
    assert seen  # the comparisons ran


# Generated inputs: the array functions against brute force.

_period = st.sampled_from([2 * math.pi, 3.0, 7.5])


@settings(max_examples=60, deadline=None)
@given(
    period=_period,
    w=hnp.arrays(
        np.float64,
        st.tuples(st.integers(1, 6), st.integers(2, 7)),
        elements=st.floats(-0.4999, 0.4999),
    ),
)
def test_min_w_gaps_equal_every_pair_wrapped(period, w):
    w = w * period  # within one period, as the core keeps w
    got = PROPS.min_w_gaps(w, period)
    n = w.shape[1]
    want = np.min(
        [
            np.abs(_brute_wrap(w[:, i] - w[:, k], period))
            for i, k in itertools.combinations(range(n), 2)
        ],
        axis=0,
    )
    np.testing.assert_allclose(got, want, atol=1e-12)
    open_got = PROPS.min_w_gaps(w, None)
    open_want = np.min(
        [np.abs(w[:, i] - w[:, k]) for i, k in itertools.combinations(range(n), 2)], axis=0
    )
    np.testing.assert_allclose(open_got, open_want, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(ok=st.lists(st.booleans(), min_size=1, max_size=30))
def test_held_since_equals_a_loop(ok):
    t = np.arange(len(ok)) * 0.1
    assert PROPS.held_since(np.array(ok), t) == _brute_since(ok, t)


@settings(max_examples=60, deadline=None)
@given(
    period=_period,
    a=hnp.arrays(np.float64, st.integers(1, 20), elements=st.floats(-40, 40)),
)
def test_wrap_lands_in_the_half_period_and_keeps_the_class(period, a):
    got = PROPS.wrap(a, period)
    assert np.all(np.abs(got) <= period / 2 + 1e-12)
    k = (a - got) / period
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    closed=st.booleans(),
    codes=st.lists(st.permutations(range(4)), min_size=1, max_size=12),
)
def test_order_since_is_the_last_change_of_who_follows_whom(closed, codes):
    # Rows whose w puts the robots in the given orders (robot order[k] at 0.1 k).
    w = np.empty((len(codes), 4))
    for row, order in enumerate(codes):
        w[row, list(order)] = 0.1 * np.arange(4)
    t = np.arange(len(codes)) * 0.5
    period = 2 * math.pi if closed else None

    def key(order: list[int]) -> tuple[int, ...]:
        if not closed:
            return tuple(order)
        return tuple(order[(order.index(i) + 1) % 4] for i in range(4))

    keys = [key(list(o)) for o in codes]
    last = max((k for k in range(1, len(keys)) if keys[k] != keys[k - 1]), default=0)
    assert PROPS.order_since(w, t, period) == t[last]


@pytest.mark.filterwarnings("ignore::platoon.PlatoonWarning")
@pytest.mark.parametrize("n", [2, 4])
def test_batch_lanes_give_the_scalar_loops_property_bits(monkeypatch, n):
    from platoon import batch as batch_mod
    from platoon.batch import PROPERTY_FIELDS

    base = platoon.load_scenario("reference-circle-3").with_(
        steps=150, robots=platoon.Robots(count=n, seed=0, layout="random", box=((-4, 4), (-4, 4)))
    )
    rng = np.random.default_rng(n)
    vary = {
        "robots.seed": list(range(6)),
        "spacing.r": np.radians(rng.uniform(10, 20, 6)),
        "control.kw": rng.uniform(0.5, 3.0, 6),
    }
    monkeypatch.setattr(batch_mod, "_LANES", True)
    lanes = platoon.simulate_batch(base, vary=vary, record="summary", tol_rate=0.05)
    monkeypatch.setattr(batch_mod, "_LANES", False)
    scalar = platoon.simulate_batch(list(lanes.scenarios), record="summary", tol_rate=0.05)
    for f in PROPERTY_FIELDS:
        a, b = (
            np.asarray(x[f], dtype=np.float64).view(np.uint64)
            for x in (lanes.summary, scalar.summary)
        )
        np.testing.assert_array_equal(a, b, err_msg=f)
    assert len(set(lanes.summary["min_w_gap"].tolist())) == 6  # six different rollouts
