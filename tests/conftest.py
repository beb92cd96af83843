"""Shared fixtures: the published reference data, copied into tests/data/reference/."""

from __future__ import annotations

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
