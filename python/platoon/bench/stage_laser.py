"""Laser throughput on Stage's benchmark worlds with all their robots, 1 and 2 threads.

Run: python benches/bench_stage_laser.py (or ``platoon bench stage``). Each world (Stage's
``benchmark/cave.world``, 100 robots, and ``benchmark/hospital.world``, 1000 robots, from
shared/reference/stage/worlds beside a source checkout) is read through the scenario code
(``[world] stage = ...``: the obstacles, flags, robot body and laser Stage would use), then a
``platoon._core.World`` holds them with every robot at its Stage pose and a full scan of all
robots is timed: the best of several repeats, as rays per second (every beam of every robot).
Two lasers per world: the one Stage publishes (the world's own ranger) and the 1081-beam,
180 degree, 30 m laser of ``bench laser``.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import platoon
from platoon import _core

from .laser import best

WORLDS = ("benchmark/cave.world", "benchmark/hospital.world")
WIDE = {"fov": math.pi, "samples": 1081, "range_min": 0.0, "range_max": 30.0}


def find_worlds() -> Path | None:
    """shared/reference/stage/worlds beside a source checkout (or the current folder's)."""
    here = Path(__file__).resolve()
    for root in (*here.parents, *Path.cwd().resolve().parents, Path.cwd().resolve()):
        candidate = root / "shared" / "reference" / "stage" / "worlds"
        if candidate.is_dir():
            return candidate
    return None


def scene(world: Path) -> tuple[list[dict[str, Any]], dict[str, Any], np.ndarray, dict[str, Any]]:
    """The world through the scenario code: obstacle dicts, body, poses (N, 3), laser dict."""
    from platoon.config.robots import core_args

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        sw = platoon.World(stage=str(world)).stage_world
        n = len(sw.robots)
        sc = platoon.Scenario.from_dict(
            {
                "name": world.stem,
                "steps": 1,
                "dt": 0.1,
                "path": {"type": "circle", "radius": 3.0},
                "control": {"speed": 1.0},
                "spacing": {"d_opt_deg": 30, "r_deg": 15, "r_top_deg": 5},
                "robots": {"w": [float(i) for i in range(n)]},
                "world": {"stage": str(world)},
            }
        )
        args = core_args(sc.robot_mode)
    poses = np.array([[r.pose.x, r.pose.y, r.pose.yaw] for r in sw.robots], dtype=float)
    return args["obstacles"], args["body"], poses, args["laser"]


def rates(
    obstacles: list[dict[str, Any]], body: dict[str, Any], poses: np.ndarray, laser: dict[str, Any]
) -> tuple[float, float]:
    """Rays per second of a full scan of every robot on 1 and 2 threads (best of repeats)."""
    worlds = {t: _core.World(obstacles, body, poses, laser=laser, threads=t) for t in (1, 2)}
    assert np.array_equal(worlds[1].scan(), worlds[2].scan()), "1 and 2 threads disagree"
    rays = len(poses) * laser["samples"]
    return rays / best(worlds[1].scan, budget=1.0), rays / best(worlds[2].scan, budget=1.0)


def main() -> None:
    """Prints the table."""
    print(
        f"platoon {platoon.__version__}, numpy {np.__version__}, Python {platform.python_version()}"
    )
    print(
        f"{platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs; {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}"
    )
    root = find_worlds()
    if root is None:
        print("Stage's worlds (shared/reference/stage/worlds) are not here: nothing to time")
        return
    print("rays per second, a full scan of every robot (best of repeats)")
    head = ("world", "N", "obstacles", "laser", "beams", "1 thread", "2 threads", "2t / 1t")
    print("{:26s} {:>5s} {:>9s} {:>10s} {:>5s} {:>10s} {:>10s} {:>7s}".format(*head))
    for name in WORLDS:
        path = root / name
        if not path.is_file():
            print(f"{name:26s} not found in {root}")
            continue
        obstacles, body, poses, laser = scene(path)
        stage = dict(laser)
        for label, spec in (("Stage's", stage), ("1081-beam", {**stage, **WIDE})):
            one, two = rates(obstacles, body, poses, spec)
            print(
                f"{name:26s} {len(poses):5d} {len(obstacles):9d} {label:>10s} "
                f"{spec['samples']:5d} {one:10.3e} {two:10.3e} {two / one:7.2f}"
            )


if __name__ == "__main__":
    main()
