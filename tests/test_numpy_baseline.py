"""The core against an independent NumPy implementation of the same Euler step."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon
from platoon.bench.numpy_dgvf import NumpyPlatoon, circle, figure_eight


# The 300-robot case is deliberately stiff (D = 1 with 1.2-degree gaps: the spacing warning
# fires and the platoon scrambles), which exercises reorderings; only one-step agreement counts.
@pytest.mark.filterwarnings("ignore:Euler is unstable at the desired spacing")
@pytest.mark.parametrize("n", [3, 40, 300])
@pytest.mark.parametrize("kind", ["circle", "lissajous"])
def test_core_equals_numpy_baseline(n, kind):
    gap = 2 * math.pi / n
    spacing = platoon.Spacing(d_opt=0.9 * gap, r=0.5 * gap, r_top=0.1 * gap)
    control = platoon.Control(k=1.5, speed=-1.0, kw=0.8, D=1.0)
    path = platoon.Circle(radius=2.0) if kind == "circle" else platoon.Lissajous(a=2.0, b=0.5)
    rng = np.random.default_rng(n)
    w0 = rng.uniform(-math.pi, math.pi, n)
    w0[1] = w0[0]  # an exact tie
    x0 = path.eval(w0)[0] + rng.normal(scale=0.3, size=(n, 2))
    sc = platoon.Scenario(
        name="np", path=path, control=control, spacing=spacing,
        robots=platoon.Robots(x=x0, w=w0), steps=50, dt=0.05,
    )  # fmt: skip
    traj = platoon.simulate(sc)
    ref = NumpyPlatoon(
        path=circle(2.0) if kind == "circle" else figure_eight(2.0, 0.5),
        k=1.5, speed=-1.0, kw=0.8, D=1.0, C=sc.coordination_gain,
        r=spacing.r, r_top=spacing.r_top, R=spacing.R, dt=0.05,
    )  # fmt: skip
    # Step by step from the core's own states, so rounding differences (the sums run in another
    # order) are not amplified by the close encounters of a forming platoon.
    for step in range(50):
        x, w, ws = ref.step(traj.x[step], traj.w[step], float(traj.w_star[step]))
        np.testing.assert_allclose(traj.x[step + 1], x, atol=1e-12, rtol=0)
        dw = traj.w[step + 1] - w
        np.testing.assert_allclose(dw - 2 * math.pi * np.round(dw / (2 * math.pi)), 0, atol=1e-12)
        assert traj.w_star[step + 1] == pytest.approx(ws, abs=1e-12)
    # And the whole run from the same start, where the platoon is sparse enough not to amplify
    # rounding chaotically (300 robots 1.2 degrees apart do, within 50 steps).
    if n <= 40:
        x, w, _ = ref.run(x0.copy(), w0.copy(), 0.0, 50)
        np.testing.assert_allclose(traj.x[-1], x, atol=1e-8)


def test_bench_helpers_run_and_agree():
    """The benchmark's timing helpers run on small sizes (no timing asserted), and the laser
    bench's scenes give the same scans in Rust and NumPy."""
    from platoon.bench import laser, step
    from platoon.bench.numpy_raycast import boxes_from_dicts
    from platoon.bench.numpy_raycast import scan as numpy_scan

    sc = step.scenario(50, "lissajous", 20)
    rates = step.core_rates(sc, 20, (1, 2), 1)
    assert len(rates) == 2 and all(math.isfinite(r) and r > 0 for r in rates)
    obstacles, poses = laser.room_scene(3)
    assert laser.robot_steps(obstacles, poses, 1, 2) > 0
    world = laser._core.World(obstacles, laser.BODY, poses, laser=laser.LASER, threads=2)
    ref = numpy_scan(poses, boxes_from_dicts(obstacles), laser.RADIUS, **laser.LASER)
    np.testing.assert_allclose(world.scan(), ref, rtol=2e-7, atol=0)
