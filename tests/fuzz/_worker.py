"""The fuzz worker: reads one JSON case per line on stdin, writes one JSON outcome per line.

Run by :mod:`harness` in a subprocess, so that an abort, a SIGSEGV or a SIGBUS kills the worker
(the parent records the case and starts another) instead of the test run, and a hang is a
timeout. A case is a folder of files (``files``: name -> ``{"text": ...}``, ``{"b64": ...}`` or
``{"copy": path}``) and what to do with them (``mode``):

- ``scenario``: ``platoon.load_scenario(main)``, then ``platoon.simulate`` of at most
  ``steps_cap`` steps (a scenario whose full run could not fit any machine is also run in full:
  it must be refused by a ConfigError, quickly);
- ``world``: ``platoon.stage.load_world(main)``;
- ``stage``: ``load_world(main)``, then a robot-mode scenario with ``[world] stage = main`` (its
  ``[robots] w`` one per robot of the world, ``scenario_extra`` appended) loaded and run.

Each outcome has its class (``ok``, ``warning``: ran with a PlatoonWarning, ``config_error``,
``simulation_error``, ``error``: any other exception, ``timeout``: over the case's soft limit)
and ``verdict``: ``pass`` when the class is allowed and a ConfigError names a field of the
input, else ``fail`` with ``why``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
import tomllib
import traceback
import warnings
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
#: Fields that name an argument rather than a key of the input.
ARGUMENTS = {"scenario", "steps", "threads", "stream_to", "integrator"}
#: Top-level keys a ConfigError may name although the input left them out (they are required).
REQUIRED = {"name", "path", "spacing", "robots"}
#: The robot mode's tables: any one of them brings the others in with their defaults.
ROBOT_TABLES = {"robot", "orchestration", "laser", "world"}
#: A message longer than this is not "one clear line" (a value echoed in full).
MAX_MESSAGE = 2000
#: A full run whose recorded arrays would need more than this many bytes fits no machine.
ABSURD_BYTES = 2**46
LOCATION = re.compile(r"[^\s:()]+:\d+:\d+")


def short(text: str, most: int = 3000) -> str:
    """``text`` with long runs of one character written ``c*N`` (a 40,000-character name)
    and cut to ``most`` characters."""
    text = re.sub(r"(.)\1{19,}", lambda m: f"{m.group(1)}*{len(m.group(0))}", text, flags=re.S)
    return text if len(text) <= most else text[:most] + f"... ({len(text)} characters)"


class CaseTimeout(BaseException):
    """The case ran past its soft time limit (raised by SIGALRM; not an ``Exception``, so that
    no ``except Exception`` in the library turns it into something else)."""


def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout


def _write_files(folder: Path, files: dict[str, dict[str, str]]) -> None:
    for name, spec in files.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if "text" in spec:
            p.write_bytes(spec["text"].encode("utf-8", "surrogatepass"))
        elif "b64" in spec:
            p.write_bytes(base64.b64decode(spec["b64"]))
        elif "copy" in spec:
            src = Path(spec["copy"])
            shutil.copyfile(src if src.is_absolute() else ROOT / src, p)


#: A long name as messages show it cut: ``kkkk... (5000 characters)``.
CUT_NAME = re.compile(r"(.*)\.\.\. \((\d+) characters\)", re.S)


def _first_component(field: str) -> str:
    """The first dotted component of a field: ``control`` of ``control.k[1]``, ``""`` of
    ``"".x`` (a quoted key, as the config writes keys that are not bare)."""
    if field.startswith('"'):
        try:
            value, _ = json.JSONDecoder().raw_decode(field)
            return str(value)
        except ValueError:
            return field
    return re.split(r"[.\[]", field, maxsplit=1)[0]


def _components(field: str) -> list[str]:
    """The dotted components of a field, indexes dropped (``robots.box[1]`` -> robots, box)."""
    out, rest = [], field
    while rest:
        if rest.startswith('"'):
            try:
                value, end = json.JSONDecoder().raw_decode(rest)
            except ValueError:
                return [*out, rest]
            out.append(str(value))
            rest = rest[end:]
        else:
            m = re.match(r"[^.\[]*", rest)
            assert m is not None
            out.append(m.group(0))
            rest = rest[m.end() :]
        rest = re.sub(r"^(\[\d+\])+", "", rest)
        rest = rest[1:] if rest.startswith(".") else rest
    return out


def _in_doc(doc: Any, parts: list[str]) -> bool:
    """Whether the dotted path ``parts`` is written in ``doc`` (lists are looked through)."""
    node = doc
    for p in parts:
        while isinstance(node, list) and node:
            node = node[0]
        if not isinstance(node, dict) or p not in node:
            return False
        node = node[p]
    return True


def _strings(node: Any, depth: int = 0) -> list[str]:
    """The strings of a document (its values, to 8 levels)."""
    if isinstance(node, str):
        return [node]
    if depth > 8:
        return []
    items = node.values() if isinstance(node, dict) else node if isinstance(node, list) else []
    return [s for v in items for s in _strings(v, depth + 1)]


def judge_config_error(
    e: Any, doc: dict[str, Any] | None, file_names: set[str], located: bool
) -> str | None:
    """Why a ConfigError is not an allowed outcome (None: it is). ``doc``: the scenario's TOML
    tables (None: the input is a world file, or TOML that does not parse); ``file_names``: the
    case's files; ``located``: values from a Stage world must say where they were written."""
    field = getattr(e, "field", "")
    if not isinstance(field, str) or not field.strip():
        return f"ConfigError with an empty field: {e}"
    message = str(e)
    if len(message) > MAX_MESSAGE:
        return f"ConfigError message of {len(message)} characters (> {MAX_MESSAGE})"
    if any(name and name in field for name in file_names):
        return None  # the file itself, or FILE:LINE:COL
    where = re.sub(r"(:\d+)+$", "", field)
    if doc is not None and any(
        where == v or where.endswith("/" + v) for v in _strings(doc) if v.strip()
    ):
        return None  # a file the input names (world.stage), which is missing or bad
    first = _first_component(field)
    if first in ARGUMENTS:
        return None
    if doc is None:
        return f"ConfigError field {field!r} names none of the files {sorted(file_names)}"
    allowed = set(doc) | REQUIRED
    if ROBOT_TABLES & set(doc):
        allowed |= ROBOT_TABLES
    cut = CUT_NAME.fullmatch(first)
    if cut is not None:  # a long key shown cut: its start and its length
        start, length = cut.group(1), int(cut.group(2))
        if any(k.startswith(start) and len(k) == length for k in doc):
            return None
    if first not in allowed:
        return f"ConfigError field {field!r} names nothing in the input (keys: {sorted(doc)})"
    from_world = located and first in ROBOT_TABLES and not _in_doc(doc, _components(field))
    if from_world and not (getattr(e, "origin", None) or LOCATION.search(message)):
        # a value the Stage world gave: its error says where the world wrote it
        return f"ConfigError {field!r} from the Stage world without its file:line:col"
    return None


def _classify(exc: BaseException | None, warned: list[str]) -> str:
    import platoon

    if exc is None:
        return "warning" if warned else "ok"
    if isinstance(exc, CaseTimeout):
        return "timeout"
    if type(exc).__name__ == "PanicException":
        return "error"
    if isinstance(exc, platoon.ConfigError):
        return "config_error"
    if isinstance(exc, platoon.SimulationError):
        return "simulation_error"
    return "error"


def _attempt(fn: Any) -> tuple[Any, BaseException | None, list[str], str]:
    """Runs ``fn`` with warnings recorded (a PlatoonWarning is fine; a RuntimeWarning is an
    error, as in the test suite); returns its value, exception, warnings and traceback tail."""
    import platoon

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("always", platoon.PlatoonWarning)
        try:
            return fn(), None, [str(w.message)[:200] for w in caught], ""
        except BaseException as exc:  # a pyo3 PanicException is a BaseException
            if isinstance(exc, (SystemExit, KeyboardInterrupt)) and not isinstance(
                exc, platoon.SimulationInterrupted
            ):
                raise
            tb = short("".join(traceback.format_exception(exc)[-6:]), 4000)
            return None, exc, [str(w.message)[:200] for w in caught], tb


def _describe(step: str, exc: BaseException | None, warned: list[str], tb: str) -> dict[str, Any]:
    out: dict[str, Any] = {"step": step, "outcome": _classify(exc, warned)}
    if warned:
        out["warnings"] = warned[:3]
    if exc is not None:
        message = str(exc)
        out |= {
            "type": type(exc).__name__,
            "text": short(message, 400),
            "message_len": len(message),
        }
        for attr in ("field", "origin", "message"):
            v = getattr(exc, attr, None)
            if isinstance(v, str):  # ConfigError's field, origin and message (str(e) is all)
                out[attr] = short(v, 400)
        if out["outcome"] in ("error", "timeout"):
            out["traceback"] = tb
    return out


def _verdict(
    res: dict[str, Any], exc: BaseException | None, doc: Any, names: set[str], located: bool
) -> dict[str, Any]:
    cls = res["outcome"]
    why = None
    if cls in ("error", "timeout"):
        why = f"{res.get('type', cls)}: {res.get('text', '')[:200]}"
    elif cls == "config_error":
        why = judge_config_error(exc, doc, names, located)
    elif cls == "simulation_error" and "this is a bug" in str(exc):
        why = f"SimulationError that says it is a bug: {str(exc)[:200]}"
    res["verdict"] = "fail" if why else "pass"
    if why:
        res["why"] = why
    return res


def _doc(text: str) -> dict[str, Any] | None:
    try:
        return tomllib.loads(text)
    except Exception:
        return None


def _recorded_bytes(sc: Any, steps: int) -> int:
    rows = steps // max(sc.record_every, 1) + 2
    return 8 * rows * max(sc.n_robots, 1) * (sc.dim + 2)


def _run_scenario(path: Path, steps_cap: int) -> tuple[Any, str]:
    import platoon

    sc = platoon.load_scenario(path)
    steps = min(sc.steps, steps_cap)
    if sc.steps > steps_cap and _recorded_bytes(sc, sc.steps) > ABSURD_BYTES:
        # no machine holds this run: it must be a ConfigError up front, not an attempt
        platoon.simulate(sc, progress=False, threads=1)
        return None, f"ran {sc.steps} steps"
    platoon.simulate(sc, steps=steps, progress=False, threads=1)
    return None, f"ran {steps} steps"


STAGE_SCENARIO = """name = "fuzz-stage"
steps = {steps}
dt = 0.1
[path]
type = "circle"
radius = 1.8
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
{robots}
[world]
stage = {stage}
"""


def _selftest(action: str) -> None:
    if action == "abort":
        os.abort()
    elif action == "segv":
        os.kill(os.getpid(), signal.SIGSEGV)
    elif action == "overrun":  # past the soft limit, in Python: a timeout
        time.sleep(3600)
    elif action == "hang":  # deaf to the soft limit: only the parent's hard limit stops it
        signal.signal(signal.SIGALRM, signal.SIG_IGN)
        time.sleep(3600)


def run_case(case: dict[str, Any], base: Path) -> list[dict[str, Any]]:
    """Runs one case in a fresh folder under ``base``; one outcome per step."""
    import platoon
    import platoon.stage

    folder = Path(tempfile.mkdtemp(dir=base))
    results: list[dict[str, Any]] = []
    limit = float(case.get("timeout", 10.0))
    try:
        _write_files(folder, case.get("files", {}))
        main = folder / case.get("main", "")
        names = {Path(n).name for n in case.get("files", {})} | {case.get("main", ""), str(main)}
        mode = case.get("mode", "scenario")
        cap = int(case.get("steps_cap", 20))
        signal.setitimer(signal.ITIMER_REAL, limit)
        start = time.perf_counter()
        try:
            if mode == "selftest":  # the harness' own tests: die, hang or overrun
                _selftest(case["action"])
                results.append({"step": "selftest", "outcome": "ok", "verdict": "pass"})
            elif mode == "scenario":
                text = case["files"][case["main"]].get("text", "")
                _, exc, warned, tb = _attempt(lambda: _run_scenario(main, cap))
                res = _describe("scenario", exc, warned, tb)
                results.append(_verdict(res, exc, _doc(text), names, located=False))
            else:
                world, exc, warned, tb = _attempt(lambda: platoon.stage.load_world(main))
                res = _describe("world", exc, warned, tb)
                results.append(_verdict(res, exc, None, names, located=False))
                if case.get("strict"):
                    _, exc2, warned, tb = _attempt(
                        lambda: platoon.stage.load_world(main, strict=True)
                    )
                    res = _describe("world_strict", exc2, warned, tb)
                    results.append(_verdict(res, exc2, None, names, located=False))
                if mode == "stage":
                    n = len(world.robots) if exc is None else 0
                    robots = (
                        "w = " + json.dumps([round(0.5 * i, 3) for i in range(n)])
                        if 0 < n <= 50
                        else "count = 3"
                    )
                    text = STAGE_SCENARIO.format(
                        steps=int(case.get("steps", 5)),
                        robots=robots,
                        stage=json.dumps(case["main"]),
                    ) + case.get("scenario_extra", "")
                    sc_path = folder / "fuzz-stage.toml"
                    sc_path.write_text(text, encoding="utf-8")
                    _, exc, warned, tb = _attempt(lambda: _run_scenario(sc_path, cap))
                    res = _describe("stage_scenario", exc, warned, tb)
                    names2 = names | {sc_path.name, str(sc_path)}
                    results.append(_verdict(res, exc, _doc(text), names2, located=True))
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        elapsed = time.perf_counter() - start
        for r in results:
            r["elapsed"] = round(elapsed, 4)
    except CaseTimeout:
        why = f"CaseTimeout: past the soft limit of {limit:g} s"
        results.append({"step": "case", "outcome": "timeout", "verdict": "fail", "why": why})
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return results


def main() -> None:
    mem_mb = int(os.environ.get("PLATOON_FUZZ_MEMORY_MB", "4096"))
    if mem_mb > 0:  # an allocation the checks let through fails here, not on the machine
        resource.setrlimit(resource.RLIMIT_AS, (mem_mb << 20, mem_mb << 20))
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 1000))
    signal.signal(signal.SIGALRM, _alarm)
    import platoon  # noqa: F401  (imported before the first case, outside its time)

    base = Path(tempfile.mkdtemp(prefix="platoon-fuzz-"))
    out = sys.stdout
    sys.stdout = sys.stderr  # whatever the library prints stays off the protocol
    try:
        out.write(json.dumps({"ready": True}) + "\n")
        out.flush()
        for line in sys.stdin:
            if not line.strip():
                continue
            case = json.loads(line)
            try:
                results = run_case(case, base)
            except BaseException as exc:  # the harness itself: still one line per case
                results = [
                    {
                        "step": "worker",
                        "outcome": "error",
                        "type": type(exc).__name__,
                        "text": str(exc)[:400],
                        "verdict": "fail",
                        "why": f"worker: {type(exc).__name__}: {str(exc)[:200]}",
                    }
                ]
            out.write(json.dumps({"id": case.get("id"), "results": results}, default=str) + "\n")
            out.flush()
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
