"""Stage world files (``.world``) read into plain, typed, frozen dataclasses; no Rust needed.

The rules are rtv/Stage 4.3.0's, as written up in ``shared/STAGE.md``: the lexer and grammar of
``Worldfile``, macros (``define``) with inheritance, ``include``, units, Stage's defaults, block
scaling and the bitmap rule (the bounding box of the dark pixels is stretched to ``size``). Angles
come out in radians, lengths in metres, intervals in seconds. Errors are :class:`ConfigError` with
``FILE:LINE:COL`` as the field; what Stage would ignore gives a :class:`PlatoonWarning`.

By default the loader is lenient where Stage's quirks only bite: numbers may have exponents,
``include`` and ``bitmap`` paths fall back to the including file's folder, Stage 2/3 names
(``laser``, ``range_max``, ``laser_return``) are read with a warning, an undefined ``floorplan`` is
a plain ``model`` and unknown model types are skipped with a warning. ``strict=True`` does as
Stage does instead.

A world is read in stages, one module each: :mod:`.lexer` (tokens with their positions,
``include``), :mod:`.parser` (the syntax tree), :mod:`.macros` (``define`` expansion), then
:mod:`.build` (values, units and defaults into the types of :mod:`.model`); :mod:`.bitmap` reads
and merges floorplan pixels, :mod:`.colors` names X11 colours.
"""

from .build import load_world
from .model import (
    StageBlock,
    StageFloorplan,
    StageLaser,
    StageMarker,
    StageModel,
    StageObstacle,
    StagePose,
    StageRobot,
    StageSize,
    StageWindow,
    StageWorld,
)

__all__ = [
    "StageBlock",
    "StageFloorplan",
    "StageLaser",
    "StageMarker",
    "StageModel",
    "StageObstacle",
    "StagePose",
    "StageRobot",
    "StageSize",
    "StageWindow",
    "StageWorld",
    "load_world",
]
