"""The report page (``platoon report``) in a real headless browser, and the files a run writes
to describe itself (``columns.txt``, ``--csv-header``).

The browser is Chromium from the system's packages (``apt-get install chromium``; ``.ci/run``
installs it when missing; ``PLATOON_CHROMIUM`` names another binary). Without it the browser
tests fail, saying how to install it, unless ``PLATOON_SKIP_BROWSER=1`` is set, for a local run
on a machine that cannot have it: then they skip. Each page is loaded once, with
``--dump-dom`` (the page's own script marks ``<body>`` once every image and video has decoded),
``--screenshot`` and the console on stderr (``--enable-logging=stderr``: Chromium logs every
console message and uncaught error as a ``CONSOLE`` line; a clean page logs none), with name
resolution switched off so that anything fetched from the network would fail and be logged.
"""

from __future__ import annotations

import base64
import html
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import platoon
from platoon import plot, report
from platoon.cli import main
from platoon.trajectory import csv_columns

SKIP_ENV = "PLATOON_SKIP_BROWSER"
BINARY_ENV = "PLATOON_CHROMIUM"


# --------------------------------------------------------------------------- the browser


@pytest.fixture(scope="module")
def chromium() -> str:
    """The Chromium binary; fails (CI installs it) or, with PLATOON_SKIP_BROWSER=1, skips."""
    names = [os.environ[BINARY_ENV]] if os.environ.get(BINARY_ENV) else []
    names += ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"]
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    why = (
        "Chromium is needed to test report.html in a real browser and was not found "
        f"(tried {', '.join(names)}): apt-get install chromium (.ci/run does), or set "
        f"{BINARY_ENV}=/path/to/chromium"
    )
    if os.environ.get(SKIP_ENV) == "1":
        pytest.skip(f"{why}; skipped because {SKIP_ENV}=1")
    pytest.fail(f"{why}; or set {SKIP_ENV}=1 to skip these tests on this machine", pytrace=False)


class Loaded:
    """What Chromium made of a page: ``body`` (the <body> tag's attributes), ``dom`` (the DOM
    after the page's scripts ran), ``console`` (its CONSOLE lines), ``screenshot`` (H, W, 3)
    floats in [0, 1]."""

    def __init__(self, body: dict[str, str], dom: str, console: list[str], shot: np.ndarray):
        self.body, self.dom, self.console, self.screenshot = body, dom, console, shot


def load(chromium: str, page: Path, tmp: Path, height: int = 3000) -> Loaded:
    """Loads ``page`` in headless Chromium once: the DOM, the console and a screenshot."""
    import matplotlib.image

    shot = tmp / f"{page.stem}-screenshot.png"
    args = [
        chromium,
        "--headless",
        "--no-sandbox",  # as root, Chromium's sandbox cannot start
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--disable-extensions",
        f"--user-data-dir={tmp / 'chromium-profile'}",
        "--host-resolver-rules=MAP * ~NOTFOUND",  # no network: an external URL would fail
        "--enable-logging=stderr",
        "--v=0",
        "--hide-scrollbars",
        f"--window-size=1280,{height}",
        "--virtual-time-budget=20000",  # timers run (virtually) until the page is quiet
        f"--screenshot={shot}",
        "--dump-dom",
        page.resolve().as_uri(),
    ]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    console = [ln for ln in proc.stderr.splitlines() if re.search(r":CONSOLE[:(]", ln)]
    tag = re.search(r"<body\b([^>]*)>", proc.stdout)
    assert tag, f"no <body> in the dumped DOM: {proc.stdout[:500]!r}"
    body = dict(re.findall(r'([\w-]+)="([^"]*)"', tag.group(1)))
    assert shot.is_file(), proc.stderr[-3000:]
    image = np.asarray(matplotlib.image.imread(shot), dtype=np.float64)[..., :3]
    return Loaded(body, proc.stdout, console, image)


def assert_not_blank(image: np.ndarray) -> None:
    """A screenshot with content: pixels vary, in many colours, over much of the page."""
    assert image.std() > 0.05, f"blank screenshot (std {image.std():.4f})"
    colours = np.unique((image[::4, ::4] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 200
    rows_with_ink = (image.std(axis=(1, 2)) > 0.02).mean()
    assert rows_with_ink > 0.3


# --------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def robots_run(tmp_path_factory) -> Path:
    """reference-robots-3 (it records scans) run through ``platoon run``, shortened."""
    out = tmp_path_factory.mktemp("robots") / "run"
    assert main(["run", "reference-robots-3", "--steps", "1500", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def circle_traj() -> platoon.Trajectory:
    return platoon.simulate(platoon.load_scenario("reference-circle-3"), steps=400)


def _images(page: str) -> list[str]:
    return re.findall(r'<img\b[^>]*\bsrc="([^"]*)"', page)


def _external(page: str) -> list[str]:
    """Every reference to another file or the network in ``page``: src/href/url() that are
    neither in-page anchors nor data: URIs."""
    refs = re.findall(r'\b(?:src|href)\s*=\s*["\']([^"\']*)["\']', page, flags=re.I)
    refs += re.findall(r"url\(\s*['\"]?([^'\")]*)", page, flags=re.I)
    return [r for r in refs if not (r.startswith("#") or r.startswith("data:"))]


def _section(page: str, name: str) -> str:
    m = re.search(rf'<section id="{name}"[^>]*>(.*?)</section>', page, flags=re.S)
    assert m, f"no section {name}"
    return m.group(0)


# --------------------------------------------------------------------------- the page


def test_report_of_reference_robots_3_from_the_cli(robots_run, capsys):
    assert main(["report", str(robots_run)]) == 0
    page_file = robots_run / "report.html"
    assert f"wrote {page_file}" in capsys.readouterr().out
    page = page_file.read_text(encoding="utf-8")
    assert not _external(page), _external(page)[:5]
    # Every figure of the run, in order, each as the run's own PNG, embedded.
    pngs = [p for p in plot.FIGURES] + ["world", "scan"]
    srcs = _images(page)
    assert len(srcs) == len(pngs) == 7
    for name, src in zip(pngs, srcs, strict=True):
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == (robots_run / f"{name}.png").read_bytes()
        assert f'alt="{name}.png"' in page
    # The summary and the resolved scenario, as text.
    traj = platoon.load_trajectory(robots_run)
    assert html.escape(str(platoon.metrics.summary(traj))) in _section(page, "summary")
    assert html.escape(traj.scenario.to_toml(resolved=True)) in _section(page, "scenario")
    assert "record_scan_every = 10" in _section(page, "scenario")
    # The animation: an MP4 with the video extra (the test extra installs it).
    from platoon import animate

    anim = _section(page, "animation")
    if animate.video_available():
        assert 'data-kind="video"' in anim
        (src,) = re.findall(r'<video\b[^>]*\bsrc="data:video/mp4;base64,([^"]*)"', anim)
        assert base64.b64decode(src)[4:8] == b"ftyp"  # an MP4 file
    else:
        assert 'data-kind="jshtml"' in anim
    assert "trajectory.npz" in _section(page, "files") and "scan.png" in _section(page, "files")


def test_report_of_reference_robots_3_in_chromium(chromium, robots_run, tmp_path):
    page = robots_run / "report.html"
    if not page.is_file():
        assert main(["report", str(robots_run)]) == 0
    loaded = load(chromium, page, tmp_path)
    assert loaded.console == []
    assert loaded.body.get("data-report") == "ready", loaded.body
    assert loaded.body["data-images"] == "7/7"
    from platoon import animate

    videos = "1/1" if animate.video_available() else "0/0"
    assert loaded.body["data-videos"] == videos
    assert_not_blank(loaded.screenshot)


def test_report_with_jshtml_from_the_api_in_chromium(chromium, circle_traj, tmp_path):
    out = report.write_report(circle_traj, tmp_path / "circle.html", animation="jshtml")
    page = out.read_text(encoding="utf-8")
    anim = _section(page, "animation")
    assert 'data-kind="jshtml"' in anim
    # matplotlib's player loads Font Awesome from a CDN; the report's copy does not.
    assert "bootstrapcdn" not in page and "<link" not in page
    assert ".fa-play::before" in page
    assert not _external(page), _external(page)[:5]
    frames = re.findall(r'frames\[\d+\] = "data:image/png;base64,', anim)
    assert 10 < len(frames) <= 60  # few frames: the page stays small
    assert out.stat().st_size < 5e6
    # A Trajectory has no run directory: the figures are drawn in memory, and no file list.
    assert len(_images(page)) == len(plot.FIGURES)
    assert 'id="files"' not in page
    loaded = load(chromium, out, tmp_path)
    assert loaded.console == []
    assert loaded.body.get("data-report") == "ready", loaded.body
    figures = len(plot.FIGURES)
    assert loaded.body["data-images"] == f"{figures + 1}/{figures + 1}"  # and the player's
    assert loaded.body["data-videos"] == "0/0"
    # The player's script ran: its <img> shows the first frame.
    (player,) = re.findall(r'<img id="_anim_img\w+"[^>]*>', loaded.dom)
    assert 'src="data:image/png;base64,' in player
    assert_not_blank(loaded.screenshot)


def test_a_broken_image_is_caught_in_chromium(chromium, circle_traj, tmp_path):
    """The page's check is not a formality: an image that does not decode marks the page."""
    page = report.report_html(circle_traj, animation="none")
    first = _images(page)[0]
    page = page.replace(first, "data:image/png;base64," + base64.b64encode(b"not a png").decode())
    bad = tmp_path / "broken.html"
    bad.write_text(page, encoding="utf-8")
    loaded = load(chromium, bad, tmp_path)
    n = len(plot.FIGURES)
    assert loaded.body.get("data-report") == "broken"
    assert loaded.body["data-images"] == f"{n - 1}/{n}"
    assert re.search(r'<figure id="fig-paths" class="broken"', loaded.dom)


def test_the_console_check_catches_errors(chromium, tmp_path):
    page = tmp_path / "error.html"
    page.write_text("<!DOCTYPE html><body><script>undefinedFunction();</script></body>")
    loaded = load(chromium, page, tmp_path, height=200)
    assert len(loaded.console) == 1 and "undefinedFunction" in loaded.console[0]


def test_report_without_platoon_animate_says_so(circle_traj, monkeypatch):
    monkeypatch.setitem(sys.modules, "platoon.animate", None)  # import fails
    snippet, kind = report.animation_html(circle_traj)
    assert kind == "none"
    assert "No animation: platoon.animate could not be imported" in snippet
    page = report.report_html(circle_traj)
    assert 'data-kind="none"' in page and "<video" not in page and "_anim_img" not in page


def test_report_animation_options(circle_traj, monkeypatch):
    assert report.animation_html(circle_traj, "none")[1] == "none"
    with pytest.raises(platoon.ConfigError) as e:
        report.animation_html(circle_traj, "gif")  # type: ignore[arg-type]
    assert e.value.field == "animation"
    from platoon import animate

    monkeypatch.setattr(animate, "video_available", lambda: False)
    with pytest.raises(platoon.ConfigError, match="platoon\\[video\\]"):
        report.animation_html(circle_traj, "video")
    assert report.animation_html(circle_traj, "auto")[1] == "jshtml"


def test_report_of_a_run_without_figures_draws_them(tmp_path):
    out = tmp_path / "run"
    argv = ["run", "reference-circle-2", "--steps", "300", "--no-plots", "--out", str(out)]
    assert main(argv) == 0
    assert not list(out.glob("*.png"))
    page_file = tmp_path / "elsewhere.html"
    assert main(["report", str(out), "--out", str(page_file), "--animation", "none"]) == 0
    srcs = _images(page_file.read_text(encoding="utf-8"))
    assert len(srcs) == len(plot.FIGURES)
    for src in srcs:
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob("*.png")) and not (out / "report.html").exists()


def test_report_bad_input_is_status_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "not a platoon run directory" in capsys.readouterr().err
    run = tmp_path / "run"
    platoon.simulate(platoon.load_scenario("reference-circle-2"), steps=20).save(run)
    assert main(["report", str(run), "--out", str(tmp_path / "no" / "such" / "r.html")]) == 2
    assert "--out" in capsys.readouterr().err


# --------------------------------------------------------------------------- columns.txt


def _columns(path: Path) -> list[list[str]]:
    return [ln.split(maxsplit=3) for ln in path.read_text().splitlines() if not ln.startswith("#")]


@pytest.mark.parametrize(("name", "dim"), [("reference-circle-3", 2), ("knot-3d", 3)])
def test_columns_txt_describes_every_csv_column(tmp_path, name, dim):
    out = tmp_path / "run"
    assert main(["run", name, "--steps", "50", "--no-plots", "--out", str(out)]) == 0
    cols = _columns(out / "columns.txt")
    data = np.loadtxt(out / "robot0.csv", delimiter=",")
    assert data.shape[1] == len(cols) == 2 * dim + 2  # the reference's six columns in 2-D
    assert [c[0] for c in cols] == [str(k) for k in range(1, len(cols) + 1)]
    names = [c[1] for c in cols]
    assert names == [*"xyz"[:dim], "w", "w_star", *(f"phi_{j}" for j in range(1, dim + 1))]
    assert [c[2] for c in cols] == ["m"] * dim + ["rad", "rad"] + ["m"] * dim
    assert all(len(c) == 4 and c[3] for c in cols)  # each has a meaning
    assert [(n, u) for n, u, _ in csv_columns(dim)] == [(c[1], c[2]) for c in cols]
    # The columns are what they say: x, y, w, w*, x - f(w) of robot 0.
    traj = platoon.load_trajectory(out)
    np.testing.assert_allclose(data[:, :dim], traj.x[:, 0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(data[:, dim], traj.w[:, 0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(data[:, dim + 1], traj.w_star, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(data[:, dim + 2 :], traj.path_error[:, 0], rtol=1e-5, atol=1e-5)
    text = (out / "columns.txt").read_text()
    assert "No header line" in text and "--csv-header" in text


def test_csv_header_line(tmp_path):
    plain, headed = tmp_path / "plain", tmp_path / "headed"
    for out, extra in ((plain, []), (headed, ["--csv-header"])):
        argv = ["run", "reference-circle-2", "--steps", "20", "--no-plots", "--out", str(out)]
        assert main([*argv, *extra]) == 0
    lines = (headed / "robot0.csv").read_text().splitlines()
    names = [c[1] for c in _columns(headed / "columns.txt")]
    assert lines[0] == ",".join(names) == "x,y,w,w_star,phi_1,phi_2"
    assert lines[1:] == (plain / "robot0.csv").read_text().splitlines()
    assert "A header line of the column names comes first" in (headed / "columns.txt").read_text()
