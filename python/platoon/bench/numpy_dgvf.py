"""A NumPy implementation of the DGVF Euler step, the baseline platoon is measured against.

It is the step a careful NumPy user would write: vectorised over robots, neighbours found from
the sorted order of w (searchsorted on the circle unrolled once each way) instead of N^2 pairs.
It is also an independent implementation of REFERENCE.md's numeric mode, and the tests check
the core against it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

PathFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def circle(radius: float) -> PathFn:
    """f and f' of a circle around the origin, vectorised."""

    def f(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, c = np.sin(w), np.cos(w)
        return np.stack([radius * c, radius * s], axis=-1), np.stack([-radius * s, radius * c], -1)

    return f


def figure_eight(a: float, b: float) -> PathFn:
    """f and f' of the reference's figure eight, vectorised."""

    def f(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, c = np.sin(w), np.cos(w)
        g = 1 + b * s * s
        dg = 2 * b * s * c
        pos = np.stack([a * c / g, a * s * c / g], axis=-1)
        tan = np.stack(
            [a * (-s * g - c * dg) / g**2, a * ((c * c - s * s) * g - s * c * dg) / g**2], -1
        )
        return pos, tan

    return f


@dataclass
class NumpyPlatoon:
    """Euler steps of the DGVF law (bounded repulsion) for point robots on a closed path."""

    path: PathFn
    k: float
    speed: float
    kw: float
    D: float
    C: float
    r: float
    r_top: float
    R: float
    dt: float
    period: float = 2 * np.pi

    def alpha(self, s: np.ndarray) -> np.ndarray:
        """The bounded repulsion (thesis eq. 2.8)."""
        r, rt, big_r = self.r, self.r_top, self.R
        mid = (big_r - s) / ((s - rt) * (big_r - r)) * (r - rt)
        return np.where(s <= r, 1.0, np.where(s <= big_r, mid, 0.0))

    def wrap(self, a: np.ndarray) -> np.ndarray:
        """Into [-period/2, period/2]."""
        return a - self.period * np.round(a / self.period)

    def repulsion_sums(self, w: np.ndarray) -> np.ndarray:
        """mu_i from the sorted order of w: each robot looks at the sorted neighbours within R."""
        n = w.size
        order = np.argsort(w, kind="stable")
        ws = w[order]
        p = self.period
        ext_w = np.concatenate([ws - p, ws, ws + p])
        ext_i = np.concatenate([order, order, order])
        lo = np.searchsorted(ext_w, ws - self.R, side="left")
        hi = np.searchsorted(ext_w, ws + self.R, side="right")
        centre = np.arange(n) + n
        mu_sorted = np.zeros(n)
        for off in range(1, int(max((hi - centre).max(), (centre - lo).max())) + 1):
            for sign in (1, -1):
                j = centre + sign * off
                ok = (j >= lo) & (j < hi) & (j != centre)
                if not ok.any():
                    continue
                jj = np.where(ok, j, centre)
                d = self.wrap(ws - ext_w[jj])
                other = ext_i[jj]
                direction = np.where(
                    d > 0, 1.0, np.where(d < 0, -1.0, np.where(order < other, -1.0, 1.0))
                )
                mu_sorted += np.where(ok, self.alpha(np.abs(d)) * direction, 0.0)
        mu = np.empty(n)
        mu[order] = mu_sorted
        return mu

    def step(
        self, x: np.ndarray, w: np.ndarray, w_star: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """One Euler step from (x, w, w*), as the reference computes it."""
        f, df = self.path(w)
        phi = x - f
        mu = self.repulsion_sums(w)
        ux = self.speed * df - self.k * phi
        uw = (
            self.speed
            + self.k * np.einsum("ij,ij->i", phi, df)
            - self.C * self.kw * self.wrap(w - w_star)
            + self.kw * self.D * mu
        )
        x = x + self.dt * ux
        w = self.wrap(w + self.wrap(self.dt * uw))
        return x, w, float(self.wrap(np.asarray(w_star + self.dt * self.speed)))

    def run(
        self, x: np.ndarray, w: np.ndarray, w_star: float, steps: int
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """`steps` Euler steps; returns the final state."""
        for _ in range(steps):
            x, w, w_star = self.step(x, w, w_star)
        return x, w, w_star
