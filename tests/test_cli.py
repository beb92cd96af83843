"""The platoon command, end to end."""

from __future__ import annotations

import dataclasses
import math
import resource
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import platoon
from platoon.cli import main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "platoon.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_run_writes_arrays_csvs_figures_and_summary(tmp_path):
    out = tmp_path / "run"
    proc = _run("run", "reference-circle-3", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.npz", "scenario.toml", "robot0.csv", "robot1.csv", "robot2.csv"} <= names
    assert {"paths.png", "repulsion.png", "gaps.png", "path_error.png"} <= names
    for png in ("paths.png", "repulsion.png", "gaps.png", "path_error.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    with np.load(out / "trajectory.npz") as z:
        assert z["t"].shape == (1000,)
        assert z["x"].shape == (1000, 3, 2) and z["path_error"].shape == (1000, 3, 2)
        assert z["w"].shape == (1000, 3) and z["repulsion"].shape == (1000, 3)
        assert z["w_star"].shape == (1000,)
    resolved = (out / "scenario.toml").read_text()
    assert "C = 0.38197" in resolved and "R = 0.785398" in resolved  # derived values written out
    csv = np.loadtxt(out / "robot1.csv", delimiter=",")
    assert csv.shape == (1000, 6)
    # The summary is printed: the platoon ordered at 30 degrees.
    assert "30.000, 30.000 deg" in proc.stdout and "settled" in proc.stdout
    show = _run("show", str(out))
    assert show.returncode == 0 and "30.000, 30.000 deg" in show.stdout


def test_defaults_overrides_and_listing(tmp_path, capsys):
    assert (
        main(["run", "--out", str(tmp_path), "--steps", "50", "--integrator", "rk4", "--no-plots"])
        == 0
    )
    traj = platoon.load_trajectory(tmp_path)
    assert traj.scenario.name == "reference-circle-3"  # the default scenario
    assert traj.scenario.integrator == "rk4" and len(traj) == 51
    assert not (tmp_path / "paths.png").exists()
    capsys.readouterr()
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    for name in platoon.builtin_scenarios():
        assert name in listing


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ('name = "x"\ndt = = 1\n', "malformed TOML"),
        ("", "name: is required"),
        ('name = "x"\nstpes = 3\n', "did you mean 'steps'"),
    ],
)
def test_bad_input_is_one_line_and_status_2(tmp_path, content, needle):
    f = tmp_path / "bad.toml"
    f.write_text(content)
    proc = _run("run", str(f), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("platoon: error: ")
    assert needle in lines[0] and "Traceback" not in proc.stderr


def test_unknown_scenario_and_bad_flags():
    proc = _run("run", "no-such-scenario")
    assert proc.returncode == 2 and "no file or built-in scenario" in proc.stderr
    proc = _run("run", "--integrator", "rk45")
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
    proc = _run("run", "--steps", "0")
    assert proc.returncode == 2 and "steps: must be an integer >= 1" in proc.stderr
    proc = _run("bench", "step", "--runs", "0")
    assert proc.returncode == 2 and "--runs: must be >= 1, got 0" in proc.stderr
    proc = _run("show", "/nonexistent/dir")
    assert proc.returncode == 2 and "not a platoon run directory" in proc.stderr


def test_warnings_are_printed_not_raised(tmp_path):
    proc = _run("run", "reference-circle-2", "--steps", "20", "--out", str(tmp_path), "--no-plots")
    assert proc.returncode == 0 and "platoon: warning" not in proc.stderr
    f = tmp_path / "unstable.toml"
    sc = platoon.load_scenario("reference-circle-2").with_(
        path=platoon.Circle(radius=4.6), steps=20
    )
    f.write_text(sc.to_toml())
    proc = _run("run", str(f), "--out", str(tmp_path / "u"), "--no-plots")
    assert proc.returncode == 0
    assert "platoon: warning: Euler is unstable here" in proc.stderr


def test_version_flag():
    proc = _run("--version")
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"platoon {platoon.__version__}"


def _one_line_error(proc: subprocess.CompletedProcess[str], status: int) -> str:
    """The single ``platoon: error:`` line of a run refused up front (nothing simulated)."""
    assert proc.returncode == status, proc.stderr
    assert proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    return line


def test_out_is_checked_before_the_run(tmp_path):
    # 10^6 steps: a run that takes a while, refused before it starts.
    args = ("run", "reference-circle-3", "--steps", "1000000", "--no-plots")
    afile = tmp_path / "afile"
    afile.write_text("not a directory")
    line = _one_line_error(_run(*args, "--out", str(afile)), 2)
    assert line == f"platoon: error: --out: {afile} exists and is not a directory"
    line = _one_line_error(_run(*args, "--out", str(afile / "sub")), 2)
    assert line.startswith("platoon: error: --out: cannot create ")
    assert "Not a directory" in line
    assert afile.read_text() == "not a directory"
    if sys.platform == "linux":  # /proc takes no new directories, not even from root
        line = _one_line_error(_run(*args, "--out", "/proc/platoon-out"), 2)
        assert line.startswith("platoon: error: --out: cannot create /proc/platoon-out")
    # A new directory (parents too) is made up front and the run goes into it.
    out = tmp_path / "a" / "b"
    proc = _run("run", "reference-circle-2", "--steps", "20", "--no-plots", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert (out / "trajectory.npz").is_file()


def _interrupt_run(tmp_path, *args: str) -> tuple[subprocess.Popen[str], str]:
    """Starts ``platoon run ARGS``, sends SIGINT half a second after it announces the run and
    returns the finished process and its stderr."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "platoon.cli", "run", *args, "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    first = proc.stderr.readline()  # the announcement: the run starts right after it
    assert first.startswith("platoon: "), first
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    return proc, first + err


def test_ctrl_c_in_a_run_of_one_chunk_saves_it(tmp_path):
    # 399999 steps of 5 robots were one chunk of the core (about 3 s on an expression path),
    # run without an interrupt handler: Ctrl-C gave a KeyboardInterrupt traceback, saved nothing.
    proc, err = _interrupt_run(tmp_path, "expression-rose", "--steps", "399999", "--no-plots")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted after" in err
    traj = platoon.load_trajectory(tmp_path / "out")
    assert not traj.complete and 2 <= len(traj) < 400000
    assert np.all(np.isfinite(traj.x)) and np.all(np.diff(traj.t) > 0)


def test_out_without_room_is_refused_up_front(tmp_path):
    # Robots x rows chosen to need twice the free space of tmp_path's disk: streamed, it ran
    # to the end (sparse files) or died of SIGBUS; now it is refused before it starts.
    n = 100_000
    row_bytes = (n * 6 + 2) * 8
    steps = 2 * shutil.disk_usage(tmp_path).free // row_bytes + 1
    d = 2 * math.pi / n
    f = tmp_path / "big.toml"
    f.write_text(
        f'name = "big"\nsteps = {steps}\ndt = 0.01\nintegrator = "rk4"\n'
        f'[path]\ntype = "circle"\nradius = 2.0\n[control]\nk = 1.0\nspeed = 0.5\nD = {d!r}\n'
        f"[spacing]\nd_opt = {0.9 * d!r}\nr = {0.5 * d!r}\nr_top = {0.1 * d!r}\n"
        f'[robots]\ncount = {n}\nlayout = "on_path"\n'
    )
    out = tmp_path / "out"
    line = _one_line_error(_run("run", str(f), "--out", str(out), "--no-plots"), 2)
    assert line.startswith(f"platoon: error: --out: not enough room in {out}: the run writes ")
    assert " bytes (" in line and "MB) are free" in line
    assert list(out.iterdir()) == []


def test_a_small_disk_is_refused_up_front(small_disk):
    # 11 robots x 20001 rows: 10.9 MB of arrays on a 2 MiB filesystem. Streamed, the run died
    # of SIGBUS (status -7) with no message; kept in memory, it ended in an OSError traceback.
    out = small_disk / "run"
    for extra in (["--stream"], []):
        proc = _run("run", "circle-11", "--steps", "20000", "--out", str(out), *extra)
        line = _one_line_error(proc, 2)
        assert f"--out: not enough room in {out}: the run writes " in line
        assert "2097152 bytes (2.1 MB) are free" in line
        assert list(out.iterdir()) == []


def test_a_write_that_fails_is_one_line_after_the_run(tmp_path):
    # A file size limit (RLIMIT_FSIZE: writes past it fail with EFBIG) stands in for a disk
    # that fills during the run: the room check passes, the npz cannot be written.
    out = tmp_path / "out"
    args = ("--no-plots", "--out", str(out))
    limit = 1 << 20

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run(
        [sys.executable, "-m", "platoon.cli", *("run", "circle-11", "--steps", "20000"), *args],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=small_files,
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1] == (
        f"platoon: run failed: cannot write {out}/trajectory.npz: [Errno 27] File too large"
    )
    assert sorted(p.name for p in out.iterdir()) == []  # no half-written trajectory.npz.part


def _unstable(tmp_path, steps: int):
    f = tmp_path / "k30.toml"
    sc = platoon.load_scenario("reference-circle-3")
    f.write_text(sc.with_(control=dataclasses.replace(sc.control, k=30.0), steps=steps).to_toml())
    return f


def test_a_diverged_run_is_saved_and_exits_1(tmp_path):
    # k = 30 with Euler: the path error doubles every step, 2.3e6 m after 18 (still under the
    # core's own limit, 10^6 times the start's scale). This exited 0 with figures.
    out = tmp_path / "out"
    proc = _run("run", str(_unstable(tmp_path, 18)), "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "overflow" not in proc.stderr
    assert proc.stderr.splitlines()[-1] == (
        "platoon: run diverged: the path error is 2.280e+06 m at the end (over 1e+06 m); "
        f"saved to {out}"
    )
    assert "DIVERGED" in proc.stdout and "settled" not in proc.stdout
    assert {"trajectory.npz", "robot0.csv", "paths.png"} <= {p.name for p in out.iterdir()}
    assert len(platoon.load_trajectory(out)) == 19


def test_a_run_that_blows_up_exits_1_without_overflow_warnings(tmp_path):
    # The reported run: x reaches 3e301 and stays finite. Either the core stops it (a
    # SimulationError: "state diverged by step ...") or the summary finds it diverged.
    proc = _run("run", str(_unstable(tmp_path, 999)), "--out", str(tmp_path / "out"))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "overflow" not in proc.stderr
    assert "diverged" in proc.stderr.splitlines()[-1]
