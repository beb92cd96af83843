"""Laser throughput of ``platoon._core.World`` beside a vectorised NumPy raycaster, in one process.

Run: python benches/bench_laser.py. Prints tables of rays per second (every beam of every robot,
per scan): Rust on 1 and 2 threads, the NumPy raycaster of ``numpy_raycast.py``, and the ratios.

Scene (a): a 20 m x 20 m room (four 0.1 m walls), 5 axis-aligned boxes of 0.8-1.6 m (seeded),
N robots (discs, r = 0.2 m) on a 2 m lattice clear of the boxes, each with a 1081-beam, 180 degree,
30 m laser that sees the boxes and the other robots. Scene (b): Stage's cave bitmap (16 m x 16 m)
as merged boxes, with 50 robots at seeded free positions. Then scene (a) again with 5,000 tiny
boxes packed outside the room's corner, where no beam can reach: cost follows what beams reach.
"""

from __future__ import annotations

import datetime
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import platoon
from platoon import _core

from .numpy_raycast import boxes_from_dicts, warm_allocator
from .numpy_raycast import scan as numpy_scan


def _find_cave() -> Path:
    """cave.png in shared/reference/tfg beside a source checkout (or the current folder's)."""
    here = Path(__file__).resolve()
    for root in (*here.parents, *Path.cwd().resolve().parents, Path.cwd().resolve()):
        candidate = root / "shared" / "reference" / "tfg" / "cave.png"
        if candidate.is_file():
            return candidate
    return Path("shared/reference/tfg/cave.png")


CAVE = _find_cave()
RADIUS = 0.2
LASER = {"fov": np.pi, "samples": 1081, "range_min": 0.0, "range_max": 30.0}
BODY = {"type": "disc", "radius": RADIUS}


def box(x0: float, y0: float, x1: float, y1: float) -> dict[str, Any]:
    """An axis-aligned box obstacle dict from its corners."""
    return {
        "type": "box",
        "center": [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
        "half_extents": [0.5 * (x1 - x0), 0.5 * (y1 - y0)],
        "angle": 0.0,
    }


def room_walls(half: float = 10.0, t: float = 0.1) -> list[dict[str, Any]]:
    """Four walls of thickness t just outside the square [-half, half]^2, overlapping at corners."""
    h, o = half, half + t
    return [box(-o, -o, o, -h), box(-o, h, o, o), box(-o, -o, -h, o), box(h, -o, o, o)]


def room_scene(n: int, seed: int = 7) -> tuple[list[dict[str, Any]], np.ndarray]:
    """Scene (a): the room's walls and 5 seeded boxes, and n robot poses on the 2 m lattice."""
    rng = np.random.default_rng(seed)
    boxes: list[tuple[float, float, float, float]] = []
    while len(boxes) < 5:
        w, h = rng.uniform(0.8, 1.6, 2)
        cx, cy = rng.uniform(-8.0, 8.0, 2)
        b = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
        if all(
            b[0] > q[2] + 0.5 or q[0] > b[2] + 0.5 or b[1] > q[3] + 0.5 or q[1] > b[3] + 0.5
            for q in boxes
        ):
            boxes.append(b)
    grid = np.array([(x, y) for x in range(-9, 10, 2) for y in range(-9, 10, 2)], dtype=float)
    clear = np.ones(len(grid), dtype=bool)
    for x0, y0, x1, y1 in boxes:
        dx = np.maximum(np.maximum(x0 - grid[:, 0], grid[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - grid[:, 1], grid[:, 1] - y1), 0.0)
        clear &= np.hypot(dx, dy) > RADIUS + 0.1
    free = grid[clear][rng.permutation(int(clear.sum()))]
    if n > len(free):
        raise ValueError(f"only {len(free)} lattice points are clear of the boxes")
    poses = np.column_stack([free[:n], rng.uniform(-np.pi, np.pi, n)])
    return room_walls() + [box(*b) for b in boxes], poses


def far_boxes(count: int = 5000, size: float = 0.02, pitch: float = 0.05) -> list[dict[str, Any]]:
    """count tiny boxes in a square patch outside the room's (+x, +y) corner, behind its walls."""
    side = int(np.ceil(np.sqrt(count)))
    k = np.arange(count)
    x0 = 10.5 + (k % side) * pitch
    y0 = 10.5 + (k // side) * pitch
    return [box(x, y, x + size, y + size) for x, y in zip(x0, y0, strict=True)]


def cave_scene(n: int = 50, seed: int = 3) -> tuple[list[dict[str, Any]], np.ndarray] | None:
    """Scene (b): the cave bitmap as boxes (plus Stage's boundary walls), n robots at free spots."""
    if not CAVE.is_file():
        return None
    from PIL import Image

    with Image.open(CAVE) as im:
        first = np.asarray(im.convert("RGBA").getchannel(0))
    occupied = first <= 127  # Stage's rule: first channel <= 127 is occupied
    obstacles = _core.World.rectangles_from_bitmap(occupied, [0.0, 0.0], [16.0, 16.0])
    e = 0.01  # Stage's `boundary 1`: 0.01 m walls inside the size box
    obstacles += [
        box(-8, -8, 8, -8 + e),
        box(-8, 8 - e, 8, 8),
        box(-8, -8, -8 + e, 8),
        box(8 - e, -8, 8, 8),
    ]
    probe = _core.World(obstacles, [BODY], np.zeros((1, 3)))
    rng = np.random.default_rng(seed)
    placed: list[tuple[float, float, float]] = []
    while len(placed) < n:
        x, y = rng.uniform(-7.7, 7.7, 2)
        th = rng.uniform(-np.pi, np.pi)
        if probe.intersects_obstacle(0, (x, y, th)):
            continue
        if all((x - p[0]) ** 2 + (y - p[1]) ** 2 > (2 * RADIUS + 0.1) ** 2 for p in placed):
            placed.append((x, y, th))
    return obstacles, np.array(placed)


def best(fn: Callable[[], object], budget: float = 0.4, max_reps: int = 200) -> float:
    """Best wall time of repeated calls, repeating until `budget` seconds are spent."""
    times: list[float] = []
    while not times or (sum(times) < budget and len(times) < max_reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def measure(
    obstacles: list[dict[str, Any]], poses: np.ndarray, np_budget: float = 0.4
) -> dict[str, float]:
    """Rays per second of Rust (1 and 2 threads) and NumPy on one scene, plus their agreement."""
    worlds = {t: _core.World(obstacles, BODY, poses, laser=LASER, threads=t) for t in (1, 2)}
    rust = worlds[1].scan()
    boxes = boxes_from_dicts(obstacles)
    ref = numpy_scan(poses, boxes, RADIUS, **LASER)
    rays = len(poses) * LASER["samples"]
    one = best(worlds[1].scan)
    two = best(worlds[2].scan)
    t_np = best(lambda: numpy_scan(poses, boxes, RADIUS, **LASER), budget=np_budget, max_reps=20)
    assert np.array_equal(worlds[2].scan(), rust), "1 and 2 threads disagree"
    return {
        "one": rays / one,
        "two": rays / two,
        "numpy": rays / t_np,
        "diff": float(np.max(np.abs(rust.astype(np.float64) - ref))),
        "scan": rust,
    }


def robot_steps(
    obstacles: list[dict[str, Any]], poses: np.ndarray, threads: int, steps: int
) -> float:
    """Seconds per whole robot-mode step (laser scans of every robot, the DGVF planner, the
    controllers, motion with stall checks, collisions) on the scene, robots heading for a
    circle of 6 m radius."""
    from platoon.simulate import _build

    x0 = np.ascontiguousarray(poses[:, :2])
    gap = 2 * np.pi / max(len(poses), 3)
    planner = platoon.Scenario(
        name="bench-robots",
        path=platoon.Circle(radius=6.0),
        control=platoon.Control(k=1.0, speed=0.2, kw=1.0, D=1.0),
        spacing=platoon.Spacing(d_opt=0.9 * gap, r=0.5 * gap, r_top=0.1 * gap),
        robots=platoon.Robots(x=x0.tolist(), w=np.arctan2(x0[:, 1], x0[:, 0]).tolist()),
        dt=0.1,
    )
    sim = _core.RobotSimulation(
        _build(planner, "euler", 1), np.ascontiguousarray(poses), obstacles=obstacles, body=BODY, laser=LASER,
        controller="turn_then_go", threads=threads,
    )  # fmt: skip
    sim.advance(2, steps)  # warm up
    return best(lambda: sim.advance(steps, steps), budget=0.6, max_reps=20) / steps


def row(label: str, n: int, m: int, r: dict[str, float]) -> None:
    """One table line."""
    print(
        f"{label:28s} {n:4d} {m:9d} {r['one']:12.3e} {r['two']:12.3e} {r['numpy']:12.3e}"
        f" {r['one'] / r['numpy']:8.1f} {r['two'] / r['numpy']:8.1f} {r['diff']:9.1e}"
    )


def main() -> None:
    """Prints the tables."""
    start = time.perf_counter()
    warm_allocator()  # NumPy at its steady-state speed from the first row
    print(
        f"platoon {platoon.__version__}, numpy {np.__version__}, Python {platform.python_version()}"
    )
    print(
        f"{platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs; {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}"
    )
    print(
        "rays per second (every beam of every robot, per scan; 1081 beams, 180 deg, 30 m); "
        "ratios vs NumPy; max |Rust - NumPy| in metres"
    )
    head = (
        "scene",
        "N",
        "obstacles",
        "Rust 1 thr",
        "Rust 2 thr",
        "NumPy",
        "1t/NumPy",
        "2t/NumPy",
        "max diff",
    )
    print("{:28s} {:>4s} {:>9s} {:>12s} {:>12s} {:>12s} {:>8s} {:>8s} {:>9s}".format(*head))
    for n in (1, 3, 10, 50):
        obstacles, poses = room_scene(n)
        row("(a) room: walls + 5 boxes", n, len(obstacles), measure(obstacles, poses))
    cave = cave_scene()
    if cave is None:
        print(f"(b) cave: skipped, {CAVE} not found")
    else:
        obstacles, poses = cave
        row("(b) cave", len(poses), len(obstacles), measure(obstacles, poses, np_budget=0.0))

    print()
    print("whole robot-mode steps (scans + planner + controllers + motion + collisions), rays per")
    print("second counting every beam of every robot each step; NumPy: its scans alone")
    print("{:28s} {:>4s} {:>9s} {:>12s} {:>12s} {:>12s} {:>8s} {:>8s}".format(*head[:-1]))
    scenes = [("(a) room: walls + 5 boxes", *room_scene(n)) for n in (1, 3, 10, 50)]
    if cave is not None:
        scenes.append(("(b) cave", *cave))
    for label, obstacles, poses in scenes:
        rays = len(poses) * LASER["samples"]
        one = rays / robot_steps(obstacles, poses, 1, 10)
        two = rays / robot_steps(obstacles, poses, 2, 10)
        boxes = boxes_from_dicts(obstacles)
        t_np = best(
            lambda p=poses, b=boxes: numpy_scan(p, b, RADIUS, **LASER), budget=0.0, max_reps=3
        )
        ref = rays / t_np
        print(
            f"{label:28s} {len(poses):4d} {len(obstacles):9d} {one:12.3e} {two:12.3e} {ref:12.3e}"
            f" {one / ref:8.1f} {two / ref:8.1f}"
        )

    print()
    print("cost follows what the beams reach: scene (a), N = 10, with 5,000 tiny boxes (0.02 m)")
    print("packed outside the room's (+x, +y) corner, behind its walls (no beam reaches them)")
    print("{:28s} {:>4s} {:>9s} {:>12s} {:>12s} {:>12s} {:>8s} {:>8s} {:>9s}".format(*head))
    obstacles, poses = room_scene(10)
    near = measure(obstacles, poses)
    far = measure(obstacles + far_boxes(), poses, np_budget=0.0)
    assert np.array_equal(near["scan"], far["scan"]), "the far boxes changed a reading"
    row("(a) room: walls + 5 boxes", 10, len(obstacles), near)
    row("(a) + 5,000 far boxes", 10, len(obstacles) + 5000, far)
    print(
        f"5,005 / 5 boxes: Rust 1 thread {far['one'] / near['one']:.2f}x the rate, "
        f"NumPy {far['numpy'] / near['numpy']:.3f}x (scans identical)"
    )
    print(f"total {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
