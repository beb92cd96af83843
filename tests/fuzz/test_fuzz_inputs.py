"""Property tests over scenario TOML, path expressions and Stage worlds: every case ends in an
allowed outcome class (it ran, a PlatoonWarning, a ConfigError naming a field of the input, or
a SimulationError of a run that diverged), never another exception, a panic, a signal or a
hang. The cases run in worker subprocesses (harness.py, _worker.py); see docs/fuzzing.md."""

from __future__ import annotations

from typing import Any

import harness
from hypothesis import given
from strategies import expression_cases, scenario_cases, stage_cases


@harness.maybe_seed
@harness.hypothesis_settings("scenario")
@given(case=scenario_cases())
def test_scenario_toml(pool: harness.Pool, case: dict[str, Any]) -> None:
    harness.check(pool, "scenario", [case])


@harness.maybe_seed
@harness.hypothesis_settings("expression")
@given(case=expression_cases())
def test_path_expressions(pool: harness.Pool, case: dict[str, Any]) -> None:
    harness.check(pool, "expression", [case])


@harness.maybe_seed
@harness.hypothesis_settings("stage")
@given(case=stage_cases())
def test_stage_worlds(pool: harness.Pool, case: dict[str, Any]) -> None:
    harness.check(pool, "stage", [case])


def test_no_failures_kept(pool: harness.Pool) -> None:
    """In a run that keeps going past failures (the on-demand run), fails at the end with
    every failure signature and its smallest case (also in last_run.json)."""
    if not harness.KEEP_GOING:
        return
    failures = harness.TALLY.summary()["failures"]
    assert not failures, harness.TALLY.table()
