"""platoon._core.World: scans against the NumPy raycaster, robots, bitmaps, errors, threads."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from platoon import ConfigError, _core
from platoon.bench.laser import BODY, CAVE, LASER, RADIUS, box, room_scene
from platoon.bench.numpy_raycast import beams, boxes_from_dicts, nearest_hits, readings
from platoon.bench.numpy_raycast import scan as numpy_scan

DISC = {"type": "disc", "radius": 0.2}


def f32_ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in float32 units in the last place between two arrays of positive float32."""
    return np.abs(a.view(np.int32).astype(np.int64) - b.view(np.int32).astype(np.int64))


@pytest.fixture(scope="module")
def room10() -> tuple[list[dict], np.ndarray]:
    return room_scene(10)


def test_scan_equals_the_numpy_raycaster(room10) -> None:
    """Scene (a), 10 robots: every float32 reading is the NumPy float64 distance rounded to
    float32, within 1 float32 ulp (in practice bit for bit), and every float64 distance from
    cast_ray agrees with NumPy's to 1e-9 m."""
    obstacles, poses = room10
    w = _core.World(obstacles, BODY, poses, laser=LASER)
    got = w.scan()
    assert got.dtype == np.float32 and got.shape == (10, 1081)
    boxes = boxes_from_dicts(obstacles)
    origins, dirs, owner = beams(poses, LASER["fov"], LASER["samples"])
    discs = np.column_stack([poses[:, :2], np.full(10, RADIUS)])
    t = nearest_hits(origins, dirs, owner, boxes, discs, np.arange(10))
    want = readings(t, 0.0, 30.0).reshape(10, 1081)
    np.testing.assert_array_equal(want, numpy_scan(poses, boxes, RADIUS, **LASER))
    assert f32_ulps(got, want).max() <= 1
    assert (got == want).mean() > 0.999
    # The room is closed: every beam hits something, robots included.
    assert np.isfinite(t).all() and got.max() < 30.0
    robot_hits = 0
    for i, (o, d) in enumerate(zip(origins, dirs, strict=True)):
        hit = w.cast_ray(o, d, 30.0, exclude_robot=int(owner[i]))
        assert hit is not None
        dist, kind, index = hit
        assert abs(dist - t[i]) <= 1e-9, (i, dist, t[i])
        assert kind == "obstacle" or (kind == "robot" and index != owner[i])
        robot_hits += kind == "robot"
    assert robot_hits > 50, "the lattice robots see one another"


def test_robots_see_each_other_not_themselves() -> None:
    laser = {"samples": 3, "fov": math.pi, "range_max": 10.0}
    poses = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, math.pi]])
    w = _core.World([], DISC, poses, laser=laser)
    r = w.scan()
    # Beams at -90, 0, +90 degrees: only the straight-on beams meet the other disc, 2.8 m away.
    np.testing.assert_array_equal(r, np.array([[10, 2.8, 10], [10, 2.8, 10]], dtype=np.float32))
    # Alone, a robot reads range_max everywhere: its own disc (which contains the origin) is
    # invisible to it, though a ray cast without exclusion starts inside it.
    alone = _core.World([], DISC, poses[:1], laser=laser)
    np.testing.assert_array_equal(alone.scan(), np.full((1, 3), 10, dtype=np.float32))
    assert alone.cast_ray([0, 0], [1, 0], 10.0) == (0.0, "robot", 0)
    assert alone.cast_ray([0, 0], [1, 0], 10.0, exclude_robot=0) is None
    d, kind, index = w.cast_ray([0, 0], [1, 0], 10.0, exclude_robot=0)
    assert (kind, index) == ("robot", 1) and d == pytest.approx(2.8, abs=1e-12)
    # Moving robot 1 out of the way: the step advances, the beam now reads range_max.
    w.set_poses(np.array([[0.0, 0.0, 0.0], [3.0, 5.0, 0.0]]))
    assert w.step == 1 and w.scan()[0, 1] == 10.0
    np.testing.assert_array_equal(w.poses, [[0, 0, 0], [3, 5, 0]])


def test_shapes_collisions_and_queries() -> None:
    obstacles = [
        box(1.0, -1.0, 2.0, 1.0),
        {"type": "disc", "center": [0.0, 5.0], "radius": 1.0},
        {"type": "convex", "points": [[-3, -1], [-2, -1], [-2.5, 1]]},
        {
            "type": "polygon",
            "points": [[5, 5], [8, 5], [8, 8], [7, 8], [7, 6], [6, 6], [6, 8], [5, 8]],
        },
        {"type": "polyline", "points": [[-6, -6], [6, -6]], "closed": False},
    ]
    bodies = [{"type": "box", "half_extents": [0.075, 0.075]}, DISC, DISC]
    poses = np.array([[0.95, 0.0, 0.0], [0.0, 3.9, 0.0], [0.0, 3.6, 0.0]])
    w = _core.World(obstacles, bodies, poses, laser={"samples": 5})
    assert (w.robots, w.obstacles, w.samples, w.threads) == (3, 5, 5, None)
    assert repr(w) == "World(robots=3, obstacles=5, samples=5)"
    c = w.collisions()
    assert [x[:3] for x in c] == [(0, "obstacle", 0), (1, "obstacle", 1), (1, "robot", 2)]
    assert c[0][3] == pytest.approx(0.025) and c[1][3] == pytest.approx(0.1)
    assert c[2][3] == pytest.approx(0.1)
    assert w.intersects_obstacle(0) and not w.intersects_obstacle(2)
    assert not w.intersects_obstacle(0, (0.0, 0.0, 0.0))
    assert w.intersects_obstacle(2, [0.0, -5.85, 0.0]), "touches the polyline wall"
    assert w.cast_ray([-10, -6.0], [1, 0], 30.0) == (4.0, "obstacle", 4)
    assert w.cast_ray([6.5, 9.0], [0, -1], 30.0) == (3.0, "obstacle", 3), "the polygon's notch"
    assert w.cast_ray([-2.5, -5], [0, 1], 30.0) == (4.0, "obstacle", 2)
    assert w.cast_ray([0, 0], [1, 0], 0.5, exclude_robot=0) is None
    assert w.point_is_free(0.0, 0.0) and not w.point_is_free(1.5, 0.0)
    laser = w.laser
    assert laser == {
        "fov": math.pi,
        "samples": 5,
        "range_min": 0.0,
        "range_max": 30.0,
        "noise_std": 0.0,
        "seed": 0,
        "mount": [0.0, 0.0, 0.0],
        "min_range_rule": "clamp",
    }
    empty = _core.World([], [], np.zeros((0, 3)))
    assert empty.scan().shape == (0, 1081) and empty.collisions() == []


def field(excinfo: pytest.ExceptionInfo[ConfigError]) -> str:
    return excinfo.value.field


BAD = [
    ([{"type": "triangle"}], DISC, None, "world.obstacles[0].type"),
    ([{"center": [0, 0], "radius": 1}], DISC, None, "world.obstacles[0].type"),
    (
        [box(0, 0, 1, 1), box(2, 2, 3, 3), {"type": "disc", "center": [5, 5], "radius": -1}],
        DISC,
        None,
        "world.obstacles[2].radius",
    ),
    (
        [{"type": "disc", "center": [5, 5], "radius": "big"}],
        DISC,
        None,
        "world.obstacles[0].radius",
    ),
    ([{"type": "disc", "center": [5, 5]}], DISC, None, "world.obstacles[0].radius"),
    (
        [box(0, 0, 1, 1), {"type": "disc", "center": [0, 0], "radius": 1, "colour": "red"}],
        DISC,
        None,
        "world.obstacles[1].colour",
    ),
    (
        [{"type": "box", "center": [0, 0, 0], "half_extents": [1, 1]}],
        DISC,
        None,
        "world.obstacles[0].center",
    ),
    (
        [{"type": "box", "center": [math.nan, 0], "half_extents": [1, 1]}],
        DISC,
        None,
        "world.obstacles[0].center",
    ),
    (
        [{"type": "box", "center": [0, 0], "half_extents": [1, 0]}],
        DISC,
        None,
        "world.obstacles[0].half_extents",
    ),
    (
        [{"type": "box", "center": [0, 0], "half_extents": [1, 1], "angle": math.inf}],
        DISC,
        None,
        "world.obstacles[0].angle",
    ),
    (
        [{"type": "polyline", "points": [[0, 0], [1, 1, 1]]}],
        DISC,
        None,
        "world.obstacles[0].points[1]",
    ),
    (
        [{"type": "polyline", "points": [[0, 0], [1, math.nan]]}],
        DISC,
        None,
        "world.obstacles[0].points[1]",
    ),
    (
        [{"type": "polyline", "points": [[0, 0], [1, 1]], "closed": "no"}],
        DISC,
        None,
        "world.obstacles[0].closed",
    ),
    (
        [{"type": "convex", "points": [[0, 0], [2, 0], [1, 0.5], [1, 2]]}],
        DISC,
        None,
        "world.obstacles[0].points",
    ),
    (["box"], DISC, None, "world.obstacles[0]"),
    ([], {"type": "disc", "radius": 0}, None, "world.robots.radius"),
    ([], {"type": "wheel", "radius": 1}, None, "world.robots.type"),
    ([], [DISC, {"type": "box", "half_extents": [0.1]}], None, "world.robots[1].half_extents"),
    ([], [DISC, {"type": "disc", "radius": 0.2, "r": 1}], None, "world.robots[1].r"),
    ([], [DISC], None, "world.robots"),
    ([], DISC, {"samples": 0}, "laser.samples"),
    ([], DISC, {"samples": -3}, "laser.samples"),
    ([], DISC, {"samples": 10.5}, "laser.samples"),
    ([], DISC, {"fov": 7.0}, "laser.fov"),
    ([], DISC, {"range_max": math.nan}, "laser.range_max"),
    ([], DISC, {"range_min": 5.0, "range_max": 5.0}, "laser.range_max"),
    ([], DISC, {"noise_std": -1.0}, "laser.noise_std"),
    ([], DISC, {"seed": -1}, "laser.seed"),
    ([], DISC, {"mount": [0, 0]}, "laser.mount"),
    ([], DISC, {"mount": [0, math.nan, 0]}, "laser.mount"),
    ([], DISC, {"beams": 10}, "laser.beams"),
]


@pytest.mark.parametrize(("obstacles", "bodies", "laser", "want"), BAD)
def test_config_errors_name_the_field(obstacles, bodies, laser, want) -> None:
    with pytest.raises(ConfigError) as e:
        _core.World(obstacles, bodies, np.zeros((2, 3)), laser=laser)
    assert field(e) == want, str(e.value)


def test_pose_query_and_thread_errors() -> None:
    poses = np.zeros((2, 3))
    with pytest.raises(ConfigError) as e:
        _core.World([], DISC, np.zeros((2, 2)))
    assert field(e) == "world.robot_poses"
    with pytest.raises(ConfigError) as e:
        _core.World([], DISC, np.array([[0, 0, 0], [0, math.inf, 0]]))
    assert field(e) == "world.robot_poses[1]"
    with pytest.raises(ConfigError) as e:
        _core.World([], DISC, poses, threads=0)
    assert field(e) == "threads"
    w = _core.World([], DISC, poses)
    for bad in (np.zeros((3, 3)), np.zeros(6)):
        with pytest.raises(ConfigError) as e:
            w.set_poses(bad)
        assert field(e) == "world.robot_poses"
    calls = [
        (lambda: w.cast_ray([0, 0], [0, 0], 1.0), "direction"),
        (lambda: w.cast_ray([math.nan, 0], [1, 0], 1.0), "origin"),
        (lambda: w.cast_ray([0, 0], [1, 0], -1.0), "max_range"),
        (lambda: w.cast_ray([0, 0], [1, 0], 1.0, exclude_robot=2), "exclude_robot"),
        (lambda: w.intersects_obstacle(2), "robot"),
        (lambda: w.intersects_obstacle(0, (0, math.nan, 0)), "pose"),
        (lambda: w.point_is_free(math.inf, 0), "point"),
        (lambda: _core.World.rectangles_from_bitmap(np.ones((2, 2)), [0, 0], [1, 1]), "occupied"),
        (lambda: _core.World.rectangles_from_bitmap(np.ones(4, bool), [0, 0], [1, 1]), "occupied"),
        (lambda: _core.World.rectangles_from_bitmap(np.ones((2, 2), bool), [0, 0], [1, 0]), "world.bitmap.size"),
        (lambda: _core.World.rectangles_from_bitmap(np.ones((2, 2), bool), [0, 0], [1, 1], fit="x"), "fit"),
    ]  # fmt: skip
    for call, want in calls:
        with pytest.raises(ConfigError) as e:
            call()
        assert field(e) == want


def covered(rects: list[dict], x: float, y: float) -> int:
    """How many box dicts contain the point."""
    n = 0
    for r in rects:
        (cx, cy), (hx, hy) = r["center"], r["half_extents"]
        n += abs(x - cx) <= hx and abs(y - cy) <= hy
    return n


def test_bitmap_rectangles_cover_the_occupied_cells() -> None:
    grid = np.array(
        [
            [0, 1, 1, 0, 0, 0],
            [0, 1, 1, 0, 1, 1],
            [0, 1, 1, 0, 1, 1],
            [0, 0, 0, 0, 0, 1],
            [1, 0, 0, 0, 0, 0],
        ],
        dtype=bool,
    )
    # Whole image: 6 x 5 pixels onto 3 m x 2.5 m around (10, 20): 0.5 m pixels, row 0 on top.
    rects = _core.World.rectangles_from_bitmap(grid, [10.0, 20.0], [3.0, 2.5], fit="whole_image")
    assert all(r["type"] == "box" and r["angle"] == 0.0 for r in rects)
    area = sum(4 * r["half_extents"][0] * r["half_extents"][1] for r in rects)
    assert area == pytest.approx(grid.sum() * 0.25)  # with exact cover below: no overlaps
    for row in range(5):
        for col in range(6):
            x, y = 8.5 + (col + 0.5) * 0.5, 21.25 - (row + 0.5) * 0.5
            assert covered(rects, x, y) == grid[row, col], (row, col)
    # The greedy merge: the 2 x 3 and 2 x 2 blocks are one box each, plus two single pixels.
    assert len(rects) == 4
    centers = {(tuple(r["center"]), tuple(r["half_extents"])) for r in rects}
    assert ((9.5, 20.5), (0.5, 0.75)) in centers and ((11.0, 20.25), (0.5, 0.5)) in centers
    # Stage's fit stretches the occupied bounding box onto the size: empty margins around an
    # image change nothing.
    trimmed = grid[:4, 1:]  # its occupied bounding box is the whole of it
    padded = np.zeros((6, 7), dtype=bool)
    padded[1:5, 2:7] = trimmed
    a = _core.World.rectangles_from_bitmap(padded, [0.0, 0.0], [5.0, 4.0])
    b = _core.World.rectangles_from_bitmap(trimmed, [0.0, 0.0], [5.0, 4.0], fit="whole_image")
    assert a == b
    assert _core.World.rectangles_from_bitmap(np.zeros((3, 3), bool), [0, 0], [1, 1]) == []
    # Non-contiguous input reads in logical order.
    assert (
        _core.World.rectangles_from_bitmap(
            np.asfortranarray(grid), [10.0, 20.0], [3.0, 2.5], fit="whole_image"
        )
        == rects
    )


def test_bitmap_rectangles_match_stage_on_the_cave() -> None:
    if not CAVE.is_file():
        pytest.skip(f"cave.png not found at {CAVE} (the shared/ folder beside the clone)")
    from platoon.stage import load_world

    (fp,) = load_world(Path(__file__).parent / "data" / "stage" / "cave.world").floorplans
    rects = _core.World.rectangles_from_bitmap(fp.occupied_grid(), [0.0, 0.0], [16.0, 16.0])
    ours = sorted(map(tuple, np.round(boxes_from_dicts(rects), 9)))
    theirs = sorted(map(tuple, np.round(fp.rectangles(), 9)))
    assert ours == theirs


def test_threads_give_bit_identical_scans(room10) -> None:
    obstacles, poses = room10
    laser = {**LASER, "noise_std": 0.02, "seed": 5}
    one = _core.World(obstacles, BODY, poses, laser=laser, threads=1)
    two = _core.World(obstacles, BODY, poses, laser=laser, threads=2)
    glob = _core.World(obstacles, BODY, poses, laser=laser)
    assert (one.threads, two.threads, glob.threads) == (1, 2, None)
    a, b, c = one.scan(), two.scan(), glob.scan()
    assert a.tobytes() == b.tobytes() == c.tobytes()
    exact = _core.World(obstacles, BODY, poses, laser=LASER).scan()
    assert 0.01 < np.std(a.astype(np.float64) - exact) < 0.03, "noise is on"
    # Noise is keyed by step: the next step differs, and both pools still agree.
    one.set_poses(poses)
    two.set_poses(poses)
    a2, b2 = one.scan(), two.scan()
    assert a2.tobytes() == b2.tobytes() and a2.tobytes() != a.tobytes()
