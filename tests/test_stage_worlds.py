"""Stage worlds as robot-mode scenarios: the laser Stage would publish, its mount, boundary
walls, and scans against an independent float64 raycaster. Our own small worlds in
tests/data/stage run in every clone; Stage's example worlds when ../shared is there."""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import platoon
from platoon.config.robots import BoxObstacle, PolygonObstacle, TurnThenGo, pick_sensor
from platoon.errors import ConfigError, PlatoonWarning

DATA = Path(__file__).resolve().parent / "data" / "stage"
STAGE_WORLDS = Path(__file__).resolve().parents[2] / "shared" / "reference" / "stage" / "worlds"

#: Stage's example worlds that Stage 4.3 loads (wifi.world does not: a 3-value pose), with
#: the sensor the laser comes from: (ranger, macro, samples, fov in degrees).
SICK = ("ranger:1", "sicklaser", 180, 180.0)
FRONT_SONAR = ("ranger:0", "p2dx_sonar_front", 1, 15.0)
STAGE = {
    "SFU.world": FRONT_SONAR,
    "autolab.world": ("ranger:1", "hokuyolaser", 270, 270.0),
    "benchmark/cave.world": ("ranger:1", "fancysicklaser", 180, 180.0),
    "benchmark/hospital.world": ("ranger:0", None, 1, 30.0),
    "camera.world": SICK,
    "circuit.world": FRONT_SONAR,
    "everything.world": ("ranger:2", "sicklaser", 180, 180.0),
    "fasr.world": ("ranger:1", "sickbase", 32, 180.0),
    "fasr2.world": ("ranger:1", "sickbase", 32, 180.0),
    "fasr_plan.world": None,
    "large.world": SICK,
    "lsp_test.world": ("ranger:2", "sicklaser", 180, 180.0),
    "mbicp.world": ("ranger:0", "p2dx_sonar", 1, 15.0),
    "pioneer_flocking.world": FRONT_SONAR,
    "pioneer_follow.world": SICK,
    "pioneer_walle.world": ("ranger:1", "fancysicklaser", 180, 180.0),
    "roomba.world": None,
    "sensor_noise_demo.world": ("ranger:1", "SICK_noisy", 180, 180.0),
    "sensor_noise_module_demo.world": SICK,
    "simple.world": SICK,
    "uoa_robotics_lab.world": ("ranger:1", "fancysicklaser", 180, 180.0),
}
#: Worlds expected to fail, with their marks (none since obstacle_return 0 is honoured).
XFAIL: dict[str, Any] = {}


def quietly(f: Any, *args: Any, **kw: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlatoonWarning)
        return f(*args, **kw)


def scenario(world: Path, **world_keys: Any) -> platoon.Scenario:
    """A robot-mode scenario on ``world``: its robots, bodies and laser, scans every row."""
    n = len(quietly(platoon.World, stage=str(world)).stage_world.robots)
    data = {
        "name": world.stem,
        "steps": 3,
        "dt": 0.1,
        "record_every": 1,
        "integrator": "rk4",
        "path": {"type": "circle", "radius": 3.0},
        "control": {"speed": 1.0},
        "spacing": {"d_opt_deg": 30, "r_deg": 15, "r_top_deg": 5},
        "robots": {"w": [float(i) for i in range(n)]},
        "laser": {"record_scan_every": 1},
        "world": {"stage": str(world), **world_keys},
    }
    return quietly(platoon.Scenario.from_dict, data)


# --------------------------------------------------------------------------- the raycaster


def _edges(mode: platoon.RobotMode, everything: bool = False) -> np.ndarray:
    """Every visible obstacle's edges (E, 4) = x0, y0, x1, y1: polygons and (turned) boxes;
    with ``everything``, the invisible ones too."""
    out = []
    for o in mode.obstacles:
        if not (o.visible or everything):
            continue
        if isinstance(o, PolygonObstacle):
            p = np.asarray(o.points, dtype=float)
        elif isinstance(o, BoxObstacle):
            (cx, cy), (hx, hy), a = o.center, o.half_extents, o.angle
            c, s = math.cos(a), math.sin(a)
            local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            p = local @ np.array([[c, s], [-s, c]]) + [cx, cy]
        else:
            raise AssertionError(f"no Stage world makes a {o.type}")
        out.append(np.column_stack([p, np.roll(p, -1, axis=0)]))
    return np.concatenate(out) if out else np.zeros((0, 4))


def _box_edges(pose: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    hx, hy = size[0] / 2, size[1] / 2
    c, s = math.cos(pose[2]), math.sin(pose[2])
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    p = local @ np.array([[c, s], [-s, c]]) + pose[:2]
    return np.column_stack([p, np.roll(p, -1, axis=0)])


def reference_scan(
    mode: platoon.RobotMode, poses: np.ndarray, i: int, everything: bool = False
) -> np.ndarray:
    """Robot ``i``'s readings at ``poses`` (N, 3), float64 ray-segment intersections against
    the obstacles' edges and the other robots' box bodies, as float32 laser readings."""
    laser = mode.laser
    assert laser is not None and mode.robot.body.size is not None
    others = [_box_edges(p, mode.robot.body.size) for j, p in enumerate(poses) if j != i]
    edges = np.concatenate([_edges(mode, everything), *others])
    x, y, th = poses[i]
    mx, my, mth = laser.mount
    ox, oy = x + math.cos(th) * mx - math.sin(th) * my, y + math.sin(th) * mx + math.cos(th) * my
    k = np.arange(laser.samples)
    step = laser.fov / (laser.samples - 1) if laser.samples > 1 else 0.0
    a = th + mth + (-0.5 * laser.fov + k * step if laser.samples > 1 else 0.0 * k)
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    ex, ey = (edges[:, 2] - edges[:, 0])[None], (edges[:, 3] - edges[:, 1])[None]
    wx, wy = (edges[:, 0] - ox)[None], (edges[:, 1] - oy)[None]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den  # along the beam
        u = (wx * dy - wy * dx) / den  # along the edge
    hit = (den != 0) & (t >= 0) & (u >= 0) & (u <= 1)
    t = np.where(hit, t, np.inf).min(axis=1)
    r = np.where(
        t <= laser.range_max, np.clip(t, laser.range_min, laser.range_max), laser.range_max
    )
    return r.astype(np.float32)


def check_scans(sc: platoon.Scenario, robots: list[int]) -> platoon.Trajectory:
    """Runs ``sc`` and checks the named robots' first and last scans against the raycaster."""
    traj = quietly(platoon.simulate, sc)
    mode = sc.robot_mode
    assert traj.scan is not None and traj.scan_t is not None
    for k in (0, len(traj.scan_t) - 1):
        row = int(np.flatnonzero(np.isclose(traj.t, traj.scan_t[k]))[0])
        for i in robots:
            want = reference_scan(mode, traj.pose[row], i)
            # The same float64 distance, rounded to float32.
            np.testing.assert_allclose(traj.scan[k, i], want, rtol=2e-7, atol=1e-6)
    return traj


# --------------------------------------------------------------------------- our worlds


def test_the_laser_not_the_sonar_and_its_mount() -> None:
    sc = scenario(DATA / "pioneer.world")
    laser = sc.robot_mode.laser
    # The first ranger is the 8-sonar ring (8 sensors of 1 beam); the laser is the second.
    sensor = sc.robot_mode.world.sensor
    assert (sensor.name, sensor.macro, sensor.sensor_index) == ("p0.ranger:1", "sicklaser", 0)
    assert (laser.samples, laser.fov, laser.range_max) == (181, pytest.approx(math.pi), 8.0)
    assert laser.mount == pytest.approx((0.03, 0.0, 0.0))
    assert "sicklaser" in sc.robot_mode.world.sensor_summary
    assert "181 beams" in sc.robot_mode.world.sensor_summary
    check_scans(sc, [0, 1, 2])


def test_boundary_walls_are_obstacles() -> None:
    mode = scenario(DATA / "pioneer.world").robot_mode
    walls = [o for o in mode.obstacles if isinstance(o, BoxObstacle)][-4:]
    # 0.01 m thick, inside the 8 x 8 size box's edges.
    lo = np.array(
        [[o.center[0] - o.half_extents[0], o.center[1] - o.half_extents[1]] for o in walls]
    )
    hi = np.array(
        [[o.center[0] + o.half_extents[0], o.center[1] + o.half_extents[1]] for o in walls]
    )
    np.testing.assert_allclose(lo.min(0), [-4, -4]) and np.testing.assert_allclose(
        hi.max(0), [4, 4]
    )
    thin = np.sort(hi - lo, axis=1)[:, 0]
    np.testing.assert_allclose(thin, 0.01, atol=1e-12)
    origins = mode.world.origins
    k = len(mode.obstacles) - 1
    assert "boundary" in origins[f"world.obstacles[{k}]"]
    # Without them, beams through the map's open border hit nothing (8 m, the range).
    sc = scenario(DATA / "pioneer.world")
    bare = sc.with_(robot_mode=dataclasses.replace(
        mode, world=platoon.World(obstacles=mode.obstacles[:-4])
    ))  # fmt: skip
    walled, open_ = (quietly(platoon.simulate, s).scan[0] for s in (sc, bare))
    changed = walled != open_
    assert changed.sum() > 50 and (open_[changed] == 8).all() and (walled[changed] < 8).all()


def test_obstacle_and_ranger_return_are_the_flags() -> None:
    sc = scenario(DATA / "flags.world")
    mode = sc.robot_mode
    # Stage's obstacles (obstacle_return 1) first, then its markers, each in file order.
    by_name = dict(zip(("hidden", "post", "ghost"), mode.obstacles, strict=True))
    assert len(mode.obstacles) == 3  # "inert" (neither flag) is left out
    assert (by_name["hidden"].contact, by_name["hidden"].visible) == (True, False)
    assert (by_name["ghost"].contact, by_name["ghost"].visible) == (False, True)
    assert (by_name["post"].contact, by_name["post"].visible) == (True, True)
    # Robot a's scans against the raycaster without the hidden wall; with it they differ.
    traj = check_scans(sc, [0])
    row = int(np.flatnonzero(np.isclose(traj.t, traj.scan_t[0]))[0])
    ahead = sc.robot_mode.laser.samples // 2
    assert traj.scan[0, 0, ahead] == pytest.approx(2.0, abs=0.05)  # the ghost's near face
    seen = reference_scan(mode, traj.pose[row], 0, everything=True)
    assert (seen != traj.scan[0, 0]).sum() > 20 and seen[ahead] == pytest.approx(0.9)
    # The core agrees: a ray stops at the ghost, a body in the hidden wall touches it.
    w = platoon._core.World(
        [o.to_dict() for o in mode.obstacles],
        {"type": "disc", "radius": 0.1},
        np.array([[5.0, 5.0, 0]]),
    )
    assert w.cast_ray([-1, 0], [1, 0], 10.0)[:2] == (pytest.approx(2.0), "obstacle")
    assert w.intersects_obstacle(0, [0, 0, 0]) and not w.intersects_obstacle(0, [1.5, 0, 0])
    assert not w.point_is_free(0, 0) and w.point_is_free(1.5, 0)


def test_a_robot_drives_through_a_non_contact_obstacle() -> None:
    sc = scenario(DATA / "flags.world").with_(steps=40)
    mode = sc.robot_mode
    # No stop for what the laser sees (robot b, inside the ghost, reads 0 in every beam).
    robot = dataclasses.replace(mode.robot, controller=TurnThenGo(stop_range=0.0))
    sc = sc.with_(robot_mode=dataclasses.replace(mode, robot=robot))
    traj = quietly(platoon.simulate, sc)
    names, who = traj.events["names"], traj.events["robot"]
    # Robot b starts inside the ghost and drives through it without a stall or collision;
    # robot a, driving at the hidden wall it cannot see, stalls against it.
    assert not np.isin(names[who == 1], ["stall", "collision"]).any()
    assert np.hypot(*(traj.pose[-1, 1, :2] - traj.pose[0, 1, :2])) > 0.3
    assert "stall" in names[who == 0]
    assert traj.pose[:, 0, 0].max() < -0.1 - 0.15 + 1e-9  # its body never enters the wall
    # As an ordinary obstacle the ghost refuses that start.
    mode = sc.robot_mode
    solid = tuple(dataclasses.replace(o, contact=True) for o in mode.obstacles)
    with pytest.raises(ConfigError, match="robot 1 starts inside an obstacle"):
        sc.with_(robot_mode=dataclasses.replace(mode, world=platoon.World(obstacles=solid)))


def test_a_laser_named_so_beats_more_samples_and_its_mount_is_composed() -> None:
    sc = scenario(DATA / "mounted.world")
    laser = sc.robot_mode.laser
    assert sc.robot_mode.world.sensor.macro == "urg"  # 241 beams, not the IR array's 400
    assert (laser.samples, laser.range_min) == (241, 0.02)
    assert laser.fov == pytest.approx(math.radians(240))
    # The ranger at (0.1, 0.05) turned 30 deg, its sensor 0.02 m ahead in the ranger's frame.
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert laser.mount == pytest.approx((0.1 + 0.02 * c, 0.05 + 0.02 * s, math.radians(30)))
    check_scans(sc, [0, 1])


def test_without_a_laser_the_most_samples() -> None:
    sc = scenario(DATA / "sonar.world")
    assert sc.robot_mode.world.sensor.macro == "wide"
    assert sc.robot_mode.laser.samples == 90
    check_scans(sc, [0])


def test_world_laser_picks_another_sensor_and_round_trips() -> None:
    sc = scenario(DATA / "pioneer.world", laser="ring[3]")
    mode = sc.robot_mode
    assert mode.world.laser == "ring[3]"
    s = mode.world.sensor
    assert (s.name, s.sensor_index, mode.laser.samples) == ("p0.ranger:0", 3, 1)
    assert mode.laser.mount == pytest.approx((0.23, 0.0, 0.0))
    for name in ("ranger:0", "p0.ranger:0", "ring"):
        assert (
            scenario(DATA / "pioneer.world", laser=name).robot_mode.world.sensor.sensor_index == 0
        )
    assert quietly(platoon.Scenario.from_toml, sc.to_toml()) == sc
    assert 'laser = "ring[3]"' in sc.to_toml()
    # A [laser] table's keys still win over the sensor's.
    data = sc.to_dict()
    data["laser"] = {"samples": 5, "mount": [0, 0, 0]}
    mode = quietly(platoon.Scenario.from_dict, data).robot_mode
    assert (mode.laser.samples, mode.laser.mount, mode.laser.range_max) == (5, (0, 0, 0), 5.0)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("sonar", "no ranger 'sonar' on the first Stage robot; it has: ranger:0 (ring), ranger:1"),
        ("ring[9]", "has 8 sensors, no sensor [9]"),
        ("ring[x]", "[K] must be a sensor's number"),
        ("", "must name one of the Stage robots' rangers"),
    ],
)
def test_world_laser_errors(value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=r"^world\.laser: .*" + re.escape(message)):
        scenario(DATA / "pioneer.world", laser=value)


def test_world_laser_needs_a_stage_world() -> None:
    with pytest.raises(ConfigError, match="needs stage"):
        platoon.World(laser="laser")


def test_pick_sensor_rule() -> None:
    w = quietly(platoon.World, stage=str(DATA / "pioneer.world")).stage_world
    sensors = w.robots[0].lasers
    assert pick_sensor(sensors).macro == "sicklaser"
    assert pick_sensor(sensors[:8]).sensor_index == 0  # all 1 beam: the first
    assert pick_sensor([]) is None


def test_the_run_header_names_the_sensor(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from platoon.cli import main

    f = tmp_path / "p.toml"
    f.write_text(quietly(scenario, DATA / "pioneer.world").to_toml())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlatoonWarning)
        assert main(["run", str(f), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert "laser from the Stage world: p0.ranger:1 (sicklaser) sensor 0: 181 beams" in err


# --------------------------------------------------------------------------- Stage's worlds


@pytest.mark.parametrize("name", [pytest.param(n, marks=XFAIL.get(n, ())) for n in sorted(STAGE)])
def test_stage_example_world_runs(name: str) -> None:
    if not STAGE_WORLDS.is_dir():
        pytest.skip(f"Stage's example worlds are not here ({STAGE_WORLDS})")
    try:
        sc = scenario(STAGE_WORLDS / name)
    except ConfigError as e:
        # Only the xfail's reason may stop these; any other error fails the test.
        assert name in XFAIL and "starts inside an obstacle" in str(e), str(e)
        raise
    mode = sc.robot_mode
    want = STAGE[name]
    sensor = mode.world.sensor
    if want is None:
        assert sensor is None and mode.laser is not None  # the default laser
    else:
        ranger, macro, samples, fov = want
        assert sensor.name.rsplit(".", 1)[-1] == ranger and sensor.macro == macro
        assert (mode.laser.samples, math.degrees(mode.laser.fov)) == (samples, pytest.approx(fov))
        m = sensor.mount
        assert mode.laser.mount == (m.x, m.y, m.yaw)
    sw = mode.world.stage_world
    walls = sum(len(fp.boundary_rectangles()) for fp in sw.floorplans)
    boxes = sum(len(fp.rectangles()) for fp in sw.floorplans)
    assert walls == 4 * sum(fp.boundary for fp in sw.floorplans)
    # Every piece robots touch (obstacle_return 1) is here; the others only if the laser
    # sees them (ranger_return >= 0 and at the rays' height).
    blocks = sum(len(o.footprint()) for o in sw.obstacles)
    solid = [fp for fp in sw.floorplans if fp.obstacle_return]
    boxes = sum(len(fp.rectangles()) + len(fp.boundary_rectangles()) for fp in solid)
    assert sum(o.contact for o in mode.obstacles) == blocks + boxes
    assert all(o.contact or o.visible for o in mode.obstacles)
    if walls:  # the last four obstacles are the last floorplan's walls
        assert "boundary" in mode.world.origins[f"world.obstacles[{len(mode.obstacles) - 1}]"]
    n = sc.n_robots
    check_scans(sc, sorted({0, n // 2, n - 1}))


def test_obstacle_flags_round_trip_and_are_checked() -> None:
    w = platoon.World(
        obstacles=[
            {"type": "disc", "center": [0, 0], "radius": 1, "visible": False},
            {"type": "box", "center": [3, 0], "half_extents": [1, 1], "contact": False},
            {"type": "polyline", "points": [[0, 5], [1, 5]]},
        ]
    )
    tables = w.to_dict()["obstacles"]
    assert tables[0]["visible"] is False and "contact" not in tables[0]
    assert tables[1]["contact"] is False and "visible" not in tables[1]
    assert "contact" not in tables[2] and "visible" not in tables[2]
    assert platoon.World(obstacles=tables) == w
    with pytest.raises(ConfigError, match=r"world.obstacles\[0\].contact"):
        platoon.World(obstacles=[{"type": "disc", "center": [0, 0], "radius": 1, "contact": 1}])


def test_the_stage_laser_bench_builds_its_worlds() -> None:
    from platoon.bench import stage_laser

    if stage_laser.find_worlds() is None:
        pytest.skip(f"Stage's example worlds are not here ({STAGE_WORLDS})")
    obstacles, body, poses, laser = stage_laser.scene(STAGE_WORLDS / "benchmark/cave.world")
    assert poses.shape == (100, 3) and laser["samples"] == 180 and len(obstacles) == 247
    w = platoon._core.World(obstacles, body, poses, laser=laser, threads=2)
    assert w.scan().shape == (100, 180)
