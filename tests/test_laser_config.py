"""The laser's range_min rule through the scenario: clamp by default, Stage's from a world."""

from __future__ import annotations

import numpy as np

import platoon


def _scenario(rule: str | None, stage: str | None = None) -> platoon.Scenario:
    data = platoon.load_scenario("reference-robots-3").to_dict()
    data["steps"] = 1
    laser = {"samples": 181, "range_min": 0.5, "record_scan_every": 1}
    if rule is not None:
        laser["min_range_rule"] = rule
    data["laser"] = laser
    # A wall 0.2 m ahead of robot 0 (at (-2, -2), heading 0): closer than range_min.
    data["world"] = {
        "obstacles": [{"type": "box", "center": [-1.7, -2.0], "half_extents": [0.1, 1.0]}]
    }
    return platoon.Scenario.from_dict(data)


def test_hits_closer_than_range_min_are_clamped_or_true_as_stage_reports_them():
    clamp = platoon.simulate(_scenario(None), progress=False)
    stage = platoon.simulate(_scenario("stage"), progress=False)
    ahead = 90  # the middle beam of 181 over 180 degrees
    assert clamp.scan[0, 0, ahead] == np.float32(0.5)
    np.testing.assert_allclose(stage.scan[0, 0, ahead], 0.2, atol=1e-6)
    # Beams that see nothing closer than range_min agree.
    far = clamp.scan[0, 1] > 0.5
    np.testing.assert_array_equal(clamp.scan[0, 1][far], stage.scan[0, 1][far])


def test_the_rule_round_trips_and_a_stage_world_laser_follows_stage(reference_dir, tmp_path):
    sc = _scenario("stage")
    assert platoon.Scenario.from_toml(sc.to_toml()) == sc
    assert sc.robot_mode.laser.min_range_rule == "stage"
    data = platoon.load_scenario("reference-robots-3").to_dict()
    for key in ("laser", "robot", "world"):
        data.pop(key, None)
    data["robots"] = {"w": [0.5, 1.0, 1.5]}
    data["robot"] = {"controller": "turn_then_go"}
    data["world"] = {"stage": str(reference_dir / "simulationWorld.world")}
    world_sc = platoon.Scenario.from_dict(data)
    assert world_sc.robot_mode.laser.min_range_rule == "stage"
    assert platoon.Laser().min_range_rule == "clamp"
