"""Paths: derivatives against finite differences, expressions against built-ins."""

from __future__ import annotations

import math

import numpy as np
import pytest

import platoon
from platoon import ConfigError

PATHS = [
    platoon.Circle(radius=1.6, center=(0.5, -0.3)),
    platoon.Ellipse(a=2.0, b=0.8, center=(1.0, 1.0), rotation=0.6),
    platoon.Lissajous(a=2.0, b=0.5),
    platoon.LissajousCurve(A=2.0, B=1.0, p=3, q=2, delta=0.4),
    platoon.Line(point=(1.0, 2.0), direction=(0.5, -1.0)),
    platoon.Line(point=(1.0, 2.0, 3.0), direction=(0.5, -1.0, 2.0)),
    platoon.Helix(radius=1.5, pitch=0.7, center=(0.0, 1.0, -1.0)),
    platoon.Lissajous3d(amplitude=(1.0, 1.5, 0.7), frequency=(3, 2, 7), phase=(0.7, 0.2, 0.0)),
    platoon.Expression(x="exp(-w^2/4)*cos(3*w)", y="sqrt(2 + sin(w))*w", z="log(3 + cos(w))"),
]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: f"{p.type}{p.dim}d")
def test_derivative_matches_central_differences(path):
    w = np.linspace(-7.0, 7.0, 801)
    h = 1e-6
    fd = (path.eval(w + h)[0] - path.eval(w - h)[0]) / (2 * h)
    df = path.eval(w)[1]
    assert df.shape == (w.size, path.dim)
    np.testing.assert_allclose(df, fd, atol=2e-7 * (1 + np.abs(df).max()))


@pytest.mark.parametrize("path", PATHS, ids=lambda p: f"{p.type}{p.dim}d")
def test_closed_paths_repeat_open_paths_do_not(path):
    w = np.linspace(-3.0, 3.0, 61)
    if path.period is None:
        assert path.type in ("line", "helix", "expression")
        assert np.abs(path.eval(w + 2 * math.pi)[0] - path.eval(w)[0]).max() > 1e-3
    else:
        np.testing.assert_allclose(path.eval(w + path.period)[0], path.eval(w)[0], atol=1e-12)


def test_builtin_positions_against_their_formulas():
    w = np.linspace(-4, 4, 97)
    s, c = np.sin(w), np.cos(w)
    f = platoon.Circle(radius=1.6, center=(0.5, -0.3)).eval(w)[0]
    np.testing.assert_allclose(f, np.column_stack([0.5 + 1.6 * c, -0.3 + 1.6 * s]), atol=1e-14)
    f = platoon.Lissajous(a=2.0, b=0.5).eval(w)[0]
    g = 1 + 0.5 * s**2
    np.testing.assert_allclose(f, np.column_stack([2 * c / g, 2 * s * c / g]), atol=1e-14)
    f = platoon.LissajousCurve(A=2.0, B=1.0, p=3, q=2, delta=0.4).eval(w)[0]
    np.testing.assert_allclose(
        f, np.column_stack([2 * np.sin(3 * w + 0.4), np.sin(2 * w)]), atol=1e-14
    )
    f = platoon.Helix(radius=1.5, pitch=0.7).eval(w)[0]
    np.testing.assert_allclose(
        f, np.column_stack([1.5 * c, 1.5 * s, 0.7 * w / (2 * np.pi)]), atol=1e-14
    )


@pytest.mark.parametrize(
    ("builtin", "expr"),
    [
        (platoon.Circle(radius=1.8, center=(1.0, -2.0)), platoon.Expression(x="1 + 1.8*cos(w)", y="-2 + 1.8*sin(w)", period=2 * math.pi)),
        (platoon.Lissajous(a=2.0, b=0.5), platoon.Expression(x="a*cos(w)/(1 + b*sin(w)^2)", y="a*sin(w)*cos(w)/(1 + b*sin(w)^2)", period=2 * math.pi, constants={"a": 2.0, "b": 0.5})),
        (platoon.Ellipse(a=2.0, b=0.8, rotation=0.6), platoon.Expression(x="cos(t0)*2*cos(w) - sin(t0)*0.8*sin(w)", y="sin(t0)*2*cos(w) + cos(t0)*0.8*sin(w)", period=2 * math.pi, constants={"t0": 0.6})),
        (platoon.Helix(radius=1.5, pitch=0.7), platoon.Expression(x="1.5*cos(w)", y="1.5*sin(w)", z="0.7*w/tau")),
        (platoon.Lissajous3d(amplitude=(1.0, 1.5, 0.7), frequency=(3, 2, 7), phase=(0.7, 0.2, 0.0)), platoon.Expression(x="cos(3*w + 0.7)", y="1.5*cos(2*w + 0.2)", z="0.7*cos(7*w)", period=2 * math.pi)),
    ],
    ids=lambda p: p.type,
)  # fmt: skip
def test_expressions_equal_the_builtin_they_spell(builtin, expr):
    w = np.linspace(-7, 7, 1001)
    fb, db = builtin.eval(w)
    fe, de = expr.eval(w)
    np.testing.assert_allclose(fe, fb, atol=1e-13)
    np.testing.assert_allclose(de, db, atol=1e-12)  # autodiff vs hand-written Rust
    assert expr.period == builtin.period


def test_explicit_derivatives_override_autodiff():
    auto = platoon.Expression(x="2*cos(w)", y="sin(w)^3")
    explicit = platoon.Expression(
        x="2*cos(w)", y="sin(w)^3", dx="-2*sin(w)", dy="3*sin(w)^2*cos(w)"
    )
    wrong = platoon.Expression(x="2*cos(w)", y="sin(w)^3", dy="0.5")
    w = np.linspace(-4, 4, 201)
    np.testing.assert_allclose(explicit.eval(w)[1], auto.eval(w)[1], atol=1e-14)
    assert np.all(wrong.eval(w)[1][:, 1] == 0.5)
    np.testing.assert_allclose(wrong.eval(w)[1][:, 0], auto.eval(w)[1][:, 0], atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "field", "position"),
    [
        ({"x": "cos(w", "y": "sin(w)"}, "path.x", 3),
        ({"x": "cos(w)", "y": "sin(w) + $"}, "path.y", 9),
        ({"x": "cos(w)", "y": "sin(w)", "dy": "2*"}, "path.dy", 2),
        ({"x": "cos(w)", "y": "sinn(w)"}, "path.y", 0),
        ({"x": "cos(w)", "y": "q*w"}, "path.y", 0),
    ],
)
def test_expression_errors_name_field_and_position(kwargs, field, position):
    with pytest.raises(ConfigError) as e:
        platoon.Expression(**kwargs)
    assert e.value.field == field
    assert f"position {position}" in str(e.value)


def test_unknown_name_suggests_a_constant():
    with pytest.raises(ConfigError, match="did you mean 'amp'"):
        platoon.Expression(x="ampl*cos(w)", y="sin(w)", constants={"amp": 2.0})
