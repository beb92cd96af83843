"""Shared fixtures: the published reference data lives in ../shared beside the checkout."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference" / "tfg"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """The reference logs and worlds; tests that need them skip, saying why, without them."""
    if not (REFERENCE / "circle2_robot0.csv").is_file():
        pytest.skip(
            f"reference data not found at {REFERENCE} (the shared/ folder beside the clone)"
        )
    return REFERENCE
