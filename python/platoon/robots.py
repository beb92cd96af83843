"""The robot mode's configuration, kept importable here: it lives in :mod:`platoon.config.robots`."""

from __future__ import annotations

from .config.robots import *  # noqa: F403
from .config.robots import __all__  # noqa: F401
