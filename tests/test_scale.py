"""Large platoons: convergence, and the same bits whatever the thread count."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon


def _ring(n: int, steps: int, **kw) -> platoon.Scenario:
    g = 2 * math.pi / n
    w0 = np.linspace(-math.pi, math.pi, n, endpoint=False)
    x0 = np.column_stack([2.4 * np.cos(w0), 2.4 * np.sin(w0)])  # 0.4 m off the path
    return platoon.Scenario(
        name="ring",
        path=platoon.Circle(radius=2.0),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=g),  # D scaled with d_opt
        spacing=platoon.Spacing(d_opt=g, r=0.5 * g, r_top=0.1 * g),
        robots=platoon.Robots(x=x0, w=w0),
        steps=steps,
        dt=0.02,
        **kw,
    )


def test_ten_thousand_robots_form_an_ordered_platoon():
    sc = _ring(10_000, 1500, record_every=50)
    traj = platoon.simulate(sc)
    s = platoon.metrics.summary(traj)
    assert s.order_settled
    assert s.final_path_error < 5e-3  # from 0.4 m; Euler's steady error at dt = 0.02
    assert s.w_rate == pytest.approx(0.5, abs=2e-3)
    gaps = platoon.metrics.sorted_gaps(traj.w[-1], 2 * math.pi)
    # The paper's property 3: every gap between r and R, here within 13% of d_opt.
    sp = sc.spacing
    assert sp.r < gaps.min() and gaps.max() < sp.R
    assert 0.99 * sp.d_opt < gaps.min() and gaps.max() < 1.13 * sp.d_opt


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_thread_count_does_not_change_a_bit(integrator):
    sc = _ring(6_000, 60, integrator=integrator)
    one = platoon.simulate(sc, threads=1)
    two = platoon.simulate(sc, threads=2)
    default = platoon.simulate(sc)
    for name in ("x", "w", "w_star", "repulsion", "path_error"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name))
        np.testing.assert_array_equal(getattr(default, name), getattr(one, name))
    with pytest.raises(platoon.ConfigError) as e:
        platoon.simulate(sc, threads=0)
    assert e.value.field == "threads"
