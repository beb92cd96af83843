"""platoon: spontaneous-ordering robot platoons under distributed guiding vector fields.

>>> import platoon
>>> traj = platoon.simulate(platoon.load_scenario("reference-circle-3"))
>>> print(platoon.metrics.summary(traj))  # doctest: +SKIP
"""

from __future__ import annotations

from . import _core
from .errors import (
    ConfigError,
    PlatoonError,
    PlatoonWarning,
    SimulationError,
    SimulationInterrupted,
)

__version__: str = _core.__version__

from . import metrics
from .batch import BatchResult, simulate_batch
from .config import (
    Circle,
    Control,
    Ellipse,
    Expression,
    Helix,
    Line,
    Lissajous,
    Lissajous3d,
    LissajousCurve,
    PathSpec,
    Robots,
    Scenario,
    Spacing,
    Target,
    builtin_scenarios,
    load_scenario,
)
from .robots import Laser, RobotMode
from .simulate import simulate
from .trajectory import Trajectory, load_trajectory

__all__ = [
    "BatchResult",
    "Circle",
    "ConfigError",
    "Control",
    "Ellipse",
    "Expression",
    "Helix",
    "Laser",
    "Line",
    "Lissajous",
    "Lissajous3d",
    "LissajousCurve",
    "PathSpec",
    "PlatoonError",
    "PlatoonWarning",
    "RobotMode",
    "Robots",
    "Scenario",
    "SimulationError",
    "SimulationInterrupted",
    "Spacing",
    "Target",
    "Trajectory",
    "__version__",
    "builtin_scenarios",
    "load_scenario",
    "load_trajectory",
    "metrics",
    "simulate",
    "simulate_batch",
]
