"""Sweeps: descriptions and plans, rows against direct batch runs, resume, failures, CLI."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import platoon
from platoon import ConfigError
from platoon.batch import SUMMARY_FIELDS
from platoon.cli import main
from platoon.properties import PROPERTY_FIELDS
from platoon.sweeps import (
    Keep,
    Sweep,
    load_arrays,
    load_sweep,
    read_failed,
    read_manifest,
    read_table,
)

ROOT = Path(__file__).resolve().parents[1]


def _bits(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def _rows_equal(a, b) -> None:
    """Two tables equal column by column, bit for bit (NaN included)."""
    assert a.column_names == b.column_names
    for name in a.column_names:
        x, y = a.column(name).to_numpy(), b.column(name).to_numpy()
        np.testing.assert_array_equal(_bits(x), _bits(y), err_msg=name)


def _scenario(base, params: dict) -> platoon.Scenario:
    """One rollout's scenario built by hand from its parameters (the truth a sweep's row is
    compared with)."""
    sc = base
    for key, v in params.items():
        table, name = key.split(".")
        if name.endswith("_deg"):
            name, v = name[:-4], math.radians(v)
        if table == "robots":
            sc = sc.with_(robots=dataclasses.replace(sc.robots, **{name: v}))
        else:
            sc = sc.with_(**{table: dataclasses.replace(getattr(sc, table), **{name: v})})
    return sc


# --------------------------------------------------------------------------- descriptions


def test_axes_kinds_and_the_grid_size():
    sw = Sweep(
        base="reference-circle-3",
        axes={
            "control.kw": {"linspace": [0.2, 2.0, 5]},
            "spacing.d_opt_deg": [20, 30],
            "control.D": {"geomspace": [0.25, 4.0, 3]},
        },
    )
    plan = sw.plan()
    assert plan.rollouts == 5 * 2 * 3 and plan.sizes == (5, 2, 3)
    p = plan.params(0, plan.rollouts)
    np.testing.assert_array_equal(np.unique(p["control.kw"]), np.linspace(0.2, 2.0, 5))
    np.testing.assert_array_equal(np.unique(p["control.D"]), [0.25, 1.0, 4.0])
    # Row-major: the last axis fastest.
    assert p["control.D"][:3].tolist() == [0.25, 1.0, 4.0] and p["control.kw"][3] == 0.2
    # Degrees travel to the batch as radians, converted as scenario files convert them.
    v = plan.vary(0, 6)
    assert v["spacing.d_opt"].tolist() == [math.radians(20)] * 3 + [math.radians(30)] * 3


def test_random_axes_are_one_design_crossed_with_the_grid():
    axes = {
        "control.kw": {"uniform": [0.2, 2.0], "count": 16},
        "control.D": {"loguniform": [0.25, 4.0], "count": 16},
        "robots.seed": {"range": [0, 3]},
    }
    sw = Sweep(base="circle-11", axes=axes, seed=5)
    plan = sw.plan()
    assert plan.rollouts == 16 * 3
    p = plan.params(0, plan.rollouts)
    pairs = set(zip(p["control.kw"].tolist(), p["control.D"].tolist(), strict=True))
    assert len(pairs) == 16  # zipped, not crossed
    assert ((p["control.kw"] >= 0.2) & (p["control.kw"] < 2.0)).all()
    assert ((p["control.D"] >= 0.25) & (p["control.D"] < 4.0)).all()
    # Fixed by the seed and the axis's name: the same draws again, others for another seed,
    # and an axis added elsewhere leaves them as they were.
    again = Sweep(base="circle-11", axes={"control.speed": [1.0, 2.0], **axes}, seed=5).plan()
    q = again.params(0, again.rollouts)
    assert set(q["control.kw"].tolist()) == set(p["control.kw"].tolist())
    other = Sweep(base="circle-11", axes=axes, seed=6).plan().params(0, 48)
    assert set(other["control.kw"].tolist()).isdisjoint(p["control.kw"].tolist())


def test_toml_and_python_give_the_same_sweep(tmp_path):
    text = """
name = "t"
base = "reference-circle-3"
chunk = 4
seed = 3
[overrides]
steps = 50
[axes]
"control.kw" = { linspace = [0.5, 1.5, 3] }
"spacing.d_opt_deg" = [25, 30]
"control.D" = { uniform = [0.5, 2.0], count = 2 }
[keep]
final = true
tol_gap_deg = 1.0
"""
    f = tmp_path / "s.toml"
    f.write_text(text)
    from_file = load_sweep(f)
    py = Sweep(
        base="reference-circle-3",
        name="t",
        chunk=4,
        seed=3,
        overrides={"steps": 50},
        axes={
            "control.kw": platoon.sweeps.Linspace(0.5, 1.5, 3),
            "spacing.d_opt_deg": [25, 30],
            "control.D": platoon.sweeps.Uniform(0.5, 2.0, 2),
        },
        keep=Keep(final=True, tol_gap=math.radians(1.0)),
    )
    assert from_file.fingerprint() == py.fingerprint()
    assert from_file.rollouts == py.rollouts == 12
    res = platoon.sweep(py, out=tmp_path / "out", progress=False)
    # The copy written into the directory reads back as the same sweep.
    assert load_sweep(res.out / "sweep.toml").fingerprint() == py.fingerprint()


BAD_SWEEPS = [
    ({"control.kww": [1.0]}, 'axes."control.kww"', "unknown key"),
    ({"contrl.kw": [1.0]}, 'axes."contrl.kw"', "unknown table"),
    ({"control.kw": []}, 'axes."control.kw"', "at least one value"),
    ({"control.kw": [0.5, -1.0]}, 'axes."control.kw"', "rollout 1"),
    ({"control.kw": {"linspace": [0, 1, 0]}}, 'axes."control.kw"', ">= 1"),
    ({"control.kw": {"linspace": [0, 1]}}, 'axes."control.kw"', "start, stop, num"),
    ({"control.kw": {"range": [3, 1]}}, 'axes."control.kw"', "empty"),
    ({"control.kw": {"uniform": [2, 1], "count": 3}}, 'axes."control.kw"', "low < high"),
    ({"control.kw": {"uniform": [1, 2]}}, 'axes."control.kw"', "count"),
    ({"control.kw": {"normal": [1, 2]}}, 'axes."control.kw"', "exactly one of"),
    ({"control.kw": [1.0, "a"]}, 'axes."control.kw"', "one kind"),
    ({"control.kw": [1.0, 1.0]}, 'axes."control.kw"', "twice"),
    ({"control.kw": [[1.0]]}, 'axes."control.kw"[0]', "numbers, strings"),
    ({"spacing.d_opt_deg": [30, 90]}, 'axes."spacing.d_opt_deg"', "spacing.d_opt"),
    ({"spacing.d_opt": [0.5], "spacing.d_opt_deg": [30]}, 'axes."spacing.d_opt_deg"', "not both"),
    ({"robots.seed": {"range": [0, 4]}}, 'axes."robots.seed"', "explicit"),
    ({"robots.count": [3, 0]}, 'axes."robots.count"', "robots.count"),
    ({"integrator": ["euler", "rk5"]}, 'axes."integrator"', "rk5"),
    ({"robots.x": [1.0]}, 'axes."robots.x"', "explicit states"),
    (
        {
            "control.kw": {"uniform": [1, 2], "count": 3},
            "control.D": {"uniform": [1, 2], "count": 4},
        },
        'axes."control.D"',
        "one count",
    ),
]


@pytest.mark.parametrize("axes, field, words", BAD_SWEEPS)
def test_bad_axes_name_the_axis_before_anything_runs(tmp_path, axes, field, words):
    with pytest.raises(ConfigError) as e:
        Sweep(base="reference-circle-3", axes=axes).plan()
    assert e.value.field == field and words in e.value.message
    # The command says the same in one line, and leaves no directory behind.
    f = tmp_path / "bad.toml"
    from platoon.config import dump_toml

    f.write_text(dump_toml({"base": "reference-circle-3"}) + "[axes]\n" + _axes_toml(axes))
    assert main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def _axes_toml(axes: dict) -> str:
    from platoon.config.toml import _toml_value

    return "".join(f'"{k}" = {_toml_value(v)}\n' for k, v in axes.items())


def test_bad_tables_name_their_field(tmp_path):
    cases = [
        ('base = "nope"\n[axes]\n"control.kw" = [1.0]\n', "base"),
        ('base = "reference-circle-3"\n', "axes"),
        ('base = "reference-circle-3"\nchunk = 0\n[axes]\n"control.kw" = [1.0]\n', "chunk"),
        ('base = "reference-circle-3"\nbogus = 1\n[axes]\n"control.kw" = [1.0]\n', "bogus"),
        ('base = "reference-circle-3"\n[keep]\ntail = 2\n[axes]\n"control.kw" = [1.0]\n', "keep.tail"),
        ('base = "reference-circle-3"\n[keep]\ntrajectories = ["q"]\n[axes]\n"control.kw" = [1.0]\n',
         "keep.trajectories[0]"),
        ('base = "reference-circle-3"\n[overrides]\n"control.kw" = -1\n[axes]\n"control.D" = [1.0]\n',
         "overrides.control.kw"),
        ('base = "reference-circle-3"\n[plot]\nx = "control.k"\n[axes]\n"control.kw" = [1.0]\n',
         "plot.x"),
        ('base = "reference-circle-3"\n[axes\n', "bad.toml"),
    ]  # fmt: skip
    for text, field in cases:
        f = tmp_path / "bad.toml"
        f.write_text(text)
        with pytest.raises(ConfigError) as e:
            load_sweep(f).plan()
        assert e.value.field.endswith(field), (text, e.value)


_NAMES = ["control.kw", "control.D", "spacing.d_opt_deg", "robots.seed", "control.speed"]
# Mostly values some axes take (gains, d_opt in degrees between r and R, seeds), some bad ones.
_good = st.one_of(
    st.floats(0.125, 3, width=32).map(float),
    st.floats(6, 14, width=32).map(float),
    st.integers(0, 20),
)
_num = st.one_of(
    *[_good] * 8,
    st.floats(-5, 60, allow_nan=False, width=32).map(float),
    st.sampled_from([math.nan, math.inf, -1]),
)
_axis = st.one_of(
    st.lists(_num, min_size=0, max_size=5),
    st.builds(lambda a, b, n: {"linspace": [a, b, n]}, _num, _num, st.integers(-1, 5)),
    st.builds(lambda a, b: {"range": [a, b]}, st.integers(-3, 12), st.integers(-3, 12)),
    st.builds(lambda a, b, n: {"uniform": [a, b], "count": n}, _num, _num, st.integers(-1, 6)),
)


def _size(spec) -> int | None:
    """The number of values an axis table gives, computed independently (None: invalid)."""
    if isinstance(spec, list):
        return len(spec)
    if "linspace" in spec:
        return spec["linspace"][2]
    if "range" in spec:
        return len(range(*spec["range"]))
    return spec["count"]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.dictionaries(st.sampled_from(_NAMES), _axis, min_size=1, max_size=3),
    st.booleans(),
)
def test_generated_axes_give_a_plan_of_their_size_or_name_an_axis(axes, toml):
    if toml:  # the same axes through a sweep file
        from platoon.sweeps.description import sweep_from_dict

        make = lambda: sweep_from_dict({"base": "circle-11", "axes": axes})  # noqa: E731
    else:
        make = lambda: Sweep(base="circle-11", axes=axes)  # noqa: E731
    try:
        plan = make().plan()
    except ConfigError as e:
        assert any(e.field.startswith(f'axes."{n}"') for n in axes), e
        return
    grid = math.prod(
        _size(s) for s in axes.values() if not (isinstance(s, dict) and "uniform" in s)
    )
    counts = {_size(s) for s in axes.values() if isinstance(s, dict) and "uniform" in s}
    assert len(counts) <= 1
    assert plan.rollouts == grid * (counts.pop() if counts else 1)
    p = plan.params(0, plan.rollouts)
    assert all(len(v) == plan.rollouts for v in p.values())


# --------------------------------------------------------------------------- running


def test_rows_equal_direct_batches_bit_for_bit(tmp_path):
    sw = Sweep(
        base="circle-11",
        overrides={"steps": 200, "integrator": "euler"},
        axes={
            "robots.count": [3, 5],
            "control.kw": [0.5, 1.25],
            "spacing.d_opt_deg": [9, 11],
            "robots.seed": {"range": [0, 4]},
        },
        chunk=7,  # chunks that straddle the two robot counts
        keep=Keep(final=True, tail=0.3, tol_path=0.03, tol_rate=0.02),
    )
    res = platoon.sweep(sw, out=tmp_path / "s", progress=False)
    assert res.complete and res.computed == math.ceil(32 / 7) and not res.failed
    table = res.table()
    assert table.column("rollout").to_pylist() == list(range(32))
    cols = {n: table.column(n).to_numpy() for n in table.column_names}
    base = platoon.load_scenario("circle-11").with_(steps=200, integrator="euler")
    for count in (3, 5):
        rows = np.flatnonzero(cols["robots.count"] == count)
        b = base.with_(robots=dataclasses.replace(base.robots, count=count))
        names = ("control.kw", "spacing.d_opt_deg", "robots.seed")
        scs = [_scenario(b, {n: cols[n][i].item() for n in names}) for i in rows]
        truth = platoon.simulate_batch(
            scs, record="summary", tail=0.3, tol_path=0.03, tol_rate=0.02, progress=False
        )
        for f in SUMMARY_FIELDS + PROPERTY_FIELDS:
            np.testing.assert_array_equal(_bits(cols[f][rows]), _bits(truth.summary[f]), err_msg=f)
        for i, r in enumerate(rows):
            kept = load_arrays(res.out, int(r))
            np.testing.assert_array_equal(kept["final_x"], truth.final_x[i])
            np.testing.assert_array_equal(kept["final_w"], truth.final_w[i])
    # The files are plain Parquet: pyarrow's dataset reader sees the same rows.
    ds = pads.dataset(res.out / "rollouts", format="parquet").to_table().sort_by("rollout")
    _rows_equal(ds, table)
    m = read_manifest(res.out)
    assert m["rollouts"] == 32 and m["status"]["complete"] and m["order"][0] == "robots.count"


def test_every_executor_gives_the_same_bits(tmp_path):
    sw = Sweep(
        base="reference-circle-3",
        overrides={"steps": 300},
        axes={"control.kw": {"linspace": [0.3, 2.0, 9]}, "control.D": [0.5, 1.0, 2.0]},
        chunk=5,
        keep=Keep(trajectories=("w", "x"), every=25, dtype="float64"),
    )
    inline = platoon.sweep(sw, out=tmp_path / "inline", progress=False)
    with cf.ThreadPoolExecutor(2) as ex:
        threads = platoon.sweep(sw, executor=ex, out=tmp_path / "threads", progress=False)
    with cf.ProcessPoolExecutor(2) as ex:
        procs = platoon.sweep(sw, executor=ex, out=tmp_path / "procs", progress=False)
    _rows_equal(inline.table(), threads.table())
    _rows_equal(inline.table(), procs.table())
    # Trajectories kept every 25th step equal a direct run of that rollout.
    t = inline.table()
    kw, d = t.column("control.kw").to_numpy()[13], t.column("control.D").to_numpy()[13]
    one = platoon.simulate(_scenario(sw.scenario, {"control.kw": kw, "control.D": d}))
    kept = load_arrays(procs.out, 13)
    np.testing.assert_array_equal(kept["w"], one.w[::25])
    np.testing.assert_array_equal(kept["x"], one.x[::25])
    np.testing.assert_array_equal(kept["t"], one.t[::25])


def test_robot_mode_rows_equal_simulate_and_metrics(tmp_path):
    sw = Sweep(
        base="reference-robots-3",
        overrides={"steps": 150},
        axes={"control.kw": [0.5, 1.0, 1.5]},
        chunk=2,
        keep=Keep(final=True, trajectories=("w", "x"), every=10, dtype="float64"),
    )
    res = platoon.sweep(sw, out=tmp_path / "r", progress=False)
    t = res.table()
    assert t.num_rows == 3 and "stalls" in t.column_names
    for i, kw in enumerate(t.column("control.kw").to_pylist()):
        sc = _scenario(sw.scenario, {"control.kw": kw})
        traj = platoon.simulate(sc, progress=False)
        s = platoon.metrics.summary(traj)
        kept = load_arrays(res.out, i)
        np.testing.assert_array_equal(kept["final_x"], traj.x[-1])
        np.testing.assert_array_equal(kept["w"], traj.w[::10])
        np.testing.assert_array_equal(kept["x"], traj.x[::10])
        assert t.column("final_path_error")[i].as_py() == s.final_path_error
        assert t.column("max_gap_error")[i].as_py() == s.max_gap_error
        assert t.column("final_gap_min")[i].as_py() == min(s.final_gaps)
        assert t.column("order_settled")[i].as_py() == s.order_settled
        assert t.column("stalls")[i].as_py() == s.stalls
        # The paper's claims, as platoon.metrics.properties measures them on the same run.
        p = platoon.metrics.properties(traj)
        for name, check in (("path", p.path), ("rate", p.rate), ("spacing", p.spacing),
                            ("separation", p.separation_w), ("order", p.order)):  # fmt: skip
            assert t.column(f"{name}_pass")[i].as_py() is check.passed, name
        assert t.column("min_w_gap")[i].as_py() == p.min_w_gap
        assert t.column("rate_error")[i].as_py() == p.rate.value
        since = t.column("spacing_since")[i].as_py()
        assert (p.spacing.since is None and math.isnan(since)) or since == p.spacing.since
    assert t.schema.field("order_pass").type == "bool"


def test_estimated_targets_run_one_by_one_and_equal_simulate(tmp_path):
    # simulate_batch refuses estimated targets (platoon.batch.batch_refusal); a sweep runs
    # such rollouts through simulate, as robot runs, with the same columns but the robots'.
    base = platoon.load_scenario("circle-11").with_(
        steps=300,
        target=platoon.Target(mode="estimated", estimation=platoon.Estimation(informed=[0])),
    )
    sw = Sweep(base=base, axes={"control.kw": [0.6, 1.2], "robots.seed": [1, 2]}, chunk=3)
    res = platoon.sweep(sw, out=tmp_path / "e", progress=False)
    t = res.table()
    assert res.complete and t.num_rows == 4 and "stalls" not in t.column_names
    assert set(SUMMARY_FIELDS + PROPERTY_FIELDS) <= set(t.column_names)
    for i in range(4):
        params = {n: t.column(n)[i].as_py() for n in ("control.kw", "robots.seed")}
        traj = platoon.simulate(_scenario(base, params), progress=False)
        assert traj.w_hat is not None  # estimated, not shared
        s = platoon.metrics.summary(traj)
        p = platoon.metrics.properties(traj)
        assert t.column("final_path_error")[i].as_py() == s.final_path_error
        assert t.column("max_gap_error")[i].as_py() == s.max_gap_error
        assert t.column("min_w_gap")[i].as_py() == p.min_w_gap
        assert t.column("order_pass")[i].as_py() is p.order.passed
    # The same rollouts with the shared target give other rows: the mode reached the runs.
    shared = base.with_(target=platoon.Target())
    one = platoon.simulate(_scenario(shared, {"control.kw": 0.6, "robots.seed": 1}))
    assert platoon.metrics.summary(one).final_path_error != t.column("final_path_error")[0].as_py()


def test_a_rollout_that_blows_up_gets_its_error_and_the_rest_their_figures(tmp_path):
    # k = 30 at dt = 0.1 makes Euler blow up: that rollout's row carries the error and NaN
    # figures; its chunk's other rollout, and every other chunk, are what a batch without it
    # gives, bit for bit.
    ks = [3.0, 2.0, 30.0, 1.0, 2.5]
    sw = Sweep(
        base="reference-circle-3", overrides={"steps": 400}, axes={"control.k": ks}, chunk=2,
        keep=Keep(final=True),
    )  # fmt: skip
    res = platoon.sweep(sw, out=tmp_path / "f", progress=False)
    assert res.complete and not res.failed
    bad = res.failed_rollouts()
    assert list(bad) == [2] and bad[2].startswith("SimulationError: state diverged")
    assert "rollout 0" not in bad[2]  # the batch's index within its retry is not the plan's
    t = res.table()
    assert t.column("error").to_pylist() == [None, None, bad[2], None, None]
    assert math.isnan(t.column("final_path_error")[2].as_py())
    assert (
        t.column("order_settled")[2].as_py() is None and t.column("order_pass")[2].is_valid is False
    )
    good = [0, 1, 3, 4]
    base = sw.scenario
    with warnings.catch_warnings():  # the scenario checks warn of the stiffer k
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        truth = platoon.simulate_batch(
            base, vary={"control.k": [ks[i] for i in good]}, record="summary", progress=False
        )
    cols = {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}
    for f in SUMMARY_FIELDS + PROPERTY_FIELDS:
        np.testing.assert_array_equal(_bits(cols[f][good].astype(truth.summary[f].dtype)),
                                      _bits(truth.summary[f]), err_msg=f)  # fmt: skip
    assert np.isnan(load_arrays(res.out, 2)["final_x"]).all()
    np.testing.assert_array_equal(load_arrays(res.out, 3)["final_x"], truth.final_x[2])
    # A random design where some draws blow up: every rollout has its row, the ones that blew
    # up their error, and the others the figures of a batch of those alone.
    rnd = Sweep(
        base="reference-circle-3",
        overrides={"steps": 400},
        axes={"control.k": {"uniform": [1.0, 40.0], "count": 24}},
        chunk=8,
        seed=1,
    )
    r = platoon.sweep(rnd, out=tmp_path / "rnd", progress=False)
    rt = r.table()
    assert r.complete and rt.column("rollout").to_pylist() == list(range(24))
    errors = rt.column("error").to_pylist()
    ok = [i for i, e in enumerate(errors) if e is None]
    assert 0 < len(ok) < 24
    k = rt.column("control.k").to_numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        alone = platoon.simulate_batch(
            rnd.scenario, vary={"control.k": k[ok]}, record="summary", progress=False
        )
    got = rt.column("converged_at").to_numpy()[ok]
    np.testing.assert_array_equal(_bits(got), _bits(alone.summary["converged_at"]))
    assert all(k[i] > 10 for i, e in enumerate(errors) if e is not None)  # the stiff draws
    assert read_manifest(r.out)["warnings"]  # the Euler checks' warnings, counted


def test_rollouts_run_one_by_one_fail_alone_too(tmp_path):
    base = platoon.load_scenario("reference-circle-3").with_(
        steps=200,
        target=platoon.Target(mode="estimated", estimation=platoon.Estimation()),
    )
    sw = Sweep(base=base, axes={"control.k": [3.0, 40.0, 2.0]}, chunk=3, keep=Keep(final=True))
    res = platoon.sweep(sw, out=tmp_path / "o", progress=False)
    assert res.complete and list(res.failed_rollouts()) == [1]
    t = res.table()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", platoon.PlatoonWarning)
        one = platoon.simulate(_scenario(base, {"control.k": 2.0}), progress=False)
    assert t.column("final_path_error")[2].as_py() == platoon.metrics.summary(one).final_path_error
    assert math.isnan(t.column("max_gap_error")[1].as_py())
    assert np.isnan(load_arrays(res.out, 1)["final_w"]).all()


def test_an_axis_of_a_robot_table_makes_robot_rows(tmp_path):
    # A laser's samples on point robots make them robots: the rows are robot runs', with
    # their counts, and equal simulate's run of that rollout.
    sw = Sweep(base="reference-circle-3", overrides={"steps": 30},
               axes={"laser.samples": [10, 20]})  # fmt: skip
    res = platoon.sweep(sw, out=tmp_path / "l", progress=False)
    t = res.table()
    assert res.complete and "stalls" in t.column_names and t.column("stalls").null_count == 0
    toml = sw.scenario.with_(steps=30).to_toml() + "\n[laser]\nsamples = 20\n"
    one = platoon.simulate(platoon.Scenario.from_toml(toml), progress=False)
    assert one.pose is not None  # a robot run
    s = platoon.metrics.summary(one)
    assert t.column("final_path_error")[1].as_py() == s.final_path_error
    assert t.column("stalls")[1].as_py() == s.stalls


def test_a_failed_chunk_is_not_retried_unless_asked(tmp_path):
    # What a chunk that could not run leaves (a worker killed three times: Dask's
    # KilledWorker): its failed record and no rows. A rerun skips it; retry_failed runs it.
    sw = Sweep(base="reference-circle-3", overrides={"steps": 100},
               axes={"control.kw": [0.5, 1.0, 1.5, 2.0]}, chunk=2)  # fmt: skip
    clean = platoon.sweep(sw, out=tmp_path / "c", progress=False)
    (clean.out / "rollouts" / "chunk-000001.parquet").unlink()
    from platoon.sweeps.store import Store

    Store(clean.out, sw, sw.plan()).write_failed(1, "KilledWorker: ...")
    again = platoon.sweep(sw, out=clean.out, progress=False)
    assert again.computed == 0 and list(again.failed) == [1] and not again.complete
    assert read_failed(clean.out)[1]["rollouts"] == [2, 4]
    assert read_table(clean.out).column("rollout").to_pylist() == [0, 1]
    retried = platoon.sweep(sw, out=clean.out, progress=False, retry_failed=True)
    assert retried.complete and retried.computed == 1 and not read_failed(clean.out)
    ref = platoon.sweep(sw, out=tmp_path / "ref", progress=False)
    _rows_equal(retried.table(), ref.table())


def test_resume_computes_only_what_is_missing(tmp_path):
    sw = Sweep(
        base="reference-circle-3",
        overrides={"steps": 200},
        axes={"control.kw": {"linspace": [0.2, 2.0, 30]}},
        chunk=4,
    )
    clean = platoon.sweep(sw, out=tmp_path / "clean", progress=False)
    seen = []

    def stop_after_three(chunk, result):
        seen.append(chunk)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(platoon.sweeps.SweepInterrupted) as e:
        platoon.sweep(sw, out=tmp_path / "r", progress=False, on_chunk=stop_after_three)
    assert not e.value.result.complete
    first = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "r" / "rollouts").iterdir()}
    assert len(first) == 3
    res = platoon.sweep(sw, out=tmp_path / "r", progress=False)
    assert res.complete and res.skipped == 3 and res.computed == clean.chunks - 3
    for name, mtime in first.items():  # never recomputed
        assert (tmp_path / "r" / "rollouts" / name).stat().st_mtime_ns == mtime
    _rows_equal(res.table(), clean.table())
    # Another sweep in the same directory is refused, naming it.
    other = dataclasses.replace(sw, chunk=5)
    with pytest.raises(ConfigError) as err:
        platoon.sweep(other, out=tmp_path / "r", progress=False)
    assert err.value.field == "out" and "another sweep" in err.value.message
    # The same sweep written by a version whose rows had other columns (before the paper's
    # claims were columns) is not mixed with new rows.
    import json

    manifest = tmp_path / "r" / "manifest.json"
    old = json.loads(manifest.read_text())
    old["metrics"] = [m for m in old["metrics"] if m not in PROPERTY_FIELDS]
    old["platoon"] = "0.0.1"
    manifest.write_text(json.dumps(old))
    with pytest.raises(ConfigError) as err:
        platoon.sweep(sw, out=tmp_path / "r", progress=False)
    assert err.value.field == "out" and "0.0.1" in err.value.message


_KILL_SWEEP = """
name = "kill"
base = "reference-circle-3"
chunk = 250
[overrides]
steps = 1000
[axes]
"control.kw" = { linspace = [0.2, 2.0, 60] }
"control.D" = { linspace = [0.5, 1.5, 100] }
"""


def _cli(*args: str) -> subprocess.Popen:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-m", "platoon.cli", "sweep", *args, "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_or_interrupted_command_resumes(tmp_path, how):
    f = tmp_path / "kill.toml"
    f.write_text(_KILL_SWEEP)
    out = tmp_path / "out"
    proc = _cli(str(f), "--out", str(out), "--threads", "1")
    deadline = time.monotonic() + 60
    while len(list((out / "rollouts").glob("*.parquet"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.005)
    proc.send_signal(how)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (-9 if how == signal.SIGKILL else 130), err
    if how == signal.SIGINT:
        assert "run the same command again to resume" in err
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "rollouts").glob("*.parquet")}
    assert 3 <= len(kept) < 24
    again = _cli(str(f), "--out", str(out))
    text, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    left = 24 - len(kept)
    assert f"{left} chunk{'s' if left > 1 else ''} computed" in text
    assert f"{len(kept)} found" in text
    for name, mtime in kept.items():
        assert (out / "rollouts" / name).stat().st_mtime_ns == mtime
    clean = platoon.sweep(load_sweep(f), out=tmp_path / "clean", progress=False)
    table = read_table(out)
    assert table.column("rollout").to_pylist() == list(range(6000))
    _rows_equal(table, clean.table())
    assert not list(out.rglob(".*.tmp"))


def test_the_command_plots_and_lists(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(
        'name = "p"\nbase = "circle-11"\n[overrides]\nsteps = 300\nintegrator = "euler"\n'
        '[axes]\n"control.kw" = [0.5, 1.0, 2.0]\n"control.D" = [0.5, 1.0]\n'
        '"robots.seed" = { range = [0, 3] }\n'
    )
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out), "--plot", "--chunk", "5"]) == 0
    text = capsys.readouterr().out
    assert "4 chunks computed" in text
    for name in ("converged_at.png", "max_gap_error.png", "study.png"):
        p = out / "figures" / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["sweep", "--list"]) == 0
    assert "kw-d-study" in capsys.readouterr().out
    assert main(["sweep", str(f), "--out", str(out), "--workers", "0"]) == 2
    assert main(["sweep", str(f), "--out", str(f)]) == 2  # a file, not a directory


def test_sweep_figure_cells_are_medians_over_seeds():
    kw = np.repeat([0.5, 1.0], 6)
    d = np.tile(np.repeat([1.0, 2.0], 3), 2)
    t = np.array([1, 2, 9, 3, 4, 5, np.nan, np.nan, 7, 6, 8, 10.0])
    table = {"control.kw": kw, "control.D": d, "converged_at": t,
             "order_settled": np.array([True, False, True] * 4)}  # fmt: skip
    from platoon.plot import _cell_stats, _groups, _metric_values, sweep_figure

    v, how = _metric_values(table, "converged_at")
    _, cell = _groups([d, kw])
    grid = _cell_stats(v, cell, 4, how).reshape(2, 2)
    # D = 1 row: kw 0.5 -> median(1, 2, 9) = 2; kw 1.0 -> median(nan, nan, 7) = not converged.
    assert grid[0, 0] == 2.0 and grid[0, 1] == np.inf and grid[1, 1] == 8.0
    frac, how = _metric_values(table, "order_settled")
    assert how == "mean" and _cell_stats(frac, cell, 4, how)[0] == pytest.approx(2 / 3)
    # A pass/fail column with checks that did not apply (None): the fraction of those that did.
    table["spacing_pass"] = np.array([True, None, False] + [True] * 9, dtype=object)
    frac, how = _metric_values(table, "spacing_pass")
    assert how == "mean" and _cell_stats(frac, cell, 4, how)[0] == pytest.approx(1 / 2)
    fig = sweep_figure(table, x="control.kw", y="control.D", metric=["converged_at", "converged"])
    assert len(fig.axes) == 4  # two heat maps, two colour bars
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "n.c." in texts and "2" in texts
    lines = sweep_figure(table, x="control.kw", metric="converged_at", facet="control.D")
    assert len(lines.axes[0].lines) == 2
    with pytest.raises(ConfigError) as e:
        sweep_figure(table, x="control.kww", y="control.D")
    assert e.value.field == "x"


def test_the_builtin_study_is_planned_as_documented():
    sw = load_sweep("kw-d-study")
    plan = sw.plan()
    assert plan.rollouts == 2 * 8 * 5 * 100
    assert plan.names[0] == "robots.count"
    assert sw.scenario.integrator == "euler" and sw.scenario.steps == 3000


def test_parquet_files_carry_the_schema(tmp_path):
    sw = Sweep(base="reference-circle-3", overrides={"steps": 20},
               axes={"integrator": ["euler", "rk4"], "control.kw": [1.0, 2.0]})  # fmt: skip
    res = platoon.sweep(sw, out=tmp_path / "s", progress=False)
    f = next((res.out / "rollouts").glob("*.parquet"))
    schema = pq.read_schema(f)
    assert str(schema.field("integrator").type) == "string"
    assert str(schema.field("order_settled").type) == "bool"
    assert schema.metadata[b"platoon.sweep"].decode() == sw.fingerprint()
    t = res.table()
    assert t.column("integrator").to_pylist() == ["euler", "euler", "rk4", "rk4"]
    rk4 = platoon.simulate_batch(
        sw.scenario.with_(integrator="rk4"), vary={"control.kw": [1.0, 2.0]}, record="summary"
    )
    np.testing.assert_array_equal(
        t.column("final_path_error").to_numpy()[2:], rk4.summary["final_path_error"]
    )


def test_a_broken_process_pool_stops_the_sweep_and_a_rerun_resumes(tmp_path):
    sw = Sweep(
        base="reference-circle-3",
        overrides={"steps": 1000},
        axes={"control.kw": {"linspace": [0.2, 2.0, 40]}, "control.D": [0.5, 1.0, 1.5]},
        chunk=6,
    )
    out = tmp_path / "p"

    def kill_a_worker(chunk, result, ex):
        if chunk is not None and len(list((out / "rollouts").glob("*.parquet"))) == 2:
            os.kill(next(iter(ex._processes)), signal.SIGKILL)

    with cf.ProcessPoolExecutor(2) as ex, pytest.raises(platoon.SimulationError) as e:
        platoon.sweep(sw, executor=ex, out=out, progress=False,
                      on_chunk=lambda c, r: kill_a_worker(c, r, ex))  # fmt: skip
    assert "executor broke" in str(e.value) and "run the sweep again" in str(e.value)
    kept = len(list((out / "rollouts").glob("*.parquet")))
    assert 2 <= kept < 20
    res = platoon.sweep(sw, out=out, progress=False)
    assert res.complete and res.computed == 20 - kept and res.skipped == kept
    clean = platoon.sweep(sw, out=tmp_path / "clean", progress=False)
    _rows_equal(res.table(), clean.table())
