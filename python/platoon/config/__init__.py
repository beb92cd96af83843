"""Scenarios: frozen, validated dataclasses, convertible to and from TOML.

One module per concern: :mod:`._checks` (the value checks every section shares), :mod:`.paths`
(the path specs), :mod:`.robots` (the robot mode's sections), :mod:`.scenario` (the other
sections, the scenario, loading) and :mod:`.toml` (reading and writing TOML).
"""

from __future__ import annotations

from ._checks import _suggest
from .paths import (
    PATH_TYPES,
    Circle,
    Ellipse,
    Expression,
    Helix,
    Line,
    Lissajous,
    Lissajous3d,
    LissajousCurve,
    PathSpec,
)
from .robots import (
    Body,
    BoxObstacle,
    Controller,
    ConvexObstacle,
    DiscObstacle,
    FieldFollow,
    Laser,
    Limits,
    Obstacle,
    Odometry,
    Orchestration,
    PolygonObstacle,
    PolylineObstacle,
    Robot,
    RobotMode,
    Smooth,
    TurnThenGo,
    World,
)
from .scenario import (
    INTEGRATORS,
    LAYOUTS,
    REPULSIONS,
    SPREADS,
    Control,
    Integrator,
    RepulsionName,
    Robots,
    Scenario,
    Spacing,
    Target,
    builtin_scenarios,
    load_scenario,
)
from .toml import dump_toml

__all__ = [
    "INTEGRATORS",
    "LAYOUTS",
    "PATH_TYPES",
    "REPULSIONS",
    "SPREADS",
    "Body",
    "BoxObstacle",
    "Circle",
    "Control",
    "Controller",
    "ConvexObstacle",
    "DiscObstacle",
    "Ellipse",
    "Expression",
    "FieldFollow",
    "Helix",
    "Integrator",
    "Laser",
    "Limits",
    "Line",
    "Lissajous",
    "Lissajous3d",
    "LissajousCurve",
    "Obstacle",
    "Odometry",
    "Orchestration",
    "PathSpec",
    "PolygonObstacle",
    "PolylineObstacle",
    "RepulsionName",
    "Robot",
    "RobotMode",
    "Robots",
    "Scenario",
    "Smooth",
    "Spacing",
    "Target",
    "TurnThenGo",
    "World",
    "_suggest",
    "builtin_scenarios",
    "dump_toml",
    "load_scenario",
]
