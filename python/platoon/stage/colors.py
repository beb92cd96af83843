"""X11 colour names, as Stage's ``rgb.txt`` gives them."""

from __future__ import annotations

import re

# X11 rgb.txt values where they differ from CSS (matplotlib's CSS4 table covers the rest).
_X11_OVERRIDES = {
    "gray": (190, 190, 190),
    "grey": (190, 190, 190),
    "green": (0, 255, 0),
    "maroon": (176, 48, 96),
    "purple": (160, 32, 240),
}


def _x11_color(name: str) -> tuple[float, float, float] | None:
    key = name.replace(" ", "").lower()
    m = re.fullmatch(r"gr[ae]y(\d{1,3})", key)
    if m and int(m[1]) <= 100:
        v = int(int(m[1]) * 2.55 + 0.5) / 255
        return (v, v, v)
    if key in _X11_OVERRIDES:
        r, g, b = _X11_OVERRIDES[key]
        return (r / 255, g / 255, b / 255)
    from matplotlib import colors as mcolors

    hexv = mcolors.CSS4_COLORS.get(key)
    return mcolors.to_rgb(hexv) if hexv else None
