"""Floorplan bitmaps: occupied pixels read as FLTK does, merged into pixel rectangles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError

# The most boxes a floorplan may merge into. Each box becomes one obstacle of the robot mode: on
# the 2-core dev VM a world costs about 13 us and 1.5 kB per box to build and run (scenario, core
# World, a short run; 917k boxes: 12 s, 1.4 GB). Stage's example maps merge into at most ~6,000;
# 3000 x 3000 pixels of noise merge into 2.06 million (27 s, 3.1 GB), refused.
MAX_BOXES = 1_000_000


def _bbox(grid: np.ndarray) -> tuple[int, int, int, int] | None:
    rows = np.flatnonzero(grid.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(grid.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _merge_runs(grid: np.ndarray) -> np.ndarray:
    """Pixel boxes (row0, row1, col0, col1), ends exclusive, in order of (row0, col0).

    Maximal runs of occupied pixels per row; a run with the same columns as one in the row above
    extends that run's box. Vectorised: the runs come from one diff over the flattened grid, and
    one stable sort by columns brings the runs of equal columns together in row order, so that
    consecutive rows are one box: O(P + R log R) for P pixels and R runs.
    """
    h, w = grid.shape
    b = int(w).bit_length()  # rows padded to 2**b > w pixels: a free pixel ends every row
    padded = np.zeros((h, 1 << b), dtype=np.int8)
    padded[:, :w] = grid
    d = np.diff(padded.ravel(), prepend=np.int8(0))
    starts = np.flatnonzero(d == 1)  # row-major order
    ends = np.flatnonzero(d == -1)
    mask = (1 << b) - 1
    row, c0, c1 = starts >> b, starts & mask, ends & mask
    o = np.argsort((c0 << b) | c1, kind="stable")  # equal columns together, rows ascending
    rs, c0s, c1s = row[o], c0[o], c1[o]
    new = np.ones(len(o), dtype=bool)
    new[1:] = (c0s[1:] != c0s[:-1]) | (c1s[1:] != c1s[:-1]) | (rs[1:] != rs[:-1] + 1)
    first = np.flatnonzero(new)
    last = np.empty_like(first)  # each box's last run
    last[:-1] = first[1:] - 1
    last[-1:] = len(o) - 1
    head = np.zeros(len(o), dtype=bool)
    head[o[first]] = True  # each box's first run, back in row-major order
    row1 = np.zeros(len(o), dtype=np.int64)
    row1[o[first]] = rs[last] + 1
    boxes = np.stack([row[head], row1[head], c0[head], c1[head]], axis=1)
    return boxes.astype(np.int64, copy=False)


def _floorplan_boxes(grid: np.ndarray, path: Path, where: str) -> np.ndarray:
    """:func:`_merge_runs`, refused (ConfigError at ``where``) beyond :data:`MAX_BOXES` boxes."""
    boxes = _merge_runs(grid)
    if len(boxes) > MAX_BOXES:
        h, w = grid.shape
        raise ConfigError(
            where,
            f"bitmap {str(path)!r} ({w} x {h} = {w * h:,} pixels, {int(grid.sum()):,} dark) "
            f"merges into {len(boxes):,} boxes, more than the limit of {MAX_BOXES:,}: each box "
            "is an obstacle, too many to build a world from; despeckle or downscale the image",
        )
    return boxes


def _read_bitmap(path: Path, where: str) -> np.ndarray:
    """Occupied pixels of an image: first channel byte <= 127 (FLTK's decode; alpha ignored)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("L", "LA", "La", "RGB", "RGBA", "RGBa", "RGBX"):
                first = np.asarray(im.getchannel(0))
            elif mode == "I" or mode.startswith("I;16"):
                first = np.clip(np.asarray(im, dtype=np.int64), 0, 65535) >> 8  # strip 16 bits
            elif mode == "F":
                first = np.clip(np.asarray(im, dtype=np.float64), 0, 255).astype(np.int64)
            elif mode in ("1", "P", "PA"):
                first = np.asarray(im.convert("RGBA").getchannel(0))
            else:
                first = np.asarray(im.convert("RGB").getchannel(0))
    except Exception as e:  # any decoder failure is bad input, not a crash
        raise ConfigError(where, f"bitmap {str(path)!r} is not a readable image: {e}") from e
    grid = first <= 127
    if grid.ndim != 2:
        raise ConfigError(where, f"bitmap {str(path)!r} is not a 2-D image")
    grid.setflags(write=False)
    return grid
