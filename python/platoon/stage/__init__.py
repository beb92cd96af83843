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

Every parsed object (:class:`StageWorld`, :class:`StageWindow`, :class:`StageModel` and its
subclasses, :class:`StageBlock`, :class:`StageLaser`) has ``where: dict[str, str]``, from each
property written for it (after ``define`` inheritance and overriding: the value that won) to
``FILE:LINE:COL`` of that value's first character (the ``[`` of a tuple, the ``"`` of a string)
in the file it is written in (an included file, a macro's body); FILE is spelled as in error
messages, lines and columns count from 1, a tab is one column. Properties left at Stage's default
have no entry; ``where`` is neither compared nor printed. A :class:`StageLaser` is keyed like its
fields: the ranger's properties (``pose``, ``origin``, ...) and the sensor's ``fov``,
``samples``, ``range``, ``noise`` (or Stage 3's ``range_min``, ``range_max``) by name, and every
property of a ``sensor( ... )`` also as ``sensor.NAME`` (``sensor.pose`` for ``sensor_pose``).
Code that checks a value later names its origin with ``getattr(obj, "where", {}).get("fov")``.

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
