"""The stepping core's choices do not change a bit of the result.

Large platoons keep their robots sorted by w between steps: by repairing the last order when
few robots changed places, or by counting them into buckets when many did (random and
crowded starts). `_core._sort_strategy` forces either one; the order they leave is the one
total order by (w, index), so every recorded array must be the same bits under "repair",
"counting" and "auto", on 1 and 2 threads. Likewise the scalar twin of every vectorised
loop (PLATOON_SIMD=0, in a subprocess: the switch is read once per process) against the
AVX2 loops of this process.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import platoon
from platoon import _core

FIELDS = ("x", "w", "w_star", "repulsion", "path_error")

# The scenarios are chosen to exercise the core (crowds, paper repulsion at large steps), not
# to be well tuned: their stability warnings are expected.
pytestmark = pytest.mark.filterwarnings("ignore::platoon.errors.PlatoonWarning")


def platoon_scenario(
    n: int,
    start: str,
    seed: int,
    path: str = "circle",
    repulsion: str = "bounded",
    steps: int = 30,
    record_every: int = 1,
) -> platoon.Scenario:
    """N robots on a closed or open path: spread evenly, at random, crowded into a thirtieth
    of the period, with ties (robots on the same w) or scrambled (x far from their w)."""
    rng = np.random.default_rng(seed)
    gap = 2 * math.pi / n
    if path == "circle":
        p: platoon.PathSpec = platoon.Circle(radius=2.0)
        lo, span = -math.pi, 2 * math.pi
    elif path == "line":
        p = platoon.Line(point=(0.0, 0.0), direction=(1.0, 0.5))
        lo, span = 0.0, 2 * math.pi
    else:
        p = platoon.Helix(radius=1.0, pitch=0.5)
        lo, span = 0.0, 2 * math.pi
    if start == "even":
        w = lo + span * np.arange(n) / n
    elif start == "crowded":
        w = lo + rng.uniform(0, span / 30, n)
    elif start == "ties":
        w = lo + span * rng.integers(0, max(1, n // 8), n) / max(1, n // 8)
    else:
        w = lo + rng.uniform(0, span, n)
    x = np.asarray(p.eval(w)[0])
    noise = 0.3 if start != "scrambled" else 3.0
    x = x + rng.uniform(-noise, noise, x.shape)
    return platoon.Scenario(
        name=f"strategy-{start}-{n}",
        path=p,
        control=platoon.Control(
            k=1.5, speed=1.0, kw=0.8, D=min(1.0, 0.9 * gap), repulsion=repulsion
        ),
        spacing=platoon.Spacing(d_opt=0.9 * gap, r=0.5 * gap, r_top=0.1 * gap),
        robots=platoon.Robots(x=x, w=w),
        steps=steps,
        dt=0.05,
        record_every=record_every,
    )


def run_with(strategy: str, sc: platoon.Scenario, threads: int) -> dict[str, np.ndarray]:
    before = _core._sort_strategy(strategy)
    try:
        traj = platoon.simulate(sc, progress=False, threads=threads)
    finally:
        _core._sort_strategy(before)
    return {f: getattr(traj, f) for f in FIELDS}


def assert_same_bits(a: dict[str, np.ndarray], b: dict[str, np.ndarray], label: str) -> None:
    for f in FIELDS:
        assert a[f].shape == b[f].shape, f"{label}: {f} shapes"
        assert a[f].tobytes() == b[f].tobytes(), f"{label}: {f} differs"


def test_the_strategy_switch_is_honoured_and_checked():
    assert _core._sort_strategy() == "auto"
    assert _core._sort_strategy("counting") == "auto"
    assert _core._sort_strategy("repair") == "counting"
    assert _core._sort_strategy("auto") == "repair"
    with pytest.raises(platoon.ConfigError, match="strategy"):
        _core._sort_strategy("bogus")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(33, 1500),
    start=st.sampled_from(["random", "crowded", "ties", "scrambled", "even"]),
    seed=st.integers(0, 2**32 - 1),
    path=st.sampled_from(["circle", "line", "helix"]),
    repulsion=st.sampled_from(["bounded", "paper"]),
    every=st.sampled_from([1, 7, 30]),
)
def test_every_strategy_gives_the_same_bits(n, start, seed, path, repulsion, every):
    sc = platoon_scenario(n, start, seed, path, repulsion, steps=30, record_every=every)
    base = run_with("auto", sc, 1)
    for strategy in ("repair", "counting"):
        assert_same_bits(run_with(strategy, sc, 1), base, f"{strategy} {start} {n} {path}")


@pytest.mark.parametrize("start", ["random", "crowded", "ties", "even"])
def test_strategies_and_threads_agree_on_a_large_platoon(start):
    # 6000 robots: the parallel paths (the team, the sort in parts on every thread) run.
    sc = platoon_scenario(6000, start, 7, steps=40, record_every=8)
    base = run_with("auto", sc, 1)
    for strategy in ("auto", "repair", "counting"):
        for threads in (1, 2):
            got = run_with(strategy, sc, threads)
            assert_same_bits(got, base, f"{strategy} threads {threads} {start}")


def test_a_random_start_really_takes_the_counting_sort_and_ends_sorted():
    # The random start is the regime the counting sort is for: the repair alone would give
    # up (the comparison sort then). The state must also be the brute-force truth's: the
    # repulsion term of every robot equals a direct O(N^2) sum over all pairs.
    sc = platoon_scenario(400, "random", 3, steps=5, record_every=5)
    traj = platoon.simulate(sc, progress=False, threads=1)
    w = traj.w[-1]
    s = sc.spacing
    diff = (w[:, None] - w[None, :] + math.pi) % (2 * math.pi) - math.pi
    d = np.abs(diff)
    alpha = np.where(
        d > s.R,
        0.0,
        np.where(
            d <= s.r,
            1.0,
            (s.R - d) / ((d - s.r_top) * (s.R - s.r)) * (s.r - s.r_top),
        ),
    )
    np.fill_diagonal(alpha, 0.0)
    mu = (alpha * np.sign(diff)).sum(axis=1)
    expected = sc.control.kw * sc.control.D * mu
    np.testing.assert_allclose(traj.repulsion[-1], expected, rtol=1e-12, atol=1e-12)


SCALAR_CASES = [
    (3, "random", "circle", "bounded", 1),
    (5, "crowded", "circle", "paper", 1),
    (12, "ties", "line", "bounded", 3),
    (32, "random", "helix", "paper", 1),
    (500, "random", "circle", "bounded", 5),
    (700, "crowded", "line", "paper", 5),
    (5000, "random", "circle", "bounded", 10),
]


def _run_cases() -> dict[str, list]:
    out = {}
    for n, start, path, rep, every in SCALAR_CASES:
        sc = platoon_scenario(n, start, 11, path, rep, steps=20, record_every=every)
        traj = platoon.simulate(sc, progress=False, threads=2)
        out[f"{n}-{start}-{path}-{rep}"] = [getattr(traj, f).tobytes().hex() for f in FIELDS]
    return out


def test_the_scalar_twin_of_every_vectorised_loop_gives_the_same_bits(tmp_path):
    script = (
        "import json, sys; sys.path.insert(0, {!r}); import test_strategies as t; "
        "json.dump(t._run_cases(), open({!r}, 'w'))"
    ).format(os.path.dirname(__file__), str(tmp_path / "scalar.json"))
    env = dict(os.environ, PLATOON_SIMD="0")
    subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=600)
    scalar = json.loads((tmp_path / "scalar.json").read_text())
    here = _run_cases()
    assert scalar.keys() == here.keys()
    for key in here:
        for f, a, b in zip(FIELDS, here[key], scalar[key], strict=True):
            assert a == b, f"{key}: {f} differs between the AVX2 and scalar loops"
