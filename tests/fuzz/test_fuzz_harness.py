"""The fuzz harness itself: a worker that dies or hangs is a failing outcome, and replaced."""

from __future__ import annotations

import harness
import pytest


@pytest.mark.parametrize(
    ("action", "outcome", "why"),
    [
        ("abort", "crash", "SIGABRT"),
        ("segv", "crash", "SIGSEGV"),
        ("overrun", "timeout", "CaseTimeout"),
        ("hang", "hang", "no answer"),
    ],
)
def test_a_dead_or_stuck_worker_is_a_failure(action: str, outcome: str, why: str) -> None:
    pool = harness.Pool(1)
    try:
        case = {"mode": "selftest", "action": action, "timeout": 0.5, "hard_timeout": 3}
        (results,) = pool.run([case])
        (res,) = results
        assert res["outcome"] == outcome and res["verdict"] == "fail"
        assert why in res["why"]
        # the next case runs on a new worker
        (again,) = pool.run([{"mode": "selftest", "action": "none", "main": ""}])
        assert again[0]["outcome"] == "ok"
    finally:
        pool.close()


def test_field_must_name_the_input() -> None:
    import _worker

    from platoon import ConfigError

    doc = {"name": "r", "control": {"k": 1}}
    judge = _worker.judge_config_error
    assert judge(ConfigError("control.k", "bad"), doc, {"fuzz.toml"}, False) is None
    assert judge(ConfigError("spacing", "is required"), doc, set(), False) is None
    assert judge(ConfigError("/tmp/x/fuzz.toml", "malformed"), None, {"fuzz.toml"}, False) is None
    assert "empty" in judge(ConfigError("", "bad"), doc, set(), False)
    assert "nothing in the input" in judge(ConfigError("laser.fov", "bad"), doc, set(), False)
    assert "characters" in judge(ConfigError("k", "x" * 3000), doc, set(), False)
    quoted = {"": 1, "control": {"": 2}}
    assert judge(ConfigError('""', "empty key"), quoted, set(), False) is None
    assert judge(ConfigError('control.""', "empty key"), quoted, set(), False) is None
    world = {"name": "s", "world": {"stage": "w.world"}}
    located = ConfigError("laser.fov", "must be > 0", origin="w.world:3:4")
    assert judge(located, world, {"w.world"}, True) is None
    assert "file:line:col" in judge(ConfigError("laser.fov", "must be > 0"), world, set(), True)
