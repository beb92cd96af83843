"""The published runs of the thesis, reproduced."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon


def test_reference_circle_2_reproduces_the_published_log(reference_dir):
    traj = platoon.simulate(platoon.load_scenario("reference-circle-2"))
    assert len(traj) == 1000
    for i in range(2):
        ref = np.loadtxt(reference_dir / f"circle2_robot{i}.csv", delimiter=",")
        assert ref.shape == (1000, 6)
        ours = np.column_stack([traj.x[:, i], traj.w[:, i], traj.w_star, traj.path_error[:, i]])
        # The log keeps six significant digits: |value| < 10 rounds to within 5e-6.
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)


def test_csv_export_matches_the_reference_format(reference_dir, tmp_path):
    traj = platoon.simulate(platoon.load_scenario("reference-circle-2"))
    files = traj.to_csv(tmp_path)
    assert [f.name for f in files] == ["robot0.csv", "robot1.csv"]
    for i, f in enumerate(files):
        ours = np.loadtxt(f, delimiter=",")
        ref = np.loadtxt(reference_dir / f"circle2_robot{i}.csv", delimiter=",")
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)
    first = files[0].read_text().splitlines()[0]
    assert first == "-2,-2,0.5,0,-3.40413,-2.76708"  # the published first row, verbatim


def _hand_euler_step(x, w, w_star, *, a, k, T, kw, D, C, s, r, r_top, R, fprime):
    """One reference step written out from REFERENCE.md, independent of the core."""
    n = len(w)

    def wrap(v):
        return (v + math.pi) % (2 * math.pi) - math.pi

    def alpha(d):
        if d <= r:
            return 1.0
        if d <= R:
            return (R - d) / ((d - r_top) * (R - r)) * (r - r_top)
        return 0.0

    nx, nw = x.copy(), w.copy()
    for i in range(n):
        f = np.array([a * math.cos(w[i]), a * math.sin(w[i])])
        df = fprime(w[i])
        phi = x[i] - f
        mu = 0.0
        for j in range(n):
            if j != i:
                dd = wrap(w[i] - w[j])
                sign = 1.0 if dd > 0 else -1.0 if dd < 0 else (-1.0 if i < j else 1.0)
                mu += alpha(abs(dd)) * sign
        u = s * df - k * phi
        uw = s + k * phi @ df - C * kw * wrap(w[i] - w_star) + kw * D * mu
        nx[i] = x[i] + T * u
        nw[i] = wrap(w[i] + wrap(T * uw))
    return nx, nw, wrap(w_star + T * s)


@pytest.mark.parametrize("name", ["reference-circle-3", "reference-circle-3-kw05"])
def test_three_robot_circle_matches_a_hand_written_step(name):
    sc = platoon.load_scenario(name)
    traj = platoon.simulate(sc, steps=40)
    deg = math.pi / 180
    d, r, rt = 30 * deg, 15 * deg, 5 * deg
    C = 1.0 * (r - rt) / (2 * (d - rt) * (1.5 * d - r))  # thesis 5.2.2 with N = 3
    assert traj.coordination_gain == pytest.approx(C, rel=1e-14)
    x, w, ws = traj.x[0].copy(), traj.w[0].copy(), 0.0
    for step in range(40):
        x, w, ws = _hand_euler_step(
            x, w, ws, a=1.8, k=3.0, T=0.1, kw=sc.control.kw, D=1.0, C=C, s=-1.0, r=r,
            r_top=rt, R=1.5 * d, fprime=lambda v: np.array([-1.8 * math.sin(v), 1.8 * math.cos(v)]),
        )  # fmt: skip
        np.testing.assert_allclose(traj.x[step + 1], x, atol=1e-12)
        np.testing.assert_allclose(traj.w[step + 1], w, atol=1e-12)
        assert traj.w_star[step + 1] == pytest.approx(ws, abs=1e-12)


def test_reference_lissajous_uses_the_published_derivative():
    sc = platoon.load_scenario("reference-lissajous-3")
    a, b = 2.0, 0.5
    w = np.linspace(-math.pi, math.pi, 101)
    f, df = sc.path.eval(w)
    s, c = np.sin(w), np.cos(w)
    g = 1 + b * s**2
    np.testing.assert_allclose(f[:, 0], a * c / g, atol=1e-14)
    np.testing.assert_allclose(f[:, 1], a * s * c / g, atol=1e-14)
    # The thesis' hand-coded derivative: 0.6 where 2b = 1.0 belongs.
    np.testing.assert_allclose(df[:, 0], a * (-s * g - 0.6 * c**2 * s) / g**2, atol=1e-14)
    np.testing.assert_allclose(
        df[:, 1], a * (np.cos(2 * w) * g - 0.6 * c**2 * s**2) / g**2, atol=1e-14
    )
    # ... which differs from the true derivative of the built-in figure eight.
    true = platoon.Lissajous(a=a, b=b).eval(w)[1]
    assert np.abs(true - df).max() > 0.1
    traj = platoon.simulate(sc)
    summ = platoon.metrics.summary(traj)
    assert summ.order_settled and summ.tail_path_error < 0.2
