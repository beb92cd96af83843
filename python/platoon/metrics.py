"""Convergence, ordering and spacing figures of a run (the paper's properties, measured)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .trajectory import Trajectory


def sorted_gaps(w: np.ndarray, period: float | None) -> np.ndarray:
    """Gaps between neighbours in sorted order of w, for each row of ``w`` (S, N) or one row.

    On an open path: the N - 1 consecutive differences. On a closed one the N circular gaps
    sum to the period; the largest (the stretch of path outside the platoon) is dropped, so
    N - 1 gaps remain as well, in circular order starting after the dropped one.
    """
    w2 = np.atleast_2d(w)
    s = np.sort(w2, axis=1)
    if period is None or w2.shape[1] < 2:
        gaps = np.diff(s, axis=1)
    else:
        circ = np.concatenate([np.diff(s, axis=1), (s[:, :1] + period) - s[:, -1:]], axis=1)
        big = np.argmax(circ, axis=1)
        n = circ.shape[1]
        idx = (big[:, None] + 1 + np.arange(n - 1)[None, :]) % n
        gaps = np.take_along_axis(circ, idx, axis=1)
    return gaps if w.ndim == 2 else gaps[0]


def nearest_gap(w: np.ndarray, period: float | None) -> np.ndarray:
    """Distance in w from each robot to its nearest neighbour, (S, N); NaN for a lone robot.

    A robot's nearest neighbour is next to it in sorted order of w (circularly on a closed
    path), so this costs O(S N log N), not O(S N^2).
    """
    s, n = w.shape
    if n < 2:
        return np.full(w.shape, np.nan)
    ww = np.mod(w, period) if period is not None else w
    order = np.argsort(ww, axis=1, kind="stable")
    srt = np.take_along_axis(ww, order, axis=1)
    diff = np.diff(srt, axis=1)  # (S, N-1): gap after sorted position k
    if period is not None:
        after = np.concatenate([diff, srt[:, :1] + period - srt[:, -1:]], axis=1)
        before = np.roll(after, 1, axis=1)
    else:
        inf = np.full((s, 1), np.inf)
        after = np.concatenate([diff, inf], axis=1)
        before = np.concatenate([inf, diff], axis=1)
    out = np.empty_like(srt)
    np.put_along_axis(out, order, np.minimum(after, before), axis=1)
    return out


def circular_order(w: np.ndarray, period: float | None) -> np.ndarray:
    """The robots' order along the path for each row (S, N): indices sorted by w, rotated on a
    closed path to start after the largest gap so that equal orders compare equal."""
    order = np.argsort(w, axis=1, kind="stable")
    if period is None or w.shape[1] < 2:
        return order
    s = np.take_along_axis(w, order, axis=1)
    circ = np.concatenate([np.diff(s, axis=1), (s[:, :1] + period) - s[:, -1:]], axis=1)
    start = (np.argmax(circ, axis=1) + 1) % w.shape[1]
    idx = (start[:, None] + np.arange(w.shape[1])[None, :]) % w.shape[1]
    return np.take_along_axis(order, idx, axis=1)


@dataclass(frozen=True)
class Summary:
    """What a run achieved; distances in m, angles in rad, times in s."""

    robots: int
    steps: int
    duration: float
    final_path_error: float
    tail_path_error: float
    d_opt: float
    final_gaps: tuple[float, ...]
    max_gap_error: float
    order_settled: bool
    final_order: tuple[int, ...]
    converged_at: float | None
    w_rate: float
    speed: float
    tolerance_path: float
    tolerance_gap: float
    complete: bool

    def as_dict(self) -> dict[str, object]:
        """The figures as a plain dict."""
        return asdict(self)

    def __str__(self) -> str:
        g = np.degrees(np.asarray(self.final_gaps))
        if g.size == 0:
            gaps = "-"
        elif g.size <= 8:
            gaps = ", ".join(f"{v:.3f}" for v in g)
        else:
            gaps = f"{g.size} gaps, min {g.min():.4g} / mean {g.mean():.4g} / max {g.max():.4g}"
        order = (
            " -> ".join(map(str, self.final_order))
            if len(self.final_order) <= 12
            else f"{len(self.final_order)} robots, starting {self.final_order[0]}"
        )
        conv = (
            f"{self.converged_at:.2f} s" if self.converged_at is not None else "not within the run"
        )
        lines = [
            f"robots              {self.robots}",
            f"steps               {self.steps} ({self.duration:.2f} s)"
            + ("" if self.complete else "  [interrupted]"),
            f"path error          final {self.final_path_error:.3e} m, tail max {self.tail_path_error:.3e} m",
            f"neighbour gaps      {gaps} deg (d_opt {np.degrees(self.d_opt):.3f} deg, "
            f"max error {np.degrees(self.max_gap_error):.3e} deg)",
            f"order               {'settled' if self.order_settled else 'still changing'}: {order}",
            f"converged           {conv} (path < {self.tolerance_path:g} m, gaps within "
            f"{np.degrees(self.tolerance_gap):g} deg)",
            f"rate of w           {self.w_rate:+.4f} rad/s (target s = {self.speed:+.4f})",
        ]
        return "\n".join(lines)


def summary(
    traj: Trajectory, *, tail: float = 0.2, tol_path: float = 5e-2, tol_gap: float | None = None
) -> Summary:
    """Figures of ``traj``: path error (final, max over the last ``tail`` fraction of rows),
    neighbour gaps vs d_opt, whether the order stayed fixed over the tail, the first time from
    which path error < ``tol_path`` and every gap is within ``tol_gap`` (default 2% of d_opt)
    of d_opt until the end, and the mean rate of w over the tail against s."""
    sc = traj.scenario
    d_opt = sc.spacing.d_opt
    tol_gap = 0.02 * d_opt if tol_gap is None else tol_gap
    period = traj.period
    rows = len(traj)
    first_tail = min(rows - 1, int(rows * (1 - tail)))
    err = np.linalg.norm(traj.path_error, axis=2).max(axis=1)  # (S,)
    gaps = sorted_gaps(traj.w, period)  # (S, N-1)
    gap_err = np.abs(gaps - d_opt).max(axis=1) if gaps.shape[1] else np.zeros(rows)
    ok = (err < tol_path) & (gap_err < tol_gap)
    if ok[-1]:
        bad = np.nonzero(~ok)[0]
        converged_at = float(traj.t[bad[-1] + 1]) if bad.size else float(traj.t[0])
    else:
        converged_at = None
    order = circular_order(traj.w, period)
    if period is None:
        settled = bool(np.all(order[first_tail:] == order[-1]))
    else:
        # Who follows whom, which does not depend on where the listing starts.
        tail = np.argsort(traj.w[first_tail:], axis=1, kind="stable")
        succ = np.empty_like(tail)
        np.put_along_axis(succ, tail, np.roll(tail, -1, axis=1), axis=1)
        settled = bool(np.all(succ == succ[-1]))
    span = traj.t[-1] - traj.t[first_tail]
    if span > 0:
        # Relative to the target, which moves at s exactly: w - w* changes slowly, so unwrapping
        # it works even when rows are recorded far apart.
        rel = traj.w[first_tail:] - traj.w_star[first_tail:, None]
        rel = np.unwrap(rel, axis=0, period=period) if period is not None else rel
        w_rate = sc.control.speed + float(np.mean((rel[-1] - rel[0]) / span))
    else:
        w_rate = float("nan")
    return Summary(
        robots=traj.n_robots,
        steps=round(float(traj.t[-1]) / sc.dt),
        duration=float(traj.t[-1]),
        final_path_error=float(err[-1]),
        tail_path_error=float(err[first_tail:].max()),
        d_opt=d_opt,
        final_gaps=tuple(float(g) for g in gaps[-1]),
        max_gap_error=float(gap_err[-1]),
        order_settled=settled,
        final_order=tuple(int(i) for i in order[-1]),
        converged_at=converged_at,
        w_rate=w_rate,
        speed=sc.control.speed,
        tolerance_path=tol_path,
        tolerance_gap=tol_gap,
        complete=traj.complete,
    )
