"""Distributed target estimation (target.mode = "estimated"): the estimator against its
analytic error recursion, the platoon against the shared-target run, graphs that split, delays
and losses, and the scenario fields."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import platoon
from platoon import ConfigError, Estimation, Target
from platoon.config.estimation import estimation_args as _estimation_args
from platoon.metrics import circular_order, sorted_gaps
from platoon.simulate import _build

TAU = 2 * math.pi


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + math.pi) % TAU - math.pi


def base(**changes: object) -> platoon.Scenario:
    return platoon.load_scenario("reference-circle-3").with_(**changes)


def estimated(sc: platoon.Scenario, **fields: object) -> platoon.Scenario:
    return sc.with_(
        target=Target(w0=sc.target.w0, mode="estimated", estimation=Estimation(**fields))  # type: ignore[arg-type]
    )


def error(traj: platoon.Trajectory) -> np.ndarray:
    """w_hat - w* per row and robot, wrapped."""
    assert traj.w_hat is not None
    return wrap(traj.w_hat - traj.w_star[:, None])


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_estimates_that_equal_w_star_give_the_shared_run_bit_for_bit(integrator: str) -> None:
    # Every robot told w* and starting at it: every correction is exactly 0, each estimate
    # advances as w* does, so the law sees the same target and the run is the shared one.
    sc = base(steps=400, integrator=integrator)
    shared = platoon.simulate(sc)
    est = platoon.simulate(estimated(sc, informed="all", graph="complete", w_hat0="target"))
    for name in ("x", "w", "w_star", "repulsion", "path_error"):
        np.testing.assert_array_equal(getattr(est, name), getattr(shared, name), err_msg=name)
    assert shared.w_hat is None
    np.testing.assert_array_equal(est.w_hat, np.repeat(shared.w_star[:, None], 3, axis=1))


def test_informed_robots_with_a_large_gain_approach_the_shared_run() -> None:
    # All told w*, each starting 0.4 rad off it, no links: e_i(k) = 0.4 (1 - dt gamma)^k, so
    # the law's target error, summed over the run, is 0.4 / gamma, and the run's distance from
    # the shared one shrinks about as 1 / gamma (at dt gamma = 1 the estimate is w* after one
    # step: one step of the law saw the wrong target).
    sc = base(steps=300)
    shared = platoon.simulate(sc)
    final, total = [], []
    for gain in (0.5, 2.0, 10.0):
        traj = platoon.simulate(
            estimated(sc, gain=gain, informed="all", graph=(), w_hat0=(0.4, 0.4, 0.4))
        )
        want = 0.4 * (1 - sc.dt * gain) ** np.arange(len(traj))
        np.testing.assert_allclose(error(traj), np.repeat(want[:, None], 3, axis=1), atol=1e-12)
        dev = np.abs(wrap(traj.w - shared.w))
        final.append(float(dev[-1].max()))
        total.append(float(dev.sum(axis=0).max() * sc.dt))
    assert final[0] > final[1] > final[2] and total[0] > total[1] > total[2]
    # 20 times the gain: about 20 times closer (measured 40x at the end, 22x summed).
    assert final[2] < 0.05 * final[0], final
    assert total[2] < 0.1 * total[0], total


def test_two_robots_error_decays_at_the_derived_consensus_rate() -> None:
    # Robot 0 told w*, robot 1 not, one link: e(k+1) = (I - dt gamma M) e(k) with
    # M = E^-1 (L + B) = [[1, -1/2], [-1, 1]], eigenvalues 1 -+ 1/sqrt(2). The slow mode decays
    # at gamma (1 - 1/sqrt(2)) in continuous time.
    sc0 = platoon.load_scenario("reference-circle-2")
    gain, dt = 2.0, sc0.dt
    w0 = float(sc0.target.w0)
    sc = estimated(sc0.with_(steps=300), gain=gain, graph=((0, 1),), w_hat0=(w0, w0 + 0.5))
    e = error(platoon.simulate(sc))
    m = np.array([[1.0, -0.5], [-1.0, 1.0]])
    step = np.eye(2) - dt * gain * m
    want = np.empty_like(e)
    want[0] = [0.0, 0.5]
    for k in range(1, len(e)):
        want[k] = step @ want[k - 1]
    np.testing.assert_allclose(e, want, atol=1e-12)
    slow = 1 - 1 / math.sqrt(2)
    late = np.arange(100, 300)
    rate = -np.polyfit(late * dt, np.log(np.abs(e[late, 1])), 1)[0]
    assert rate == pytest.approx(-math.log(1 - dt * gain * slow) / dt, rel=1e-6)
    assert rate == pytest.approx(gain * slow, rel=0.05)  # the continuous rate, O(dt) off


def test_a_split_graph_keeps_its_error_and_the_spacing_fails() -> None:
    # Robots {0, 1} (0 told w*) and {2} (alone, starting 1 rad ahead): robot 2's estimate
    # never learns w*, it keeps its 1 rad error (its rate is s), and its coordination term
    # pulls it towards a target 1 rad off: the gaps settle away from the shared run's.
    sc = base(steps=999)
    shared = platoon.simulate(sc)
    w0 = float(sc.target.w0)
    traj = platoon.simulate(
        estimated(sc, gain=2.0, graph=((0, 1),), w_hat0=(w0, w0 + 0.3, w0 + 1.0))
    )
    e = error(traj)
    np.testing.assert_allclose(e[:, 2], 1.0, atol=1e-9)
    assert np.abs(e[-1, :2]).max() < 1e-9
    gaps_shared = sorted_gaps(shared.w[-1], TAU)
    gaps = sorted_gaps(traj.w[-1], TAU)
    np.testing.assert_allclose(gaps_shared, math.radians(30), atol=1e-6)
    assert np.abs(gaps - gaps_shared).max() > math.radians(5), np.degrees(gaps)


def test_a_graph_in_w_that_splits_before_the_estimates_agree_breaks_the_spacing() -> None:
    # The same run as the connected case with graph "w", at gain 2 instead of 5: robots 1 and
    # 2 start from their own w, the path term drives the w's apart during the approach, robot
    # 0 (told w*) leaves the others' radius R before their estimates have learnt w*, and the
    # graph stays split: {1, 2} agree on a wrong target for ever, and the gaps settle far from
    # 30 deg.
    sc = base(steps=1500)
    traj = platoon.simulate(estimated(sc, gain=2.0, informed=1, graph="w"))
    e = error(traj)
    tail = e[-500:]
    assert np.abs(tail[:, 0]).max() < 1e-9
    np.testing.assert_allclose(tail[:, 1], tail[-1, 1], atol=1e-9)  # constant
    np.testing.assert_allclose(tail[:, 2], tail[:, 1], atol=1e-9)  # {1, 2} agree
    assert abs(tail[-1, 1]) > 0.5
    d = np.abs(wrap(traj.w[-500:, :1] - traj.w[-500:, 1:]))
    assert (d > sc.spacing.R).all()  # robot 0 has no neighbour within R
    gaps = sorted_gaps(traj.w[-1], TAU)
    assert np.abs(gaps - math.radians(30)).max() > math.radians(10), np.degrees(gaps)


@pytest.mark.parametrize(
    "fields",
    [
        {"graph": "w", "gain": 5.0},
        {"graph": "line", "delay": 4, "drop": 0.3},
        {"graph": "space", "distance": 2.0, "integrator": "rk4"},
    ],
)
def test_on_a_connected_graph_the_platoon_still_orders_and_spaces(fields: dict) -> None:
    # One robot told w*, the others starting from their own w: the estimates converge and
    # the platoon reaches the shared run's order and gaps (30 deg for three robots).
    fields = dict(fields)
    integrator = fields.pop("integrator", "euler")
    sc = base(steps=1500, integrator=integrator)
    shared = platoon.simulate(sc)
    traj = platoon.simulate(estimated(sc, **{"gain": 2.0, "informed": 1, **fields}))
    assert np.abs(error(traj)[-1]).max() < 1e-8
    gaps = sorted_gaps(traj.w[-1], TAU)
    np.testing.assert_allclose(gaps, sorted_gaps(shared.w[-1], TAU), atol=1e-6)
    np.testing.assert_allclose(gaps, math.radians(30), atol=1e-6)
    order = circular_order(traj.w[-300:], TAU)
    assert (order == order[-1]).all()
    assert tuple(order[-1]) == tuple(circular_order(shared.w[-1:], TAU)[0])


def test_delays_and_losses_repeat_for_a_seed_and_differ_between_seeds() -> None:
    sc = base(steps=800)
    fields = {"gain": 2.0, "graph": "ring", "delay": 3, "drop": 0.4}
    a = platoon.simulate(estimated(sc, seed=5, **fields))
    b = platoon.simulate(estimated(sc, seed=5, **fields))
    c = platoon.simulate(estimated(sc, seed=6, **fields))
    np.testing.assert_array_equal(a.w_hat, b.w_hat)
    np.testing.assert_array_equal(a.w, b.w)
    assert not np.array_equal(a.w_hat, c.w_hat)
    for t in (a, c):
        assert np.abs(error(t)[-1]).max() < 1e-8
    # Without losses the same run is another one again (losses act).
    d = platoon.simulate(estimated(sc, seed=5, **{**fields, "drop": 0.0}))
    assert not np.array_equal(a.w_hat, d.w_hat)


def test_the_estimates_are_saved_loaded_streamed_and_written_to_csv(tmp_path) -> None:
    sc = estimated(base(steps=50), gain=2.0)
    traj = platoon.simulate(sc)
    assert traj.w_hat.shape == traj.w.shape
    back = platoon.load_trajectory(traj.save(tmp_path / "saved"))
    np.testing.assert_array_equal(back.w_hat, traj.w_hat)
    assert back.scenario.target == sc.target
    streamed = platoon.simulate(sc, stream_to=tmp_path / "stream")
    np.testing.assert_array_equal(streamed.w_hat, traj.w_hat)
    np.testing.assert_array_equal(streamed.w, traj.w)
    # A shared run streamed into the same folder leaves no estimates behind.
    again = platoon.simulate(base(steps=50), stream_to=tmp_path / "stream")
    assert again.w_hat is None and platoon.load_trajectory(tmp_path / "stream").w_hat is None
    files = traj.to_csv(tmp_path / "csv", header=True)
    head = files[1].read_text().splitlines()
    assert head[0].split(",")[-1] == "w_hat"
    assert float(head[1].split(",")[-1]) == pytest.approx(traj.w_hat[0, 1], rel=1e-5)
    assert "w_hat rad" in (tmp_path / "csv" / "columns.txt").read_text()


def test_the_scenario_round_trips_through_toml() -> None:
    sc = estimated(
        base(),
        gain=3.0,
        informed=(0, 2),
        graph=((0, 1), (1, 2)),
        delay=2,
        drop=0.1,
        seed=9,
        w_hat0=(0.1, 0.2, 0.3),
    )
    text = sc.to_toml()
    assert platoon.Scenario.from_toml(text) == sc
    sc2 = estimated(base(), graph="w", w_radius=0.5)
    assert platoon.Scenario.from_toml(sc2.to_toml()) == sc2
    toml = (
        base()
        .to_toml()
        .replace(
            "[target]\nw0 = 0.0\n",
            '[target]\nw0 = 0.0\nmode = "estimated"\n\n[target.estimation]\nw_radius_deg = 40\n',
        )
    )
    got = platoon.Scenario.from_toml(toml)
    assert got.target.estimation.w_radius == pytest.approx(math.radians(40))
    # The shared default writes what it always wrote.
    assert "mode" not in base().to_toml()


def test_batches_and_robot_runs_refuse_estimated_targets() -> None:
    # (Sweeps run them one by one through simulate: tests/test_sweep.py.)
    sc = estimated(base(steps=10))
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch([sc, sc])
    assert e.value.field == "scenarios[0].target.mode"
    # Varying the target keeps the base's mode: the rollouts are refused, not run shared.
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(sc, vary={"target.w0": [0.0, 0.1]})
    assert e.value.field.endswith("target.mode")
    robots = platoon.load_scenario("reference-robots-3")
    with pytest.raises(ConfigError) as e:
        estimated(robots)
    assert e.value.field == "target.mode"
    # dp54 computes the shared w* at every stage; the estimator steps once per dt.
    with pytest.raises(ConfigError) as e:
        estimated(base(integrator="dp54"))
    assert e.value.field == "target.mode"
    with pytest.raises(ConfigError) as e:  # the equal design anchors on the shared w*
        estimated(base(control=dataclasses.replace(base().control, C="equal")))
    assert e.value.field == "target.mode"
    with pytest.raises(ConfigError) as e:  # the core says so too, to a caller of _core
        sim = _build(base(integrator="dp54"), "dp54", 1)
        platoon._core.EstimatedSimulation(sim, **_estimation_args(estimated(base())))
    assert e.value.field == "target.mode"


BAD = [
    ({"gain": -1.0}, "target.estimation.gain"),
    ({"gain": 20.0}, "target.estimation.gain"),  # dt gain = 2 > 1
    ({"gain": "big"}, "target.estimation.gain"),
    ({"informed": 4}, "target.estimation.informed"),
    ({"informed": [0, 3]}, "target.estimation.informed[1]"),
    ({"informed": [1, 1]}, "target.estimation.informed"),
    ({"informed": "some"}, "target.estimation.informed"),
    ({"graph": "star"}, "target.estimation.graph"),
    ({"graph": [[0, 5]]}, "target.estimation.graph[0]"),
    ({"graph": [[0]]}, "target.estimation.graph[0]"),
    ({"graph": 3}, "target.estimation.graph"),
    ({"graph": "space"}, "target.estimation.distance"),
    ({"graph": "space", "distance": -1}, "target.estimation.distance"),
    ({"graph": "line", "w_radius": 0.3}, "target.estimation.w_radius"),
    ({"w_radius": 0.0}, "target.estimation.w_radius"),
    ({"delay": -1}, "target.estimation.delay"),
    ({"delay": 1.5}, "target.estimation.delay"),
    ({"drop": 1.0}, "target.estimation.drop"),
    ({"drop": float("nan")}, "target.estimation.drop"),
    ({"seed": -3}, "target.estimation.seed"),
    ({"w_hat0": [0.0, 1.0]}, "target.estimation.w_hat0"),
    ({"w_hat0": "guess"}, "target.estimation.w_hat0"),
    ({"w_hat0": [0.0, float("inf"), 1.0]}, "target.estimation.w_hat0[1]"),
    ({"colour": 1}, "target.estimation.colour"),
]


@pytest.mark.parametrize(("table", "field"), BAD)
def test_bad_estimation_tables_name_their_field(table: dict, field: str) -> None:
    data = base().to_dict()
    data["target"] = {"w0": 0.0, "mode": "estimated", "estimation": table}
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == field


def test_bad_modes_name_their_field() -> None:
    data = base().to_dict()
    data["target"] = {"w0": 0.0, "mode": "guessed"}
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == "target.mode"
    data["target"] = {"w0": 0.0, "estimation": {"gain": 1.0}}
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == "target.estimation"


values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.integers(-3, 5), max_size=4),
    st.lists(st.lists(st.integers(-2, 5), max_size=3), max_size=3),
    st.lists(st.floats(allow_nan=True), max_size=4),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from([f.name for f in dataclasses.fields(Estimation)]), values))
def test_any_estimation_table_builds_or_raises_a_config_error(table: dict) -> None:
    # Whatever the table holds, the scenario either builds (and then steps) or says which
    # field is wrong: no other exception, no panic.
    data = base(steps=5).to_dict()
    data["target"] = {"w0": 0.0, "mode": "estimated", "estimation": table}
    try:
        sc = platoon.Scenario.from_dict(data)
    except ConfigError as e:
        assert e.field.startswith("target.estimation")
        return
    assert platoon.Scenario.from_toml(sc.to_toml()) == sc
    traj = platoon.simulate(sc)
    assert np.isfinite(traj.w_hat).all()


def test_the_cli_reports_the_estimates(tmp_path, capsys) -> None:
    from platoon.cli import main
    from platoon.estimates import estimate_line

    sc = estimated(base(steps=999, name="est"), gain=2.0, graph=((0, 1),))
    path = tmp_path / "est.toml"
    path.write_text(sc.to_toml())
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    # Robot 2 is alone and uninformed: it keeps its start, its own w = 1.5 rad, off w* = 0.
    assert "target estimates    final max |w_hat - w*| 1.500e+00 rad" in out
    assert "robots 2 still off by more than 0.001 rad" in out
    connected = platoon.simulate(estimated(base(steps=999), gain=5.0, graph="line"))
    line = estimate_line(connected)
    assert line is not None and "all within 0.001 rad from" in line
    assert estimate_line(platoon.simulate(base(steps=10))) is None


@pytest.mark.parametrize(
    "fields", [{"graph": "w"}, {"graph": "line", "delay": 5, "drop": 0.3}], ids=["w", "line"]
)
def test_five_robots_from_random_starts_reach_the_shared_runs_gaps(fields: dict) -> None:
    # The thesis' C gives five robots unequal gaps (30.45, 26.75, 26.75, 30.45 deg): the
    # estimated runs reach that same equilibrium (their order may differ: it is spontaneous).
    sc = base(
        steps=2000,
        robots=platoon.Robots(count=5, seed=3, layout="random", box=((-4, 4), (-4, 4))),
    )
    shared = platoon.simulate(sc)
    traj = platoon.simulate(estimated(sc, gain=2.0, **fields))
    assert np.abs(error(traj)[-1]).max() < 1e-5
    gaps = sorted_gaps(traj.w[-1], TAU)
    np.testing.assert_allclose(gaps, sorted_gaps(shared.w[-1], TAU), atol=1e-6)
    assert np.abs(gaps - math.radians(30)).max() > math.radians(3)  # not d_opt: the rule's
    order = circular_order(traj.w[-400:], TAU)
    assert (order == order[-1]).all()
