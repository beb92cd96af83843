"""Shared fixtures: the published reference data, copied into tests/data/reference/."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The copy of the published logs and worlds kept with the tests, so every clone has them.
REFERENCE_COPY = ROOT / "tests" / "data" / "reference"
#: Where the published data lives beside a checkout (the shared/ folder), used if the copy is gone.
REFERENCE_SHARED = ROOT.parent / "shared" / "reference" / "tfg"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """The reference logs and worlds: tests/data/reference first, then ../shared/reference/tfg;
    tests that need them skip, saying why, when neither has them."""
    for d in (REFERENCE_COPY, REFERENCE_SHARED):
        if (d / "circle2_robot0.csv").is_file():
            return d
    pytest.skip(f"reference data not found in {REFERENCE_COPY} or {REFERENCE_SHARED}")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A real 2 MiB filesystem (a tmpfs mounted for the test), to fill up; skips where mounting
    is not allowed (not root, or in a container without the capability)."""
    where = tmp_path / "disk"
    where.mkdir()
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a small filesystem needs root to mount a tmpfs")
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)
