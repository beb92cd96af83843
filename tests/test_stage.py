"""Stage world files: the TFG worlds, the cave bitmap, macros, includes, and every kind of bad input."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import random
import warnings
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from PIL import Image

import platoon
from platoon.errors import ConfigError, PlatoonWarning
from platoon.stage import (
    StageFloorplan,
    StageMarker,
    StageObstacle,
    StagePose,
    StageRobot,
    StageSize,
    load_world,
)
from platoon.stage.bitmap import MAX_BOXES, _merge_runs

DATA = Path(__file__).resolve().parent / "data" / "stage"
#: The TFG reference worlds: the copy kept in tests/data (public data), else ../shared.
TFG_COPIES = (
    Path(__file__).resolve().parent / "data" / "reference",
    Path(__file__).resolve().parents[2] / "shared" / "reference" / "tfg",
)


@pytest.fixture(scope="module")
def tfg() -> Path:
    """The TFG reference worlds; tests that need them skip, saying why, without them."""
    for d in TFG_COPIES:
        if (d / "simulationWorld.world").is_file() and (d / "cave.png").is_file():
            return d
    pytest.skip(f"TFG reference worlds not found in {' or '.join(map(str, TFG_COPIES))}")


def write(tmp_path: Path, text: str, name: str = "w.world") -> Path:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def load_quiet(path: Path, **kw: bool):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlatoonWarning)
        return load_world(path, **kw)


# --------------------------------------------------------------------------- the TFG worlds


def test_simulation_world(tfg: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlatoonWarning)  # nothing in it is unknown
        w = load_world(tfg / "simulationWorld.world")
    assert w.warnings == []
    assert w.resolution == 0.02
    assert w.interval_sim == pytest.approx(0.1)
    assert w.threads == 1 and w.interval_real is None and w.quit_time == 0
    assert w.window is not None
    assert w.window.size == (635, 666)  # floats in the file, read as ints
    assert w.window.center == pytest.approx((-0.040, -0.274))
    assert w.window.scale == pytest.approx(36.995)
    assert w.obstacles == [] and w.markers == [] and w.floorplans == []  # block and target unused
    assert [r.name for r in w.robots] == ["Robot1", "Robot2", "Robot3"]
    assert [r.color for r in w.robots] == ["blue", "green", "red"]
    assert w.robots[1].rgba == (0.0, 1.0, 0.0, 1.0)  # X11 green, not CSS green
    for r, (x, y) in zip(w.robots, [(-2, -2), (-3.5, 4), (2, 3.75)], strict=True):
        assert isinstance(r, StageRobot)
        assert r.macro == "erratic"
        assert r.pose == StagePose(x, y, 0.0, 0.0)
        assert r.size == pytest.approx(StageSize(0.15, 0.15, 0.15))
        assert r.origin == StagePose(0, 0, 0, 0)
        assert r.drive == "diff" and r.obstacle_return and r.ranger_return == 1.0
        assert r.blocks == [] and r.localization == "gps"
        assert r.velocity_bounds == pytest.approx((-1, 1, -1, 1, -1, 1, -math.pi / 2, math.pi / 2))
        (laser,) = r.lasers
        assert laser.name == f"{r.name}.ranger:0" and laser.macro == "topurg"
        assert laser.fov == pytest.approx(math.pi)
        assert laser.samples == 1081
        assert (laser.range_min, laser.range_max) == (0.0, 30.0)
        assert laser.angle_min == pytest.approx(-1.5707963)
        assert laser.angle_increment == pytest.approx(0.0029088821)  # STAGE.md 1.9
        assert laser.pose == pytest.approx(StagePose(0, 0, -0.05, 0))
        assert laser.sensor_pose == StagePose(0, 0, 0, 0)
        assert laser.sensor_size == pytest.approx(StageSize(0.02, 0.02, 0.02))
        # ray height: 0 - 0.05 + 0.15 (stacked on the body) + 0.02 / 2 = 0.11 m (STAGE.md 1.10)
        assert laser.mount == pytest.approx(StagePose(0, 0, 0.11, 0))
        assert laser.noise == (0, 0, 0)
        hx = 0.075
        (fp,) = r.footprint()
        assert fp == pytest.approx(
            np.array([[-hx, -hx], [hx, -hx], [hx, hx], [-hx, hx]]) + np.array([x, y])
        )


def test_simple_world(tfg: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlatoonWarning)
        w = load_world(tfg / "simple.world")
    assert w.warnings == []
    assert (w.resolution, w.interval_sim) == (0.02, pytest.approx(0.1))
    assert [(r.name, r.pose.x, r.pose.y) for r in w.robots] == [
        ("Audrie", -6, -6),
        ("robotASeguir", -5, -5),
    ]
    for r in w.robots:
        assert r.lasers[0].mount.z == pytest.approx(0.16)  # the rays pass over the 0.15 m robots
    (block,) = w.obstacles
    assert isinstance(block, StageObstacle)
    assert (block.name, block.macro, block.color) == ("obstacle", "block", "red")
    assert block.pose == StagePose(4, 4, 0, 0)
    assert block.size == pytest.approx(StageSize(0.5, 0.5, 0.5))
    assert block.obstacle_return and block.ranger_return == 1.0
    assert [m.name for m in w.markers] == ["obs1", "obs2", "obs3", "obs4"]
    poses = [(2, -5), (4, -1), (-2, 0), (-1, 5)]
    for m, (x, y) in zip(w.markers, poses, strict=True):
        assert isinstance(m, StageMarker)
        assert m.pose == StagePose(x, y, 0, 0) and not m.obstacle_return
        assert m.size == pytest.approx(StageSize(0.15, 0.15, 0.15))
        assert m.color == "yellow" and m.ranger_return == 1.0
    assert w.floorplans == []


# --------------------------------------------------------------------------- the cave bitmap


@pytest.fixture(scope="module")
def cave(tfg: Path) -> StageFloorplan:
    w = load_world(DATA / "cave.world")
    assert w.warnings == []
    (fp,) = w.floorplans
    return fp


def test_cave_floorplan(cave: StageFloorplan, tfg: Path) -> None:
    assert cave.bitmap.resolve() == (tfg / "cave.png").resolve()
    assert cave.name == "cave" and cave.macro == "floorplan" and cave.boundary
    assert cave.size == pytest.approx(StageSize(16, 16, 0.8))
    assert cave.color == "gray30" and cave.rgba[:3] == pytest.approx((77 / 255,) * 3)
    # independent read: matplotlib's decoder, black = first channel <= 127
    img = mpimg.imread(tfg / "cave.png")
    black = np.round(img[..., 0] * 255) <= 127
    assert black.shape == (500, 500)
    assert np.array_equal(cave.occupied_grid(), black)
    assert cave.pixel_size == pytest.approx((0.032, 0.032))  # dark pixels span the whole canvas

    rects = cave.rectangles()
    assert rects.shape[1] == 4 and 0 < len(rects) < 3000
    assert np.all(rects[:, 2] > rects[:, 0]) and np.all(rects[:, 3] > rects[:, 1])
    area = np.sum((rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1]))
    assert area == pytest.approx(black.sum() * 0.032**2, rel=1e-12)
    assert rects[:, :2].min(axis=0) == pytest.approx([-8, -8])
    assert rects[:, 2:].max(axis=0) == pytest.approx([8, 8])

    def covered(x: float, y: float) -> bool:
        inside = (rects[:, 0] <= x) & (x <= rects[:, 2]) & (rects[:, 1] <= y) & (y <= rects[:, 3])
        return bool(inside.any())

    rng = np.random.default_rng(0)
    for value in (True, False):
        rows, cols = np.nonzero(black == value)
        for k in rng.choice(len(rows), 40, replace=False):
            r, c = rows[k], cols[k]
            x, y = -8 + (c + 0.5) * 0.032, 8 - (r + 0.5) * 0.032  # row 0 is the top
            assert covered(x, y) == value, (r, c)
    # the whole image, painted back from the boxes: equal, and the area test rules out overlaps
    paint = np.zeros_like(black)
    for x0, y0, x1, y1 in rects:
        c0, c1 = round((x0 + 8) / 0.032), round((x1 + 8) / 0.032)
        r0, r1 = round((8 - y1) / 0.032), round((8 - y0) / 0.032)
        paint[r0:r1, c0:c1] = True
    assert np.array_equal(paint, black)
    walls = cave.boundary_rectangles()
    assert walls.shape == (4, 4) and walls[:, :2].min() == -8 and walls[:, 2:].max() == 8


def test_bitmap_rules(tmp_path: Path) -> None:
    # 6 x 10 RGBA canvas: white margins, a transparent pixel that is black (alpha is ignored),
    # a red pixel (first channel 255: free) and a dark grey one (127: occupied).
    a = np.full((6, 10, 4), 255, dtype=np.uint8)
    a[1, 2] = (0, 0, 0, 255)
    a[4, 7] = (0, 0, 0, 0)
    a[2, 4] = (255, 0, 0, 255)
    a[3, 3] = (127, 127, 127, 255)
    a[3, 4] = (128, 0, 0, 255)
    Image.fromarray(a, "RGBA").save(tmp_path / "m.png")
    p = write(
        tmp_path,
        'model( name "m" bitmap "m.png" size [ 12 8 1 ] pose [ 100 50 0 90 ] origin [ 1 0 0 0 ] )\n',
    )
    w = load_world(p)
    (fp,) = w.floorplans
    grid = fp.occupied_grid()
    assert grid.sum() == 3 and grid[1, 2] and grid[4, 7] and grid[3, 3] and not grid[2, 4]
    # dark bbox: rows 1..4 (4 rows), cols 2..7 (6 cols) stretched to 12 x 8: 2 m x 2 m pixels
    assert fp.pixel_size == (2.0, 2.0)
    local = fp.local_rectangles()
    assert sorted(local.tolist()) == [[-6, 2, -4, 4], [-4, -2, -2, 0], [4, -4, 6, -2]]
    # body at pose + origin = (100, 51), yaw 90: local (x, y) -> (-y, x)
    assert fp.body_pose == pytest.approx(StagePose(100, 51, 0, math.pi / 2))
    world = np.array(sorted(fp.rectangles().tolist()))
    assert np.allclose(world, [[96, 45, 98, 47], [100, 47, 102, 49], [102, 55, 104, 57]])
    # grey and palette images
    Image.fromarray((~grid).astype(np.uint8) * 255, "L").save(tmp_path / "g.png")
    Image.fromarray((~grid).astype(np.uint8) * 255, "L").convert("P").save(tmp_path / "p.png")
    for name in ("g.png", "p.png"):
        q = write(tmp_path, f'model( bitmap "{name}" size [ 1 1 1 ] )\n', "b.world")
        assert np.array_equal(load_world(q).floorplans[0].occupied_grid(), grid)
    # a rotation that is not a multiple of 90 degrees cannot give axis-aligned boxes
    q = write(tmp_path, 'model( bitmap "g.png" pose [ 0 0 0 30 ] )\n', "r.world")
    with pytest.raises(ConfigError, match="rotated"):
        load_world(q).floorplans[0].rectangles()


def check_boxes(grid: np.ndarray, boxes: np.ndarray) -> None:
    """Pixel boxes (row0, row1, col0, col1) cover each occupied pixel once and nothing else, and
    are the row-run merge: every row of a box is a maximal run, not continued by the next row."""
    h, w = grid.shape
    assert boxes.dtype == np.int64 and boxes.shape == (len(boxes), 4)
    count = np.zeros(grid.shape, dtype=np.int64)
    for r0, r1, c0, c1 in boxes.tolist():
        assert 0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w
        count[r0:r1, c0:c1] += 1
        for r in range(r0, r1):  # a maximal run in each of its rows
            assert (c0 == 0 or not grid[r, c0 - 1]) and (c1 == w or not grid[r, c1])
        if r1 < h and grid[r1, c0:c1].all():  # the same run below would have extended the box
            assert (c0 > 0 and grid[r1, c0 - 1]) or (c1 < w and grid[r1, c1])
    np.testing.assert_array_equal(count, grid.astype(np.int64))  # union exact, no overlaps
    assert boxes[:, [0, 2]].tolist() == sorted(boxes[:, [0, 2]].tolist())


@settings(max_examples=300, deadline=None)
@given(hnp.arrays(bool, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=24)))
def test_merged_boxes_cover_exactly_the_occupied_pixels(grid: np.ndarray) -> None:
    check_boxes(grid, _merge_runs(grid))


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 80), st.integers(1, 80), st.floats(0.0, 1.0), st.integers(0, 2**32 - 1))
def test_merged_boxes_of_noise_and_blocks(h: int, w: int, density: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    noise = rng.random((h, w)) < density
    blocks = np.kron(rng.random((h // 8 + 1, w // 8 + 1)) < density, np.ones((8, 8), bool))
    for grid in (noise, blocks[:h, :w], noise ^ blocks[:h, :w]):
        check_boxes(grid, _merge_runs(grid))


def paint(boxes: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """How many pixel boxes (row0, row1, col0, col1) cover each pixel (a 2-D difference array)."""
    h, w = shape
    r0, r1, c0, c1 = boxes.T

    def corners(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.bincount(rows * (w + 1) + cols, minlength=(h + 1) * (w + 1))

    d = corners(r0, c0) - corners(r0, c1) - corners(r1, c0) + corners(r1, c1)
    return d.reshape(h + 1, w + 1).cumsum(axis=0).cumsum(axis=1)[:h, :w]


@pytest.mark.slow
def test_a_big_noise_bitmap_loads_and_is_refused_clearly(tmp_path: Path) -> None:
    """3000 x 3000 pixels of noise: read and merged in bounded time, then refused by name."""
    rng = np.random.default_rng(7)
    noise = rng.random((3000, 3000)) < 0.5
    Image.fromarray(np.where(noise, 0, 255).astype(np.uint8), "L").save(
        tmp_path / "noise.png", compress_level=1
    )
    p = write(tmp_path, 'model( name "n" size [ 30 30 1 ]\n  bitmap "noise.png" )\n')
    (fp,) = load_world(p).floorplans
    np.testing.assert_array_equal(fp.occupied_grid(), noise)
    boxes = _merge_runs(fp.occupied_grid())
    assert len(boxes) > MAX_BOXES  # about 2.06 million: noise hardly merges
    np.testing.assert_array_equal(paint(boxes, noise.shape), noise)  # exact cover, no overlaps
    with pytest.raises(ConfigError) as e:
        fp.rectangles()
    assert e.value.field == f"{p}:2:10"  # the bitmap's value in the world file
    msg = str(e.value)
    assert str(tmp_path / "noise.png") in msg and "3000 x 3000 = 9,000,000 pixels" in msg
    assert f"{len(boxes):,} boxes" in msg and "limit of 1,000,000" in msg
    data = platoon.load_scenario("reference-robots-3").to_dict()  # the robot mode refuses it too
    data["world"] = {"stage": str(p)}
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == f"{p}:2:10"
    # the same size with structure merges into few boxes and loads
    blocks = np.kron(rng.random((30, 30)) < 0.5, np.ones((100, 100), bool))
    Image.fromarray(np.where(blocks, 0, 255).astype(np.uint8), "L").save(
        tmp_path / "noise.png", compress_level=1
    )
    (fp,) = load_world(p).floorplans
    rects = fp.rectangles()
    assert len(rects) < 900 and np.array_equal(paint(_merge_runs(blocks), blocks.shape), blocks)
    area = np.sum((rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1]))
    bb = np.nonzero(blocks)
    span = (bb[0].max() - bb[0].min() + 1) * (bb[1].max() - bb[1].min() + 1)
    assert area == pytest.approx(blocks.sum() / span * 900, rel=1e-12)


# --------------------------------------------------------------------------- macros, includes


def test_inheritance_and_include() -> None:
    w = load_world(DATA / "inherit.world")
    assert w.warnings == []
    assert [p.name for p in w.includes] == ["inherit.world", "robots.inc"]
    assert (w.resolution, w.interval_sim, w.threads, w.speedup) == (0.05, 0.05, 2, -1.0)
    r1, r2, r3 = w.robots
    # fastbot extends bot extends position: fastbot's values win over bot's, instances over both
    assert (r1.name, r1.macro, r1.drive, r1.color, r1.wheelbase) == (
        "r1",
        "fastbot",
        "car",
        "blue",
        0.3,
    )
    assert r1.size == pytest.approx(StageSize(0.5, 0.3, 0.25))
    assert r1.origin == pytest.approx(StagePose(-0.05, 0, 0, 0))  # from bot
    assert r1.pose == pytest.approx(StagePose(1, 2, 0, math.pi / 2))
    assert r1.body_pose == pytest.approx(StagePose(1, 1.95, 0, math.pi / 2))
    assert (r2.name, r2.macro, r2.drive, r2.color) == ("position:1", "bot", "diff", "red")
    assert r2.size == pytest.approx(StageSize(0.4, 0.3, 0.2)) and r2.wheelbase == 1.0
    assert r2.pose.yaw == pytest.approx(-math.pi / 2)
    assert r3.pose.yaw == pytest.approx(math.pi)
    for r in w.robots:  # the macro's ranger is created again for every instance
        la = r.lasers[0]
        assert la.name == f"{r.name}.ranger:0" and la.macro == "short_laser"
        assert (la.fov, la.samples, la.range_min, la.range_max) == (
            pytest.approx(math.pi / 2),
            5,
            0.1,
            12.0,
        )
        assert la.pose == pytest.approx(StagePose(0.1, 0, 0.05, 0))
        assert la.mount == pytest.approx(StagePose(0.1, 0, 0.05 + r.size.z + 0.01, 0))
        assert la.angle_increment == pytest.approx(math.pi / 8)
    assert len(r1.lasers) == len(r2.lasers) == 1
    extra = r3.lasers[1]  # the instance adds a second ranger
    assert extra.name == "r3.ranger:1"
    assert extra.mount == pytest.approx(StagePose(0, 0, 0.25 + 0.01, math.pi / 4))


# --------------------------------------------------------------------------- provenance


def test_where_names_each_value_in_the_tfg_world(tfg: Path) -> None:
    f = str(tfg / "simulationWorld.world")
    w = load_world(f)
    assert w.where == {"resolution": f"{f}:13:12", "interval_sim": f"{f}:15:14"}
    assert w.window is not None
    assert (w.window.where["size"], w.window.where["scale"]) == (f"{f}:4:8", f"{f}:5:9")
    r1 = w.robots[0]
    # the instance's own values, then those of the erratic macro (a '[' or a '"' for strings)
    assert (r1.where["pose"], r1.where["name"], r1.where["color"]) == (
        f"{f}:95:15",
        f"{f}:95:34",
        f"{f}:95:49",
    )
    assert (r1.where["size"], r1.where["drive"]) == (f"{f}:73:8", f"{f}:77:9")
    (la,) = r1.lasers
    # the sensor's values inside the topurg macro (a line with tabs: one column each)
    assert (la.where["range"], la.where["fov"], la.where["samples"]) == (
        f"{f}:60:11",
        f"{f}:61:9",
        f"{f}:62:12",
    )
    assert la.where["sensor.fov"] == la.where["fov"] and "sensor.pose" not in la.where
    # the ranger's own: pose where erratic makes its topurg, size in topurg's define
    assert (la.where["pose"], la.where["size"]) == (f"{f}:78:15", f"{f}:67:8")
    assert "origin" not in la.where  # not written: Stage's default


def test_where_follows_includes_and_macros() -> None:
    world, inc = str(DATA / "inherit.world"), str(DATA / "robots.inc")
    w = load_world(world)
    assert w.where["resolution"] == f"{world}:4:12" and w.where["speedup"] == f"{world}:7:9"
    r1, r2, r3 = w.robots
    # r1 is a fastbot (robots.inc), which extends bot (robots.inc): the winning value's file
    assert (r1.where["name"], r1.where["pose"]) == (f"{world}:9:15", f"{world}:9:25")
    assert r1.where["size"] == f"{inc}:22:8"  # fastbot's size overrides bot's
    assert r1.where["origin"] == f"{inc}:12:10"  # from bot
    assert r1.where["wheelbase"] == f"{inc}:23:13"
    assert r2.where["size"] == f"{inc}:11:8" and r2.where["drive"] == f"{world}:10:33"
    assert "name" not in r2.where
    for r in w.robots:
        la = r.lasers[0]  # bot's short_laser, its sensor in short_laser's define
        assert (la.where["range"], la.where["fov"], la.where["samples"]) == (
            f"{inc}:4:17",
            f"{inc}:4:35",
            f"{inc}:4:49",
        )
        assert la.where["pose"] == f"{inc}:15:21" and la.where["size"] == f"{inc}:6:8"
    assert r3.lasers[1].where["pose"] == f"{world}:15:21"  # the instance's own ranger


def test_where_of_floorplans_blocks_and_legacy_lasers(tmp_path: Path) -> None:
    cave = str(DATA / "cave.world")
    (fp,) = load_world(cave).floorplans
    assert (fp.where["bitmap"], fp.where["size"], fp.where["boundary"]) == (
        f"{cave}:22:10",
        f"{cave}:20:8",
        f"{cave}:8:12",
    )
    p = write(
        tmp_path,
        'model( name "box"\n'
        "  block( points 3 point[0] [ 0 0 ] point[1] [ 1 0 ] point[2] [ 0 1 ] z [ 0 1 ] )\n)\n"
        "position( laser( fov 90 range_max 4 samples 3 ) )\n",
    )
    w = load_quiet(p)
    (b,) = w.obstacles[0].blocks
    assert (b.where["points"], b.where["point[2]"], b.where["z"]) == (
        f"{p}:2:17",
        f"{p}:2:62",
        f"{p}:2:72",
    )
    (la,) = w.robots[0].lasers  # a Stage 2/3 laser is its own sensor
    assert (la.where["fov"], la.where["range_max"], la.where["samples"]) == (
        f"{p}:4:22",
        f"{p}:4:35",
        f"{p}:4:45",
    )


def test_where_is_neither_compared_nor_printed(tmp_path: Path) -> None:
    p = write(tmp_path, "resolution 0.1\nposition( pose [ 1 2 0 0 ] ranger( sensor( fov 90 ) ) )\n")
    w = load_world(p)
    (r,) = w.robots
    assert r.where["pose"] == f"{p}:2:16" and r.lasers[0].where["fov"] == f"{p}:2:48"
    for obj in (w, r, r.lasers[0]):
        assert dataclasses.replace(obj, where={}) == obj and "where=" not in repr(obj)


def test_include_paths(tmp_path: Path) -> None:
    write(tmp_path, "define thing model ( size [ 1 2 3 ] )\n", "top.inc")
    write(tmp_path, 'include "inner.inc"\n', "sub/outer.inc")
    write(tmp_path, "define inner model ( size [ 4 5 6 ] )\n", "sub/inner.inc")
    p = write(
        tmp_path,
        'include "top.inc"   this rest of the line is discarded\n'
        'include "sub/outer.inc"\nthing( )\ninner( )\n',
    )
    w = load_world(p)
    assert [o.size for o in w.obstacles] == [(1, 2, 3), (4, 5, 6)]
    assert [o.name for o in w.obstacles] == ["model:0", "model:1"]
    # Stage resolves against the top-level world's folder; strict mode has no fallback
    with pytest.raises(ConfigError) as e:
        load_world(p, strict=True)
    assert e.value.field == f"{tmp_path / 'sub' / 'outer.inc'}:1:9"
    # when both exist, Stage's rule wins, with a warning
    write(tmp_path, "define inner model ( size [ 7 8 9 ] )\n", "inner.inc")
    with pytest.warns(PlatoonWarning, match="relative to the top-level world"):
        w = load_world(p)
    assert w.obstacles[1].size == (7, 8, 9)


def test_stage_semantics(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "\n".join(
            [
                "define block model ( size [ 0.5 0.5 0.5 ] )  # shadows the polygon keyword",
                "define tall model ( size [ 1 1 2 ] )",
                "define tall model ( size [ 9 9 9 ] )",
                'position( name "robotX" name "robot2" ranger( sensor( ) ) )',
                "block( pose [ 1 1 0 0 ] )",
                "tall( pose [ 0 0 0 0 ] obstacle_return 0 )",
                "position( model( ) ranger( ) )",
                "",
            ]
        ),
    )
    with pytest.warns(PlatoonWarning) as rec:
        w = load_world(p)
    msgs = [str(m.message) for m in rec]
    assert msgs == w.warnings
    assert any(m.startswith(f"{p}:3:8: macro 'tall' is already defined") for m in msgs)
    assert any(m.startswith(f"{p}:7:20:") and "no sensor" in m for m in msgs)
    r, r2 = w.robots
    assert r.name == "robot2"  # the last assignment wins (Stage's macro-02.world)
    assert r.size == (0.4, 0.4, 1.0) and r.color == "" and r.rgba == (1, 0, 0, 1)  # defaults
    la = r.lasers[0]  # sensor defaults
    assert (la.fov, la.samples, la.range_min, la.range_max) == (0.1, 1, 0.0, 5.0)
    assert r2.name == "position:1" and r2.lasers == []
    assert w.obstacles[0].size == (0.5, 0.5, 0.5)  # the macro, not a polygon
    assert w.markers[0].size == (1, 1, 2)  # the first define wins


def test_blocks_scaled_to_size(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "model( size [ 2 1 0.5 ] pose [ 3 0 0 0 ]\n"
        "  block( points 4 point[0] [ 0 0 ] point[1] [ 0 10 ] point[2] [ 20 10 ] point[3] [ 20 0 ]"
        " z [ 0 4 ] )\n"
        "  block( points 3 point[0] [ 20 0 ] point[1] [ 30 0 ] point[2] [ 30 5 ] z [ 0 2 ] )\n"
        ")\n",
    )
    (m,) = load_world(p).obstacles
    b1, b2 = m.blocks
    # bounding box x 0..30, y 0..10 -> centred and stretched to 2 x 1; z 0..4 -> 0..0.5
    assert np.allclose(b1.points, [(1 / 3, -0.5), (1 / 3, 0.5), (-1, 0.5), (-1, -0.5)])  # CCW
    assert b1.z == (0, 0.5) and b2.z == (0, 0.25)
    assert np.allclose(b2.points, [(1 / 3, -0.5), (1, -0.5), (1, 0)])
    assert b1.raw_points == ((0, 0), (0, 10), (20, 10), (20, 0))
    fp = m.footprint()
    assert fp[0] == pytest.approx(np.array(b1.points) + np.array([3, 0]))


def test_units_and_angles(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "position( pose [ 1 2 0 90 ] ranger( sensor( fov 270.25 samples 1081 ) ) )\n"
        "position( pose [ 0 0 0 270 ] )\nposition( pose [ 0 0 0 -540 ] )\n",
    )
    r, r2, r3 = load_world(p).robots
    assert r.pose.yaw == pytest.approx(math.pi / 2)
    assert r2.pose.yaw == pytest.approx(-math.pi / 2) and r3.pose.yaw == pytest.approx(math.pi)
    la = r.lasers[0]
    assert la.fov == pytest.approx(math.radians(270.25))
    assert la.angle_increment == pytest.approx(0.0043674, abs=1e-7)  # STAGE.md 1.9
    assert la.angle_max == pytest.approx(2.3583762)
    q = write(
        tmp_path,
        'unit_length "cm"\nunit_angle "radians"\n'
        "position( pose [ 100 -50 10 1.5 ] size [ 20 20 10 ] ranger( sensor( fov 3 range [ 0 200 ] ) ) )\n",
        "u.world",
    )
    w = load_world(q)
    (r,) = w.robots
    assert r.pose == pytest.approx(StagePose(1, -0.5, 0.1, 1.5))
    assert r.size == pytest.approx(StageSize(0.2, 0.2, 0.1))
    assert r.lasers[0].fov == 3 and r.lasers[0].range_max == pytest.approx(2)
    assert (w.unit_length, w.unit_angle, w.resolution) == ("cm", "radians", 0.02)


def test_line_endings_and_numbers(tmp_path: Path) -> None:
    p = tmp_path / "crlf.world"
    p.write_bytes(b"resolution +.05\r\n\n\rinterval_sim 2.5e1\n\rmodel( pose [ -1. 2 0 0 ] \r) ,\n")
    with pytest.raises(ConfigError) as e:
        load_world(p)
    assert e.value.field == f"{p}:5:3"  # CRLF, LFCR, LFCR, CR: one line end each
    p.write_bytes(b"resolution +.05\r\n\n\rinterval_sim 2.5e1\n\rmodel( pose [ -1. 2 0 0 ] \r)\n")
    w = load_world(p)
    assert (w.resolution, w.interval_sim) == (0.05, 0.025)
    assert w.obstacles[0].pose == (-1, 2, 0, 0)
    with pytest.raises(ConfigError) as e:
        load_world(p, strict=True)  # Stage lexes 2.5e1 as 2.5 and the word e1
    assert e.value.field == f"{p}:3:14"


def test_legacy_names(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "position( laser( range_max 12 fov 240 ) model( laser_return 0 ) )\n"
        "floorplan( laser_return 0 obstacle_return 0 )\n"
        "position( ranger( spose[0] [ 0 0 0 ] sensor( range_max 4 ) ) )\n",
    )
    with pytest.warns(PlatoonWarning) as rec:
        w = load_world(p)
    msgs = [str(m.message) for m in rec]
    (la,) = w.robots[0].lasers
    assert (la.range_max, la.fov, la.samples) == (12, pytest.approx(math.radians(240)), 180)
    assert w.markers[0].ranger_return == -1.0  # laser_return 0 meant invisible
    assert w.robots[1].lasers[0].range_max == 4
    assert any(m.startswith(f"{p}:1:11:") and "laser" in m for m in msgs)
    assert any(m.startswith(f"{p}:2:1:") and "floorplan" in m for m in msgs)
    assert any(m.startswith(f"{p}:3:19:") and "Stage 3 ranger syntax" in m for m in msgs)
    with pytest.raises(ConfigError) as e:
        load_quiet(p, strict=True)
    assert e.value.field == f"{p}:1:11" and "unknown model type 'laser'" in e.value.message


# --------------------------------------------------------------------------- warnings and errors


def test_unknown_property_and_model_warn(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        'resolution 0.02\nfoo 3\nmodel( pose [ 0 0 0 0 ]  colour "red" )\n'
        'widget( size [ 1 1 1 ] )\nposition( drive "tank" )\n',
    )
    with pytest.warns(PlatoonWarning) as rec:
        w = load_world(p)
    msgs = [str(m.message) for m in rec]
    assert len(msgs) == 4 and msgs == w.warnings
    assert msgs[0].startswith(f"{p}:2:1: unknown global property 'foo'")
    assert msgs[1].startswith(f"{p}:3:26: unknown property 'colour'") and "'color'" in msgs[1]
    assert msgs[2].startswith(f"{p}:4:1: unknown model type 'widget'")
    assert msgs[3].startswith(f"{p}:5:17: drive 'tank'")
    assert len(w.obstacles) == 1 and w.robots[0].drive == "diff"
    with pytest.raises(ConfigError) as e:
        load_quiet(p, strict=True)
    assert e.value.field == f"{p}:4:1"


SYNTAX_ERRORS = [
    ("model(\n  pose [ 0 0 0 0 ]\n", 1, 6, "never closed"),
    ("resolution 0.02\n)\n", 2, 1, "without a matching"),
    ('model( name "abc )\n', 1, 13, "unterminated string"),
    ("model( pose [ 1, 2, 0, 0 ] )\n", 1, 16, "commas"),
    ("model { }\n", 1, 7, "unexpected character '{'"),
    ("model( size [ 1 1 1 ] ) @\n", 1, 25, "unexpected character '@'"),
    ("position( drive diff )\n", 1, 17, "quote it"),
    ("resolution\n0.02\n", 1, 1, "needs a value on the same line"),
    ("model( pose [ 1 2\n 0 0 ] )\n", 1, 13, "unclosed tuple"),
    ("model( pose[1 2 0 0] )\n", 1, 8, "put a blank"),
    ("model( pose [ 1 2 0 ] )\n", 1, 13, "needs 4 values"),
    ("model( size 1 )\n", 1, 13, "expects a tuple"),
    ("model( pose [ 1 2 a 0 ] )\n", 1, 19, "only numbers"),
    ('model( obstacle_return "yes" )\n', 1, 24, "expects a number"),
    ("resolution 1.2.3\n", 1, 12, "malformed number"),
    ("resolution 0\n", 1, 12, "must be > 0"),
    ("define foo bar ( size [ 1 1 1 ] )\n", 1, 12, "unknown parent type 'bar'"),
    ("define a b ( )\ndefine b a ( )\n", 1, 8, "cycle"),
    ("define a model ( a( ) )\na( )\n", 1, 18, "nested too deeply"),
    ("model( define x model ( ) )\n", 1, 8, "top level"),
    ('include "nope.inc"\n', 1, 9, "not found"),
    ("include nope.inc\n", 1, 1, "quoted path"),
    ('include "w.world"\n', 1, 9, "include cycle"),
    ('model( bitmap "missing.png" )\n', 1, 15, "not found"),
    ('model( bitmap "fake.png" )\n', 1, 15, "not a readable image"),
    ("position( ranger( sensor( samples 0 ) ) )\n", 1, 35, "samples must be >= 1"),
    ("position( ranger( sensor( range [ 5 1 ] ) ) )\n", 1, 33, "range must satisfy"),
    ("model( block( points 1e9 ) )\n", 1, 22, "at most 100,000 points, got 1e+09"),
    # numbers in messages as %g: never 309 digits, nor 0.30000000000000004
    ("position( ranger( sensor( samples -1e308 ) ) )\n", 1, 35, "got -1e+308"),
    (
        'unit_length "cm"\nposition( ranger( sensor( range [ 70 35 ] ) ) )\n',
        2,
        33,
        "got [0.7 0.35]",
    ),
    ('unit_length "cm"\nmodel( size [ 30 -1e300 1 ] )\n', 2, 13, "got [0.3 -1e+298 0.01]"),
]


@pytest.mark.parametrize(("text", "line", "col", "message"), SYNTAX_ERRORS)
def test_syntax_errors(tmp_path: Path, text: str, line: int, col: int, message: str) -> None:
    (tmp_path / "fake.png").write_text("not an image")
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_quiet(p)
    assert e.value.field == f"{p}:{line}:{col}"
    assert message in e.value.message
    assert str(e.value).startswith(f"{p}:{line}:{col}: ")


def test_error_in_included_file(tmp_path: Path) -> None:
    inc = write(tmp_path, "define a model\n(\n  size [ 1 1 ]\n)\n", "a.inc")
    p = write(tmp_path, 'include "a.inc"\na( )\n')
    with pytest.raises(ConfigError) as e:
        load_world(p)
    assert e.value.field == f"{inc}:3:8" and "needs 3 values" in e.value.message


def test_missing_world(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_world(tmp_path / "none.world")


def test_never_a_bare_exception(tfg: Path, tmp_path: Path) -> None:
    """Random edits of a real world either load or raise ConfigError."""
    text = (tfg / "simple.world").read_text()
    rng = random.Random(0)
    alphabet = '()[]"# \n\t-.0123456789abcz_,'
    p = tmp_path / "fuzz.world"
    for _ in range(300):
        chars = list(text)
        for _ in range(rng.randint(1, 4)):
            k = rng.randrange(len(chars))
            op = rng.random()
            if op < 0.4:
                del chars[k]
            elif op < 0.8:
                chars.insert(k, rng.choice(alphabet))
            else:
                chars[k] = rng.choice(alphabet)
        p.write_text("".join(chars))
        with contextlib.suppress(ConfigError):
            load_quiet(p)
