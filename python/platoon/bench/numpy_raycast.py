"""A vectorised NumPy laser raycaster for scenes of axis-aligned boxes and discs.

The baseline that ``benches/bench_laser.py`` and ``tests/test_world.py`` hold
``platoon._core.World`` against: every beam of every robot at once, as arrays of shape
(beams,) against (M,) boxes (slab test) and (K,) discs (the ray-circle quadratic), processed in
blocks of beams so that the (block, M) temporaries stay within a fixed memory budget. Each beam
keeps its nearest hit; a robot's own disc is invisible to its beams. Conventions match the
Rust world: touching counts as a hit, a beam starting inside a solid reads 0, beams that hit
nothing within ``range_max`` read ``range_max``, readings are clamped to
``[range_min, range_max]`` and returned as float32.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

BLOCK_ELEMENTS = 1 << 17
"""Beam-obstacle pairs per block (1 MiB per float64 temporary; 2**15 to 2**18 run within 10%)."""


def warm_allocator() -> None:
    """Frees one 16 MiB array so that glibc's malloc raises its mmap threshold.

    Until then every temporary above 128 KiB is mmap-ed and unmapped afresh (page faults on each
    block), which halves this raycaster's speed in a fresh process; later in a process it is gone.
    """
    a = np.ones(1 << 21)
    del a


def boxes_from_dicts(obstacles: Sequence[dict[str, Any]]) -> np.ndarray:
    """Axis-aligned box obstacle dicts as an (M, 4) array of x_min, y_min, x_max, y_max."""
    out = np.empty((len(obstacles), 4))
    for i, o in enumerate(obstacles):
        if o.get("type") != "box" or o.get("angle", 0.0) != 0.0:
            raise ValueError(f"obstacle {i} is not an axis-aligned box: {o}")
        (cx, cy), (hx, hy) = o["center"], o["half_extents"]
        out[i] = (cx - hx, cy - hy, cx + hx, cy + hy)
    return out


def beams(
    poses: np.ndarray, fov: float, samples: int, mount: Sequence[float] = (0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origins (N*S, 2), unit directions (N*S, 2) and owning robot (N*S,) of every beam.

    Beam k of S points at -fov/2 + k fov/(S-1) from the sensor heading (one beam: straight on).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = len(poses)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    ox = poses[:, 0] + (c * mount[0] - s * mount[1])
    oy = poses[:, 1] + (s * mount[0] + c * mount[1])
    heading = poses[:, 2] + mount[2]
    step = fov / (samples - 1) if samples > 1 else 0.0
    rel = -0.5 * fov + np.arange(samples) * step if samples > 1 else np.zeros(1)
    a = (heading[:, None] + rel[None, :]).ravel()
    origins = np.stack([np.repeat(ox, samples), np.repeat(oy, samples)], axis=1)
    dirs = np.stack([np.cos(a), np.sin(a)], axis=1)
    return origins, dirs, np.repeat(np.arange(n), samples)


def _boxes_block(
    ox: np.ndarray, oy: np.ndarray, dx: np.ndarray, dy: np.ndarray, boxes: np.ndarray
) -> np.ndarray:
    """Nearest slab-test entry distance per beam of the block (inf: no box ahead)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ix, iy = (1.0 / dx)[:, None], (1.0 / dy)[:, None]
        t1 = (boxes[None, :, 0] - ox[:, None]) * ix
        t2 = (boxes[None, :, 2] - ox[:, None]) * ix
        near = np.minimum(t1, t2)
        far = np.maximum(t1, t2)
        t1 = (boxes[None, :, 1] - oy[:, None]) * iy
        t2 = (boxes[None, :, 3] - oy[:, None]) * iy
        near_y = np.minimum(t1, t2)
        far_y = np.maximum(t1, t2)
    # A beam parallel to a slab is inside it for every t or for none (this also replaces the
    # NaN of 0 * inf for a beam running exactly along a box edge, which touches, so hits).
    for par, o, lo, hi, n, f in (
        (dx == 0.0, ox, boxes[:, 0], boxes[:, 2], near, far),
        (dy == 0.0, oy, boxes[:, 1], boxes[:, 3], near_y, far_y),
    ):
        if par.any():
            inside = (lo[None, :] <= o[par, None]) & (o[par, None] <= hi[None, :])
            n[par] = np.where(inside, -np.inf, np.inf)
            f[par] = np.where(inside, np.inf, -np.inf)
    np.maximum(near, near_y, out=near)
    np.minimum(far, far_y, out=far)
    np.maximum(near, 0.0, out=near)
    near[near > far] = np.inf
    return near.min(axis=1)


def _discs_block(
    ox: np.ndarray,
    oy: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    owner: np.ndarray,
    discs: np.ndarray,
    disc_owner: np.ndarray,
) -> np.ndarray:
    """Nearest disc hit per beam of the block, skipping the beam's own robot (inf: none)."""
    mx = ox[:, None] - discs[None, :, 0]
    my = oy[:, None] - discs[None, :, 1]
    k = mx * mx + my * my - (discs[:, 2] ** 2)[None, :]
    b = mx * dx[:, None] + my * dy[:, None]
    disc = b * b - k
    ahead = (b <= 0.0) & (disc >= 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        # k / (-b + sqrt(disc)): the nearer root without cancellation for far discs.
        t = np.where(ahead, k / (np.sqrt(np.maximum(disc, 0.0)) - b), np.inf)
    t[k <= 0.0] = 0.0
    t[owner[:, None] == disc_owner[None, :]] = np.inf
    return t.min(axis=1)


def nearest_hits(
    origins: np.ndarray,
    dirs: np.ndarray,
    owner: np.ndarray,
    boxes: np.ndarray,
    discs: np.ndarray,
    disc_owner: np.ndarray,
    *,
    block: int = BLOCK_ELEMENTS,
) -> np.ndarray:
    """Distance to the first box or disc along each beam (inf where none), float64 (B,).

    ``boxes`` (M, 4) are x_min, y_min, x_max, y_max; ``discs`` (K, 3) are cx, cy, r, with
    ``disc_owner`` (K,) the robot each disc is (-1 for a static disc); beam i ignores the discs
    whose owner equals ``owner[i]``.
    """
    nb = len(origins)
    out = np.full(nb, np.inf)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    discs = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
    disc_owner = np.asarray(disc_owner).reshape(-1)
    rows = max(1, block // max(1, len(boxes) + len(discs)))
    for s in range(0, nb, rows):
        e = min(nb, s + rows)
        ox, oy = origins[s:e, 0], origins[s:e, 1]
        dx, dy = dirs[s:e, 0], dirs[s:e, 1]
        if len(boxes):
            out[s:e] = _boxes_block(ox, oy, dx, dy, boxes)
        if len(discs):
            np.minimum(
                out[s:e], _discs_block(ox, oy, dx, dy, owner[s:e], discs, disc_owner), out=out[s:e]
            )
    return out


def readings(t: np.ndarray, range_min: float, range_max: float) -> np.ndarray:
    """Hit distances (inf: none) as float32 laser readings."""
    r = np.where(t <= range_max, np.clip(t, range_min, range_max), range_max)
    return r.astype(np.float32)


def scan(
    poses: np.ndarray,
    boxes: np.ndarray,
    robot_radius: float | None,
    *,
    fov: float = np.pi,
    samples: int = 1081,
    range_min: float = 0.0,
    range_max: float = 30.0,
    discs: np.ndarray | None = None,
    block: int = BLOCK_ELEMENTS,
) -> np.ndarray:
    """Every robot's readings (N, samples) float32: boxes, static ``discs`` and the other robots
    (discs of ``robot_radius`` at their poses; None: robots are invisible)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = len(poses)
    origins, dirs, owner = beams(poses, fov, samples)
    all_discs = [np.zeros((0, 3))] if discs is None else [np.asarray(discs).reshape(-1, 3)]
    owners = [np.full(len(all_discs[0]), -1)]
    if robot_radius is not None:
        all_discs.append(np.column_stack([poses[:, :2], np.full(n, robot_radius)]))
        owners.append(np.arange(n))
    t = nearest_hits(
        origins, dirs, owner, boxes, np.concatenate(all_discs), np.concatenate(owners), block=block
    )
    return readings(t, range_min, range_max).reshape(n, samples)
