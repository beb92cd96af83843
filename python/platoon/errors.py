"""The exceptions and warnings platoon raises."""

from __future__ import annotations

from typing import Any


class PlatoonError(Exception):
    """Base class of every platoon error."""


class ConfigError(PlatoonError, ValueError):
    """A scenario, file or argument that is not valid; ``field`` names the culprit.

    ``field`` is dotted as in scenario files (``control.k``, ``path.radius``) or, for files, the
    file and position (``world.toml:3:7``).
    """

    def __init__(self, field: str, message: str, *args: Any) -> None:
        super().__init__(field, message, *args)
        self.field = field
        self.message = message

    def __str__(self) -> str:
        return f"{self.field}: {self.message}"


class SimulationError(PlatoonError, RuntimeError):
    """A run that cannot go on, such as a state that became non-finite."""


class SimulationInterrupted(PlatoonError, KeyboardInterrupt):
    """Ctrl-C during a run; ``trajectory`` holds everything computed up to the last chunk."""

    def __init__(self, trajectory: Any) -> None:
        super().__init__("interrupted")
        self.trajectory = trajectory


class PlatoonWarning(UserWarning):
    """A scenario that runs but probably not as intended (unstable step, crowded path)."""
