"""Hypothesis strategies for the fuzz suite: scenario TOML documents, path expressions and
Stage world files, each as a case for the worker (``files``, ``main``, ``mode``).

Scenarios start from valid documents (the built-ins and robot-mode seeds written here, which
cover every table and path type) and are mutated: keys dropped, unknown keys added, values of
other types and extreme values, tables of the wrong type, deep nesting, empty keys. They are
written by the small TOML writer below (tomllib only reads). Most cases keep runs small
(``steps`` <= 20, <= 50 robots, small lasers); a fraction keep the extreme sizes, which must
be refused quickly by a ConfigError.
"""

from __future__ import annotations

import base64
import datetime as dt
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from harness import Case
from hypothesis import strategies as st

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SCENARIO = "fuzz.toml"


def chance(draw: st.DrawFn, p: float) -> bool:
    """True with probability about ``p`` (hypothesis favours the ends of a range, so the
    window is drawn from its middle)."""
    return draw(st.integers(0, 9999)) in range(5000 - int(5000 * p), 5000 + int(5000 * p))


# --------------------------------------------------------------------------- a TOML writer


def _key(k: str) -> str:
    if re.fullmatch(r"[A-Za-z0-9_-]+", k):
        return k
    return _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04x}")
        elif 0xD800 <= o <= 0xDFFF:  # not a scalar value: TOML cannot hold it
            out.append("\\ufffd")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


class Deep:
    """``value`` nested ``depth`` times in arrays or inline tables ``{a = ...}``, written
    without recursion (a document 3000 deep is a case, not a problem of the writer)."""

    def __init__(self, value: Any, depth: int, kind: str) -> None:
        self.value, self.depth, self.kind = value, depth, kind

    def toml(self) -> str:
        open_, close = ("[", "]") if self.kind == "list" else ("{ a = ", " }")
        return open_ * self.depth + toml_value(self.value) + close * self.depth


def toml_value(v: Any) -> str:
    """``v`` as a TOML value, on one line (tables inline)."""
    if isinstance(v, Deep):
        return v.toml()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__}")


def dump(doc: dict[str, Any]) -> str:
    """A TOML document: top-level values first, then one ``[table]`` per table."""
    lines = [f"{_key(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{_key(k)}]"]
            lines += [f"{_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- seeds

SPACING = {"d_opt_deg": 30, "r_deg": 15, "r_top_deg": 5}
CIRCLE = {"type": "circle", "radius": 1.8}


def _builtins() -> list[dict[str, Any]]:
    root = resources.files("platoon") / "scenarios"
    docs = []
    for p in sorted(root.iterdir(), key=lambda p: p.name):
        if p.name.endswith(".toml"):
            docs.append(tomllib.loads(p.read_text("utf-8")))
    return docs


def _seeds() -> list[tuple[dict[str, Any], dict[str, dict[str, str]]]]:
    """Valid documents (with the files they need): the built-ins, every path type, and the
    robot mode with every table."""
    small = {"steps": 10, "dt": 0.1}
    docs: list[dict[str, Any]] = _builtins()
    docs += [
        {"name": "ellipse", **small, "path": {"type": "ellipse", "a": 2.0, "b": 1.0,
         "center": [0.5, 0.0], "rotation_deg": 30}, "spacing": SPACING,
         "robots": {"count": 4, "seed": 1, "layout": "random", "box": [[-3, 3], [-3, 3]]}},
        {"name": "lc", **small, "integrator": "rk4", "path": {"type": "lissajous_curve",
         "A": 2.0, "B": 1.5, "p": 1, "q": 2, "delta_deg": 90}, "spacing": SPACING,
         "robots": {"count": 3, "spread": "random", "w_range": [-1.0, 1.0]}},
        {"name": "line", **small, "record_every": 3, "path": {"type": "line",
         "point": [0.0, 0.0], "direction": [1.0, 0.5]}, "control": {"k": [3.0, 2.0],
         "repulsion": "paper", "alpha_max": 8.0, "C": 0.5}, "spacing": {**SPACING, "R_deg": 50},
         "target": {"w0_deg": 10}, "robots": {"count": 5}},
        {"name": "line3", **small, "path": {"type": "line", "point": [0.0, 0.0, 1.0],
         "direction": [0.0, 1.0, 1.0]}, "spacing": SPACING,
         "robots": {"x": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], "w": [0.0, 0.6]}},
        {"name": "helix", **small, "path": {"type": "helix", "radius": 1.0, "pitch": 0.5,
         "center": [0, 0, 0]}, "spacing": SPACING, "robots": {"count": 3, "seed": 2}},
        {"name": "l3d", **small, "path": {"type": "lissajous3d", "amplitude": [1.0, 2.0, 0.5],
         "frequency": [1, 2, 3], "phase": [0.0, 0.5, 1.0]}, "spacing": SPACING,
         "robots": {"count": 3}},
        {"name": "dp54", **small, "integrator": "dp54", "rtol": 1e-6, "atol": 1e-9,
         "dt_min": 1e-6, "dt_max": 0.2, "path": CIRCLE, "control": {"repulsion": "paper",
         "alpha_max": math.inf}, "spacing": SPACING, "robots": {"count": 4, "seed": 3}},
        {"name": "equal", **small, "integrator": "rk4", "path": CIRCLE,
         "control": {"C": "equal", "C_anchor": 0.5}, "spacing": SPACING,
         "robots": {"count": 5, "spread": "random", "seed": 1}},
    ]  # fmt: skip
    robot = {"name": "robots", "steps": 10, "dt": 0.1, "path": CIRCLE, "spacing": SPACING}
    laser = {
        "fov_deg": 90,
        "samples": 31,
        "range_min": 0.0,
        "range_max": 10.0,
        "noise_std": 0.01,
        "seed": 3,
        "mount": [0.05, 0.0, 0.0],
        "record_scan_every": 1,
    }
    obstacles = [
        {"type": "box", "center": [4.0, 4.0], "half_extents": [0.25, 0.25], "angle": 0.3},
        {"type": "disc", "center": [-4.0, 4.0], "radius": 0.3},
        {"type": "polygon", "points": [[5, -5], [6, -5], [6, -4], [5.5, -4.5], [5, -4]]},
        {"type": "convex", "points": [[-6, -6], [-5, -6], [-5.5, -5]]},
        {"type": "polyline", "points": [[7, 7], [8, 7], [8, 8]], "closed": True},
    ]
    docs += [
        {**robot, "robots": {"x": [[-2.0, -2.0], [-3.5, 4.0], [2.0, 3.75]],
         "w": [0.5, 1.0, 1.5]}, "robot": {"controller": "turn_then_go"}},
        {**robot, "record_every": 2, "robots": {"count": 4},
         "robot": {"controller": {"type": "smooth", "speed": 0.3, "k_rho": 4.0, "k_alpha": 2.0,
                   "cos_power": 2.0, "arrive_tolerance": 0.1, "stop_range": 0.4,
                   "slow_range": 0.6, "wait": 1.0},
                   "body": {"type": "disc", "radius": 0.1}, "control_period": 0.05,
                   "limits": {"v_min": -0.1, "v_max": 0.6, "omega_max": 1.5, "accel_max": 2.0,
                              "alpha_max": 4.0, "jerk_max": math.inf},
                   "odometry": {"std_v": 0.01, "std_omega": 0.02, "seed": 7}, "stall": False,
                   "theta": [0.0, 0.5, 1.0, 1.5]},
         "orchestration": {"mode": "goal_barrier", "feedback": "measured"},
         "laser": laser, "world": {"obstacles": obstacles}},
        {**robot, "robots": {"count": 3, "layout": "random", "seed": 5},
         "robot": {"controller": {"type": "field", "heading_gain": 2.0, "speed_gain": 1.0,
                                  "feedforward": True, "stop_range": 0.2},
                   "body": {"type": "box", "size": [0.2, 0.15]}},
         "orchestration": {"mode": "continuous", "feedback": "planned"},
         "laser": {"enabled": False}},
        {**robot, "robots": {"w": [0.5, 1.0, 1.5]}, "world": {"stage": "simulationWorld.world"},
         "laser": {"samples": 61}},
        {**robot, "robots": {"w": [0.5, 1.0]}, "world": {"stage": "simple.world",
         "obstacles": obstacles[:2]}, "laser": {"samples": 45, "fov_deg": 120}},
    ]  # fmt: skip
    world_files = {
        "simulationWorld.world": {"copy": "tests/data/reference/simulationWorld.world"},
        "simple.world": {"copy": "tests/data/reference/simple.world"},
    }
    return [(d, world_files if "world" in d else {}) for d in docs]


SEEDS = _seeds()

# --------------------------------------------------------------------------- values

HUGE_INTS = [2**31 - 1, 2**31, 2**32, 2**53 + 1, 2**63 - 1, 2**64, 10**8, 10**12, 10**30]
INTS = [0, -1, 1, 2, 3, 20, -(2**63), *HUGE_INTS]
FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0, 1e-300, 0.5, 1.8,
          3.0, -2.5, 1e16]  # fmt: skip
WORDS = ["", "x", "auto", "euler", "rk4", "circle", "expression", "box", "disc", "polygon",
         "turn_then_go", "smooth", "field", "goal_barrier", "continuous", "planned",
         "measured", "random", "on_path", "even", "bounded", "paper", "unicycle", "missing.world",
         "simulationWorld.world", "sqrt(w)", "sin(w)", "é∞", "nan", "\x00", "../" * 5]  # fmt: skip
DATES = [dt.date(1979, 5, 27), dt.time(7, 32), dt.datetime(1979, 5, 27, 7, 32)]

scalars = st.one_of(
    st.sampled_from(INTS),
    st.integers(-(2**70), 2**70),
    st.sampled_from(FLOATS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(WORDS),
    st.text(max_size=12),
    st.just("a" * 10_000),
    st.booleans(),
    st.sampled_from(DATES),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(
            st.sampled_from(["type", "x", "", "a", "size", "radius"]), inner, max_size=3
        ),
    ),
    max_leaves=8,
)

# --------------------------------------------------------------------------- the schema

OBSTACLE_KEYS = ["type", "center", "half_extents", "angle", "radius", "points", "closed"]
SCHEMA: dict[str, list[str]] = {
    "": ["name", "description", "steps", "dt", "integrator", "record_every", "rtol", "atol",
         "dt_min", "dt_max"],
    "control": ["k", "speed", "kw", "D", "C", "C_anchor", "repulsion", "alpha_max"],
    "spacing": ["d_opt", "r", "r_top", "R", "d_opt_deg", "r_deg", "r_top_deg", "R_deg"],
    "target": ["w0", "w0_deg", "mode", "estimation"],
    "target.estimation": ["gain", "informed", "graph", "w_radius", "w_radius_deg", "distance",
                          "delay", "drop", "seed", "w_hat0"],
    "robots": ["x", "w", "count", "seed", "layout", "spread", "w_range", "box"],
    "robot": ["model", "controller", "body", "limits", "control_period", "odometry", "stall",
              "theta", "params"],
    "robot.controller": ["type", "angle_tolerance", "turn_rate", "speed", "arrive_tolerance",
                         "stop_range", "wait", "k_rho", "k_alpha", "cos_power", "slow_range",
                         "heading_gain", "speed_gain", "feedforward"],
    "robot.body": ["type", "size", "radius"],
    "robot.limits": ["v_min", "v_max", "omega_max", "accel_max", "alpha_max", "jerk_max"],
    "robot.odometry": ["std_v", "std_omega", "seed"],
    "orchestration": ["mode", "feedback"],
    "laser": ["enabled", "fov", "fov_deg", "samples", "range_min", "range_max", "noise_std",
              "seed", "mount", "record_scan_every"],
    "world": ["stage", "obstacles", "laser"],
}  # fmt: skip
PATH_FIELDS: dict[str, list[str]] = {
    "circle": ["radius", "center"],
    "ellipse": ["a", "b", "center", "rotation", "rotation_deg"],
    "lissajous": ["a", "b", "center"],
    "lissajous_curve": ["A", "B", "p", "q", "delta", "delta_deg", "center"],
    "line": ["point", "direction"],
    "helix": ["radius", "pitch", "center"],
    "lissajous3d": ["amplitude", "frequency", "phase", "center"],
    "expression": ["x", "y", "z", "dx", "dy", "dz", "period", "constants"],
}
TABLES = ["path", "control", "spacing", "target", "robots", "robot", "orchestration", "laser",
          "world"]  # fmt: skip

#: Plausible values per key, so that a mutation often reaches the checks past the types.
PLAUSIBLE: dict[str, list[Any]] = {
    "type": [*PATH_FIELDS, "box", "disc", "convex", "polygon", "polyline", "turn_then_go",
             "smooth", "field", "nope"],
    "center": [[0.0, 0.0], [0.0, 0.0, 0.0], [1e308, 1e308], [math.nan, 0.0], []],
    "size": [[0.15, 0.15], [0.0, 0.15], [-1.0, 1.0], [1e308, 1e308], [0.1]],
    "points": [[[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 1]], [], [[0, 0], [0, 0], [0, 0]],
               [[0, 0], [2, 2], [2, 0], [0, 2]], [[1e308, 0], [0, 1e308], [-1e308, 0]]],
    "x": [[[0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [], [[math.nan, 0.0]], "sqrt(w)", "w"],
    "w": [[0.0], [0.0, 0.0], [], [math.inf], [1e308, -1e308]],
    "box": [[[-1, 1], [-1, 1]], [[1, -1], [0, 1]], [[-1e308, 1e308], [0, 1]]],
    "w_range": [[-1.0, 1.0], [1.0, -1.0], [-1e308, 1e308], [0.0, 0.0]],
    "theta": [[0.0], [0.0, 0.0, 0.0], [math.nan, 0.0, 0.0]],
    "mount": [[0.0, 0.0, 0.0], [math.nan, 0.0, 0.0], [0.0]],
    "k": [[3.0, 2.0], [3.0], [], [0.0, 1.0], 30.0],
    "constants": [{"a": 1.0}, {"w": 1.0}, {"sin": 2.0}, {"": 1.0}, {"a": math.nan}, {"pi": 3}],
    "mode": ["goal_barrier", "continuous", "shared", "estimated"],
    "graph": ["w", "space", "line", "ring", "complete", [[0, 1]], [[0, 9]], [[0]]],
    "informed": ["all", 1, [0], [0, 0], 99],
    "w_hat0": ["own", "target", [0.0], [1e308, -1e308, 0.0]],
    "drop": [0.0, 0.5, 1.0],
    "integrator": ["euler", "rk4", "dp54", "RK4", ""],
    "C": ["auto", "equal", 0.5, 0.0, -1.0, math.inf],
    "C_anchor": [0.5, 0.0, -1.0, math.nan, "auto"],
    "alpha_max": [8.0, math.inf, 0.0, -1.0, math.nan],
    "rtol": [1e-6, 1e-15, 0.0, -1.0, math.nan, 1.0],
    "atol": [1e-9, 0.0, math.inf],
    "dt_min": [1e-6, 0.0, 1.0, -1.0],
    "dt_max": [0.5, 1e-7, 0.0, math.inf],
}  # fmt: skip


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path in a document (dict keys and list indexes) to 6 levels, outermost
    first."""
    out: list[tuple[Any, ...]] = []
    if len(prefix) >= 6:
        return out
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:6]):
            out.append((*prefix, i))
            out += _paths(v, (*prefix, i))
    return out


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def _nest(value: Any, depth: int, kind: str) -> Any:
    if isinstance(value, Deep):
        return Deep(value.value, value.depth + depth, value.kind)
    return Deep(value, depth, kind)


def _table_at(doc: dict[str, Any], name: str) -> dict[str, Any] | None:
    """The (sub)table ``name`` (dotted), created where missing; None where a non-table is."""
    node: Any = doc
    for part in name.split(".") if name else []:
        if part not in node:
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            return None
    return node


@st.composite
def mutation(draw: st.DrawFn, doc: dict[str, Any]) -> None:
    """One mutation of ``doc``, in place."""
    doc.update(_copy(doc))  # values drawn before may be shared (sampled_from): unshare them
    kind = draw(
        st.sampled_from(
            ["drop", "replace", "replace", "set", "set", "set", "unknown", "retable", "nest",
             "path", "obstacles", "controller", "robot_mode", "empty_key"]
        )
    )  # fmt: skip
    paths = _paths(doc)
    if kind in ("drop", "replace", "nest") and paths:
        path = draw(st.sampled_from(paths))
        parent = _get(doc, path[:-1])
        if kind == "drop":
            del parent[path[-1]]
        elif kind == "replace":
            parent[path[-1]] = draw(values)
        else:
            deep = chance(draw, 0.1)
            depth = draw(st.sampled_from([500, 1000, 3000]) if deep else st.integers(1, 60))
            kind2 = draw(st.sampled_from(["list", "table"]))
            parent[path[-1]] = _nest(parent[path[-1]], depth, kind2)
    elif kind == "set":
        table = draw(st.sampled_from(list(SCHEMA)))
        key = draw(st.sampled_from(SCHEMA[table]))
        node = _table_at(doc, table)
        if node is not None:
            node[key] = draw(st.one_of(values, st.sampled_from(PLAUSIBLE.get(key, [None]))))
            if node[key] is None:
                node[key] = draw(scalars)
    elif kind == "unknown":
        candidates = [()] + [p for p in paths if isinstance(_get(doc, p), dict)]
        node = _get(doc, draw(st.sampled_from(candidates)))
        known = [k for ks in SCHEMA.values() for k in ks]
        key = draw(
            st.one_of(
                st.text(max_size=8),
                st.sampled_from(known).map(lambda k: k[:-1] + "x" if k else "x"),
                st.sampled_from(known).map(lambda k: k + "_deg"),
                st.sampled_from(["bogus", "Steps", "stpes", "params", "é", "a.b", " "]),
                st.just("k" * 5000),
            )
        )
        node[key] = draw(values)
    elif kind == "retable":
        table = draw(st.sampled_from(TABLES))
        doc[table] = draw(
            st.one_of(st.sampled_from([1, 1.5, "x", True, [], [1], [1.0, 2.0], [{}]]), values)
        )
    elif kind == "path":
        ptype = draw(st.sampled_from([*PATH_FIELDS, "nope", ""]))
        names = PATH_FIELDS.get(ptype, ["radius"])
        chosen = draw(st.lists(st.sampled_from(names), unique=True, max_size=len(names)))
        table: dict[str, Any] = {"type": ptype}
        for name in chosen:
            table[name] = draw(st.one_of(_path_value(name), values))
        doc["path"] = table
    elif kind == "obstacles":
        world = _table_at(doc, "world")
        if world is not None:
            world["obstacles"] = draw(st.lists(_obstacle(), max_size=4))
    elif kind == "controller":
        robot = _table_at(doc, "robot")
        if robot is not None:
            ctype = draw(st.sampled_from(["turn_then_go", "smooth", "field", "nope"]))
            params = draw(
                st.dictionaries(st.sampled_from(SCHEMA["robot.controller"][1:]),
                                st.one_of(st.sampled_from(FLOATS), values), max_size=4)
            )  # fmt: skip
            robot["controller"] = {"type": ctype, **params}
    elif kind == "robot_mode":
        table = draw(st.sampled_from(["robot", "orchestration", "laser", "world"]))
        doc.setdefault(table, {})
    elif kind == "empty_key":
        candidates = [()] + [p for p in paths if isinstance(_get(doc, p), dict)]
        _get(doc, draw(st.sampled_from(candidates)))[""] = draw(values)


def _path_value(name: str) -> st.SearchStrategy[Any]:
    if name in ("x", "y", "z", "dx", "dy", "dz"):
        return expressions()
    if name in ("center", "point", "direction", "amplitude", "phase"):
        return st.lists(st.sampled_from([*FLOATS, 1, 2]), min_size=1, max_size=4)
    if name == "frequency":
        return st.lists(st.sampled_from(INTS), min_size=1, max_size=4)
    if name == "constants":
        return st.dictionaries(st.sampled_from(["a", "b", "w", "pi", "sin", "", "c1"]),
                               st.sampled_from(FLOATS + INTS), max_size=3)  # fmt: skip
    return st.sampled_from(FLOATS + INTS)


@st.composite
def _obstacle(draw: st.DrawFn) -> Any:
    otype = draw(st.sampled_from(["box", "disc", "convex", "polygon", "polyline", "nope"]))
    base: dict[str, Any] = {
        "box": {"center": [2.0, 2.0], "half_extents": [0.2, 0.3], "angle": 0.0},
        "disc": {"center": [-2.0, 2.0], "radius": 0.3},
        "polyline": {"points": [[0.0, 5.0], [1.0, 5.0]], "closed": False},
    }.get(otype, {"points": [[3.0, 3.0], [4.0, 3.0], [3.5, 4.0]]})
    table = {"type": otype, **base}
    for _ in range(draw(st.integers(0, 2))):
        key = draw(st.sampled_from(OBSTACLE_KEYS))
        table[key] = draw(st.one_of(st.sampled_from(PLAUSIBLE.get(key, FLOATS)), values))
    if draw(st.booleans()) and table:
        del table[draw(st.sampled_from(sorted(table)))]
    return draw(st.one_of(st.just(table), st.just(table), values))


def _clamp(doc: dict[str, Any]) -> None:
    """Keeps a run small: steps <= 20, <= 50 robots, <= 64 laser beams, few recorded scans."""
    if isinstance(doc.get("steps"), int) and not isinstance(doc["steps"], bool):
        doc["steps"] = max(min(doc["steps"], 20), -5)
    robots = doc.get("robots")
    if isinstance(robots, dict) and isinstance(robots.get("count"), int):
        robots["count"] = min(robots["count"], 50)
    laser = doc.get("laser")
    if isinstance(laser, dict) and isinstance(laser.get("samples"), int):
        laser["samples"] = min(laser["samples"], 64)
    if laser is None and ("robot" in doc or "world" in doc or "orchestration" in doc):
        doc["laser"] = {"samples": 32}  # not the default 1081 beams
    elif isinstance(laser, dict) and "samples" not in laser:
        laser["samples"] = 32


@st.composite
def _text_damage(draw: st.DrawFn, text: str) -> str:
    """Malformed TOML: a few characters cut or put in."""
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(text)))
        if draw(st.booleans()):
            text = text[:i] + text[i + draw(st.integers(1, 5)) :]
        else:
            text = (
                text[:i]
                + draw(st.sampled_from([*list("[]{}=\"'#\n.,\\"), "[[", "\x00"]))
                + text[i:]
            )
    return text


@st.composite
def scenario_cases(draw: st.DrawFn) -> Case:
    """A scenario TOML document, mutated from a valid one, as a worker case."""
    doc, files = draw(st.sampled_from(SEEDS))
    doc = _copy(doc)
    for _ in range(draw(st.integers(0, 4))):
        draw(mutation(doc))
    huge = chance(draw, 0.1)  # keep the extreme sizes in a tenth of the cases
    if not huge:
        doc = _copy(doc)
        _clamp(doc)
    try:
        text = dump(doc)
    except TypeError:  # a None left in
        text = dump({k: v for k, v in doc.items() if v is not None})
    if chance(draw, 0.04):
        text = draw(_text_damage(text))
    return Case(mode="scenario", main=SCENARIO, files={SCENARIO: {"text": text}, **files})


# --------------------------------------------------------------------------- expressions

FUNCTIONS = ["sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log",
             "ln", "sqrt", "abs"]  # fmt: skip
NUMBERS = ["0", "1", "2", "2.5", ".5", "5.", "1e308", "1e-308", "1e999", "1e", "0x10", "1_000",
           "00", "3.14159", "-1", "1e+3", "9" * 40]  # fmt: skip
TOKENS = [*FUNCTIONS, *NUMBERS, "w", "w", "w", "pi", "tau", "a", "b", "+", "-", "*", "/", "^",
          "(", "(", ")", ")", ",", " ", "**", "e", "W", "sinn", "atan2", "$", "#", "é", "[",
          "]", "=", ";", "\t", "π"]  # fmt: skip


@st.composite
def expressions(draw: st.DrawFn, names: tuple[str, ...] = ("a", "b")) -> str:
    """An expression string: mostly well formed over ``w``, numbers, ``pi``, ``tau``, the
    constants ``names`` and the functions; else soups of the grammar's tokens, unknown and
    long names, deep parentheses, any text."""
    unknown = st.one_of(
        st.text("abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12),
        st.sampled_from([100, 2000, 40_000]).map(lambda n: "q" * n),
    )
    leaves = ["w", "w", "pi", "tau", "0", "1", "2", "2.5", ".5", "1e308", "1e-308", *names]
    leaf = st.sampled_from(leaves)
    if chance(draw, 0.1):
        leaf = st.one_of(leaf, unknown)

    def grow(inner: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
        return st.one_of(
            st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "^"]), inner).map(
                lambda t: f"({t[0]} {t[1]} {t[2]})"
            ),
            st.tuples(st.sampled_from(FUNCTIONS), inner).map(lambda t: f"{t[0]}({t[1]})"),
            inner.map(lambda e: f"-{e}"),
        )

    if not chance(draw, 0.3):
        return draw(st.recursive(leaf, grow, max_leaves=10))
    return draw(
        st.one_of(
            st.lists(st.sampled_from(TOKENS), max_size=30).map("".join),
            st.sampled_from([10, 300, 5000]).map(lambda n: "(" * n + "w" + ")" * n),
            st.text(max_size=20),
            unknown,
        )
    )


@st.composite
def expression_cases(draw: st.DrawFn) -> Case:
    """A small scenario on an expression path, as a worker case."""
    dim3 = chance(draw, 0.15)
    constants: Any = {"a": 2.0, "b": 0.5}
    if chance(draw, 0.2):  # odd names and values
        constants = draw(
            st.dictionaries(
                st.one_of(st.sampled_from(["a", "b", "w", "pi", "sin", "", "a b", "1a", "é"]),
                          st.text(max_size=6)),
                st.one_of(st.sampled_from(FLOATS + INTS), values),
                max_size=3,
            )
        )  # fmt: skip
    names = tuple(k for k in constants if isinstance(k, str)) if chance(draw, 0.9) else ()
    path: dict[str, Any] = {"type": "expression"}
    for coord in ("x", "y", "z") if dim3 else ("x", "y"):
        path[coord] = draw(expressions(names))
    for d in ("dx", "dy", "dz") if dim3 else ("dx", "dy"):
        if chance(draw, 0.15):
            path[d] = draw(expressions(names))
    if chance(draw, 0.5):
        path["period"] = draw(
            st.sampled_from([2 * math.pi, 2 * math.pi, math.pi, 0.0, -1.0, math.nan, math.inf,
                             1e308, 5e-324, 1, 2**64])
        )  # fmt: skip
    if names or chance(draw, 0.3):
        path["constants"] = constants
    robots: dict[str, Any] = draw(
        st.sampled_from(
            [{"count": 3}, {"count": 1}, {"count": 5, "spread": "random", "seed": 4},
             {"count": 3, "layout": "random"}, {"count": 2, "w_range": [-1.0, 1.0]},
             {"x": [[0.0, 0.0, 0.0][: 3 if dim3 else 2]] * 2, "w": [0.0, 0.5]}]
        )
    )  # fmt: skip
    doc: dict[str, Any] = {
        "name": "expr",
        "steps": draw(st.integers(1, 20)),
        "dt": draw(st.sampled_from([0.05, 0.1, 0.5])),
        "integrator": draw(st.sampled_from(["euler", "rk4"])),
        "path": path,
        "spacing": SPACING,
        "robots": robots,
    }
    doc = _copy(doc)  # the tables above are shared: mutate a copy
    if not dim3 and chance(draw, 0.2):
        doc["robot"] = {"controller": draw(st.sampled_from(["turn_then_go", "smooth"]))}
        doc["laser"] = {"samples": 16}
    if chance(draw, 0.1):
        draw(mutation(doc))
    return Case(mode="scenario", main=SCENARIO, files={SCENARIO: {"text": dump(doc)}})


# --------------------------------------------------------------------------- Stage worlds

STAGE_DATA = HERE / "data" / "stage"


def _read(rel: str) -> str:
    return (ROOT / rel).read_text("utf-8")


def _world_seeds() -> list[tuple[str, dict[str, dict[str, str]]]]:
    """(main file, files) of every seed world, with what each includes and shows."""
    cave_png = {"copy": "tests/data/reference/cave.png"}
    fuzz = "tests/fuzz/data/stage/"
    pioneer = {n: {"text": _read(fuzz + n)} for n in ("pioneer.inc", "map.inc", "sick.inc")}
    cave = re.sub(r'bitmap "[^"]*"', 'bitmap "cave.png"', _read("tests/data/stage/cave.world"))
    return [
        ("cave.world", {"cave.world": {"text": cave}, "cave.png": cave_png}),
        ("inherit.world", {"inherit.world": {"text": _read("tests/data/stage/inherit.world")},
                           "robots.inc": {"text": _read("tests/data/stage/robots.inc")}}),
        ("simple.world", {"simple.world": {"text": _read("tests/data/reference/simple.world")}}),
        ("simulationWorld.world", {"simulationWorld.world": {
            "text": _read("tests/data/reference/simulationWorld.world")}}),
        ("roomba.world", {"roomba.world": {"text": _read(fuzz + "roomba.world")},
                          "irobot.inc": {"text": _read(fuzz + "irobot.inc")},
                          "map.inc": pioneer["map.inc"],
                          "bitmaps/cave.png": {"copy": fuzz + "bitmaps/cave.png"}}),
        ("sensor_noise_module_demo.world", {
            "sensor_noise_module_demo.world": {"text": _read(fuzz + "sensor_noise_module_demo.world")},
            **pioneer, "bitmaps/cave.png": {"copy": fuzz + "bitmaps/cave.png"}}),
    ]  # fmt: skip


WORLD_SEEDS = _world_seeds()
TOKEN = re.compile(r'"(?:[^"\\\n]|\\.)*"?|#[^\n]*|[()\[\]]|[^\s()\[\]"#]+|\s+')
NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
STAGE_NUMBERS = ["1e308", "-1e308", "nan", "inf", "-inf", "-1", "0", "-0", "1e999", "1e-320",
                 "99999999999999999999", "2147483648", "1e12", "0.0001", "3", "1e", "--1", "0x10"]  # fmt: skip
_CAVE = (ROOT / "tests/data/reference/cave.png").read_bytes()
JUNK: dict[str, bytes] = {
    "empty.png": b"",
    "text.png": b"not an image\n",
    "half.png": _CAVE[: len(_CAVE) // 2],
    "header.png": _CAVE[:33],
    "huge.pgm": b"P5\n100000 100000\n255\n",
    "tiny.pgm": b"P5\n2 2\n255\n\x00\xff\xff\x00",
    "wide.pgm": b"P5\n1000000 1\n255\n" + b"\x00" * 1000,
}
STAGE_LINES = [
    "interval_sim {n}", "resolution {n}", "threads {n}", "speedup {n}", "quit_time {n}",
    'include "missing.inc"', 'include "{self}"', 'include ""', 'include "/"',
    'bitmap "{junk}"', 'floorplan( bitmap "{junk}" size [ {n} {n} 1 ] )',
    'floorplan( bitmap "missing.png" size [ 4 4 1 ] )',
    "model( pose [ {n} {n} 0 {n} ] size [ {n} {n} {n} ] )",
    "position( pose [ {n} 0 0 0 ] size [ 0.2 0.2 0.2 ] drive \"diff\" ranger( sensor( "
    "range [ 0 {n} ] fov {n} samples {n} ) ) )",
    "define a a ( )", "define b c ( size [ 1 1 1 ] ) define c b ( ) b( )",
    "define {long} model ( ) {long}( )", "window( size [ {n} {n} ] scale {n} )",
    "block( points {n} point[0] [ 0 0 ] point[1] [ 1 0 ] point[2] [ {n} {n} ] z [ 0 1 ] )",
    "model( block( points 3 point[0] [0 0] point[1] [1 0] point[2] [0 {n}] z [0 1] ) )",
    "model( block( points 200000 ) )", 'model( color "{long}" )', 'model( color "nope" )',
    "model( origin [ {n} {n} 0 0 ] obstacle_return {n} ranger_return {n} )",
    "position( name \"r{n}\" pose [ 1 1 0 0 ] localization \"gps\" )",
]  # fmt: skip


@st.composite
def _world_text(draw: st.DrawFn, text: str, main: str) -> tuple[str, set[str]]:
    """A mutated world file, and the junk files it names."""
    tokens = TOKEN.findall(text)
    junk: set[str] = set()

    def fill(template: str) -> str:
        out = template
        while "{n}" in out:
            out = out.replace("{n}", draw(st.sampled_from(STAGE_NUMBERS)), 1)
        if "{junk}" in out:
            name = draw(st.sampled_from(sorted(JUNK)))
            junk.add(name)
            out = out.replace("{junk}", name)
        out = out.replace("{self}", main)
        return out.replace("{long}", "m" * draw(st.sampled_from([40, 5000, 100_000])))

    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["number", "number", "number", "line", "line", "line",
                                   "string", "delete", "duplicate", "bracket", "nest",
                                   "truncate"]))  # fmt: skip
        solid = [i for i, t in enumerate(tokens) if not t.isspace()]
        if not solid:
            tokens.append(fill(draw(st.sampled_from(STAGE_LINES))))
            continue
        i = draw(st.sampled_from(solid))
        if op == "delete":
            tokens[i] = ""
        elif op == "duplicate":
            tokens.insert(i, tokens[i] + " ")
        elif op == "number":
            numbers = [j for j in solid if NUMBER.fullmatch(tokens[j])]
            if numbers:
                tokens[draw(st.sampled_from(numbers))] = draw(st.sampled_from(STAGE_NUMBERS))
        elif op == "string":
            strings = [j for j in solid if tokens[j].startswith('"')]
            if strings:
                j = draw(st.sampled_from(strings))
                new = draw(st.sampled_from(['""', '"missing.png"', '"{junk}"', '"' + "s" * 5000
                                            + '"', '"\\"', '"a\\"b"', '"{self}"', '"/"']))  # fmt: skip
                tokens[j] = fill(new)
        elif op == "bracket":
            tokens.insert(i, draw(st.sampled_from(["(", ")", "[", "]", "((", "))"])))
        elif op in ("line", "nest"):
            # between statements mostly (after a line break), anywhere else sometimes
            breaks = [j + 1 for j, t in enumerate(tokens) if "\n" in t and t.isspace()]
            if breaks and not chance(draw, 0.1):
                i = draw(st.sampled_from(breaks))
            if op == "line":
                tokens.insert(i, fill(draw(st.sampled_from(STAGE_LINES))) + "\n")
            else:
                n = draw(st.sampled_from([10, 200, 3000]))
                tokens.insert(i, "model( " * n + ")" * n + "\n")
        elif op == "truncate":
            tokens = tokens[:i]
    return "".join(tokens), junk


@st.composite
def stage_cases(draw: st.DrawFn) -> Case:
    """A mutated Stage world, loaded on its own and as a robot-mode scenario's world."""
    main, files = draw(st.sampled_from(WORLD_SEEDS))
    files = dict(files)
    text, junk = draw(_world_text(files[main]["text"], main))
    files[main] = {"text": text}
    incs = [n for n in files if n.endswith(".inc")]
    if incs and chance(draw, 0.25):
        inc = draw(st.sampled_from(incs))
        inc_text, junk2 = draw(_world_text(files[inc]["text"], inc))
        files[inc] = {"text": inc_text}
        junk |= junk2
    for name in junk:
        files[name] = {"b64": base64.b64encode(JUNK[name]).decode()}
    extra = draw(
        st.sampled_from(["", "[laser]\nsamples = 16\n", "[robot]\ncontrol_period = 0.1\n",
                         "[laser]\nenabled = false\n", '[robot]\ncontroller = "smooth"\n'])
    )  # fmt: skip
    strict = chance(draw, 0.3)  # also read as Stage itself would (load_world(strict=True))
    return Case(mode="stage", main=main, files=files, scenario_extra=extra, steps=5, strict=strict)


__all__ = ["dump", "expression_cases", "scenario_cases", "stage_cases", "toml_value"]
