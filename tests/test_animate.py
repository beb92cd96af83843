"""Animations: written files decoded with real readers (imageio's ffmpeg for MP4, Pillow for
GIF), frame counts and sizes, robots' colours at their pixels, the CLI and its errors."""

from __future__ import annotations

import base64
import io
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.animation import FuncAnimation
from matplotlib.collections import PathCollection, PolyCollection

import platoon
from platoon.animate import LARGE, Scene, animate, frame_timing, save
from platoon.cli import main

iio = pytest.importorskip("imageio.v3")
pytest.importorskip("imageio_ffmpeg")
Image = pytest.importorskip("PIL.Image")

W, H = 800, 600
#: Per-channel tolerance of a decoded colour: H.264's 4:2:0 chroma and Pillow's 256 colours.
TOL = {".mp4": 30, ".gif": 12}


@pytest.fixture(scope="module")
def numeric(tmp_path_factory: pytest.TempPathFactory) -> tuple[platoon.Trajectory, Path]:
    """The reference's 3-robot circle for 20 s, every step recorded, saved."""
    sc = platoon.load_scenario("reference-circle-3").with_(steps=200)
    traj = platoon.simulate(sc, progress=False)
    d = traj.save(tmp_path_factory.mktemp("numeric"))
    return traj, d


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> tuple[platoon.Trajectory, Path]:
    """reference-robots-3 for 30 s (rows every 1 s) with two obstacles, a scan every row."""
    data = platoon.load_scenario("reference-robots-3").to_dict()
    data["laser"]["record_scan_every"] = 1
    data["world"] = {
        "obstacles": [
            {"type": "disc", "center": [3.0, 0.0], "radius": 0.4},
            {"type": "box", "center": [0.0, -3.2], "half_extents": [1.0, 0.2], "angle": 0.3},
        ]
    }
    sc = platoon.Scenario.from_dict(data).with_(steps=300)
    traj = platoon.simulate(sc, progress=False)
    d = traj.save(tmp_path_factory.mktemp("robots"))
    return traj, d


def _decode(path: Path) -> np.ndarray:
    """Every frame (F, H, W, 3) of an MP4 (imageio's ffmpeg reader) or a GIF (Pillow)."""
    if path.suffix == ".mp4":
        return np.asarray(iio.imread(path, index=None, plugin="FFMPEG"))
    with Image.open(path) as im:
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
    return np.stack(frames)


def _gif_durations(path: Path) -> list[int]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(int(im.info["duration"]))
    return out


def _pixels(scene: Scene, k: int, xy: np.ndarray) -> np.ndarray:
    """Image (row, column) of data points ``xy`` (M, 2) in frame ``k``, from the axes' data
    transform once the figure is drawn (image rows run down, display y up)."""
    scene.update(k)
    scene.figure.canvas.draw()
    disp = scene.ax.transData.transform(np.asarray(xy, dtype=float))
    return np.column_stack([H - disp[:, 1], disp[:, 0]])


def _isolated(scene: Scene, traj: platoon.Trajectory, min_px: float = 22.0) -> tuple[int, int]:
    """A frame k and robot i that stands clear of every other robot, its goal, the target and
    the clock, and that moved at least ``min_px`` since frame 0."""
    first = None
    for k in range(scene.timing.frames):
        row = int(scene.timing.rows[k])
        pos = scene._xy(row)
        target = traj.scenario.path.eval(np.array([traj.w_star[row]]))[0][:, :2]
        others = [target]
        if traj.goal is not None:
            others.append(np.asarray(traj.goal[row]))
        px = _pixels(scene, k, np.vstack([pos, *others]))
        if first is None:
            first = px[: traj.n_robots]
            continue
        for i in range(traj.n_robots):
            d = np.hypot(*(px - px[i]).T)
            d[i] = np.inf
            r, c = px[i]
            moved = math.hypot(*(px[i] - first[i]))
            if d.min() > min_px and moved > min_px and 60 < r < H - 90 and 120 < c < W - 40:
                return k, i
    raise AssertionError("no frame with an isolated robot")


def _assert_colour_at_robot(path: Path, scene: Scene, traj: platoon.Trajectory) -> None:
    frames = _decode(path)
    k, i = _isolated(scene, traj)
    row = int(scene.timing.rows[k])
    (r, c) = _pixels(scene, k, scene._xy(row)[[i]])[0]
    (r0, c0) = _pixels(scene, 0, scene._xy(0)[[i]])[0]
    want = scene.colors[i, :3] * 255
    tol = TOL[path.suffix]
    patch = frames[k, int(r) - 1 : int(r) + 2, int(c) - 1 : int(c) + 2].reshape(-1, 3).mean(axis=0)
    print(f"frame {k}, robot {i} at pixel ({r:.1f}, {c:.1f}): {patch.round()} vs {want.round()}")
    np.testing.assert_allclose(patch, want, atol=tol)
    # Where the robot was at frame 0 it no longer is at frame k (the frame is that frame).
    before = frames[k, int(r0) - 1 : int(r0) + 2, int(c0) - 1 : int(c0) + 2].reshape(-1, 3)
    assert np.abs(before.mean(axis=0) - want).max() > tol


def test_frame_timing_counts_and_rows(numeric):
    traj, _ = numeric
    t = frame_timing(traj, fps=4, speed=2)  # 20 s at 2x, 4 frames a second: 40 intervals
    assert t.frames == 41
    np.testing.assert_allclose(t.times, traj.t[0] + np.arange(41) * 0.5, atol=1e-12)
    assert t.rows[0] == 0 and t.rows[-1] == len(traj) - 1
    assert np.all(traj.t[t.rows] <= t.times + 1e-9)  # the row at or before each frame
    odd = frame_timing(traj, fps=3, speed=7)  # 60/7 = 8.57 intervals: 9, the last at the end
    assert odd.frames == 10 and odd.times[-1] == traj.t[-1]
    assert frame_timing(traj).speed == 1.0  # a 20 s run plays in real time by default


@pytest.mark.parametrize("ext", [".mp4", ".gif"])
def test_numeric_video_frames_size_and_robot_colour(numeric, tmp_path, ext):
    traj, _ = numeric
    fps, speed = 5, 4
    path = save(traj, tmp_path / f"a{ext}", fps=fps, speed=speed)
    frames = _decode(path)
    expected = math.ceil(fps * 20 / speed) + 1  # 26; rows every 0.1 s, frames 0.8 s apart
    assert frames.shape == (expected, H, W, 3)
    if ext == ".gif":
        assert sum(_gif_durations(path)) == pytest.approx(expected * 1000 / fps, abs=10)
    scene = animate(traj, fps=fps, speed=speed).scene
    _assert_colour_at_robot(path, scene, traj)


def test_robot_mode_mp4_with_bodies_goals_obstacles_scans(robots, tmp_path):
    traj, _ = robots
    fps, speed = 2, 6
    path = save(traj, tmp_path / "r.mp4", fps=fps, speed=speed, scans=True)
    frames = _decode(path)
    assert frames.shape == (math.ceil(fps * 30 / speed) + 1, H, W, 3)  # 11
    scene = animate(traj, fps=fps, speed=speed, scans=True).scene
    _assert_colour_at_robot(path, scene, traj)
    # Bodies (one polygon per robot, rotated boxes of 0.15 m), obstacles, goals, laser hits.
    scene.update(5)
    (bodies,) = [c for c in scene.ax.collections if isinstance(c, PolyCollection)]
    polys = bodies.get_paths()
    assert len(polys) == 3
    row = int(scene.timing.rows[5])
    for i, p in enumerate(polys):
        corners = p.vertices[:4]
        np.testing.assert_allclose(corners.mean(axis=0), traj.pose[row, i, :2], atol=1e-9)
        np.testing.assert_allclose(np.hypot(*(corners[1] - corners[0])), 0.15, atol=1e-9)
    assert len(scene.ax.patches) == 2
    assert scene.goal_marks is not None and scene.hits is not None
    assert len(scene.hits.get_offsets()) > 100  # 3 x 1081 beams, many hit the obstacles


def test_gif_merges_repeated_rows_but_keeps_the_time(robots, tmp_path):
    traj, _ = robots
    fps, speed = 4, 2  # frames 0.5 s apart, rows 1 s apart: each row shown twice
    path = save(traj, tmp_path / "r.gif", fps=fps, speed=speed, trail=0)
    timing = frame_timing(traj, fps, speed)
    distinct = 1 + int(np.count_nonzero(np.diff(timing.rows)))
    durations = _gif_durations(path)
    assert timing.frames == 61 and len(durations) == distinct == 31
    assert sum(durations) == timing.frames * 1000 // fps
    assert _decode(path).shape[1:] == (H, W, 3)
    # An MP4 keeps every frame, at the constant rate asked for.
    assert _decode(save(traj, tmp_path / "r.mp4", fps=fps, speed=speed)).shape[0] == 61


def test_html_embeds_every_frame(numeric, tmp_path):
    traj, _ = numeric
    path = save(traj, tmp_path / "a.html", fps=2, speed=10)  # ceil(2 * 20 / 10) + 1 = 5
    html = path.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>")
    frames = re.findall(r'frames\[(\d+)\] = "data:image/png;base64,([^"]+)"', html)
    assert [int(k) for k, _ in frames] == list(range(5))
    png = base64.b64decode(frames[-1][1].replace("\\n", ""))
    with Image.open(io.BytesIO(png)) as im:
        assert im.size == (W, H)


def test_trajectory_animate_returns_a_funcanimation(numeric, tmp_path):
    traj, _ = numeric
    anim = traj.animate(tmp_path / "api.gif", fps=2, speed=10)
    assert isinstance(anim, FuncAnimation)
    assert anim.written == tmp_path / "api.gif" and (tmp_path / "api.gif").is_file()
    html = anim.to_jshtml()
    assert html.count("data:image/png;base64,") == 5
    assert anim.scene.figure.canvas.__class__.__name__ == "FigureCanvasAgg"


def test_large_platoon_is_one_scatter_coloured_by_rank(tmp_path):
    n = LARGE + 100
    sc = platoon.Scenario(
        name="large",
        path=platoon.Circle(radius=2.0),
        control=platoon.Control(k=2.0, speed=0.5, kw=1.0, D=2 * math.pi / n),
        spacing=platoon.Spacing(d_opt=2 * math.pi / n, r=math.pi / n, r_top=0.2 * math.pi / n),
        robots=platoon.Robots(count=n, layout="random", seed=3),
        steps=40,
        dt=0.05,
    )
    traj = platoon.simulate(sc, progress=False)
    anim = animate(traj, fps=10)
    scene = anim.scene
    assert scene.large and scene.colors is None and scene.trails is None
    robots = [c for c in scene.ax.collections if isinstance(c, PathCollection) and c is scene.dots]
    assert len(robots) == 1
    k = scene.timing.frames - 1
    scene.update(k)
    row = int(scene.timing.rows[k])
    rel = (traj.w[row] - traj.w_star[row] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_array_equal(np.asarray(scene.dots.get_array()), np.argsort(np.argsort(rel)))
    np.testing.assert_allclose(scene.dots.get_offsets(), traj.x[row])
    path = save(traj, tmp_path / "large.gif", fps=10)
    assert _decode(path).shape == (scene.timing.frames, H, W, 3)


def test_3d_path_is_drawn_as_its_xy_projection(tmp_path):
    traj = platoon.simulate(platoon.load_scenario("knot-3d").with_(steps=100), progress=False)
    scene = animate(traj, fps=5).scene
    assert "x-y projection" in scene.figure.get_suptitle()
    scene.update(scene.timing.frames - 1)
    np.testing.assert_allclose(scene.dots.get_offsets(), traj.x[-1, :, :2])


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_animate_writes_the_default_mp4(numeric, capsys):
    _, d = numeric
    rc, out, err = _cli(["animate", str(d), "--fps", "2", "--speed", "10"], capsys)
    assert rc == 0, err
    assert _decode(d / "animation.mp4").shape == (5, H, W, 3)
    assert "animation.mp4 (5 frames of 800x600 at 2 fps, 10x" in out


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--fps", "0"], "--fps"),
        (["--fps", "-2"], "--fps"),
        (["--fps", "abc"], "--fps"),
        (["--fps", "nan"], "--fps"),
        (["--speed", "0"], "--speed"),
        (["--trail", "-1"], "--trail"),
        (["--out", "movie.avi"], "--out"),
        (["--out", "movie.gif", "--fps", "60"], "--fps"),
        (["--scans"], "--scans"),  # the numeric run has no scans
        (["--fps", "0.001"], "--fps"),
        (["--fps", "1000", "--speed", "1e-3"], "--speed"),  # 2e7 frames
    ],
)
def test_cli_bad_arguments_exit_2_in_one_line(numeric, capsys, args, field):
    _, d = numeric
    rc, _, err = _cli(["animate", str(d), *args], capsys)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"platoon: error: {field}: "), err


@pytest.mark.parametrize("argv", [["animate"], ["animate", "/no/such/run"]])
def test_cli_missing_run_dir_exits_2(capsys, argv):
    rc, _, err = _cli(argv, capsys)
    assert rc == 2 and err.count("\n") == 1 and err.startswith("platoon: error: "), err


def test_run_animate_lists_the_animation(tmp_path, capsys):
    out = tmp_path / "run"
    rc, stdout, err = _cli(
        [
            "run",
            "reference-circle-2",
            "--steps",
            "20",
            "--no-plots",
            "--animate",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0, err
    assert "  animation.mp4\n" in stdout
    assert _decode(out / "animation.mp4").shape == (41, H, W, 3)  # 2 s in real time at 20 fps


#: Runs the command in a fresh interpreter where imageio and imageio_ffmpeg cannot be imported,
#: as without the video extra: a meta-path finder refuses them before any other finder looks.
_WITHOUT_VIDEO = """
import sys
from importlib.abc import MetaPathFinder

class NoVideo(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("imageio", "imageio_ffmpeg"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NoVideo())
from platoon.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _without_video(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _WITHOUT_VIDEO, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_mp4_without_the_video_extra_says_what_to_install(numeric, tmp_path):
    _, d = numeric
    proc = _without_video("animate", str(d), "--out", str(tmp_path / "a.mp4"))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("platoon: error: --out: ")
    assert "pip install 'platoon[video]'" in proc.stderr
    assert not (tmp_path / "a.mp4").exists()
    # GIF and HTML need no extra; the default becomes a GIF.
    proc = _without_video("animate", str(d), "--fps", "1", "--speed", "10")
    assert proc.returncode == 0, proc.stderr
    assert "animation.gif" in proc.stdout
    with Image.open(d / "animation.gif") as im:
        assert im.n_frames == 3 and im.size == (W, H)
