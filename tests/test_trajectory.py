"""Saving, loading, exporting and interrupting runs."""

from __future__ import annotations

import importlib
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import platoon


def test_save_and_load_round_trip(tmp_path):
    traj = platoon.simulate(platoon.load_scenario("knot-3d"), steps=300)
    traj.save(tmp_path / "run")
    back = platoon.load_trajectory(tmp_path / "run")
    for name in ("t", "x", "w", "w_star", "repulsion", "path_error"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    assert back.coordination_gain == traj.coordination_gain
    assert back.complete
    assert pytest.approx(traj.coordination_gain) == back.scenario.control.C  # resolved on disk
    # The resolved scenario re-runs to the same arrays, bit for bit.
    again = platoon.simulate(back.scenario)
    np.testing.assert_array_equal(again.x, traj.x)


def test_shapes_follow_the_contract():
    sc = platoon.load_scenario("circle-11").with_(steps=95, record_every=10)
    traj = platoon.simulate(sc)
    rows = 11  # steps 0, 10, ..., 90 and the final state 95
    assert traj.t.shape == (rows,) and traj.w_star.shape == (rows,)
    assert traj.x.shape == (rows, 11, 2) and traj.path_error.shape == (rows, 11, 2)
    assert traj.w.shape == (rows, 11) and traj.repulsion.shape == (rows, 11)
    np.testing.assert_allclose(traj.t, [*np.arange(0, 91, 10) * sc.dt, 95 * sc.dt])
    # Row 0 is the initial state; path_error is x - f(w) at every row.
    x0, _ = sc.initial_state
    np.testing.assert_array_equal(traj.x[0], x0)
    f = sc.path.eval(traj.w.ravel())[0].reshape(traj.x.shape)
    np.testing.assert_allclose(traj.path_error, traj.x - f, atol=1e-12)
    # Recording every 10th state gives the same states as recording all of them.
    full = platoon.simulate(sc.with_(record_every=1))
    np.testing.assert_array_equal(traj.x[:-1], full.x[:-1:10][: rows - 1])
    np.testing.assert_array_equal(traj.x[-1], full.x[-1])


def test_chunked_runs_equal_one_chunk(monkeypatch):
    simmod = importlib.import_module("platoon.simulate")

    sc = platoon.load_scenario("reference-circle-3").with_(record_every=7)
    whole = platoon.simulate(sc)
    monkeypatch.setattr(simmod, "CHUNK_ROBOT_STEPS", 3 * 7 * 5)  # 5 recorded rows per chunk
    pieces = platoon.simulate(sc)
    for name in ("t", "x", "w", "w_star", "repulsion", "path_error"):
        np.testing.assert_array_equal(getattr(pieces, name), getattr(whole, name))


def test_non_finite_state_is_an_error_not_nan():
    sc = platoon.Scenario(
        name="domain",
        path=platoon.Expression(x="sqrt(w)", y="log(w)"),  # leaves its domain at w <= 0
        spacing=platoon.Spacing(d_opt=0.5, r=0.25, r_top=0.05),
        robots=platoon.Robots(x=[[1.0, 0.0]], w=[0.3]),
        control=platoon.Control(speed=-1.0),
        steps=100,
        integrator="rk4",
    )
    with pytest.raises(platoon.SimulationError, match="non-finite at step"):
        platoon.simulate(sc)


@pytest.mark.parametrize(("record_every", "streamed"), [(100, True), (5000, False)])
def test_ctrl_c_saves_what_was_computed(tmp_path, record_every, streamed):
    # Every 100th state of 3000 robots over 10^6 steps is 1.4 GB: platoon run streams it to
    # disk by itself; every 5000th stays in memory and is saved when Ctrl-C comes.
    n = 3000
    d = 2 * math.pi / n
    scenario = tmp_path / "long.toml"
    scenario.write_text(
        f"""
name = "long"
steps = 1000000
dt = 0.01
integrator = "rk4"
record_every = {record_every}
[path]
type = "circle"
radius = 2.0
[control]
k = 1.0
speed = 0.5
D = {0.9 * d!r}
[spacing]
d_opt = {0.9 * d!r}
r = {0.5 * d!r}
r_top = {0.1 * d!r}
[robots]
count = {n}
layout = "on_path"
"""
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "platoon.cli",
            "run",
            str(scenario),
            "--out",
            str(out),
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    traj = platoon.load_trajectory(out)
    assert not traj.complete
    assert 2 <= len(traj) < 10**6 // record_every + 1
    assert np.all(np.diff(traj.t) > 0)
    assert traj.x.shape == (len(traj), n, 2)
    assert np.all(np.isfinite(traj.x))
    if streamed:
        assert "streamed" in err and (out / "frames" / "x.npy").is_file()
        assert isinstance(traj.x, np.memmap)
    else:
        assert os.path.getsize(out / "trajectory.npz") > 0


def test_load_errors(tmp_path):
    with pytest.raises(platoon.ConfigError, match="not a platoon run directory"):
        platoon.load_trajectory(tmp_path)
    traj = platoon.simulate(platoon.load_scenario("reference-circle-2"), steps=5)
    traj.save(tmp_path)
    (tmp_path / "trajectory.npz").write_bytes(b"not a zip")
    with pytest.raises(platoon.ConfigError, match="cannot read"):
        platoon.load_trajectory(tmp_path)


def test_streamed_run_equals_the_in_memory_run(tmp_path):
    sc = platoon.load_scenario("knot-3d").with_(steps=1500, record_every=7)
    mem = platoon.simulate(sc)
    disk = platoon.simulate(sc, stream_to=tmp_path / "s")
    assert (tmp_path / "s" / "frames" / "meta.json").is_file()
    assert not (tmp_path / "s" / "trajectory.npz").exists()
    for name in ("t", "x", "w", "w_star", "repulsion", "path_error"):
        np.testing.assert_array_equal(getattr(disk, name), getattr(mem, name))
    again = platoon.load_trajectory(tmp_path / "s", mmap=False)
    np.testing.assert_array_equal(again.x, mem.x)
    assert again.complete and again.coordination_gain == mem.coordination_gain
    # Saving a streamed trajectory elsewhere gives an ordinary npz run.
    disk.save(tmp_path / "copy")
    np.testing.assert_array_equal(platoon.load_trajectory(tmp_path / "copy").w, mem.w)


def test_streamed_chunks_are_written_as_they_come(tmp_path, monkeypatch):
    simmod = importlib.import_module("platoon.simulate")
    monkeypatch.setattr(simmod, "CHUNK_ROBOT_STEPS", 11 * 50)  # 50 steps per chunk
    sc = platoon.load_scenario("circle-11").with_(steps=500)
    seen = []
    real = simmod._StreamSink.append

    def spy(self, rows):
        real(self, rows)
        meta = json.loads((self.dir / "frames" / "meta.json").read_text())
        seen.append(meta["rows_written"])

    monkeypatch.setattr(simmod._StreamSink, "append", spy)
    traj = platoon.simulate(sc, stream_to=tmp_path)
    assert seen == [*range(50, 501, 50), 501]
    np.testing.assert_array_equal(traj.x, platoon.simulate(sc).x)


def test_streamed_files_are_allocated_up_front(tmp_path, monkeypatch):
    # A sparse file gets its blocks only when the memory map is written, and on a full disk
    # that write is a SIGBUS; the files' blocks are reserved before the first row.
    simmod = importlib.import_module("platoon.simulate")
    monkeypatch.setattr(simmod, "CHUNK_ROBOT_STEPS", 11 * 50)
    seen = []
    real = simmod._StreamSink.append

    def spy(self, rows):
        if not seen:
            for f in (self.dir / "frames").glob("*.npy"):
                seen.append((f.name, f.stat().st_blocks * 512, f.stat().st_size))
        real(self, rows)

    monkeypatch.setattr(simmod._StreamSink, "append", spy)
    platoon.simulate(platoon.load_scenario("circle-11").with_(steps=5000), stream_to=tmp_path)
    assert len(seen) == 6
    for name, allocated, size in seen:
        assert allocated >= size, f"{name}: {allocated} of {size} bytes allocated"


_FILL_THE_DISK_MID_RUN = """
import importlib, sys
import platoon
simmod = importlib.import_module("platoon.simulate")
simmod.CHUNK_ROBOT_STEPS = 11 * 50  # chunks of 50 steps
real, chunks = simmod._StreamSink.append, []

def append_then_fill(self, rows):
    real(self, rows)
    chunks.append(len(rows["t"]))
    if len(chunks) == 1:  # another program takes the rest of the disk
        with open(sys.argv[2], "wb", buffering=0) as hog:
            try:
                while True:
                    hog.write(bytes(1 << 16))
            except OSError:
                pass

simmod._StreamSink.append = append_then_fill
try:
    platoon.simulate(platoon.load_scenario("circle-11").with_(steps=2000), stream_to=sys.argv[1])
except platoon.SimulationError as e:
    print(e)
    sys.exit(3)
"""


def test_a_disk_that_fills_mid_run_leaves_a_loadable_run(small_disk):
    out, hog = small_disk / "run", small_disk / "hog"
    proc = subprocess.run(
        [sys.executable, "-c", _FILL_THE_DISK_MID_RUN, str(out), str(hog)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    # It was a SIGBUS (status -7) with no word: the second chunk wrote into a sparse map.
    assert proc.returncode == 3, (proc.returncode, proc.stderr)
    assert proc.stdout.strip() == (
        f"cannot write {out}/frames/meta.json: [Errno 28] No space left on device; 50 rows are "
        f"on disk in {out} (platoon.load_trajectory reads them)"
    )
    traj = platoon.load_trajectory(out)
    assert len(traj) == 50 and not traj.complete
    whole = platoon.simulate(platoon.load_scenario("circle-11").with_(steps=50))
    np.testing.assert_array_equal(traj.x[:50], whole.x[:50])
    assert not list(out.rglob("*.part"))


_SAVE_UNDER_A_FILE_SIZE_LIMIT = """
import resource, sys
import platoon
sc = platoon.load_scenario("circle-11").with_(steps=5000)
traj = platoon.simulate(sc)  # x alone is 880 kB
resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 18, 1 << 18))  # writes past 256 kB: EFBIG
for what, write in [
    ("save", lambda: traj.save(sys.argv[1])),
    ("csv", lambda: traj.to_csv(sys.argv[1])),
    ("stream", lambda: platoon.simulate(sc, stream_to=sys.argv[1] + "/s")),
]:
    try:
        write()
    except platoon.SimulationError as e:
        print(f"{what}: {e}")
"""


def test_write_failures_name_the_file_and_leave_no_half_file(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", _SAVE_UNDER_A_FILE_SIZE_LIMIT, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    why = "[Errno 27] File too large"
    assert proc.stdout.splitlines() == [
        f"save: cannot write {tmp_path}/trajectory.npz: {why}",
        f"csv: cannot write {tmp_path}/robot0.csv: {why}",
        f"stream: cannot write {tmp_path}/s/frames/x.npy: {why}",
    ]
    assert not list(tmp_path.rglob("*.part"))
    assert not (tmp_path / "trajectory.npz").exists() and not (tmp_path / "robot0.csv").exists()
