"""Floorplan bitmaps: occupied pixels read as FLTK does, merged into pixel rectangles."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError


def _bbox(grid: np.ndarray) -> tuple[int, int, int, int] | None:
    rows = np.flatnonzero(grid.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(grid.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _merge_runs(grid: np.ndarray) -> np.ndarray:
    """Pixel boxes (row0, row1, col0, col1), ends exclusive: row runs, then equal runs stacked."""
    h, w = grid.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = grid
    d = np.diff(padded, axis=1)
    sr, sc = np.nonzero(d == 1)
    _, ec = np.nonzero(d == -1)
    boxes: list[tuple[int, int, int, int]] = []
    open_: dict[tuple[int, int], int] = {}
    last = -2
    i, n = 0, len(sr)
    while i < n:
        r = int(sr[i])
        j = i
        while j < n and sr[j] == r:
            j += 1
        runs = {(int(a), int(b)) for a, b in zip(sc[i:j], ec[i:j], strict=True)}
        for run in [k for k in open_ if r != last + 1 or k not in runs]:
            boxes.append((open_.pop(run), last + 1, *run))
        for run in runs:
            open_.setdefault(run, r)
        last, i = r, j
    boxes.extend((start, last + 1, *run) for run, start in open_.items())
    boxes.sort()
    return np.array(boxes, dtype=np.int64).reshape(-1, 4)


def _read_bitmap(path: Path, where: str) -> np.ndarray:
    """Occupied pixels of an image: first channel byte <= 127 (FLTK's decode; alpha ignored)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("L", "LA", "La", "RGB", "RGBA", "RGBa", "RGBX"):
                first = np.asarray(im.getchannel(0), dtype=np.int64)
            elif mode == "I" or mode.startswith("I;16"):
                first = np.clip(np.asarray(im, dtype=np.int64), 0, 65535) >> 8  # strip 16 bits
            elif mode == "F":
                first = np.clip(np.asarray(im, dtype=np.float64), 0, 255).astype(np.int64)
            elif mode in ("1", "P", "PA"):
                first = np.asarray(im.convert("RGBA").getchannel(0), dtype=np.int64)
            else:
                first = np.asarray(im.convert("RGB").getchannel(0), dtype=np.int64)
    except Exception as e:  # any decoder failure is bad input, not a crash
        raise ConfigError(where, f"bitmap {str(path)!r} is not a readable image: {e}") from e
    grid = first <= 127
    if grid.ndim != 2:
        raise ConfigError(where, f"bitmap {str(path)!r} is not a 2-D image")
    grid.setflags(write=False)
    return grid
