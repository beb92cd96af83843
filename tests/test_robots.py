"""The robot mode end to end: the reference's robots, Stage worlds, controllers, bad input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import platoon
from platoon import ConfigError


def _on_circle(traj, radius, tol):
    p = traj.pose[-1]
    return np.abs(np.hypot(p[:, 0], p[:, 1]) - radius).max() < tol


def test_reference_robot_mode_ends_on_the_circle_in_order():
    traj = platoon.simulate(platoon.load_scenario("reference-robots-3"))
    assert traj.pose.shape == (601, 3, 3) and traj.goal.shape == (601, 3, 2)
    assert traj.cmd.shape == (601, 3, 2)
    assert _on_circle(traj, 1.8, 0.1)
    # Ordered: the planner's platoon at d_opt, and the robots around the circle in its order.
    s = platoon.metrics.summary(traj)
    assert s.order_settled
    np.testing.assert_allclose(s.final_gaps, math.radians(30), atol=1e-6)
    angles = np.arctan2(traj.pose[-1, :, 1], traj.pose[-1, :, 0])
    robots_order = platoon.metrics.circular_order(angles[None, :], 2 * math.pi)[0]
    planner_order = platoon.metrics.circular_order(traj.w[-1:], 2 * math.pi)[0]
    assert list(robots_order) == list(planner_order)
    # Events: every goal round is handed to all three robots, and all arrive before the next.
    names = list(traj.events["names"])
    goals, arrived = names.count("goal"), names.count("arrived")
    assert goals % 3 == 0 and goals > 300
    assert goals - 3 <= arrived <= goals
    # Commands are the reference's bang-bang set: stop, turn +-0.5 rad/s, or drive 0.5 m/s.
    cmds = {tuple(c) for c in traj.cmd.reshape(-1, 2).round(12)}
    assert cmds <= {(0.0, 0.0), (0.0, 0.5), (0.0, -0.5), (0.5, 0.0)}


def test_robot_runs_save_and_load(tmp_path):
    sc = platoon.load_scenario("reference-robots-3").with_(steps=400)
    traj = platoon.simulate(sc)
    traj.save(tmp_path)
    back = platoon.load_trajectory(tmp_path)
    np.testing.assert_array_equal(back.pose, traj.pose)
    np.testing.assert_array_equal(back.events["kind"], traj.events["kind"])
    assert list(back.events["names"]) == list(traj.events["names"])
    assert back.scenario.robot_mode == traj.scenario.robot_mode


def test_stage_world_gives_the_robots_and_laser(reference_dir, tmp_path):
    f = tmp_path / "robots.toml"
    f.write_text(
        f"""
name = "stage"
steps = 300
dt = 0.1
[path]
type = "circle"
radius = 1.8
[control]
speed = -1.0
kw = 1.0
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
w = [0.5, 1.0, 1.5]
[robot]
controller = "turn_then_go"
[world]
stage = "{reference_dir / "simulationWorld.world"}"
"""
    )
    sc = platoon.load_scenario(f)
    np.testing.assert_array_equal(sc.initial_state[0], [[-2, -2], [-3.5, 4], [2, 3.75]])
    mode = sc.robot_mode
    assert mode.robot.theta == (0.0, 0.0, 0.0)
    assert mode.robot.body == platoon.Body(type="box", size=(0.15, 0.15))
    assert mode.laser.samples == 1081 and mode.laser.fov == pytest.approx(math.pi)
    assert mode.laser.range_max == 30
    traj = platoon.simulate(sc)
    ref = platoon.simulate(
        platoon.load_scenario("reference-robots-3").with_(steps=300, record_every=1)
    )
    np.testing.assert_array_equal(traj.pose, ref.pose)


def _first_on_circle(traj, radius, tol):
    d = np.abs(np.hypot(traj.pose[:, :, 0], traj.pose[:, :, 1]) - radius).max(axis=1)
    bad = np.nonzero(d >= tol)[0]
    return float(traj.t[bad[-1] + 1]) if bad.size and bad[-1] + 1 < len(d) else math.inf


def test_field_mode_converges_sooner_with_fewer_collisions():
    # The target's pace along the path, |s| a = 0.36 m/s, within the robots' 0.5 m/s: a field
    # faster than the robots can drive is not one they can follow.
    base = platoon.load_scenario("reference-robots-3").with_(steps=3000, record_every=1)
    base = base.with_(control=platoon.Control(k=3.0, speed=-0.2, kw=1.0, D=1.0))
    goal = platoon.simulate(base)
    field_mode = platoon.RobotMode(
        robot=platoon.Robot(controller="field"),
        orchestration=platoon.Orchestration(mode="continuous"),
    )
    field = platoon.simulate(base.with_(robot_mode=field_mode))
    t_goal, t_field = _first_on_circle(goal, 1.8, 0.1), _first_on_circle(field, 1.8, 0.1)
    collisions = [list(tr.events["names"]).count("collision") for tr in (goal, field)]
    print(
        f"on the circle within 0.1 m: turn_then_go {t_goal:.1f} s, field {t_field:.1f} s; collisions {collisions}"
    )
    assert t_field < t_goal < math.inf
    assert collisions[1] <= collisions[0]
    np.testing.assert_allclose(
        platoon.metrics.summary(field).final_gaps, math.radians(30), atol=1e-6
    )


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"robot": {"controller": "teleport"}}, "robot.controller"),
        ({"robot": {"control_period": 0.5}}, "robot.control_period"),
        ({"robot": {"controller": "field"}}, "robot.controller"),  # field needs continuous
        ({"laser": {"samples": 0}}, "laser.samples"),
        ({"laser": {"fov": 7.0}}, "laser.fov"),
        ({"orchestration": {"mode": "async"}}, "orchestration.mode"),
        ({"orchestration": {"feedback": "guessed"}}, "orchestration.feedback"),
        (
            {"world": {"obstacles": [{"type": "disc", "center": [-2, -2], "radius": 0.3}]}},
            "robots.pose[0]",
        ),
        (
            {"world": {"obstacles": [{"type": "disc", "center": [5, 5], "radius": -1}]}},
            "world.obstacles[0].radius",
        ),
        ({"world": {"stage": "/no/such.world"}}, "world.stage"),
        ({"robot": {"spped": 1}}, "robot.spped"),
    ],
)
def test_bad_robot_input_names_the_field(change, field):
    data = platoon.load_scenario("reference-robots-3").to_dict()
    for table, values in change.items():
        data.setdefault(table, {}).update(values)
    with pytest.raises(ConfigError) as e:
        platoon.simulate(platoon.Scenario.from_dict(data).with_(steps=2))
    assert e.value.field == field, str(e.value)


def test_a_cave_floorplan_world_builds_and_runs(reference_dir, tmp_path):
    cave = Path(__file__).parent / "data" / "stage" / "cave.world"
    sc = platoon.load_scenario("reference-robots-3")
    data = sc.to_dict()
    data["world"] = {"stage": str(cave)}
    data["robot"]["controller"] = "turn_then_go"
    data["laser"]["record_scan_every"] = 10
    cave_world = platoon.World(stage=str(cave))
    boxes = [o for o in cave_world.all_obstacles if isinstance(o, platoon.BoxObstacle)]
    # The cave's dark pixels as 243 merged boxes (see test_stage), then boundary 1's 4 walls.
    assert len(boxes) == 243 + 4
    # The reference robots at (-2, -2), (-3.5, 4), (2, 3.75) are in free space in the cave?
    core = platoon._core.World(
        [o.to_dict() for o in cave_world.all_obstacles], [], np.zeros((0, 3))
    )
    free = [core.point_is_free(x, y) for x, y in data["robots"]["x"]]
    if not all(free):
        # Put them where the cave is free, near the circle, to run.
        rng = np.random.default_rng(5)
        spots = []
        while len(spots) < 3:
            a = rng.uniform(-math.pi, math.pi)
            x, y = 2.6 * math.cos(a), 2.6 * math.sin(a)
            if all(core.point_is_free(x + dx, y + dy) for dx in (-0.2, 0.2) for dy in (-0.2, 0.2)):
                spots.append([x, y])
        data["robots"]["x"] = spots
    world = platoon.Scenario.from_dict(data)
    assert world.robot_mode.obstacles == cave_world.all_obstacles
    traj = platoon.simulate(world.with_(steps=300))
    assert traj.scan.shape[1:] == (3, 1081) and traj.scan.dtype == np.float32
    assert traj.scan.min() >= 0 and traj.scan.max() <= 30
    assert (traj.scan < 30).mean() > 0.5  # the cave's walls are seen
    from platoon.plot import save_figures

    files = save_figures(traj, tmp_path)
    names = {f.name for f in files}
    assert {"world.png", "scan.png"} <= names
    for f in files:
        assert f.read_bytes()[:4] == b"\x89PNG" and f.stat().st_size > 5000


def test_simple_world_loads_and_runs(reference_dir, tmp_path):
    f = tmp_path / "simple.toml"
    f.write_text(
        f"""
name = "simple"
steps = 4000
dt = 0.1
record_every = 20
[path]
type = "circle"
radius = 1.6
[control]
speed = 1.0
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
w = [0.5, 1.0]
[world]
stage = "{reference_dir / "simple.world"}"
"""
    )
    sc = platoon.load_scenario(f)
    np.testing.assert_array_equal(sc.initial_state[0], [[-6, -6], [-5, -5]])
    # The 0.5 m block at (4, 4) is an obstacle; the four goal markers are not.
    (block,) = sc.robot_mode.obstacles
    pts = np.array(block.points)
    np.testing.assert_allclose(pts.min(axis=0), [3.75, 3.75], atol=1e-12)
    np.testing.assert_allclose(pts.max(axis=0), [4.25, 4.25], atol=1e-12)
    traj = platoon.simulate(sc)
    # The reference's weakness, reproduced: robot 0 drives behind robot 1, sees it closer than
    # 0.5 m, and stops for it again after every wait; robot 1 waits at the barrier for robot 0.
    names = list(traj.events["names"])
    assert names.count("obstacle") > 50 and names.count("goal") < 20
    assert not _on_circle(traj, 1.6, 0.1)
    # Following the field instead (no stops), both reach the circle, in order.
    field = platoon.simulate(sc.with_(robot_mode=platoon.RobotMode(
        robot=platoon.Robot(controller="field", theta=sc.robot_mode.robot.theta),
        orchestration=platoon.Orchestration(mode="continuous"),
        world=platoon.World(obstacles=sc.robot_mode.obstacles),
    ), control=platoon.Control(speed=0.2)))  # fmt: skip
    assert _on_circle(field, 1.6, 0.1)
    assert platoon.metrics.summary(field).order_settled


def test_robot_model_and_stage_interval(reference_dir):
    data = platoon.load_scenario("reference-robots-3").to_dict()
    data["robot"]["model"] = "ackermann"
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == "robot.model"
    data["robot"]["model"] = "unicycle"
    del data["robot"]["control_period"]
    data["world"] = {"stage": str(reference_dir / "simulationWorld.world")}
    sc = platoon.Scenario.from_dict(data)
    # The world's interval_sim, 100 ms.
    assert sc.robot_mode.robot.control_period == pytest.approx(0.1)


def test_odometry_drift_is_seeded():
    base = platoon.load_scenario("reference-robots-3").with_(steps=600, record_every=1)

    def with_odometry(mode, **odometry):
        robot = dataclasses.replace(mode.robot, odometry=platoon.Odometry(**odometry))
        return dataclasses.replace(mode, robot=robot)

    noisy = with_odometry(base.robot_mode, std_v=0.05, std_omega=0.05, seed=3)
    a = platoon.simulate(base.with_(robot_mode=noisy))
    b = platoon.simulate(base.with_(robot_mode=noisy))
    clean = platoon.simulate(base)
    np.testing.assert_array_equal(a.pose, b.pose)  # same seed, same drift
    drift = np.abs(a.pose[:, :, :2] - clean.pose[:, :, :2]).max()
    assert 1e-3 < drift < 1.0  # the controllers steer on a drifting estimate
    other = with_odometry(noisy, std_v=0.05, std_omega=0.05, seed=4)
    assert not np.array_equal(platoon.simulate(base.with_(robot_mode=other)).pose, a.pose)


def test_robot_runs_through_the_cli_and_are_not_streamed(tmp_path):
    from platoon.cli import main

    assert (
        main(["run", "reference-robots-3", "--steps", "200", "--out", str(tmp_path), "--stream"])
        == 0
    )
    traj = platoon.load_trajectory(tmp_path)
    assert traj.pose.shape == (21, 3, 3)
    assert (tmp_path / "world.png").is_file()
    with pytest.raises(ConfigError) as e:
        platoon.simulate(platoon.load_scenario("reference-robots-3"), stream_to=tmp_path / "s")
    assert e.value.field == "stream_to"
