"""The fuzz suite's shared worker pool, and the tally it prints and writes at the end."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness


@pytest.fixture(scope="session")
def pool() -> Iterator[harness.Pool]:
    """Worker subprocesses shared by every fuzz test of the session."""
    p = harness.Pool()
    try:
        yield p
    finally:
        p.close()


def pytest_sessionfinish(session: pytest.Session) -> None:
    if harness.TALLY.counts:
        harness.TALLY.write()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if harness.TALLY.counts:
        terminalreporter.write_line(harness.TALLY.table())
        terminalreporter.write_line(f"(counts and failures in {harness.SUMMARY})")
