"""Garbage into the core: always a ConfigError (or a valid result), never a Rust panic."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from platoon import ConfigError, _core

PATH_KEYS = [
    "type", "radius", "center", "a", "b", "rotation", "A", "B", "p", "q", "delta", "point",
    "direction", "pitch", "amplitude", "frequency", "phase", "x", "y", "z", "dx", "dy", "dz",
    "period", "constants", "bogus",
]  # fmt: skip
TYPES = [
    "circle",
    "ellipse",
    "lissajous",
    "lissajous_curve",
    "line",
    "helix",
    "lissajous3d",
    "expression",
    "nope",
]
EXPR_ALPHABET = "w+-*/^().,0123456789eE sincotaxplgqrbpi_$#"

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
values = st.one_of(
    floats,
    st.integers(-(10**20), 10**20),
    st.text(EXPR_ALPHABET, max_size=30),
    st.lists(floats, max_size=5),
    st.dictionaries(st.text("abcw", min_size=1, max_size=3), floats, max_size=3),
    st.none(),
    st.booleans(),
)


def _only_config_errors(fn):
    try:
        return fn()
    except ConfigError:
        return None
    except BaseException as e:  # a pyo3 PanicException is a BaseException
        raise AssertionError(f"{type(e).__name__}: {e}") from e


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(TYPES),
    fields=st.dictionaries(st.sampled_from(PATH_KEYS), values, max_size=8),
)
def test_path_specs_never_panic(kind, fields):
    spec = {**fields, "type": kind}
    path = _only_config_errors(lambda: _core.Path(spec))
    if path is not None:
        w = np.array([0.0, 1.0, -2.5, math.nan, math.inf, 1e300])
        pos, tan = path.eval(w)
        assert pos.shape == (6, path.dim) and tan.shape == (6, path.dim)


@settings(max_examples=600, deadline=None)
@given(st.text(EXPR_ALPHABET, max_size=40), st.text(EXPR_ALPHABET, max_size=40))
def test_expression_garbage_never_panics(x, y):
    _only_config_errors(lambda: _core.Path({"type": "expression", "x": x, "y": y}))


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(0, 4),
    dim=st.integers(1, 4),
    k=st.lists(floats, min_size=0, max_size=4),
    scalars=st.lists(floats, min_size=12, max_size=12),
    integrator=st.sampled_from(["euler", "rk4", "rk45"]),
    repulsion=st.sampled_from(["bounded", "paper", "hard"]),
    auto=st.booleans(),
)
def test_simulation_inputs_never_panic(n, dim, k, scalars, integrator, repulsion, auto):
    path = _core.Path({"type": "circle", "radius": 1.0})
    rng = np.random.default_rng(n * 7 + dim)
    x0 = rng.normal(size=(n, dim))
    w0 = rng.normal(size=n)
    if n and scalars[11] < 0:
        x0[0, 0] = scalars[10]
    dt, speed, kw, d, c, d_opt, r, r_top, big_r, amax, ws, _ = scalars

    def build():
        sim = _core.Simulation(
            path, x0, w0, w_star0=ws, dt=dt, integrator=integrator, k=np.array(k, dtype=float),
            speed=speed, kw=kw, D=d, C=None if auto else c, d_opt=d_opt, repulsion=repulsion,
            r=r, r_top=r_top, R=big_r, alpha_max=amax,
        )  # fmt: skip
        try:
            sim.advance(5, 1)
        except Exception as e:  # a run may legitimately go non-finite
            assert "non-finite" in str(e)
        return sim

    _only_config_errors(build)


def test_wrong_shapes_name_the_field():
    path = _core.Path({"type": "circle", "radius": 1.0})
    kw = dict(
        w_star0=0.0, dt=0.1, integrator="euler", k=np.array([3.0]), speed=1.0, kw=0.5, D=1.0,
        C=None, d_opt=0.5, repulsion="bounded", r=0.25, r_top=0.05, R=0.75,
    )  # fmt: skip
    for x0, w0, field in [
        (np.zeros((2, 3)), np.zeros(2), "robots.x"),
        (np.zeros((3, 2)), np.zeros(2), "robots.x"),
        (np.zeros(4), np.zeros(2), "robots.x"),
        (np.zeros((2, 2)), np.zeros((2, 1)), "robots.w"),
        (np.zeros((0, 2)), np.zeros(0), "robots"),
    ]:
        try:
            _core.Simulation(path, x0, w0, **kw)
        except ConfigError as e:
            assert e.field == field, (e.field, field)
        else:
            raise AssertionError(f"accepted {x0.shape} {w0.shape}")
