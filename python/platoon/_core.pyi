"""Type stubs for the compiled core, ``platoon._core`` (checked by ``mypy.stubtest``)."""

from collections.abc import Sequence
from typing import Any, Literal, final

import numpy as np
from numpy.typing import NDArray

__version__: str
__all__ = [
    "Batch",
    "EstimatedSimulation",
    "Path",
    "RobotSimulation",
    "Simulation",
    "World",
    "__version__",
    "_panic_for_test",
    "_panic_in_pool_for_test",
    "_rk4_general",
    "_sort_strategy",
    "alpha",
    "auto_coordination_gain",
    "equilibrium",
]

@final
class Path:
    """A desired path built from a spec dict (``{"type": "circle", "radius": 1.6}``)."""

    def __new__(cls, spec: dict[str, Any]) -> Path: ...
    @property
    def dim(self) -> int:
        """Dimension of the path's space (2 or 3)."""
    @property
    def period(self) -> float | None:
        """Period in w of a closed path, None for an open one."""
    @property
    def kind(self) -> str:
        """The path type name."""
    def eval(self, w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions f(w) and tangents f'(w) at every w: two arrays of shape (len(w), dim)."""

@final
class Simulation:
    """A running simulation of point robots under the DGVF law."""

    def __new__(
        cls,
        path: Path,
        x0: NDArray[np.float64],
        w0: NDArray[np.float64],
        *,
        w_star0: float,
        dt: float,
        integrator: Literal["euler", "rk4", "dp54"],
        k: NDArray[np.float64],
        speed: float,
        kw: float,
        D: float,
        C: float | None,
        d_opt: float,
        repulsion: Literal["bounded", "paper"],
        r: float,
        r_top: float,
        R: float,
        alpha_max: float = 10.0,
        threads: int | None = None,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        dt_min: float | None = None,
        dt_max: float | None = None,
        design: Literal["uniform", "equal"] | None = None,
        C_anchor: float | None = None,
    ) -> Simulation: ...
    @property
    def robots(self) -> int:
        """Robots in the platoon."""
    @property
    def dim(self) -> int:
        """Dimension of the path's space."""
    @property
    def coordination_gain(self) -> float:
        """The coordination gain C in use (resolved when automatic; the anchors' C_a under the
        equal-spacing design)."""
    @property
    def steps_done(self) -> int:
        """Steps taken so far."""
    @property
    def stepping(self) -> dict[str, float] | None:
        """The adaptive integrator's figures so far (None for the fixed steps): accepted,
        rejected, rejected_events, min_gap, h_min, h_max."""
    def advance(
        self, steps: int, record_every: int = 1, snapshot: bool = False
    ) -> dict[str, NDArray[np.float64]]:
        """Advances `steps` steps with the GIL released; returns the recorded rows (and, with
        `snapshot`, the final state as one more row)."""
    def snapshot(self) -> dict[str, NDArray[np.float64]]:
        """The current state as one recorded row."""
    def advance_into(
        self,
        steps: int,
        record_every: int,
        out: dict[str, NDArray[np.float64]],
        row: int,
        snapshot: bool = False,
        defer_start: bool = False,
    ) -> int:
        """`advance` recording into `out` (float64 arrays t, x, w, w_star, repulsion,
        path_error, C-ordered, with room for the rows) from row `row` on; returns the number
        of rows written. With `defer_start`, a large platoon's row at step 0 may be left
        without its x and w (`start_deferred`), for `write_start_into` to write."""
    def snapshot_into(
        self, out: dict[str, NDArray[np.float64]], row: int, last: bool = False
    ) -> int:
        """`snapshot` into row `row` of `out` (as for `advance_into`); returns 1. With
        `last`, the state goes into the row and the simulation cannot be used after."""
    @property
    def start_deferred(self) -> bool:
        """Whether a row at step 0 was recorded without its x and w."""
    def write_start_into(self, out: dict[str, NDArray[np.float64]], row: int) -> None:
        """Writes the start's x and w (w wrapped into the period) into row `row` of `out`."""

@final
class EstimatedSimulation:
    """A running simulation of point robots that each estimate the virtual target from their
    neighbours (see docs/target-estimation.md)."""

    def __new__(
        cls,
        sim: Simulation,
        *,
        gain: float,
        informed: list[bool],
        graph: Literal["w", "space", "edges"],
        w_hat0: list[float],
        radius: float | None = None,
        edges: NDArray[np.int64] | None = None,
        delay: int = 0,
        drop: float = 0.0,
        seed: int = 0,
    ) -> EstimatedSimulation: ...
    @property
    def robots(self) -> int:
        """Robots in the platoon."""
    @property
    def dim(self) -> int:
        """Dimension of the path's space."""
    @property
    def coordination_gain(self) -> float:
        """The coordination gain C in use (resolved when automatic)."""
    @property
    def steps_done(self) -> int:
        """Steps taken so far."""
    @property
    def w_hat(self) -> NDArray[np.float64]:
        """The robots' current estimates of w*."""
    def advance(
        self, steps: int, record_every: int = 1, snapshot: bool = False
    ) -> dict[str, NDArray[np.float64]]:
        """As `Simulation.advance`, with the estimates of each row as `w_hat` (rows, N)."""
    def snapshot(self) -> dict[str, NDArray[np.float64]]:
        """The current state as one recorded row (with its estimates)."""

def alpha(
    kind: Literal["bounded", "paper"],
    s: NDArray[np.float64],
    *,
    r: float,
    r_top: float,
    R: float,
    alpha_max: float = 10.0,
) -> NDArray[np.float64]:
    """alpha(s) of the named repulsion function at every distance s."""

def auto_coordination_gain(
    kind: Literal["bounded", "paper"],
    *,
    r: float,
    r_top: float,
    R: float,
    d_opt: float,
    D: float,
    robots: int,
    alpha_max: float = 10.0,
) -> float:
    """The coordination gain C that balances attraction and repulsion at d_opt."""

@final
class Batch:
    """Rollouts of equal shape advanced together, in parallel across rollouts."""

    def __new__(
        cls,
        sims: list[Simulation],
        *,
        summary: dict[str, list[float]] | None = None,
        threads: int | None = None,
    ) -> Batch: ...
    @staticmethod
    def varied(
        sim: Simulation,
        columns: dict[str, NDArray[np.float64]],
        *,
        summary: dict[str, list[float]] | None = None,
        threads: int | None = None,
    ) -> Batch:
        """Rollouts of `sim`'s spec with the numbers of `columns` varied, one row per rollout."""
    @property
    def lanes(self) -> bool:
        """Whether small platoons step four rollouts per vector lane set (the same numbers)."""
    @lanes.setter
    def lanes(self, on: bool) -> None: ...
    def set_gap_targets(self, targets: Sequence[Sequence[float] | None]) -> None:
        """Each rollout's equilibrium gaps (or None: d_opt) its summary judges convergence by."""
    def __len__(self) -> int:
        """Rollouts in the batch."""
    def advance(
        self,
        steps: int,
        record_every: int,
        row: int,
        finish: bool,
        out: dict[str, NDArray[np.float64] | NDArray[np.float32]],
    ) -> int:
        """Advances every rollout, writing recorded rows into `out` from `row`; returns rows."""
    def summaries(self) -> dict[str, NDArray[Any]]:
        """Running summaries, one value per rollout (empty without them)."""
    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Current positions (B, N, dim), virtual coordinates (B, N) and targets (B,)."""
    @property
    def steps_done(self) -> int:
        """Steps taken so far."""

@final
class World:
    """Obstacles, robot bodies (one dict per pose, or one dict for all) and their shared laser."""

    def __new__(
        cls,
        obstacles: list[dict[str, Any]],
        bodies: list[dict[str, Any]] | dict[str, Any],
        poses: NDArray[np.float64],
        *,
        laser: dict[str, Any] | None = None,
        threads: int | None = None,
    ) -> World: ...
    @property
    def robots(self) -> int:
        """Number of robots."""
    @property
    def obstacles(self) -> int:
        """Number of obstacles, as given."""
    @property
    def samples(self) -> int:
        """Beams per scan (laser.samples)."""
    @property
    def threads(self) -> int | None:
        """Threads of the world's own pool; None when scans use rayon's global pool."""
    @property
    def step(self) -> int:
        """The step number that keys laser noise (0 at construction, +1 per set_poses)."""
    @property
    def poses(self) -> NDArray[np.float64]:
        """Current robot poses, shape (N, 3): x, y, theta."""
    @property
    def laser(self) -> dict[str, Any]:
        """The laser in use, every field filled in."""
    def set_poses(self, poses: NDArray[np.float64]) -> None:
        """Moves every robot to `poses` (N, 3) and advances the step by one."""
    def scan(self) -> NDArray[np.float32]:
        """Every robot's laser readings, float32 (N, samples), robots in parallel, GIL released."""
    def cast_ray(
        self,
        origin: Sequence[float],
        direction: Sequence[float],
        max_range: float,
        exclude_robot: int | None = None,
    ) -> tuple[float, Literal["obstacle", "robot"], int] | None:
        """First hit of the ray within max_range: (distance, "obstacle" | "robot", index) or None."""
    def collisions(self) -> list[tuple[int, Literal["obstacle", "robot"], int, float]]:
        """Every intersection now: (robot, "obstacle" | "robot", index, depth), sorted."""
    def intersects_obstacle(self, robot: int, pose: Sequence[float] | None = None) -> bool:
        """Whether robot `robot`'s body, at `pose` (default: its current pose), touches an obstacle."""
    def point_is_free(self, x: float, y: float) -> bool:
        """Whether the point lies outside every obstacle (walls count as occupied)."""
    @staticmethod
    def rectangles_from_bitmap(
        occupied: NDArray[np.bool_],
        center: Sequence[float],
        size: Sequence[float],
        *,
        fit: Literal["occupied_bounds", "whole_image"] = "occupied_bounds",
    ) -> list[dict[str, Any]]:
        """Occupied pixels (bool (H, W), row 0 on top) as box obstacle dicts, stretched to `size`."""

@final
class RobotSimulation:
    """Differential-drive robots in a world under a DGVF planner or following its field."""

    def __new__(
        cls,
        planner: Simulation,
        poses: NDArray[np.float64],
        *,
        obstacles: list[dict[str, Any]],
        body: dict[str, Any],
        laser: dict[str, Any] | None = None,
        controller: str,
        controller_params: dict[str, float] | None = None,
        limits: dict[str, float] | None = None,
        control_period: float = 0.1,
        mode: str = "goal_barrier",
        feedback: str = "planned",
        odometry: dict[str, float] | None = None,
        stall: bool = True,
        threads: int | None = None,
    ) -> RobotSimulation: ...
    @property
    def robots(self) -> int:
        """Robots."""
    @property
    def samples(self) -> int:
        """Beams per scan (0 without a laser)."""
    @property
    def steps_done(self) -> int:
        """Control periods so far."""
    @property
    def planner_steps(self) -> int:
        """DGVF steps the planner has taken."""
    @property
    def coordination_gain(self) -> float:
        """The coordination gain C the planner uses."""
    def advance(
        self, steps: int, record_every: int = 1, scan_every: int = 0
    ) -> dict[str, NDArray[Any]]:
        """Runs `steps` control periods; returns the recorded rows (and scans)."""
    def snapshot(self, scan: bool = False) -> dict[str, NDArray[Any]]:
        """The current state as one row."""
    def events(self) -> tuple[NDArray[np.float64], NDArray[np.uint32], NDArray[np.uint8]]:
        """Every event so far: times, robots, kind codes."""

def _panic_for_test(message: str) -> None:
    """Panics inside the core (raises SimulationError): for the tests that prove no panic
    crosses the binding."""

def _panic_in_pool_for_test(message: str) -> None:
    """Panics on a worker thread of a parallel run (raises SimulationError)."""

def _rk4_general(general: bool | None = None) -> bool:
    """Sends RK4 steps of large platoons through the general loop (True) or the sorted
    storage (False, the default; None keeps it) for every simulation in the process; returns
    the setting before. Both give the same numbers: for tests."""

def _sort_strategy(name: str | None = None) -> str:
    """Sets how large platoons keep their order ("auto", "repair" or "counting"; None keeps
    it) for every simulation in the process; returns the strategy before. Each gives the same
    numbers: for tests and benchmarks."""

def equilibrium(
    w0: NDArray[np.float64],
    *,
    w_star0: float,
    period: float | None,
    kw: float,
    D: float,
    C: float,
    d_opt: float,
    repulsion: Literal["bounded", "paper"],
    r: float,
    r_top: float,
    R: float,
    alpha_max: float = 10.0,
    design: Literal["thesis", "equal"] = "thesis",
) -> dict[str, Any]:
    """The ordered equilibrium of the w-dynamics on the path (see ``platoon.equilibrium``)."""
