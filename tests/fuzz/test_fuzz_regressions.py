"""Every concrete case of issue 10, replayed through the fuzz worker (regressions.toml)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import harness
import pytest

CASES = tomllib.loads((Path(__file__).parent / "regressions.toml").read_text("utf-8"))["case"]


def to_case(entry: dict[str, Any]) -> dict[str, Any]:
    """The worker's case for one entry of regressions.toml (its placeholders expanded)."""
    files = {}
    for name, text in entry["files"].items():
        for placeholder, unit, count in entry.get("repeat", []):
            text = text.replace(placeholder, unit * count)
        files[name] = {"text": text}
    case = {"mode": entry.get("mode", "scenario"), "main": entry["main"], "files": files}
    if "steps_cap" in entry:
        case["steps_cap"] = entry["steps_cap"]
    case["timeout"] = max(harness.CASE_SECONDS, 2 * entry.get("max_seconds", 0))
    return case


def mismatch(entry: dict[str, Any], res: dict[str, Any]) -> str | None:
    """What in the outcome ``res`` differs from what ``entry`` expects (None: nothing)."""
    expect = entry["expect"]
    got = res["outcome"]
    if res.get("verdict") == "fail":
        return f"failed: {res.get('why')}"
    if got != expect and not (expect == "ok" and got == "warning"):
        return f"expected {expect}, got {got}"
    field = res.get("field", "")
    want = entry.get("field")
    if want == "@main":
        if not field.endswith(entry["main"]):
            return f"expected the file as the field, got {field!r}"
    elif want is not None and field != want:
        return f"expected field {want!r}, got {field!r}"
    prefix = entry.get("field_prefix")
    if prefix is not None and not field.startswith(prefix):
        return f"expected a field starting {prefix!r}, got {field!r}"
    text = res.get("text", "")
    if "message_contains" in entry and entry["message_contains"] not in text:
        return f"expected {entry['message_contains']!r} in the message"
    if entry.get("message_location") and not (res.get("origin") or harness.LOCATION.search(text)):
        return "expected a world file's FILE:LINE:COL in the message"
    if "max_message" in entry and res.get("message_len", 0) > entry["max_message"]:
        return f"message of {res['message_len']} characters > {entry['max_message']}"
    if "max_seconds" in entry and res.get("elapsed", 0) > entry["max_seconds"]:
        return f"took {res['elapsed']} s > {entry['max_seconds']} s"
    return None


@pytest.mark.parametrize("entry", CASES, ids=[c["id"] for c in CASES])
def test_issue_10_case(pool: harness.Pool, entry: dict[str, Any]) -> None:
    case = to_case(entry)
    (results,) = pool.run([case])
    harness.TALLY.add("regression", case, results)
    res = results[-1]
    problem = mismatch(entry, res)
    shown = {k: res.get(k) for k in ("outcome", "type", "field", "origin", "text", "elapsed")}
    assert problem is None, f"{entry['id']}: {problem}; got {shown}"
