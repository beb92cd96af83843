"""The paper's claims, checked on a run: each with pass/fail, its margin and the time from which
it held to the end.

The claims (Hu et al., T-RO 2023; the thesis lists them in chapter 2.1.1):

1. every robot converges to the path: ``|phi_i| -> 0``;
2. every robot's w moves at the same rate, the target's: ``dw_i/dt -> dw*/dt = s``;
3. the consecutive gaps end between r and R: ``r < |w_s[k] - w_s[k+1]| < R``;
4. no two robots come within r in w, at any time: ``|w_ik(t)| > r`` for all t >= 0.

:func:`properties` measures them on a :class:`~platoon.trajectory.Trajectory` and adds what the
thesis' implementation cares about beside: the bodies' separation in space (robot mode, or a
``body_radius`` given), the order formed and kept, and the gaps at the equilibrium the gains
produce (when given one, or d_opt where the thesis' rule promises it). Every figure is in SI
units and radians; the text rendering shows angles in degrees.

The per-row figures are computed so that ``rust/sim/summary.rs`` (the figures that
``simulate_batch(record="summary")`` returns) can compute the same ones row by row: the same
operations in the same order, so the two agree to the bit on the same rows.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .errors import ConfigError
from .metrics import norm, sorted_gaps
from .trajectory import Trajectory

#: Default path tolerance, m (as :func:`platoon.metrics.summary`).
TOL_PATH = 5e-2
#: Default gap tolerance around the predicted equilibrium, as a fraction of d_opt.
TOL_GAP_FRACTION = 0.02
#: Default rate tolerance, as a fraction of |s| (``TOL_RATE_FLOOR`` rad/s when s = 0).
TOL_RATE_FRACTION = 0.01
#: The rate tolerance when s = 0, rad/s.
TOL_RATE_FLOOR = 0.01
#: Default tail: the order must stay fixed, and the rate is averaged, over this last fraction
#: of the rows (as :func:`platoon.metrics.summary`).
TAIL = 0.2
#: The thesis' rule (``C = "auto"``) gives gaps of exactly d_opt up to this many robots.
AUTO_EXACT_ROBOTS = 3
#: The paper's claims as flat per-rollout figures, as ``simulate_batch(record="summary")``
#: returns them and a sweep's table holds them (times NaN where the claim does not hold at the
#: end): :meth:`Properties.row` gives them for one run.
PROPERTY_FIELDS = (
    "min_w_gap", "separation_since", "path_since", "spacing_since", "order_since", "rate_error",
    "rate_since", "path_pass", "rate_pass", "spacing_pass", "separation_pass",
    "separation_top_pass", "order_pass",
)  # fmt: skip


@dataclass(frozen=True)
class Check:
    """One claim on one run: ``passed`` (None where it does not apply or cannot be judged:
    ``note`` says why), the ``value`` measured against its ``bound`` in ``unit``, the signed
    ``margin`` (positive inside the bound, negative outside) and ``since``, the first time from
    which the claim held to the end of the run (None if it does not hold at the end)."""

    name: str
    claim: str
    passed: bool | None
    value: float
    bound: float
    margin: float
    unit: str
    since: float | None
    note: str = ""


@dataclass(frozen=True)
class Properties:
    """The paper's claims measured on one run (see the module's docstring): ``path`` (claim
    1), ``rate`` (2), ``spacing`` (3), ``separation_w`` (4, against r; ``min_w_gap`` also
    against ``r_top``), ``separation_space`` (bodies), ``order`` and ``equilibrium``.
    ``passed``: every check that applies passed."""

    path: Check
    rate: Check
    spacing: Check
    separation_w: Check
    separation_space: Check
    order: Check
    equilibrium: Check
    min_w_gap: float
    r: float
    r_top: float
    R: float
    duration: float

    @property
    def checks(self) -> tuple[Check, ...]:
        """The checks, in the order the table shows them."""
        return (
            self.path,
            self.rate,
            self.spacing,
            self.separation_w,
            self.separation_space,
            self.order,
            self.equilibrium,
        )

    @property
    def passed(self) -> bool:
        """Whether every check that applies passed."""
        return all(c.passed is not False for c in self.checks)

    @property
    def failures(self) -> tuple[Check, ...]:
        """The checks that failed."""
        return tuple(c for c in self.checks if c.passed is False)

    def as_dict(self) -> dict[str, object]:
        """The figures as a plain dict."""
        return asdict(self)

    def row(self) -> dict[str, float | bool | None]:
        """The figures of :data:`PROPERTY_FIELDS`, as a batch's summary holds them: times NaN
        where the claim does not hold at the end; a check that does not apply (no prediction
        of the gaps, one robot) None.

        >>> import platoon
        >>> p = platoon.metrics.properties(platoon.simulate(platoon.load_scenario("reference-circle-3")))
        >>> row = p.row()
        >>> row["order_pass"], row["separation_top_pass"], row["min_w_gap"] == p.min_w_gap
        (True, True, True)
        """

        def since(c: Check) -> float:
            return math.nan if c.since is None else float(c.since)

        return {
            "min_w_gap": float(self.min_w_gap),
            "separation_since": since(self.separation_w),
            "path_since": since(self.path),
            "spacing_since": since(self.spacing),
            "order_since": float(self.order.value),
            "rate_error": float(self.rate.value),
            "rate_since": since(self.rate),
            "path_pass": self.path.passed,
            "rate_pass": self.rate.passed,
            "spacing_pass": self.spacing.passed,
            "separation_pass": self.separation_w.passed,
            "separation_top_pass": (
                None if self.separation_w.passed is None else bool(self.min_w_gap > self.r_top)
            ),
            "order_pass": self.order.passed,
        }

    def __str__(self) -> str:
        rows = [("property", "result", "measured", "bound", "margin", "held since")]
        for c in self.checks:
            result = "n/a" if c.passed is None else "PASS" if c.passed else "FAIL"
            since = "-" if c.since is None else f"{c.since:.2f} s"
            if c.passed is None and not np.isfinite(c.bound):
                rows.append((c.claim, result, _show(c.value, c.unit), "-", "-", "-"))
            else:
                rows.append(
                    (
                        c.claim,
                        result,
                        _show(c.value, c.unit),
                        _bound(c, self),
                        _show(c.margin, c.unit, signed=True),
                        since,
                    )
                )
        widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
        lines = [
            "  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in rows
        ]
        notes = [f"  {c.claim}: {c.note}" for c in self.checks if c.note]
        failed = self.failures
        verdict = (
            "properties          all that apply hold"
            if not failed
            else f"properties          FAILED: {', '.join(c.claim for c in failed)}"
        )
        return "\n".join([verdict, *lines, *notes])


def _show(v: float, unit: str, *, signed: bool = False) -> str:
    """``v`` in ``unit`` for a person: radians as degrees."""
    if not np.isfinite(v):
        return "-" if np.isnan(v) else f"{v}"
    sign = "+" if signed else ""
    if unit == "rad":
        return f"{np.degrees(v):{sign}.4g} deg"
    return f"{v:{sign}.4g} {unit}"


def _bound(c: Check, p: Properties) -> str:
    """The bound of ``c`` for a person."""
    if c.name == "spacing":
        return f"in ({_show(p.r, 'rad')}, {_show(p.R, 'rad')})"
    if c.name == "order":
        return f"since <= {c.bound:.4g} s"
    op = ">" if c.name in ("separation_w", "separation_space") else "<"
    return f"{op} {_show(c.bound, c.unit)}"


def wrap(a: np.ndarray, period: float) -> np.ndarray:
    """``a`` wrapped to [-period/2, period/2], as the core's ``law::wrap`` does it (the same
    operations: within a turn one subtraction or addition of the period)."""
    a = np.asarray(a, dtype=np.float64)
    half = 0.5 * period
    near = np.where(a >= half, a - period, np.where(a <= -half, a + period, a))
    q = a / period
    far = a - period * (np.sign(q) * np.floor(np.abs(q) + 0.5))
    return np.where((np.abs(a) > period) | np.isnan(a), far, near)


def held_since(ok: np.ndarray, t: np.ndarray) -> float | None:
    """The time of the first row of the last run of True rows in ``ok`` (S,), None if the last
    row is False: the time from which a condition held to the end."""
    ok = np.asarray(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def min_w_gaps(w: np.ndarray, period: float | None) -> np.ndarray:
    """The smallest distance in w between any two robots, for each row of ``w`` (S, N) (NaN
    for fewer than two robots): on a closed path the smallest circular gap (w within one
    period, as the core keeps it), which is the smallest of :func:`sorted_gaps`' gaps."""
    w = np.atleast_2d(np.asarray(w, dtype=np.float64))
    if w.shape[1] < 2:
        return np.full(w.shape[0], np.nan)
    return sorted_gaps(w, period).min(axis=1)


def follow_codes(w: np.ndarray, period: float | None) -> np.ndarray:
    """The order of each row of ``w`` (S, N) as the core's summary compares it: on an open
    path the robots sorted by w (ties by index); on a closed one each robot's successor in
    that order, circularly (who follows whom, whatever the rotation). (S, N) integers."""
    order = np.argsort(w, axis=1, kind="stable")
    if period is None:
        return order
    succ = np.empty_like(order)
    np.put_along_axis(succ, order, np.roll(order, -1, axis=1), axis=1)
    return succ


def order_since(w: np.ndarray, t: np.ndarray, period: float | None) -> float:
    """The time of the row from which the order (:func:`follow_codes`) no longer changed."""
    codes = follow_codes(w, period)
    changed = np.flatnonzero(np.any(codes[1:] != codes[:-1], axis=1))
    return float(t[changed[-1] + 1]) if changed.size else float(t[0])


def relative_steps(w: np.ndarray, w_star: np.ndarray, period: float | None) -> np.ndarray:
    """How far each robot moved against the target between consecutive rows, (S-1, N):
    ``wrap((w_i - w*)[k] - (w_i - w*)[k-1])``."""
    rel = w - w_star[:, None]
    d = rel[1:] - rel[:-1]
    return wrap(d, period) if period is not None else d


def path_errors(traj: Trajectory) -> np.ndarray:
    """max_i |x_i - f(w_i)| for each row, m."""
    return norm(traj.path_error, axis=2).max(axis=1)


def first_tail_row(rows: int, tail: float) -> int:
    """The first row of the tail, as :func:`platoon.metrics.summary` takes it."""
    return min(rows - 1, int(rows * (1 - tail)))


def body_radius_of(traj: Trajectory) -> float | None:
    """The radius of a disc around each robot's body (a box's circumscribed disc), m, or None
    when the scenario gives no body (point robots)."""
    mode = traj.scenario.robot_mode
    if mode is None:
        return None
    body = mode.robot.body
    if body.type == "disc":
        return float(body.radius)  # type: ignore[arg-type]
    sx, sy = body.size  # type: ignore[misc]
    return 0.5 * float(np.hypot(sx, sy))


def min_distances(xy: np.ndarray) -> np.ndarray:
    """The smallest distance between any two robots' positions ``xy`` (S, N, n) per row (S,);
    NaN for fewer than two robots."""
    s, n = xy.shape[:2]
    if n < 2:
        return np.full(s, np.nan)
    out = np.full(s, np.inf)
    for i in range(n - 1):
        d = norm(xy[:, i + 1 :] - xy[:, i : i + 1], axis=2).min(axis=1)
        out = np.minimum(out, d)
    return out


def properties(
    traj: Trajectory,
    *,
    expected_gaps: np.ndarray | None = None,
    tail: float = TAIL,
    tol_path: float = TOL_PATH,
    tol_gap: float | None = None,
    tol_rate: float | None = None,
    body_radius: float | None = None,
) -> Properties:
    """The paper's claims on ``traj``, each with pass/fail, margin and the time from which it held.

    ``expected_gaps``: the consecutive gaps (N - 1, rad) of the equilibrium the gains produce,
    in :func:`platoon.metrics.sorted_gaps`' order (ascending w, on a closed path starting after
    the largest gap; compared as sorted values, as the summary compares them); None takes
    :func:`platoon.equilibrium`'s (point robots, 2 to ``metrics.EQUILIBRIUM_ROBOTS``), else
    d_opt where the thesis' rule promises it (N <= 3 with ``C = "auto"``), else says "no
    prediction". Tolerances: ``tol_path`` m (default
    0.05), ``tol_gap`` rad (default 2% of d_opt), ``tol_rate`` rad/s (default 1% of |s|, or
    0.01 when s = 0); ``tail`` (default 0.2) is the last fraction of rows over which the order
    must stay fixed and the rate is averaged. ``body_radius`` m overrides the scenario's body
    (robot mode: a disc's radius, a box's circumscribed disc; point robots: none, "not given").

    >>> import platoon
    >>> p = platoon.metrics.properties(platoon.simulate(platoon.load_scenario("reference-circle-3")))
    >>> p.path.passed, p.order.passed
    (True, True)
    """
    if not 0 < tail <= 1:
        raise ConfigError("tail", f"must be in (0, 1], got {tail}")
    for name, v in (("tol_path", tol_path), ("tol_gap", tol_gap), ("tol_rate", tol_rate)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ConfigError(name, f"must be a number > 0, got {v!r}")
    if body_radius is not None and not (
        isinstance(body_radius, (int, float)) and math.isfinite(body_radius) and body_radius >= 0
    ):
        raise ConfigError("body_radius", f"must be a number >= 0 (m), got {body_radius!r}")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _properties(traj, expected_gaps, tail, tol_path, tol_gap, tol_rate, body_radius)


def _properties(
    traj: Trajectory,
    expected_gaps: np.ndarray | None,
    tail: float,
    tol_path: float,
    tol_gap: float | None,
    tol_rate: float | None,
    body_radius: float | None,
) -> Properties:
    sc = traj.scenario
    sp = sc.spacing
    d_opt, r, r_top, big_r = sp.d_opt, sp.r, sp.r_top, float(sp.R)  # type: ignore[arg-type]
    speed = sc.control.speed
    tol_gap = TOL_GAP_FRACTION * d_opt if tol_gap is None else float(tol_gap)
    if tol_rate is None:
        tol_rate = TOL_RATE_FRACTION * abs(speed) if speed != 0 else TOL_RATE_FLOOR
    period = traj.period
    t, w, n = traj.t, traj.w, traj.n_robots
    rows = len(t)
    first_tail = first_tail_row(rows, tail)
    t_tail = float(t[first_tail])
    one = n < 2
    lone = "one robot: no pairs"

    # 1: path convergence.
    err = path_errors(traj)
    path = Check(
        "path", "path convergence [1]", bool(err[-1] < tol_path), float(err[-1]), tol_path,
        tol_path - float(err[-1]), "m", held_since(err < tol_path, t),
    )  # fmt: skip

    # 2: equal rates, the target's.
    steps = relative_steps(w, traj.w_star, period)  # (S-1, N)
    span = float(t[-1] - t[first_tail])
    if rows >= 2 and span > 0:
        moved = np.cumsum(steps[first_tail:], axis=0)[-1]
        rate_err = float(np.max(np.abs(moved / span)))
        dt_rows = t[1:] - t[:-1]
        dev = np.max(np.abs(steps), axis=1) / dt_rows
        ok = np.concatenate([[False], dev < tol_rate])
        rate = Check(
            "rate", "equal rates, the target's [2]", bool(rate_err < tol_rate), rate_err,
            tol_rate, tol_rate - rate_err, "rad/s", held_since(ok, t),
            "max over robots of |mean rate of w_i - rate of w*| over the tail",
        )  # fmt: skip
    else:
        rate = Check(
            "rate", "equal rates, the target's [2]", None, np.nan, tol_rate, np.nan, "rad/s",
            None, "no tail to measure over",
        )  # fmt: skip

    # 3: consecutive gaps between r and R at the end; 4: every pair apart by more than r.
    if one:
        spacing = Check("spacing", "gaps in (r, R) [3]", None, np.nan, np.nan, np.nan, "rad",
                        None, lone)  # fmt: skip
        sep_w = Check("separation_w", "separation in w [4]", None, np.nan, r, np.nan, "rad",
                      None, lone)  # fmt: skip
        min_gap = float("nan")
    else:
        gaps = sorted_gaps(w, period)  # (S, N-1)
        g_min, g_max = gaps.min(axis=1), gaps.max(axis=1)
        inside = (g_min > r) & (g_max < big_r)
        sp_margin = float(min(g_min[-1] - r, big_r - g_max[-1]))
        spacing = Check(
            "spacing", "gaps in (r, R) [3]", bool(inside[-1]), float(g_min[-1]), r, sp_margin,
            "rad", held_since(inside, t),
            f"final gaps {np.degrees(g_min[-1]):.4g}..{np.degrees(g_max[-1]):.4g} deg, "
            f"r = {np.degrees(r):.4g}, R = {np.degrees(big_r):.4g} deg",
        )  # fmt: skip
        min_gap = float(g_min.min())
        at = float(t[int(np.argmin(g_min))])
        if min_gap > r:
            note = f"closest {np.degrees(min_gap):.4g} deg at {at:.2f} s"
        elif min_gap > r_top:
            note = (
                f"below r at {at:.2f} s ({np.degrees(min_gap):.4g} deg), above r_top "
                f"({np.degrees(r_top):.4g} deg) by {np.degrees(min_gap - r_top):.4g} deg"
            )
        else:
            note = (
                f"below r_top ({np.degrees(r_top):.4g} deg) at {at:.2f} s: "
                f"{np.degrees(min_gap):.4g} deg"
            )
        if g_min[0] <= r:
            note += (
                f"; the start is already within r ({np.degrees(g_min[0]):.4g} deg): the claim "
                "assumes starts apart by more than r"
            )
        sep_w = Check(
            "separation_w", "separation in w [4]", bool(min_gap > r), min_gap, r, min_gap - r,
            "rad", held_since(g_min > r, t), note,
        )  # fmt: skip

    # Bodies in space.
    radius = body_radius_of(traj) if body_radius is None else float(body_radius)
    if radius is None:
        sep_s = Check("separation_space", "separation in space", None, np.nan, np.nan, np.nan,
                      "m", None, "not given (point robots have no body)")  # fmt: skip
    elif one:
        sep_s = Check("separation_space", "separation in space", None, np.nan, 2 * radius,
                      np.nan, "m", None, lone)  # fmt: skip
    else:
        xy = traj.pose[:, :, :2] if traj.pose is not None else traj.x
        dist = min_distances(xy)
        clear = 2 * radius
        dmin = float(dist.min())
        sep_s = Check(
            "separation_space", "separation in space", bool(dmin > clear), dmin, clear,
            dmin - clear, "m", held_since(dist > clear, t),
            f"closest centres {dmin:.4g} m at {float(t[int(np.argmin(dist))]):.2f} s; bodies "
            f"as discs of radius {radius:.4g} m",
        )  # fmt: skip

    # Order formed and kept.
    if one:
        order = Check("order", "order formed and kept", None, np.nan, np.nan, np.nan, "s", None,
                      lone)  # fmt: skip
    else:
        since = order_since(w, t, period)
        order = Check(
            "order", "order formed and kept", bool(since <= t_tail), since, t_tail,
            t_tail - since, "s", since if since <= t_tail else None,
            f"last change at {since:.2f} s; must hold over the tail (from {t_tail:.2f} s)",
        )  # fmt: skip

    equilibrium = _equilibrium(traj, expected_gaps, tol_gap, d_opt)
    return Properties(
        path=path, rate=rate, spacing=spacing, separation_w=sep_w, separation_space=sep_s,
        order=order, equilibrium=equilibrium, min_w_gap=min_gap, r=r, r_top=r_top, R=big_r,
        duration=float(t[-1]),
    )  # fmt: skip


def _scenario_equilibrium(traj: Trajectory) -> Any:
    """The run's :func:`platoon.equilibrium` (point robots of 2 to
    ``metrics.EQUILIBRIUM_ROBOTS``), or None."""
    from .metrics import equilibrium_of  # metrics imports this module: late

    return equilibrium_of(traj)


def _equilibrium(
    traj: Trajectory, expected: np.ndarray | None, tol_gap: float, d_opt: float
) -> Check:
    """Claim (d): the final gaps against the predicted equilibrium's."""
    n = traj.n_robots
    name, claim = "equilibrium", "gaps at the equilibrium"
    if n < 2:
        return Check(name, claim, None, np.nan, np.nan, np.nan, "rad", None, "one robot: no gaps")
    gaps = sorted_gaps(traj.w, traj.period)
    if expected is not None:
        expected = np.asarray(expected, dtype=np.float64)
        if expected.shape != (n - 1,):
            raise ConfigError(
                "expected_gaps", f"needs {n - 1} gaps (N - 1), got shape {expected.shape}"
            )
        source = "the given equilibrium"
    elif (eq := _scenario_equilibrium(traj)) is not None:
        expected = np.asarray(eq.gaps, dtype=np.float64)
        source = f"platoon.equilibrium ({eq.design} design)"
    elif n <= AUTO_EXACT_ROBOTS and traj.scenario.control.C == "auto":
        expected = np.full(n - 1, d_opt)
        source = "d_opt (the thesis' rule gives it for N <= 3)"
    else:
        final = float(np.abs(gaps[-1] - d_opt).max())
        return Check(
            name, claim, None, final, np.nan, np.nan, "rad", None,
            f"no prediction; final gaps off d_opt by up to {np.degrees(final):.4g} deg",
        )  # fmt: skip
    off = float(np.abs(expected - d_opt).max())
    source += f", off d_opt by up to {np.degrees(off):.4g} deg"
    # Compared as sorted values, as the summary does: the solver lists a platoon's gaps from
    # its own end, and a closed ring's N gaps lose their largest as sorted_gaps' do.
    want = np.sort(expected)[: n - 1]
    e = np.abs(np.sort(gaps, axis=1) - want[None, :]).max(axis=1)
    return Check(
        name, claim, bool(e[-1] < tol_gap), float(e[-1]), tol_gap, tol_gap - float(e[-1]),
        "rad", held_since(e < tol_gap, traj.t), f"max |gap - predicted|, against {source}",
    )  # fmt: skip
