"""Rays and scans against concave polygons, checked with an independent float64 raycaster.

The property test draws batches of random simple polygons (star-shaped ones on a decimal grid
with runs of vertices collinear in decimal but not in binary, and rectilinear "histogram" ones
with axis-aligned collinear runs), at random scales, with their vertex lists rotated and
reversed, places each batch far apart in one world and compares `World.cast_ray` and
`World.scan` with `reference_cast` below (ray against every edge, float64). The CI run covers
POLYGONS_CI polygons; set PLATOON_RAYS_POLYGONS (e.g. 1000000) for a longer run (docs/rays.md).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon import ConfigError, _core

POLYGONS_CI = 10_240
POLYGONS = int(os.environ.get("PLATOON_RAYS_POLYGONS", POLYGONS_CI))
BATCH = 512
"""Polygons per world (one hypothesis example)."""
SPACING = 100.0
"""Distance between the polygons' cells; every polygon fits in a disc of radius 10."""
RANGE = 30.0
"""Laser and ray range: a sensor sees only its own cell's polygon."""


def reference_cast(o: np.ndarray, d: np.ndarray, edges: np.ndarray, rmax: float) -> np.ndarray:
    """Nearest hit of rays (R, 2) from `o` along unit `d` on polygons' edges (R, E, 2, 2), NaN
    padded; `rmax` where none; 0 from inside (crossing number). Touching counts."""
    a, b = edges[:, :, 0], edges[:, :, 1]
    e = b - a
    w = a - o[:, None, :]
    cross = lambda p, q: p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]  # noqa: E731
    dd = np.broadcast_to(d[:, None, :], w.shape)
    denom = cross(dd, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(w, e) / denom
        s = cross(w, dd) / denom
    ok = (denom != 0) & (t >= 0) & (s >= 0) & (s <= 1)
    t = np.where(ok, t, np.inf)
    best = np.nanmin(np.where(np.isnan(t), np.inf, t), axis=1)
    # Inside: crossing number of the ray towards +x.
    ay, by = a[..., 1], b[..., 1]
    oy, ox = o[:, 1:2], o[:, 0:1]
    with np.errstate(invalid="ignore", divide="ignore"):
        straddle = (ay > oy) != (by > oy)
        xc = a[..., 0] + (oy - ay) * (b[..., 0] - a[..., 0]) / (by - ay)
    inside = (np.nansum(straddle & (xc > ox), axis=1) % 2) == 1
    best = np.where(inside, 0.0, best)
    return np.where(best <= rmax, best, rmax)


def star(rng: np.random.Generator) -> list[list[float]]:
    """A star-shaped polygon on an integer grid, some edges split by grid points collinear
    with their ends; scaled by a decimal factor (collinear in decimal, rarely in binary)."""
    n = int(rng.integers(4, 10))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.2:
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(0, 1)
    rad = rng.uniform(2, 10, n)
    pts = [(round(r * math.cos(t)), round(r * math.sin(t))) for r, t in zip(rad, ang, strict=True)]
    out: list[tuple[int, int]] = []
    for i, p in enumerate(pts):
        q = pts[(i + 1) % n]
        out.append(p)
        g = math.gcd(q[0] - p[0], q[1] - p[1])
        if g > 1 and rng.random() < 0.6:
            u = ((q[0] - p[0]) // g, (q[1] - p[1]) // g)
            for j in sorted(
                rng.choice(np.arange(1, g), size=int(rng.integers(1, g)), replace=False)
            ):
                out.append((p[0] + j * u[0], p[1] + j * u[1]))
    scale = float(rng.choice([0.1, 0.3, 0.7, 0.37, 0.9, 1.1])) * float(rng.choice([1.0, 0.1]))
    if rng.random() < 0.3:
        scale = float(rng.uniform(0.01, 1.1))
    return [[x * scale, y * scale] for x, y in out]


def histogram(rng: np.random.Generator) -> list[list[float]]:
    """A rectilinear polygon: bars of random integer heights on a base, with collinear runs."""
    k = int(rng.integers(2, 8))
    h = rng.integers(1, 5, k)
    pts = [(0, 0), (k, 0)]
    for i in range(k - 1, -1, -1):
        pts += [(i + 1, int(h[i])), (i, int(h[i]))]
    ring: list[tuple[int, int]] = []
    for p in pts:
        if not ring or ring[-1] != p:
            ring.append(p)
    if ring[-1] == ring[0]:
        ring.pop()
    s = float(rng.uniform(0.05, 2.0)) if rng.random() < 0.5 else float(rng.choice([0.1, 0.3, 0.7]))
    return [[(x - k / 2) * s, (y - 2) * s] for x, y in ring]


def reorder(pts: list[list[float]], rng: np.random.Generator) -> list[list[float]]:
    """The same outline, its vertex list rotated and maybe reversed."""
    r = int(rng.integers(len(pts)))
    pts = pts[r:] + pts[:r]
    return pts[::-1] if rng.random() < 0.5 else pts


def polygon_batch(
    rng: np.random.Generator, count: int
) -> tuple[list[dict], np.ndarray, np.ndarray]:
    """`count` valid random polygons, one per cell: obstacles, their cell centres, edges."""
    obstacles: list[dict] = []
    centres: list[np.ndarray] = []
    rings: list[np.ndarray] = []
    side = math.ceil(math.sqrt(count))
    while len(obstacles) < count:
        k = len(obstacles)
        c = np.array([(k % side) * SPACING, (k // side) * SPACING])
        pts = reorder(star(rng) if rng.random() < 0.6 else histogram(rng), rng)
        pts = [[x + c[0], y + c[1]] for x, y in pts]
        ob = {"type": "polygon", "points": pts}
        try:
            _core.World([ob], [], np.zeros((0, 3)))
        except ConfigError:
            continue  # rounding made it self-touching; draw another
        obstacles.append(ob)
        centres.append(c)
        rings.append(np.array(pts))
    e = max(len(r) for r in rings)
    edges = np.full((count, e, 2, 2), np.nan)
    for i, r in enumerate(rings):
        edges[i, : len(r), 0] = r
        edges[i, : len(r), 1] = np.roll(r, -1, axis=0)
    return obstacles, np.array(centres), edges


def outside_points(rng: np.random.Generator, centres: np.ndarray, edges: np.ndarray, clear: float):
    """One point per polygon outside it, at least `clear` from its edges (some in notches)."""
    out = np.empty_like(centres)
    todo = np.arange(len(centres))
    while len(todo):
        p = centres[todo] + rng.uniform(-11, 11, (len(todo), 2))
        a, b = edges[todo, :, 0], edges[todo, :, 1]
        ab = b - a
        with np.errstate(invalid="ignore"):
            s = np.clip(np.sum((p[:, None] - a) * ab, axis=2) / np.sum(ab * ab, axis=2), 0, 1)
        dist = np.nanmin(np.linalg.norm(p[:, None] - (a + s[..., None] * ab), axis=2), axis=1)
        far = reference_cast(p, np.tile([1.0, 0.0], (len(p), 1)), edges[todo], 1e9) > 0
        good = (dist > clear) & far
        out[todo[good]] = p[good]
        todo = todo[~good]
    return out


def f32_close(rust: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Agreement to float32 rounding of the range (a few ulps)."""
    r32 = np.asarray(rust, dtype=np.float32).astype(np.float64)
    tol = 4 * np.spacing(np.abs(ref).astype(np.float32)).astype(np.float64) + 1e-9
    return np.abs(r32 - ref) <= tol


def grazes_vertex(o: np.ndarray, d: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Whether each ray passes within rounding (1e-9 relative) of a vertex ahead of it: there
    whether it touches the corner is decided by rounding, and either reading is right."""
    v = edges[:, :, 0] - o[:, None, :]
    side = np.abs(d[:, None, 0] * v[..., 1] - d[:, None, 1] * v[..., 0])
    ahead = (v * d[:, None, :]).sum(axis=2) >= 0
    with np.errstate(invalid="ignore"):
        near = ahead & (side <= 1e-9 * np.maximum(1.0, np.linalg.norm(v, axis=2)))
    return near.any(axis=1)


def check_batch(seed: int, count: int) -> None:
    rng = np.random.default_rng(seed)
    obstacles, centres, edges = polygon_batch(rng, count)
    # cast_ray: from points outside (and inside notches) and from inside, random directions.
    world = _core.World(obstacles, [], np.zeros((0, 3)))
    nv = np.sum(~np.isnan(edges[:, :, 0, 0]), axis=1)
    for kind in ("outside", "aimed", "aimed", "aimed", "near vertex"):
        if kind == "near vertex":  # inside or outside, near the boundary
            v = edges[np.arange(count), rng.integers(0, 3, count), 0]
            origins = v + rng.normal(0, 0.05, (count, 2))
        else:
            origins = outside_points(rng, centres, edges, 1e-6)
        if kind == "aimed":  # at a vertex, give or take: along and across near-collinear runs
            v = edges[np.arange(count), (rng.random(count) * nv).astype(int), 0]
            target = v + rng.normal(0, 0.02, (count, 2)) * rng.choice([0.0, 1.0, 10.0], (count, 1))
            d = target - origins
            d /= np.linalg.norm(d, axis=1)[:, None]
        else:
            ang = rng.uniform(-np.pi, np.pi, count)
            d = np.column_stack([np.cos(ang), np.sin(ang)])
        ref = reference_cast(origins, d, edges, RANGE)
        got = np.array(
            [
                (h[0] if (h := world.cast_ray(tuple(o), tuple(u), RANGE)) else RANGE)
                for o, u in zip(origins, d, strict=True)
            ]
        )
        bad = ~f32_close(got, ref) & ~grazes_vertex(origins, d, edges)
        assert not bad.any(), (
            f"{kind}: {bad.sum()} rays disagree, first: polygon {obstacles[np.argmax(bad)]}, "
            f"origin {origins[np.argmax(bad)].tolist()}, dir {d[np.argmax(bad)].tolist()}: "
            f"{got[bad][0]} vs {ref[bad][0]}"
        )
    # Scans: one tiny robot per polygon, outside it, 360 degrees.
    poses = np.column_stack([outside_points(rng, centres, edges, 0.002), rng.uniform(-3, 3, count)])
    beams = 61
    laser = {"fov": 2 * np.pi, "samples": beams, "range_max": RANGE}
    bodies = [{"type": "disc", "radius": 0.001}] * count
    scan = _core.World(obstacles, bodies, poses, laser=laser).scan()
    rel = -np.pi + np.arange(beams) * (2 * np.pi / (beams - 1))
    a = (poses[:, 2:3] + rel[None, :]).ravel()
    d = np.column_stack([np.cos(a), np.sin(a)])
    o = np.repeat(poses[:, :2], beams, axis=0)
    ref = reference_cast(o, d, np.repeat(edges, beams, axis=0), RANGE).reshape(count, beams)
    graze = grazes_vertex(o, d, np.repeat(edges, beams, axis=0)).reshape(count, beams)
    bad = ~f32_close(scan, ref) & ~graze
    assert not bad.any(), (
        f"{bad.sum()} beams disagree, first: robot {np.argwhere(bad)[0].tolist()}, polygon "
        f"{obstacles[np.argwhere(bad)[0][0]]}, pose {poses[np.argwhere(bad)[0][0]].tolist()}"
    )


@settings(
    max_examples=max(1, math.ceil(POLYGONS / BATCH)),
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
    database=None,
)
@given(seed=st.integers(0, 2**63))
def test_random_concave_polygons_match_the_reference(seed: int) -> None:
    check_batch(seed, BATCH)


PENTAGON = [[0, 0], [3, 0], [2.1, 0.7], [0.9, 0.3], [0, 1]]


def test_no_phantom_wall_through_decimal_collinear_vertices() -> None:
    """Issue 11's pentagon: (0,0), (0.9,0.3), (2.1,0.7) are collinear in decimal only."""
    for pts in (PENTAGON, PENTAGON[2:] + PENTAGON[:2], PENTAGON[::-1]):
        w = _core.World([{"type": "polygon", "points": pts}], [], np.zeros((0, 3)))
        o = np.array([-1.0, 3.0])
        assert w.cast_ray(tuple(o), tuple(np.array([-2.8, -0.9333]) - o), 30.0) is None
        # Along the decimal line from outside: enters the polygon at (0, 0).
        hit = w.cast_ray((-3.0, -1.0), (3.0, 1.0), 30.0)
        assert hit is not None and abs(hit[0] - math.hypot(3, 1)) < 1e-12
        laser = {"fov": 2 * np.pi, "samples": 1081, "range_max": 30.0}
        pose = np.array([[4.0, 1.2, 0.0]])
        scan = _core.World(
            [{"type": "polygon", "points": pts}],
            [{"type": "disc", "radius": 0.01}],
            pose,
            laser=laser,
        ).scan()[0]
        a = -np.pi + np.arange(1081) * (2 * np.pi / 1080)
        d = np.column_stack([np.cos(a), np.sin(a)])
        e = np.array(pts, dtype=float)
        edges = np.stack([e, np.roll(e, -1, axis=0)], axis=1)[None].repeat(1081, axis=0)
        ref = reference_cast(np.repeat(pose[:, :2], 1081, axis=0), d, edges, 30.0)
        assert f32_close(scan, ref).all(), np.flatnonzero(~f32_close(scan, ref))


L_SHAPE = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 3], [0, 3]]


@pytest.mark.parametrize(
    "origin, direction",
    [
        ((-1.0, 0.0), (1.0, 0.0)),  # along the bottom edge: its near end
        ((3.0, 1.0), (-1.0, 0.0)),  # along the notch's floor, towards the inner corner
        ((1.0, 4.0), (0.0, -1.0)),  # along the notch's wall (x = 1) from above
        ((-0.5, 3.0), (1.0, 0.0)),  # along the top edge
        ((2.0, -1.0), (0.0, 1.0)),  # along the right edge
        ((5.0, 1.0), (-1.0, 0.0)),
        ((1.0, 7.0), (0.0, -1.0)),
    ],
)
def test_beams_along_edges_do_not_depend_on_vertex_order(origin, direction) -> None:
    """A beam along an edge hits the boundary where it first touches it (its near end), for
    every start vertex and winding, and as the L's two boxes or two convex pieces read."""
    boxes = [
        {"type": "box", "center": [1.0, 0.5], "half_extents": [1.0, 0.5]},
        {"type": "box", "center": [0.5, 2.0], "half_extents": [0.5, 1.0]},
    ]
    convex = [
        {"type": "convex", "points": [[0, 0], [2, 0], [2, 1], [0, 1]]},
        {"type": "convex", "points": [[0, 1], [1, 1], [1, 3], [0, 3]]},
    ]

    def cast(obstacles: list[dict]) -> float:
        h = _core.World(obstacles, [], np.zeros((0, 3))).cast_ray(origin, direction, 30.0)
        return 30.0 if h is None else h[0]

    want = cast(boxes)
    assert cast(convex) == want
    n = len(L_SHAPE)
    for r in range(n):
        for pts in (L_SHAPE[r:] + L_SHAPE[:r], (L_SHAPE[r:] + L_SHAPE[:r])[::-1]):
            assert cast([{"type": "polygon", "points": pts}]) == want, (pts, want)


def test_scans_along_edges_do_not_depend_on_vertex_order() -> None:
    """Scans whose beams run along (or within rounding of) edges read alike for every vertex
    order of a concave polygon."""
    outline = [[x * 0.7, y * 0.7] for x, y in L_SHAPE]
    laser = {"fov": 2 * np.pi, "samples": 361, "range_max": 30.0}
    poses = np.array([[-0.7, 0.0, 0.0], [2.1, 0.7, 0.0], [0.7, 2.8, 0.0], [3.5, 0.7, 0.3]])
    bodies = [{"type": "disc", "radius": 1e-3}] * len(poses)
    scans = []
    for r in range(len(outline)):
        for pts in (outline[r:] + outline[:r], (outline[r:] + outline[:r])[::-1]):
            obs = [{"type": "polygon", "points": pts}]
            scans.append(_core.World(obs, bodies, poses, laser=laser).scan())
    assert all(np.array_equal(s, scans[0]) for s in scans)


def test_min_range_rule_clamp_or_stage() -> None:
    """Hits closer than range_min read range_min ("clamp", the default) or their true distance
    ("stage", as Stage's ranger); a miss reads range_max either way."""
    obs = [{"type": "box", "center": [0.3, 0.0], "half_extents": [0.1, 1.0]}]
    body = [{"type": "disc", "radius": 0.05}]
    pose = np.zeros((1, 3))
    base = {"fov": np.pi, "samples": 3, "range_min": 0.5, "range_max": 10.0}
    clamp = _core.World(obs, body, pose, laser=base)
    assert clamp.laser["min_range_rule"] == "clamp"
    np.testing.assert_array_equal(clamp.scan()[0], np.array([10.0, 0.5, 10.0], dtype=np.float32))
    stage = _core.World(obs, body, pose, laser={**base, "min_range_rule": "stage"})
    assert stage.laser["min_range_rule"] == "stage"
    np.testing.assert_array_equal(stage.scan()[0], np.array([10.0, 0.2, 10.0], dtype=np.float32))
    inside = _core.World(
        obs, body, np.array([[0.3, 0.0, 0.0]]), laser={**base, "min_range_rule": "stage"}
    )
    assert inside.scan()[0][1] == 0.0
    with pytest.raises(ConfigError, match=r"laser\.min_range_rule"):
        _core.World(obs, body, pose, laser={**base, "min_range_rule": "nan"})


def test_rectangle_with_collinear_vertices_reads_as_convex() -> None:
    """A rectangle given as a polygon with extra vertices on its edges (decimal coordinates,
    so rarely exact in binary) reads as the same rectangle given as `convex`, beam for beam,
    for every start vertex and winding, from sensors on its edges' lines."""
    x0, y0, x1, y1 = -4.6, -4.8, -3.2, -4.1
    rect = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    pts = [[x0, y0], [-4.1, y0], [x1, y0], [x1, y1], [-3.9, y1], [x0, y1], [x0, -4.5]]
    poses = np.array(
        [
            [x0 - 1, y0, 0.3],
            [x1 + 1, y1, -1.0],
            [x0, y0 - 1.5, 2.0],
            [x1, y1 + 2, 0.0],
            [-2.2, y1, 0.0],
        ]
    )
    bodies = [{"type": "disc", "radius": 1e-4}] * len(poses)
    laser = {"fov": 2 * np.pi, "samples": 721, "range_max": 30.0}
    want = _core.World([{"type": "convex", "points": rect}], bodies, poses, laser=laser).scan()
    convex = _core.World([{"type": "convex", "points": rect}], [], np.zeros((0, 3)))
    for r in range(len(pts)):
        for p in (pts[r:] + pts[:r], (pts[r:] + pts[:r])[::-1]):
            obs = [{"type": "polygon", "points": p}]
            np.testing.assert_array_equal(_core.World(obs, bodies, poses, laser=laser).scan(), want)
            w = _core.World(obs, [], np.zeros((0, 3)))
            for o in poses[:, :2]:
                for d in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
                    a, b = w.cast_ray(tuple(o), d, 30.0), convex.cast_ray(tuple(o), d, 30.0)
                    assert (a is None) == (b is None), (p, o, d, a, b)
                    assert a is None or b is None or abs(a[0] - b[0]) < 1e-12, (p, o, d, a, b)
