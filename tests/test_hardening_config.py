"""Issue 10 (hardening), the configuration's items: typed robot-mode sections that round-trip,
every bad value a ConfigError naming its key (and the Stage world's line it came from), huge
numbers and sizes refused before anything is allocated, deep TOML, empty keys, names given to
simulate."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import platoon
from platoon import ConfigError
from platoon.config import _checks

ROBOTS_3 = "reference-robots-3"
REFERENCE = Path(__file__).parent / "data" / "reference"


def robot_data() -> dict:
    return platoon.load_scenario(ROBOTS_3).to_dict()


def changed(data: dict, change: dict) -> dict:
    """``data`` with each top-level value replaced, or merged into its table when both are."""
    out = copy.deepcopy(data)
    for k, v in change.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k].update(v)
        else:
            out[k] = v
    return out


def config_error(data: dict) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    return e.value


# --------------------------------------------------------------------------- A: typed sections

SECTIONS = [
    platoon.RobotMode, platoon.Robot, platoon.Orchestration, platoon.Laser, platoon.World,
    platoon.Body, platoon.Limits, platoon.Odometry, platoon.TurnThenGo, platoon.Smooth,
    platoon.FieldFollow, platoon.BoxObstacle, platoon.DiscObstacle, platoon.ConvexObstacle,
    platoon.PolygonObstacle, platoon.PolylineObstacle,
]  # fmt: skip


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_robot_sections_are_public_frozen_dataclasses(cls):
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    assert cls.__name__ in platoon.__all__ and cls.__doc__


def test_string_choices_are_literal_types():
    hints = typing.get_type_hints(platoon.Orchestration)
    assert typing.get_args(hints["mode"]) == ("goal_barrier", "continuous")
    assert typing.get_args(hints["feedback"]) == ("planned", "measured")
    assert typing.get_args(typing.get_type_hints(platoon.Body)["type"]) == ("box", "disc")


def test_the_robot_mode_holds_dataclasses_not_dicts():
    mode = platoon.load_scenario(ROBOTS_3).robot_mode
    assert isinstance(mode.robot, platoon.Robot)
    assert isinstance(mode.robot.controller, platoon.TurnThenGo)
    assert mode.robot.body == platoon.Body(type="box", size=(0.15, 0.15))
    assert isinstance(mode.robot.limits, platoon.Limits)
    assert isinstance(mode.robot.odometry, platoon.Odometry)
    assert mode.orchestration == platoon.Orchestration("goal_barrier", "planned")
    assert mode.laser == platoon.Laser(record_scan_every=10)  # the built-in records scans
    assert mode.world == platoon.World()


@pytest.mark.parametrize("name", platoon.builtin_scenarios())
def test_every_builtin_round_trips_to_an_equal_scenario(name):
    sc = platoon.load_scenario(name)
    assert platoon.Scenario.from_toml(sc.to_toml()) == sc


def test_a_full_robot_scenario_round_trips():
    data = changed(robot_data(), {
        "robot": {
            "controller": {"type": "smooth", "speed": 0.3, "k_rho": 4.0},
            "body": {"type": "disc", "radius": 0.1},
            "limits": {"v_max": 0.4, "accel_max": math.inf},
            "odometry": {"std_v": 0.01, "seed": 7},
            "stall": False,
        },
        "orchestration": {"feedback": "measured"},
        "laser": {"fov": math.radians(270), "samples": 181, "noise_std": 0.01, "mount": [0.1, 0, 0],
                  "record_scan_every": 5},
        "world": {"obstacles": [
            {"type": "box", "center": [9, 9], "half_extents": [0.5, 0.2], "angle": 0.3},
            {"type": "disc", "center": [-9, 9], "radius": 0.4},
            {"type": "convex", "points": [[8, -8], [9, -8], [9, -7]]},
            {"type": "polygon", "points": [[-9, -9], [-8, -9], [-8.5, -8.5], [-8, -8], [-9, -8]]},
            {"type": "polyline", "points": [[10, 0], [10, 1], [11, 1]], "closed": True},
        ]},
    })  # fmt: skip
    sc = platoon.Scenario.from_dict(data)
    assert isinstance(sc.robot_mode.world.obstacles[4], platoon.PolylineObstacle)
    assert sc.robot_mode.robot.controller == platoon.Smooth(speed=0.3, k_rho=4.0)
    assert platoon.Scenario.from_toml(sc.to_toml()) == sc
    # A disabled laser stays disabled.
    off = platoon.Scenario.from_dict(changed(data, {"laser": {"enabled": False}}))
    assert off.robot_mode.laser is None
    assert platoon.Scenario.from_toml(off.to_toml()) == off


def test_a_stage_world_scenario_round_trips(reference_dir, tmp_path):
    data = robot_data()
    del data["robots"]["x"], data["robot"]["control_period"], data["robot"]["theta"]
    data["world"] = {"stage": "simulationWorld.world"}
    sc = platoon.Scenario.from_dict(data, base=reference_dir)
    again = platoon.Scenario.from_toml(sc.to_toml())
    assert again == sc
    assert again.robot_mode.obstacles == sc.robot_mode.obstacles  # read from the file again


# Generated robot tables: every combination the core accepts round-trips.
_pos = st.floats(0.05, 5.0)
_controller = st.one_of(
    st.sampled_from(["turn_then_go", "smooth"]),
    st.fixed_dictionaries(
        {"type": st.just("turn_then_go")},
        optional={"angle_tolerance": st.floats(0.01, 3.0), "turn_rate": _pos, "speed": _pos,
                  "arrive_tolerance": _pos, "stop_range": st.floats(0, 2), "wait": st.floats(0, 9)},
    ),
    st.fixed_dictionaries(
        {"type": st.just("smooth")},
        optional={"speed": _pos, "k_rho": _pos, "k_alpha": _pos, "cos_power": _pos,
                  "arrive_tolerance": _pos, "wait": st.floats(0, 9)},
    ),
)  # fmt: skip
_obstacle = st.one_of(
    st.fixed_dictionaries({
        "type": st.just("box"), "center": st.tuples(st.floats(20, 30), st.floats(-5, 5)),
        "half_extents": st.tuples(_pos, _pos), "angle": st.floats(-3, 3),
    }),
    st.fixed_dictionaries({
        "type": st.just("disc"), "center": st.tuples(st.floats(-30, -20), st.floats(-5, 5)),
        "radius": _pos,
    }),
)  # fmt: skip
_robot_tables = st.fixed_dictionaries(
    {},
    optional={
        "robot": st.fixed_dictionaries({}, optional={
            "controller": _controller,
            "body": st.one_of(
                st.fixed_dictionaries({"type": st.just("box"), "size": st.tuples(_pos, _pos)}),
                st.fixed_dictionaries({"type": st.just("disc"), "radius": st.floats(0.01, 0.5)}),
            ),
            "limits": st.fixed_dictionaries({}, optional={
                "v_max": _pos, "omega_max": _pos, "accel_max": st.one_of(_pos, st.just(math.inf)),
                "v_min": st.floats(-1, 0),
            }),
            "control_period": st.floats(0.001, 0.1),
            "odometry": st.fixed_dictionaries({}, optional={
                "std_v": st.floats(0, 1), "std_omega": st.floats(0, 1),
                "seed": st.integers(0, 2**64 - 1),
            }),
            "stall": st.booleans(),
            "theta": st.tuples(*[st.floats(-3, 3)] * 3),
        }),
        "orchestration": st.fixed_dictionaries({}, optional={
            "feedback": st.sampled_from(["planned", "measured"]),
        }),
        "laser": st.one_of(
            st.just({"enabled": False}),
            st.fixed_dictionaries({}, optional={
                "fov": st.floats(0.1, 6.28), "samples": st.integers(1, 400),
                "range_max": st.floats(31, 60), "noise_std": st.floats(0, 0.1),
                "seed": st.integers(0, 2**64 - 1), "record_scan_every": st.integers(0, 9),
            }),
        ),
        "world": st.fixed_dictionaries({"obstacles": st.lists(_obstacle, max_size=4)}),
    },
)  # fmt: skip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tables=_robot_tables)
def test_generated_robot_tables_round_trip(tables):
    data = robot_data()
    for t in ("robot", "orchestration", "laser", "world"):
        data.pop(t, None)
    data |= {k: copy.deepcopy(v) for k, v in tables.items()}
    data.setdefault("robot", {})
    sc = platoon.Scenario.from_dict(data)
    assert platoon.Scenario.from_toml(sc.to_toml()) == sc


# Every wrong type or value is a ConfigError naming the key (the cases first).
BAD_ROBOT = [
    ({"robot": 1}, "robot", "must be a table"),
    ({"orchestration": [1.0, 2.0]}, "orchestration", "must be a table"),
    ({"robot": "x"}, "robot", "must be a table"),
    ({"world": {"obstacles": 5}}, "world.obstacles", "must be a list"),
    ({"robot": {"body": 5}}, "robot.body", "must be a table"),
    ({"robot": {"odometry": 1.0}}, "robot.odometry", "must be a table"),
    ({"world": {"stage": 1}}, "world.stage", "must be the name of a Stage .world file"),
    ({"world": {"stage": {}}}, "world.stage", "must be the name of a Stage .world file"),
    ({"laser": {"record_scan_every": {}}}, "laser.record_scan_every", "must be an integer"),
    ({"robot": {"stall": "yes"}}, "robot.stall", "must be true or false"),
    # and more of the same kinds
    ({"laser": 5}, "laser", "must be a table"),
    ({"world": 5}, "world", "must be a table"),
    ({"laser": {"enabled": "no"}}, "laser.enabled", "must be true or false"),
    ({"robot": {"controller": 5}}, "robot.controller", "controller's name"),
    ({"robot": {"controller": {"speed": 1}}}, "robot.controller.type", "is required"),
    ({"robot": {"controller": {"type": "smooth", "spped": 1}}}, "robot.controller.spped",
     "did you mean 'speed'"),
    ({"robot": {"controller": {"type": "smooth", "speed": "fast"}}}, "robot.controller.speed",
     "must be a number"),
    ({"robot": {"controller": {"type": "smooth", "speed": -1}}}, "robot.controller.speed",
     "must be > 0, got -1"),
    ({"robot": {"controller": {"type": "turn_then_go", "angle_tolerance": 4}}},
     "robot.controller.angle_tolerance", "<= pi"),
    ({"robot": {"params": {"speed": 1}}}, "robot.params", "controller = {"),
    ({"robot": {"body": {"type": "box", "size": [0.1, "a"]}}}, "robot.body.size[1]",
     "must be a number"),
    ({"robot": {"body": {"type": "box", "size": [0.1, -0.2]}}}, "robot.body.size[1]",
     "must be > 0, got -0.2"),
    ({"robot": {"body": {"type": "box", "size": [0.1]}}}, "robot.body.size", "needs 2 numbers"),
    ({"robot": {"body": {"type": "disc"}}}, "robot.body.radius", "is required"),
    ({"robot": {"body": {"type": "disc", "radius": 0.1, "size": [1, 1]}}}, "robot.body.size",
     "for boxes"),
    ({"robot": {"body": {"type": "wheel"}}}, "robot.body.type", "unknown value 'wheel'"),
    ({"robot": {"limits": {"v_max": "a"}}}, "robot.limits.v_max", "must be a number"),
    ({"robot": {"limits": {"v_max": -1}}}, "robot.limits.v_max", "must be > 0"),
    ({"robot": {"limits": {"jerk": 1}}}, "robot.limits.jerk", "did you mean 'jerk_max'"),
    ({"robot": {"odometry": {"std_v": -1}}}, "robot.odometry.std_v", "must be >= 0"),
    ({"robot": {"odometry": {"seed": -1}}}, "robot.odometry.seed", "integer >= 0"),
    ({"robot": {"odometry": {"seed": 2**64}}}, "robot.odometry.seed", "<= 1.84467e+19"),
    ({"robot": {"control_period": "0.1"}}, "robot.control_period", "must be a number"),
    ({"robot": {"control_period": 1e308}}, "robot.control_period", "got 1e+308"),
    ({"robot": {"theta": [0, 0, "a"]}}, "robot.theta[2]", "must be a number"),
    ({"robot": {"theta": [0, 0]}}, "robot.theta", "needs 3 headings"),
    ({"orchestration": {"mode": 1}}, "orchestration.mode", "unknown value 1"),
    ({"laser": {"samples": 2.5}}, "laser.samples", "must be an integer"),
    ({"laser": {"samples": -3}}, "laser.samples", "whole number >= 1"),
    ({"laser": {"fov": 0}}, "laser.fov", "must be > 0, got 0"),
    ({"laser": {"mount": [0, 0]}}, "laser.mount", "needs 3 numbers"),
    ({"laser": {"seed": -1}}, "laser.seed", "whole number >= 0"),
    ({"world": {"obstacles": [5]}}, "world.obstacles[0]", "must be a table"),
    ({"world": {"obstacles": [{"center": [1, 1]}]}}, "world.obstacles[0].type", "is required"),
    ({"world": {"obstacles": [{"type": "star"}]}}, "world.obstacles[0].type", "unknown value"),
    ({"world": {"obstacles": [{"type": "disc", "center": [9, 9]}]}},
     "world.obstacles[0].radius", "is required"),
    ({"world": {"obstacles": [{"type": "disc", "center": [9, "a"], "radius": 1}]}},
     "world.obstacles[0].center[1]", "must be a number"),
    ({"world": {"obstacles": [{"type": "polygon", "points": 3}]}},
     "world.obstacles[0].points", "list of [x, y] points"),
    ({"world": {"obstacles": [{"type": "polygon", "points": [[0, 0], [1, 0], [1]]}]}},
     "world.obstacles[0].points[2]", "needs 2 numbers"),
    ({"world": {"obstacles": [{"type": "polygon", "points": [[9, 9], [9, 9], [8, 9]]}]}},
     "world.obstacles[0].points[1]", "repeats the previous point"),
    ({"world": {"obstacles": [{"type": "polyline", "points": [[9, 9], [8, 9]], "closed": 1}]}},
     "world.obstacles[0].closed", "must be true or false"),
    ({"world": {"obstacles": [{"type": "box", "center": [9, 9], "half_extents": [1, 1],
                               "radius": 2}]}}, "world.obstacles[0].radius", "unknown key"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "field", "words"), BAD_ROBOT)
def test_bad_robot_values_are_config_errors_naming_the_key(change, field, words):
    e = config_error(changed(robot_data(), change))
    assert e.field == field, str(e)
    assert words in e.message, str(e)
    assert not re.search(r"\d{16}", str(e)), str(e)  # numbers in %g form


def test_python_objects_are_checked_as_tables_are():
    with pytest.raises(ConfigError) as e:
        platoon.Robot(body=5)
    assert e.value.field == "robot.body"
    with pytest.raises(ConfigError) as e:
        platoon.Laser(fov=-1.0)
    assert e.value.field == "laser.fov"
    with pytest.raises(ConfigError) as e:
        platoon.World(obstacles=[platoon.DiscObstacle(center=(0, 0), radius=-1)])
    assert e.value.field == "world.obstacles[0].radius"
    with pytest.raises(ConfigError) as e:
        platoon.RobotMode(robot={"controller": "teleport"})
    assert e.value.field == "robot.controller"
    mode = platoon.RobotMode(robot={"controller": {"type": "field"}}, laser=False)
    assert mode.robot.controller == platoon.FieldFollow() and mode.laser is None


_junk = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(allow_nan=True),
    st.text(max_size=3), st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.sampled_from(["type", "x", ""]), st.integers(), max_size=2),
)  # fmt: skip
_keys = st.sampled_from([
    ("robot",), ("robot", "controller"), ("robot", "body"), ("robot", "limits"),
    ("robot", "control_period"), ("robot", "odometry"), ("robot", "stall"), ("robot", "theta"),
    ("orchestration",), ("orchestration", "mode"), ("orchestration", "feedback"), ("laser",),
    ("laser", "fov"), ("laser", "samples"), ("laser", "range_max"), ("laser", "mount"),
    ("laser", "seed"), ("laser", "record_scan_every"), ("world",), ("world", "obstacles"),
    ("world", "stage"), ("robot", "body", "size"), ("robot", "limits", "v_max"),
    ("robot", "odometry", "seed"),
])  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(key=_keys, value=_junk)
def test_junk_anywhere_in_the_robot_tables_is_a_config_error(key, value):
    data = robot_data()
    data["robot"]["body"] = {"type": "box", "size": [0.15, 0.15]}
    data["robot"]["limits"] = {}
    data["robot"]["odometry"] = {}
    d = data
    for k in key[:-1]:
        d = d.setdefault(k, {})
    d[key[-1]] = value
    try:
        platoon.Scenario.from_dict(data)
    except ConfigError as e:
        head = e.field.split(".")[0].split("[")[0]
        # A Stage file that is not there is named by its path, as load_world names it.
        assert head in {key[0], "robots"} or key == ("world", "stage"), str(e)
        assert not re.search(r"\d{17}", str(e))


def test_more_beams_than_memory_is_a_config_error_not_an_abort():
    # In a child process: a core that allocated without checking would abort the tests.
    import subprocess
    import sys

    code = (
        "import platoon\n"
        "d = platoon.load_scenario('reference-robots-3').to_dict()\n"
        "d['laser']['samples'] = 10**15\n"
        "try:\n"
        "    platoon.Scenario.from_dict(d)\n"
        "except platoon.ConfigError as e:\n"
        "    print(e.field, '|', e.message)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("laser.samples |") and "bytes" in out.stdout, out.stdout


# --------------------------------------------------------------------------- 12: Stage origins


def _world_with(tmp_path: Path, old: str, new: str) -> Path:
    text = (REFERENCE / "simple.world").read_text()
    assert old in text
    f = tmp_path / "bad.world"
    f.write_text(text.replace(old, new))
    return f


_SIMPLE = """
name = "simple"
steps = 10
[path]
type = "circle"
radius = 1.6
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
w = [0.5, 1.0]
[world]
stage = "bad.world"
"""


def _line_of(f: Path, needle: str) -> int:
    return next(i for i, line in enumerate(f.read_text().splitlines(), 1) if needle in line)


@pytest.mark.parametrize(
    ("old", "new", "needle", "field", "words"),
    [
        ("interval_sim 100", "interval_sim 1e308", "interval_sim", "robot.control_period",
         "must be <= dt = 0.1"),
        ("block( pose [ 4 4 0 0 ]", "block( pose [ 1e308 1e308 0 0 ]", "block( pose",
         "world.obstacles[0].points[1]", "repeats the previous point"),
        ("    fov 180.0", "    fov 0", "fov 0", "laser.fov", "must be > 0, got 0"),
        ("    fov 180.0", "    fov 400", "fov 400", "laser.fov", "must be <= 2 pi"),
        ("  size [0.150 0.150 0.150]\n  origin", "  size [0 0.150 0.150]\n  origin",
         "size [0 0.150", "robot.body.size[0]", "must be > 0, got 0"),
    ],
)  # fmt: skip
def test_values_from_a_stage_world_name_where_it_wrote_them(
    tmp_path, old, new, needle, field, words
):
    f = _world_with(tmp_path, old, new)
    (tmp_path / "s.toml").write_text(_SIMPLE)
    with pytest.raises(ConfigError) as e:
        platoon.load_scenario(tmp_path / "s.toml")
    err = e.value
    assert err.field == field, str(err)
    assert words in err.message, str(err)
    assert err.origin is not None and "bad.world" in err.origin, str(err)
    assert f"{err.field} (from " in str(err)
    assert not re.search(r"\d{16}", str(err)), str(err)
    if getattr(platoon.stage.load_world(f).robots[0], "where", None):
        # The Stage reader tells where each property was written: the line is that one's.
        assert f"bad.world:{_line_of(f, needle)}:" in err.origin, str(err)


def test_toml_values_are_not_blamed_on_the_world(tmp_path):
    _world_with(tmp_path, "interval_sim 100", "interval_sim 100")
    (tmp_path / "s.toml").write_text(_SIMPLE + "[robot]\ncontrol_period = 0.5\n")
    with pytest.raises(ConfigError) as e:
        platoon.load_scenario(tmp_path / "s.toml")
    assert e.value.field == "robot.control_period" and e.value.origin is None


# --------------------------------------------------------------------------- 5: huge numbers

BASE = """
name = "t"
steps = 20
[path]
type = "circle"
radius = 1.6
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
count = 3
"""


def _toml_error(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_toml(text)
    return e.value


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        (BASE.replace('name = "t"', 'name = "t"\nrecord_every = 18446744073709551616'),
         "record_every", "<= 9.22337e+18"),
        (BASE.replace("steps = 20", "steps = 18446744073709551616"), "steps", "<= 9.22337e+18"),
        (BASE.replace("count = 3", "count = 18446744073709551616"), "robots.count",
         "at most 4294967295 robots"),
        (BASE.replace("count = 3", "count = 9223372036854775807"), "robots.count",
         "at most 4294967295 robots"),
        (BASE.replace("count = 3", "count = 1e12"), "robots.count", "got 1e+12"),
        (BASE.replace("count = 3", "count = 3\nw_range = [-1e308, 1e308]\nlayout = \"random\""),
         "robots.w_range", "hi - lo to be a finite number"),
        (BASE.replace("count = 3", "count = 3\nw_range = [-1e308, 1e308]"),
         "robots.w_range", "hi - lo"),
        (BASE.replace("count = 3", "count = 3\nlayout = \"random\"\nbox = [[-1e308, 1e308], [0, 1]]"),
         "robots.box[0]", "hi - lo"),
        (BASE.replace('type = "circle"\nradius = 1.6',
                      'type = "line"\npoint = [0, 0]\ndirection = [1, 0]')
         .replace("count = 3", "count = 9223372036854775807"), "robots.count", "at most"),
        (BASE.replace("count = 3", "count = 3\nseed = 1e300"), "robots.seed", "<= 9.22337e+18"),
    ],
)  # fmt: skip
def test_huge_integers_and_ranges_are_config_errors(text, field, words):
    e = _toml_error(text)
    assert e.field == field, str(e)
    assert words in e.message, str(e)


@pytest.mark.parametrize("count", [10**8, 10**9, 4 * 10**9])
def test_robot_counts_past_memory_are_refused_before_allocating(monkeypatch, count):
    monkeypatch.setattr(_checks, "memory", lambda: (2 * 10**9, 10**9))
    e = _toml_error(BASE.replace("count = 3", f"count = {count}"))
    assert e.field == "robots.count", str(e)
    nbytes = 8 * count * (3 * 2 + 2)
    assert f"({nbytes} bytes)" in e.message and "would need" in e.message
    assert "this machine has 2.000 GB of memory (1.000 GB available)" in e.message


def test_check_allocation_names_the_field_the_bytes_and_the_memory(monkeypatch):
    monkeypatch.setattr(_checks, "memory", lambda: (8 * 10**9, 3 * 10**9))
    _checks.check_allocation("steps", 8 * 10**9, "the rows")  # fits
    with pytest.raises(ConfigError) as e:
        _checks.check_allocation("steps", 10**10, "the rows of 10^9 steps")
    assert e.value.field == "steps"
    assert e.value.message == (
        "the rows of 10^9 steps would need 10.000 GB (10000000000 bytes); this machine has "
        "8.000 GB of memory (3.000 GB available)"
    )


def test_memory_reads_this_machine():
    total, available = platoon.config.memory()
    assert total is not None and total > 2**20
    assert available is not None and 0 < available <= total


# --------------------------------------------------------------------------- 6: deep TOML


@pytest.mark.parametrize("text", ["a = " + "[" * 2000 + "]" * 2000, "a = " + "{ b = " * 2000])
def test_toml_nested_too_deeply_is_a_config_error_naming_the_file(tmp_path, text):
    f = tmp_path / "deep.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        platoon.load_scenario(f)
    assert e.value.field == str(f)
    assert "TOML" in e.value.message


# --------------------------------------------------------------------------- 8: names to simulate


def test_simulate_takes_a_builtin_name_or_a_path(tmp_path):
    ref = platoon.simulate(platoon.load_scenario("reference-circle-3"), steps=5)
    by_name = platoon.simulate("reference-circle-3", steps=5)
    np.testing.assert_array_equal(by_name.x, ref.x)
    f = tmp_path / "c.toml"
    f.write_text(platoon.load_scenario("reference-circle-3").to_toml())
    np.testing.assert_array_equal(platoon.simulate(f, steps=5).x, ref.x)
    np.testing.assert_array_equal(platoon.simulate(str(f), steps=5).x, ref.x)
    with pytest.raises(ConfigError) as e:
        platoon.simulate("reference-circle-33")
    assert "did you mean 'reference-circle-3'" in e.value.message


@pytest.mark.parametrize("bad", [5, None, 2.5, {"name": "x"}, b"reference-circle-3"])
def test_simulate_refuses_anything_else_saying_what_it_takes(bad):
    with pytest.raises(TypeError, match=r"simulate\(\) takes a Scenario, the name of a built-in"):
        platoon.simulate(bad)
    with pytest.raises(TypeError, match=r"simulate_batch\(\) takes a Scenario"):
        platoon.simulate_batch(bad)


def test_simulate_batch_takes_names_and_paths(tmp_path):
    vary = {"control.kw": [0.5, 1.0]}
    base = platoon.load_scenario("reference-circle-3").with_(steps=50)
    ref = platoon.simulate_batch(base, vary=vary, record=("w",))
    got = platoon.simulate_batch("reference-circle-3", vary=vary, steps=50, record=("w",))
    np.testing.assert_array_equal(got.w, ref.w)
    f = tmp_path / "c.toml"
    f.write_text(base.to_toml())
    both = platoon.simulate_batch([f, "reference-circle-3"], steps=50, record=("w",))
    one = platoon.simulate_batch([base], record=("w",))
    np.testing.assert_array_equal(both.w, np.concatenate([one.w, one.w]))
    with pytest.raises(TypeError, match="simulate_batch"):
        platoon.simulate_batch([base, 7])


# --------------------------------------------------------------------------- 11: expression paths

EXPRESSION = """
name = "e"
[path]
type = "expression"
x = "sqrt(w)"
y = "w"
period = 6.283185307179586
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
count = 3
"""


def test_an_expression_path_not_finite_where_robots_start_names_the_expression():
    e = _toml_error(EXPRESSION)
    assert e.field == "path.x", str(e)
    assert "sqrt(w)" in e.message and "w = -3.14159" in e.message and "robot 0" in e.message
    # y's turn: the error names the coordinate that is not finite.
    e = _toml_error(EXPRESSION.replace('x = "sqrt(w)"\ny = "w"', 'x = "w"\ny = "log(w)"'))
    assert e.field == "path.y" and "log(w)" in e.message
    # Inside the domain it builds.
    ok = EXPRESSION.replace("count = 3", "count = 3\nw_range = [0.5, 2.0]")
    assert np.isfinite(platoon.Scenario.from_toml(ok).initial_state[0]).all()


# --------------------------------------------------------------------------- 13: empty keys


@pytest.mark.parametrize(
    ("keys", "field"),
    [
        ((), '""'),
        (("control",), 'control.""'),
        (("path",), 'path.""'),
        (("spacing",), 'spacing.""'),
        (("target",), 'target.""'),
        (("robots",), 'robots.""'),
        (("robot",), 'robot.""'),
        (("robot", "body"), 'robot.body.""'),
        (("robot", "controller"), 'robot.controller.""'),
        (("robot", "limits"), 'robot.limits.""'),
        (("robot", "odometry"), 'robot.odometry.""'),
        (("orchestration",), 'orchestration.""'),
        (("laser",), 'laser.""'),
        (("world",), 'world.""'),
        (("world", "obstacles", 0), 'world.obstacles[0].""'),
    ],
)
def test_an_empty_key_is_named_and_said_to_be_empty(keys, field):
    data = changed(robot_data(), {
        "robot": {"controller": {"type": "smooth"}, "limits": {}, "odometry": {}},
        "world": {"obstacles": [{"type": "disc", "center": [9, 9], "radius": 1}]},
    })  # fmt: skip
    d = data
    for k in keys:
        d = d[k]
    d[""] = 1
    e = config_error(data)
    assert e.field == field, str(e)
    assert "the key is empty" in e.message, str(e)


def test_an_empty_key_in_a_toml_file_is_quoted():
    e = _toml_error('"" = 1\n' + BASE)
    assert e.field == '""' and str(e).startswith('"": unknown key: the key is empty')
    e = _toml_error(BASE.replace("[path]\n", '[path]\n"" = 2\n'))
    assert e.field == 'path.""'


def test_number_formatting_is_short():
    f = _checks._fmt
    assert [f(0.1), f(1e308), f(2**64), f(3), f(-(10**30)), f(10**400)] == [
        "0.1",
        "1e+308",
        "1.84467e+19",
        "3",
        "-1e+30",
        "1e+400",
    ]
