"""The step bench's start families, the Numba baseline against the core, the memory bench's
child (real numbers, no timings asserted)."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

import platoon
from platoon.bench import step

nb = step.numba_module()
# numba is in the test extra; without it only its own tests are skipped.
needs_numba = pytest.mark.skipif(nb is None, reason="numba not installed (the test extra has it)")


@pytest.mark.parametrize("kind", ["circle", "lissajous"])
def test_random_family_covers_the_period_near_the_path(kind):
    n = 10_000
    x, w = step.start("random", n, kind)
    period = 2 * math.pi
    assert x.shape == (n, 2) and w.shape == (n,)
    assert w.min() >= -period / 2 and w.max() < period / 2
    counts, _ = np.histogram(w, bins=20, range=(-period / 2, period / 2))
    assert counts.min() > 0.7 * n / 20  # uniform: every twentieth of the period taken
    off = x - step.path_of(kind).eval(w)[0]
    assert np.abs(off).max() <= step.SCATTER
    assert np.abs(off).max() > 0.95 * step.SCATTER  # scattered, not on the path
    # The same start every time (a fixed seed), as the scenario's explicit robots.
    again = step.scenario(n, kind, 10, "random").initial_state
    np.testing.assert_array_equal(again[0], x)
    np.testing.assert_array_equal(again[1], w)


@pytest.mark.parametrize("n", [3, 100, 10_000])
def test_crowded_family_is_far_closer_than_r(n):
    sc = step.scenario(n, "circle", 10, "crowded")
    even = step.scenario(n, "circle", 10, "even")
    assert sc.spacing == even.spacing and sc.control == even.control
    x, w = sc.initial_state
    gaps = np.diff(np.sort(w))
    assert np.median(gaps) < sc.spacing.r / 10
    assert np.ptp(w) < 2 * math.pi / step.CROWD
    np.testing.assert_allclose(x, sc.path.eval(w)[0], atol=0)


def _wrapped_err(a: np.ndarray, b: np.ndarray) -> float:
    d = a - b
    return float(np.abs(d - 2 * math.pi * np.round(d / (2 * math.pi))).max())


def _run(sc: platoon.Scenario) -> platoon.Trajectory:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        return platoon.simulate(sc.with_(record_every=1), progress=False)


FAMILIES = ["even", "random", "crowded"]
REPULSIONS = ["bounded", "paper"]


# The whole run from the same start, where rounding (the core's sincos against libm's, an ulp
# apart) is not amplified: close encounters under the paper's 1/(s - r) and crowded platoons
# of 100 amplify it chaotically within 50 steps, so those are checked step by step below.
@needs_numba
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize(("repulsion", "n"), [("bounded", 3), ("bounded", 100), ("paper", 3)])
def test_numba_kernel_runs_as_the_core(family, repulsion, n, threads):
    sc = step.scenario(n, "circle", 50, family, repulsion)
    traj = _run(sc)
    g = nb.Gains.of(sc).array()
    x, w, ws = nb.fresh(*sc.initial_state, sc.target.w0, g)
    done = 0
    for upto in (1, 10, 50):
        ws = nb.steps(x, w, ws, upto - done, g, threads)
        done = upto
        np.testing.assert_allclose(x, traj.x[upto], atol=1e-12, rtol=0)
        assert _wrapped_err(w, traj.w[upto]) < 1e-12
        assert ws == pytest.approx(float(traj.w_star[upto]), abs=1e-12)


# Step by step from the core's own rows: every family and repulsion, the parallel kernel too,
# a lissajous path, and platoons past the core's sorted-storage threshold.
@needs_numba
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("repulsion", REPULSIONS)
@pytest.mark.parametrize(("kind", "n"), [("circle", 100), ("lissajous", 5000)])
def test_numba_step_equals_the_core_step(family, repulsion, kind, n):
    sc = step.scenario(n, kind, 50, family, repulsion)
    traj = _run(sc)
    g = nb.Gains.of(sc).array()
    for upto in (1, 10, 50):
        for threads in (1, 2):
            x, w = traj.x[upto - 1].copy(), traj.w[upto - 1].copy()
            ws = nb.steps(x, w, float(traj.w_star[upto - 1]), 1, g, threads)
            np.testing.assert_allclose(x, traj.x[upto], atol=1e-12, rtol=0)
            assert _wrapped_err(w, traj.w[upto]) < 1e-12
            assert ws == pytest.approx(float(traj.w_star[upto]), abs=1e-12)


@needs_numba
def test_numba_rollout_and_batch_equal_the_core():
    sc = platoon.load_scenario("reference-circle-3")
    traj = platoon.simulate(sc, progress=False)
    g = nb.Gains.of(sc).array()
    x, w, ws = nb.rollout(*sc.initial_state, sc.target.w0, sc.steps, g)
    assert x.shape == traj.x.shape and w.shape == traj.w.shape
    np.testing.assert_allclose(x, traj.x, atol=1e-9, rtol=0)
    assert _wrapped_err(w, traj.w) < 1e-9
    np.testing.assert_allclose(ws, traj.w_star, atol=1e-12)
    base = sc.with_(steps=300)
    kw = np.array([0.5, 0.75, 1.0])
    res = platoon.simulate_batch(base, vary={"control.kw": kw}, record="summary")
    xf, wf, err, gap_min, gap_max = nb.batch_summaries(
        *base.initial_state, base.target.w0, base.steps, g, kw
    )
    for j, k in enumerate(kw):
        one = platoon.simulate(base.with_(control=replace(base.control, kw=float(k))))
        np.testing.assert_allclose(xf[j], one.x[-1], atol=1e-9, rtol=0)
        assert _wrapped_err(wf[j], one.w[-1]) < 1e-9
    np.testing.assert_allclose(err, res.summary["final_path_error"], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(gap_min, res.summary["final_gap_min"], atol=1e-9)
    np.testing.assert_allclose(gap_max, res.summary["final_gap_max"], atol=1e-9)


@pytest.mark.parametrize("impl", ["core", pytest.param("numba", marks=needs_numba), "numpy"])
def test_memory_child_measures_a_run(impl):
    from platoon.bench import memory

    r = memory.measure(impl, 200_000, 2)
    assert r.n == 200_000 and r.steps == 2
    assert r.per_robot > 0 and math.isfinite(r.per_robot)
    assert r.baseline > 200_000 * 3 * 8  # the start itself is resident


def test_step_bench_cells_run_small():
    """The bench's measuring functions run on a small size (no timing asserted)."""
    steady, first = step.measure("crowded", "circle", 50, nb)
    for cell in (steady, first):
        rates = [cell.core1, cell.core2, cell.numpy]
        rates += [cell.numba1, cell.numba2] if nb is not None else []
        assert all(math.isfinite(r) and r > 0 for r in rates)
    assert 1 <= first.numpy_steps <= step.FIRST
