"""Numba baselines of the DGVF Euler step, beside the NumPy one (needs ``numba``:
``pip install platoon[bench]``).

Three kernels, each the same law as :mod:`platoon.bench.numpy_dgvf` and the core (bounded or
paper repulsion, the reference's Euler update, the coordination term towards w*), written as
a Numba user would:

- :func:`run_steps` (serial ``@njit``) and :func:`run_steps_parallel` (``@njit(parallel=True)``,
  ``prange`` over robots and buckets): every step, a counting sort of w into N buckets, each
  bucket sorted by (w, index), neighbours walked from the sorted order, then the law and the
  update. Large platoons on closed 2-D paths (circle, figure eight).
- :func:`batch_summaries`: ``prange`` over rollouts of a small platoon (the 3-robot reference
  circle with one Kw per rollout), dense neighbours; returns each rollout's final state, its
  final path error and its final smallest and largest neighbour gap (the gaps of
  ``platoon.metrics.sorted_gaps``): a part of ``simulate_batch(record="summary")``'s figures.
- :func:`rollout`: one small rollout, dense neighbours, every row of x, w and w* recorded, as
  ``platoon.simulate`` records them.

Kernels compile on their first call (seconds); :func:`warm_up` compiles them all.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import njit, prange

import platoon

CIRCLE, FIGURE_EIGHT = 0, 1
BOUNDED, PAPER = 0, 1

# Indices into the gains array `g` every kernel takes (one array: fewer arguments to pass).
K, SPEED, KW, D, C, R, R_TOP, BIG_R, ALPHA_MAX, DT, PERIOD, PATH_A, PATH_B, PATH_KIND, REP = range(
    15
)
N_GAINS = 15


@dataclass(frozen=True)
class Gains:
    """The scalars of a scenario the kernels need, packed by :meth:`array`."""

    k: float
    speed: float
    kw: float
    D: float
    C: float
    r: float
    r_top: float
    R: float
    alpha_max: float
    dt: float
    path_kind: int
    path_a: float
    path_b: float = 0.0
    repulsion: int = BOUNDED
    period: float = 2 * math.pi

    @classmethod
    def of(cls, sc: platoon.Scenario, kw: float | None = None) -> Gains:
        """The gains of ``sc`` (a circle or a Lissajous figure eight, one gain k for both axes),
        with Kw replaced by ``kw`` when given."""
        c, s, p = sc.control, sc.spacing, sc.path
        ks = set(c.k_per_axis(sc.dim))
        if len(ks) != 1 or sc.dim != 2:
            raise ValueError("the Numba kernels take 2-D paths and one gain k")
        if isinstance(p, platoon.Circle):
            kind, a, b = CIRCLE, float(p.radius), 0.0
        elif isinstance(p, platoon.Lissajous):
            kind, a, b = FIGURE_EIGHT, float(p.a), float(p.b)
        else:
            raise ValueError(f"the Numba kernels take circles and figure eights, not {p.type}")
        return cls(
            k=ks.pop(), speed=c.speed, kw=c.kw if kw is None else kw, D=c.D,
            C=sc.coordination_gain, r=s.r, r_top=s.r_top, R=s.R, alpha_max=c.alpha_max,
            dt=sc.dt, path_kind=kind, path_a=a, path_b=b,
            repulsion=PAPER if c.repulsion == "paper" else BOUNDED,
        )  # fmt: skip

    def array(self) -> np.ndarray:
        """The gains as the kernels take them."""
        g = np.empty(N_GAINS)
        g[[K, SPEED, KW, D, C, R, R_TOP, BIG_R, ALPHA_MAX, DT, PERIOD]] = (
            self.k, self.speed, self.kw, self.D, self.C, self.r, self.r_top, self.R,
            self.alpha_max, self.dt, self.period,
        )  # fmt: skip
        g[[PATH_A, PATH_B, PATH_KIND, REP]] = (
            self.path_a,
            self.path_b,
            self.path_kind,
            self.repulsion,
        )
        return g


@njit(cache=True)
def _wrap(a: float, period: float) -> float:
    """Into [-period/2, period/2], as the core's wrap (a compare for one turn off)."""
    half = 0.5 * period
    if abs(a) <= period:
        if a >= half:
            return a - period
        if a <= -half:
            return a + period
        return a
    q = a / period
    n = math.floor(abs(q) + 0.5)  # round half away from zero, as Rust's round
    return a - period * (n if q >= 0 else -n)


@njit(cache=True)
def _path(g: np.ndarray, w: float) -> tuple[float, float, float, float]:
    """f(w) and f'(w): (fx, fy, dfx, dfy)."""
    s, c = math.sin(w), math.cos(w)
    a = g[PATH_A]
    if g[PATH_KIND] == CIRCLE:
        return a * c, a * s, -a * s, a * c
    b = g[PATH_B]
    gg = 1 + b * s * s
    dg = 2 * b * s * c
    return (
        a * c / gg,
        a * s * c / gg,
        a * (-s * gg - c * dg) / gg**2,
        a * ((c * c - s * s) * gg - s * c * dg) / gg**2,
    )


@njit(cache=True)
def _alpha(g: np.ndarray, s: float) -> float:
    """alpha(s): bounded (thesis eq. 2.8) or paper (eq. 2.7 capped at alpha_max)."""
    r, big_r = g[R], g[BIG_R]
    if s > big_r:
        return 0.0
    if g[REP] == BOUNDED:
        if s <= r:
            return 1.0
        return (big_r - s) / ((s - g[R_TOP]) * (big_r - r)) * (r - g[R_TOP])
    if s <= r:
        return g[ALPHA_MAX]
    return min(1.0 / (s - r) - 1.0 / (big_r - r), g[ALPHA_MAX])


@njit(cache=True)
def _direction(d: float, i: int, k: int) -> float:
    """sign(w_i - w_k), ties to -1 for the lower index (the reference's tie-break)."""
    if d > 0.0:
        return 1.0
    if d < 0.0 or i < k:
        return -1.0
    return 1.0


@njit(cache=True)
def _update(x: np.ndarray, w: np.ndarray, i: int, mu: float, w_star: float, g: np.ndarray) -> None:
    """Robot i's Euler step under the DGVF law, in place: x += dt u_x,
    w = wrap(w + wrap(dt u_w))."""
    fx, fy, dfx, dfy = _path(g, w[i])
    k, speed, kw, dt, period = g[K], g[SPEED], g[KW], g[DT], g[PERIOD]
    kx = k * (x[i, 0] - fx)
    ky = k * (x[i, 1] - fy)
    rep = kw * g[D] * mu
    uw = (speed - g[C] * kw * _wrap(w[i] - w_star, period) + rep) + (kx * dfx + ky * dfy)
    x[i, 0] = x[i, 0] + (dfx * speed - kx) * dt
    x[i, 1] = x[i, 1] + (dfy * speed - ky) * dt
    w[i] = _wrap(w[i] + _wrap(dt * uw, period), period)


@njit(cache=True)
def _walk(p: int, ws: np.ndarray, order: np.ndarray, g: np.ndarray) -> float:
    """mu of the robot at sorted position p: its neighbours within R behind, then ahead,
    around the seam of the closed path (the distance w_i - w_k, + period past it)."""
    n = ws.size
    p = np.int64(p)  # a prange index may be unsigned: q - 1 must stay an integer
    i, wi, big_r, period = order[p], ws[p], g[BIG_R], g[PERIOD]
    total = 0.0
    seen = 0
    q, off = p, 0.0
    while seen < n - 1:
        if q == 0:
            q, off = n - 1, period
        else:
            q -= 1
        d = wi - ws[q] + off
        if d > big_r:
            break
        seen += 1
        a = _alpha(g, abs(d))
        if a != 0.0:
            total += a * _direction(d, i, order[q])
    q, off = p, 0.0
    while seen < n - 1:
        if q == n - 1:
            q, off = 0, period
        else:
            q += 1
        ahead = ws[q] - wi + off
        if ahead > big_r:
            break
        seen += 1
        a = _alpha(g, ahead)
        if a != 0.0:
            total += a * _direction(-ahead, i, order[q])
    return total


def _run_steps(x: np.ndarray, w: np.ndarray, w_star: float, steps: int, g: np.ndarray) -> float:
    """`steps` Euler steps of (x, w) in place; returns the final w*."""
    n = w.size
    period = g[PERIOD]
    half, scale = 0.5 * period, n / period
    bucket = np.empty(n, np.int64)
    start = np.empty(n + 1, np.int64)
    cursor = np.empty(n, np.int64)
    order = np.empty(n, np.int64)
    ws = np.empty(n)
    mu = np.empty(n)
    for _ in range(steps):
        # The counting sort: each robot's bucket (w's share of the period), the buckets'
        # starts, the robots scattered into them in index order.
        for i in prange(n):
            bucket[i] = min(max(int((w[i] + half) * scale), 0), n - 1)
        start[:] = 0
        for i in range(n):
            start[bucket[i] + 1] += 1
        for b in range(n):
            start[b + 1] += start[b]
        cursor[:] = start[:n]
        for i in range(n):
            b = bucket[i]
            order[cursor[b]] = i
            cursor[b] += 1
        # Each bucket by (w, index): insertion sort, the buckets hold one robot on average
        # (the bucket is monotone in w, so the whole order is sorted).
        for c in prange(n):
            first = start[c]
            for e in range(first + 1, start[c + 1]):
                j = order[e]
                wj = w[j]
                q = e - 1
                while q >= first and (w[order[q]] > wj or (w[order[q]] == wj and order[q] > j)):
                    order[q + 1] = order[q]
                    q -= 1
                order[q + 1] = j
        for p in prange(n):
            ws[p] = w[order[p]]
        for pos in prange(n):
            mu[order[pos]] = _walk(pos, ws, order, g)
        for i in prange(n):
            _update(x, w, i, mu[i], w_star, g)
        w_star = _wrap(w_star + g[DT] * g[SPEED], period)
    return w_star


def _renamed(fn: Callable[..., Any], name: str) -> Callable[..., Any]:
    """A copy of `fn` under another name: Numba's on-disk cache files go by the name, and the
    serial and the parallel kernel compile the same source differently."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, name)
    copy.__qualname__ = name
    return copy


run_steps = njit(cache=True)(_renamed(_run_steps, "run_steps"))
run_steps_parallel = njit(cache=True, parallel=True)(_renamed(_run_steps, "run_steps_parallel"))


@njit(cache=True)
def _dense_mu(w: np.ndarray, i: int, g: np.ndarray) -> float:
    """mu of robot i by direct summation over all others (small platoons)."""
    total = 0.0
    for k in range(w.size):
        if k != i:
            d = _wrap(w[i] - w[k], g[PERIOD])
            a = _alpha(g, abs(d))
            if a != 0.0:
                total += a * _direction(d, i, k)
    return total


@njit(cache=True)
def _dense_step(
    x: np.ndarray, w: np.ndarray, w_star: float, mu: np.ndarray, g: np.ndarray
) -> float:
    for i in range(w.size):
        mu[i] = _dense_mu(w, i, g)
    for i in range(w.size):
        _update(x, w, i, mu[i], w_star, g)
    return _wrap(w_star + g[DT] * g[SPEED], g[PERIOD])


@njit(cache=True)
def rollout(
    x0: np.ndarray, w0: np.ndarray, w_star0: float, steps: int, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One rollout of a small platoon, every row recorded: x (S, N, 2), w (S, N), w* (S,),
    S = steps + 1 (row 0 the start)."""
    n = w0.size
    xs = np.empty((steps + 1, n, 2))
    wr = np.empty((steps + 1, n))
    wsr = np.empty(steps + 1)
    x, w = x0.copy(), w0.copy()
    _wrap_all(w, g[PERIOD])  # as the core wraps its start
    mu = np.empty(n)
    w_star = _wrap(w_star0, g[PERIOD])
    xs[0], wr[0], wsr[0] = x, w, w_star
    for s in range(steps):
        w_star = _dense_step(x, w, w_star, mu, g)
        xs[s + 1], wr[s + 1], wsr[s + 1] = x, w, w_star
    return xs, wr, wsr


@njit(cache=True)
def _gaps(w: np.ndarray, period: float) -> tuple[float, float]:
    """The smallest and largest of metrics.sorted_gaps on a closed path (the N circular gaps
    less the largest)."""
    s = np.sort(w)
    n = s.size
    circ = np.empty(n)
    circ[: n - 1] = s[1:] - s[: n - 1]
    circ[n - 1] = (s[0] + period) - s[n - 1]
    big = np.argmax(circ)
    lo, hi = np.inf, -np.inf
    for j in range(n):
        if j != big:
            lo, hi = min(lo, circ[j]), max(hi, circ[j])
    return lo, hi


@njit(cache=True, parallel=True)
def batch_summaries(
    x0: np.ndarray, w0: np.ndarray, w_star0: float, steps: int, g: np.ndarray, kw: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`kw.size` rollouts from (x0, w0, w*0), rollout j with Kw = kw[j]: their final x, w,
    path error max_i |x_i - f(w_i)|, smallest and largest neighbour gap."""
    m, n = kw.size, w0.size
    xf = np.empty((m, n, 2))
    wf = np.empty((m, n))
    err = np.empty(m)
    gap_min = np.empty(m)
    gap_max = np.empty(m)
    for j in prange(m):
        gj = g.copy()
        gj[KW] = kw[j]
        x, w = x0.copy(), w0.copy()
        _wrap_all(w, gj[PERIOD])  # as the core wraps its start
        mu = np.empty(n)
        w_star = _wrap(w_star0, gj[PERIOD])
        for _ in range(steps):
            w_star = _dense_step(x, w, w_star, mu, gj)
        e = 0.0
        for i in range(n):
            fx, fy, _, _ = _path(gj, w[i])
            e = max(e, math.hypot(x[i, 0] - fx, x[i, 1] - fy))
        xf[j], wf[j], err[j] = x, w, e
        gap_min[j], gap_max[j] = _gaps(w, gj[PERIOD])
    return xf, wf, err, gap_min, gap_max


@njit(cache=True)
def _wrap_all(w: np.ndarray, period: float) -> None:
    for i in range(w.size):
        w[i] = _wrap(w[i], period)


def fresh(
    x0: np.ndarray, w0: np.ndarray, w_star0: float, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Copies of a start, w and w* wrapped as the core wraps them when it builds a simulation
    (its wrap takes -period/2 to +period/2): the state the kernels step."""
    x = np.array(x0, dtype=np.float64, order="C")
    w = np.array(w0, dtype=np.float64, order="C")
    _wrap_all(w, g[PERIOD])
    return x, w, float(_wrap(w_star0, g[PERIOD]))


def steps(
    x: np.ndarray, w: np.ndarray, w_star: float, n_steps: int, g: np.ndarray, threads: int = 1
) -> float:
    """`n_steps` counting-sort steps of (x, w) in place on `threads` threads (1: the serial
    kernel; more: the parallel one with that many Numba threads); returns the final w*."""
    if threads == 1:
        return float(run_steps(x, w, w_star, n_steps, g))
    numba.set_num_threads(threads)
    return float(run_steps_parallel(x, w, w_star, n_steps, g))


def warm_up(threads: int = 2) -> None:
    """Compiles every kernel (for both path kinds' code, one function) on a tiny platoon."""
    g = Gains(
        k=1.0, speed=1.0, kw=1.0, D=1.0, C=0.5, r=0.5, r_top=0.1, R=1.5, alpha_max=10.0, dt=0.05,
        path_kind=CIRCLE, path_a=1.0,
    ).array()  # fmt: skip
    w = np.array([0.0, 1.0, 2.0])
    x = np.stack([np.cos(w), np.sin(w)], axis=1)
    steps(*fresh(x, w, 0.0, g), 2, g, 1)
    steps(*fresh(x, w, 0.0, g), 2, g, min(threads, numba.config.NUMBA_NUM_THREADS))
    rollout(x, w, 0.0, 2, g)
    batch_summaries(x, w, 0.0, 2, g, np.array([1.0, 0.5]))
