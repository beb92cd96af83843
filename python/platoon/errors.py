"""The exceptions and warnings platoon raises."""

from __future__ import annotations

from typing import Any


class PlatoonError(Exception):
    """Base class of every platoon error."""


class ConfigError(PlatoonError, ValueError):
    """A scenario, file or argument that is not valid; ``field`` names the culprit.

    ``field`` is dotted as in scenario files (``control.k``, ``path.radius``) or, for files, the
    file and position (``world.toml:3:7``). ``origin``, when set, is where the value came from
    if not from the scenario file itself (``simple.world:12:5``, a Stage world's property).
    """

    def __init__(self, field: str, message: str, *args: Any, origin: str | None = None) -> None:
        super().__init__(field, message, *args)
        self.field = field
        self.message = message
        self.origin = origin

    def __str__(self) -> str:
        where = f" (from {self.origin})" if self.origin else ""
        return f"{self.field}{where}: {self.message}"


class SimulationError(PlatoonError, RuntimeError):
    """A run that cannot go on, such as a state that became non-finite."""


class SimulationInterrupted(PlatoonError, KeyboardInterrupt):
    """Ctrl-C during a run; ``trajectory`` holds everything computed up to the last chunk."""

    def __init__(self, trajectory: Any) -> None:
        super().__init__("interrupted")
        self.trajectory = trajectory


class PlatoonWarning(UserWarning):
    """A scenario that runs but probably not as intended (unstable step, crowded path)."""
