"""Batches that vary numbers by arrays (one column per field, no scenario per rollout) and step
small platoons four rollouts per vector lane set: the same bits as rollouts run one by one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import platoon
from platoon import ConfigError
from platoon import batch as batch_mod
from platoon.batch import SUMMARY_FIELDS


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(autouse=True)
def lanes(monkeypatch):
    """Batches here step in lanes where they can (the reference runs turn them off)."""
    monkeypatch.setattr(batch_mod, "_LANES", True)


def _scalar_summary(res_scenarios, monkeypatch, **kw):
    """The summaries of the same rollouts stepped one at a time (no lanes, scenario path)."""
    monkeypatch.setattr(batch_mod, "_LANES", False)
    try:
        return platoon.simulate_batch(list(res_scenarios), record="summary", **kw)
    finally:
        monkeypatch.setattr(batch_mod, "_LANES", True)


def _base(n: int, repulsion: str, steps: int = 120):
    base = platoon.load_scenario("reference-circle-3").with_(steps=steps)
    w = np.array([0.5, 1.0, 1.5, 2.1][:n])
    x = np.array([[-4.0, -4.0], [-3.5, 4.0], [2.0, 3.75], [1.0, -2.0]][:n])
    control = base.control.__class__(**{**base.control.__dict__, "repulsion": repulsion})
    return base.with_(robots=platoon.Robots(x=x, w=w), control=control)


@pytest.mark.filterwarnings("ignore::platoon.PlatoonWarning")
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(1, 4),
    b=st.integers(1, 9),
    repulsion=st.sampled_from(["bounded", "paper"]),
    seed=st.integers(0, 2**32 - 1),
    every=st.sampled_from([1, 3]),
)
def test_array_batches_equal_rollouts_one_by_one(monkeypatch, n, b, repulsion, seed, every):
    rng = np.random.default_rng(seed)
    base = _base(n, repulsion).with_(record_every=every)
    vary = {
        "control.kw": rng.uniform(0.5, 1.0, b),
        "control.k": rng.uniform(1.0, 4.0, b),
        "control.D": rng.uniform(0.5, 1.5, b),
        "control.speed": rng.choice([-1.0, 0.8], b),
        "spacing.d_opt": np.radians(rng.uniform(27, 33, b)),
        "target.w0": rng.uniform(-1, 1, b),
        "robots.w": base.robots.w + rng.uniform(-0.1, 0.1, (b, n)),
    }
    res = platoon.simulate_batch(base, vary=vary, record="summary", progress=False)
    assert isinstance(res.scenarios, batch_mod._Rollouts)
    ref = _scalar_summary(res.scenarios, monkeypatch)
    for f in SUMMARY_FIELDS:
        np.testing.assert_array_equal(_bits(res.summary[f]), _bits(ref.summary[f]), err_msg=f)
    for k in range(b):
        one = platoon.simulate(res.scenarios[k], progress=False)
        np.testing.assert_array_equal(_bits(res.final_x[k]), _bits(one.x[-1]))
        np.testing.assert_array_equal(_bits(res.final_w[k]), _bits(one.w[-1]))
        assert res.final_w_star[k] == one.w_star[-1]


def test_every_record_mode_on_the_array_path():
    base = platoon.load_scenario("reference-circle-3").with_(steps=200, record_every=7)
    kw = np.linspace(0.5, 1.0, 5)
    res = platoon.simulate_batch(base, vary={"control.kw": kw}, progress=False)
    for k in range(5):
        one = platoon.simulate(base.with_(control=res.scenarios[k].control), progress=False)
        assert res.scenarios[k].control.kw == kw[k]
        for a in ("x", "w", "w_star", "repulsion", "path_error"):
            np.testing.assert_array_equal(getattr(res, a)[k], getattr(one, a), err_msg=a)


@pytest.mark.filterwarnings("ignore::platoon.PlatoonWarning")
def test_seeds_of_generated_robots_by_arrays(monkeypatch):
    base = platoon.load_scenario("circle-11").with_(steps=80)
    base = base.with_(robots=platoon.Robots(count=4, layout="random", seed=1))
    res = platoon.simulate_batch(
        base, vary={"robots.seed": [3, 4, 5, 6, 7]}, record="summary", progress=False
    )
    assert isinstance(res.scenarios, batch_mod._Rollouts)
    ref = _scalar_summary(res.scenarios, monkeypatch)
    for f in SUMMARY_FIELDS:
        np.testing.assert_array_equal(_bits(res.summary[f]), _bits(ref.summary[f]), err_msg=f)
    np.testing.assert_array_equal(res.final_x, ref.final_x)


def test_one_rollout_going_non_finite_is_named_alone():
    base = platoon.load_scenario("reference-circle-3").with_(steps=400)
    # k = 30 at dt = 0.1: Euler's step blows up (rollout 5 only, in the second lane set).
    k = np.full(7, 3.0)
    k[5] = 30.0
    with pytest.warns(platoon.PlatoonWarning), pytest.raises(platoon.SimulationError) as e:
        platoon.simulate_batch(base, vary={"control.k": k}, record="summary", progress=False)
    assert "rollout 5" in str(e.value)
    one = base.with_(control=base.control.__class__(**{**base.control.__dict__, "k": 30.0}))
    with pytest.warns(platoon.PlatoonWarning), pytest.raises(platoon.SimulationError) as alone:
        platoon.simulate(one, progress=False)
    assert str(alone.value).split(": ")[-1] in str(e.value)


BAD = [
    ("control.kw", [0.5, math.nan, -1.0]),
    ("control.kw", [0.5, 0.6, -1.0]),
    ("control.k", [1.0, 0.0, 2.0]),
    ("control.k", [1.0, 2.0, math.inf]),
    ("control.D", [1.0, -0.1, 1.0]),
    ("control.C", [1.0, 0.5, -2.0]),
    ("control.speed", [1.0, math.nan, 1.0]),
    ("spacing.d_opt", [0.5, 0.1, 0.5]),
    ("spacing.r", [0.2, 0.3, 1.0]),
    ("spacing.r_top", [0.05, 0.3, 0.05]),
    ("spacing.R", [0.8, 0.4, 0.8]),
    ("target.w0", [0.0, 1.0, math.inf]),
]


@pytest.mark.parametrize("key, values", BAD)
def test_bad_columns_raise_the_scenario_path_s_error(monkeypatch, key, values):
    base = platoon.load_scenario("reference-circle-3")
    with pytest.raises(ConfigError) as fast:
        platoon.simulate_batch(base, vary={key: np.array(values)}, record="summary")
    with pytest.raises(ConfigError) as slow:
        batch_mod._variants(base, {key: values})
    assert (fast.value.field, fast.value.message) == (slow.value.field, slow.value.message)
    assert fast.value.field.startswith("vary[")


def test_bad_state_arrays_name_field_and_rollout():
    base = platoon.load_scenario("reference-circle-3")
    w = np.tile(base.robots.w, (3, 1))
    w[2, 1] = math.nan
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"robots.w": w}, record="summary")
    assert e.value.field == "vary[2].robots.w" and "finite" in e.value.message
    x = np.tile(base.robots.x, (2, 1, 1))
    x[1, 0, 0] = math.inf
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"robots.x": x}, record="summary")
    assert e.value.field == "vary[1].robots.x"
    # Wrong lengths: the scenario path's messages (robots count per rollout).
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"robots.w": [[0.1, 0.2], [0.3, 0.4]]})
    assert e.value.field.startswith("vary[0].robots")
    with pytest.raises(ConfigError) as e:
        platoon.simulate_batch(base, vary={"control.kw": [0.5, 0.6], "control.D": [1.0]})
    assert e.value.field == "vary"


@pytest.mark.parametrize(
    "vary",
    [
        {"control.kw": np.linspace(0.5, 1.5, 2000)},
        {"control.D": np.linspace(0.5, 1.5, 1000), "robots.seed": np.arange(1000)},
    ],
)
def test_a_varied_batch_builds_no_scenario_per_rollout(vary):
    # The point of varying by arrays: 10^4 Scenario objects cost more than stepping 10^4
    # three-robot rollouts (session 9's equilibrium targets built one per rollout, 3.5x the
    # batch's time). Neither the checks nor the summary's targets may build them.
    base = platoon.load_scenario("circle-11").with_(steps=20)
    res = platoon.simulate_batch(base, vary=vary, record="summary", progress=False)
    assert len(res) == len(next(iter(vary.values())))
    assert len(res.scenarios._built) <= 1  # type: ignore[attr-defined]
    # Still each rollout's own figures (a rollout built afterwards, run alone).
    one = platoon.simulate(res.scenarios[7], progress=False)
    s = platoon.metrics.summary(one)
    assert res.summary["final_path_error"][7] == s.final_path_error
