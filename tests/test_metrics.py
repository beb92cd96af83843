"""Metrics against brute force and hand-made cases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import platoon
from platoon.metrics import circular_order, nearest_gap, sorted_gaps

TAU = 2 * math.pi


def _brute_gaps(w, period):
    """All pairwise forward distances; the N - 1 platoon gaps are the consecutive ones."""
    s = sorted(w)
    if period is None:
        return sorted(b - a for a, b in itertools.pairwise(s))
    circ = [b - a for a, b in itertools.pairwise(s)] + [s[0] + period - s[-1]]
    circ.remove(max(circ))
    return sorted(circ)


@pytest.mark.parametrize("period", [TAU, None])
def test_sorted_gaps_against_brute_force(period):
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = rng.integers(2, 9)
        w = rng.uniform(-math.pi, math.pi, n)
        ours = np.sort(sorted_gaps(w, period))
        np.testing.assert_allclose(ours, _brute_gaps(list(w), period), atol=1e-14)


def test_gaps_across_the_seam():
    w = np.array([math.pi - 0.1, -math.pi + 0.2, -math.pi + 0.5])
    np.testing.assert_allclose(sorted_gaps(w, TAU), [0.3, 0.3], atol=1e-14)
    np.testing.assert_allclose(nearest_gap(w[None, :], TAU)[0], [0.3, 0.3, 0.3], atol=1e-14)
    order = circular_order(w[None, :], TAU)[0]
    assert list(order) == [0, 1, 2]  # the platoon runs through +-pi in this order


def test_summary_of_the_reference_run():
    traj = platoon.simulate(platoon.load_scenario("reference-circle-3"))
    s = platoon.metrics.summary(traj)
    assert s.robots == 3 and s.steps == 999
    assert s.order_settled and sorted(s.final_order) == [0, 1, 2]
    np.testing.assert_allclose(s.final_gaps, math.radians(30), atol=1e-9)
    assert s.w_rate == pytest.approx(-1.0, abs=1e-4)
    assert 0.028 < s.final_path_error < 0.030  # Euler's steady error at T = 0.1
    # Converged: from then on errors stay within tolerance, just before they did not.
    i = int(np.searchsorted(traj.t, s.converged_at))
    err = np.linalg.norm(traj.path_error, axis=2).max(axis=1)
    gap_err = np.abs(sorted_gaps(traj.w, TAU) - math.radians(30)).max(axis=1)
    assert np.all(err[i:] < s.tolerance_path) and np.all(gap_err[i:] < s.tolerance_gap)
    assert err[i - 1] >= s.tolerance_path or gap_err[i - 1] >= s.tolerance_gap
    text = str(s)
    assert "30.000, 30.000 deg" in text and "settled" in text


@pytest.mark.parametrize("period", [TAU, None])
def test_nearest_gap_against_brute_force(period):
    rng = np.random.default_rng(2)
    w = rng.uniform(-math.pi, math.pi, (7, 80))
    w[3, 5] = w[3, 6]  # a tie
    if period is not None:
        w[4] += TAU * rng.integers(-2, 3, 80)  # unwrapped values must not matter
    d = w[:, :, None] - w[:, None, :]
    if period is not None:
        d -= period * np.round(d / period)
    d = np.abs(d)
    d[:, np.arange(80), np.arange(80)] = np.inf
    np.testing.assert_allclose(nearest_gap(w, period), d.min(axis=2), atol=1e-12)
    assert np.isnan(nearest_gap(w[:, :1], period)).all()
