"""Batches of rollouts against the same rollouts run one by one."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon
from platoon import ConfigError

ARRAYS = ("x", "w", "w_star", "repulsion", "path_error")


def test_batch_equals_rollouts_run_one_by_one():
    base = platoon.load_scenario("reference-circle-3").with_(steps=300, record_every=7)
    vary = {
        "control.kw": [0.5, 1.0, 0.8],
        "spacing.d_opt": [math.radians(30), math.radians(28), math.radians(33)],
        "control.speed": [-1.0, -0.7, 1.2],
    }
    res = platoon.simulate_batch(base, vary=vary)
    assert len(res) == 3 and res.x.shape == (3, 44, 3, 2) and res.w_star.shape == (3, 44)
    for b, sc in enumerate(res.scenarios):
        assert sc.control.kw == vary["control.kw"][b]
        one = platoon.simulate(sc)
        np.testing.assert_array_equal(res.t, one.t)
        for a in ARRAYS:
            np.testing.assert_array_equal(getattr(res, a)[b], getattr(one, a), err_msg=a)
        np.testing.assert_array_equal(res.final_x[b], one.x[-1])
        np.testing.assert_array_equal(res.trajectory(b).w, one.w)


def test_a_list_of_scenarios_and_3d_paths():
    knot = platoon.load_scenario("knot-3d").with_(steps=200)
    scs = [
        knot,
        knot.with_(robots=platoon.Robots(count=6, seed=9, layout="on_path", spread="random")),
    ]
    res = platoon.simulate_batch(scs, record=("x", "w"))
    assert set(res.arrays) == {"x", "w"}
    with pytest.raises(AttributeError, match="was not recorded"):
        res.repulsion  # noqa: B018
    for b, sc in enumerate(scs):
        one = platoon.simulate(sc)
        np.testing.assert_array_equal(res.x[b], one.x)


def test_float32_is_the_float64_run_rounded_once():
    base = platoon.load_scenario("circle-11").with_(steps=200)
    seeds = {"robots.seed": [1, 2, 3, 4]}
    f64 = platoon.simulate_batch(base, vary=seeds)
    f32 = platoon.simulate_batch(base, vary=seeds, dtype="float32")
    for a in ARRAYS:
        assert getattr(f32, a).dtype == np.float32
        np.testing.assert_array_equal(getattr(f32, a), getattr(f64, a).astype(np.float32))


@pytest.mark.parametrize(
    "name", ["reference-circle-3", "reference-lissajous-3", "knot-3d", "circle-11"]
)
def test_summary_in_rust_equals_metrics_summary(name):
    base = platoon.load_scenario(name)
    vary = {"control.kw": [0.5, 1.0]}
    res = platoon.simulate_batch(base, vary=vary, record="summary", tail=0.3, tol_path=0.03)
    assert res.arrays == {}
    for b, sc in enumerate(res.scenarios):
        s = platoon.metrics.summary(platoon.simulate(sc), tail=0.3, tol_path=0.03)
        got = {k: v[b] for k, v in res.summary.items()}
        assert got["final_path_error"] == pytest.approx(s.final_path_error, abs=1e-12)
        assert got["tail_path_error"] == pytest.approx(s.tail_path_error, abs=1e-12)
        assert got["max_gap_error"] == pytest.approx(s.max_gap_error, abs=1e-12)
        assert got["final_gap_min"] == pytest.approx(min(s.final_gaps), abs=1e-12)
        assert got["final_gap_max"] == pytest.approx(max(s.final_gaps), abs=1e-12)
        assert bool(got["order_settled"]) == s.order_settled
        if s.converged_at is None:
            assert math.isnan(got["converged_at"])
        else:
            assert got["converged_at"] == pytest.approx(s.converged_at, abs=1e-9)
        assert got["w_rate"] == pytest.approx(s.w_rate, abs=1e-9)
        assert got["duration"] == pytest.approx(s.duration)


def test_summary_on_an_open_path():
    sc = platoon.Scenario(
        name="line",
        path=platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.5)),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=1.0),
        spacing=platoon.Spacing(d_opt=0.6, r=0.3, r_top=0.05),
        robots=platoon.Robots(x=[[0.0, 1.0], [0.5, -1.0], [-1.0, 0.0]], w=[0.0, 0.1, -0.05]),
        steps=2000,
        dt=0.05,
        integrator="rk4",
    )
    res = platoon.simulate_batch([sc, sc], record="summary")
    s = platoon.metrics.summary(platoon.simulate(sc))
    assert res.summary["max_gap_error"][1] == pytest.approx(s.max_gap_error, abs=1e-12)
    assert res.summary["converged_at"][0] == pytest.approx(s.converged_at)
    assert res.summary["order_settled"].all() == s.order_settled


def test_thread_count_does_not_change_a_bit():
    base = platoon.load_scenario("circle-11").with_(steps=150)
    vary = {"robots.seed": list(range(12))}
    runs = [platoon.simulate_batch(base, vary=vary, threads=t) for t in (1, 2, None)]
    for other in runs[1:]:
        for a in ARRAYS:
            np.testing.assert_array_equal(getattr(other, a), getattr(runs[0], a))


def test_bad_batches_name_the_field():
    base = platoon.load_scenario("reference-circle-3")
    with pytest.raises(ConfigError, match=r"did you mean 'control\.kw'") as e:
        platoon.simulate_batch(base, vary={"control.kww": [1.0]})
    assert e.value.field == "vary.control.kww"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"control.kw": [1.0, 2.0], "control.D": [1.0]})
    assert e.value.field == "vary"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"control.kw": [1.0, -2.0]})
    assert e.value.field == "vary[1].control.kw"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch([base, platoon.load_scenario("reference-circle-2")])
    assert e.value.field == "scenarios[1].n_robots"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, record=("x", "speed"))
    assert e.value.field == "record"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, dtype="float16")
    assert e.value.field == "dtype"
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch([])
    assert e.value.field == "scenarios"


def test_ctrl_c_returns_every_row_computed(monkeypatch):
    import importlib
    import os
    import signal
    import threading

    monkeypatch.setattr(importlib.import_module("platoon.batch"), "CHUNK_ROBOT_STEPS", 3 * 64 * 20)
    base = platoon.load_scenario("reference-circle-3").with_(steps=10**6, record_every=10)
    vary = {"control.kw": np.linspace(0.5, 1.0, 64)}
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(platoon.SimulationInterrupted) as stop:
        platoon.simulate_batch(base, vary=vary, record=("w",), progress=False)
    timer.join()
    res = stop.value.trajectory
    assert not res.complete and 2 < len(res.t) < 10**5
    assert np.all(np.diff(res.t) > 0)
    # The rows are exactly those of an uninterrupted run of the same length.
    steps = round(res.t[-1] / base.dt)
    ref = platoon.simulate_batch(base.with_(steps=steps), vary=vary, record=("w",))
    np.testing.assert_array_equal(res.w, ref.w)
    np.testing.assert_array_equal(res.t, ref.t)


def test_robot_scenarios_are_refused():
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(platoon.load_scenario("reference-robots-3"))
    assert e.value.field == "scenarios[0]"
