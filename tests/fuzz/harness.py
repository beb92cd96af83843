"""The parent side of the fuzz suite: worker subprocesses, the run's settings and its tally.

Cases go to ``_worker.py`` subprocesses as JSON lines, one at a time per worker. A worker that
dies (a signal, an abort) or does not answer within the hard limit (a hang: it is killed) is
replaced by a new one, and the case is recorded as ``crash`` or ``hang``. Every outcome is
tallied by generator and class; failures are kept, the smallest input per signature, and
written with the counts to ``tests/fuzz/last_run.json`` at the end of the session.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from _worker import LOCATION, short

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
WORKER = HERE / "_worker.py"
SUMMARY = HERE / "last_run.json"
__all__ = ["LOCATION", "TALLY", "Pool", "check", "hypothesis_settings"]

#: Cases per generator in the default (CI) run, sized so that the whole fuzz suite takes about
#: a minute on 2 cores; PLATOON_FUZZ_EXAMPLES=N runs N cases in all, split in these proportions.
CI_CASES = {"scenario": 1000, "expression": 500, "stage": 300}
SPLIT = {"scenario": 0.6, "expression": 0.25, "stage": 0.15}


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name, "")
    return int(value) if value.strip() else default


#: The on-demand run's total number of cases (0: the CI run).
TOTAL = _env_int("PLATOON_FUZZ_EXAMPLES", 0)
#: Worker subprocesses (cases of one example run on them side by side).
WORKERS = max(1, _env_int("PLATOON_FUZZ_WORKERS", 1))
#: The soft limit of one case (the worker stops it), and the hard one (the worker is killed).
CASE_SECONDS = float(os.environ.get("PLATOON_FUZZ_CASE_SECONDS", "10"))
HARD_SECONDS = CASE_SECONDS + 20
#: Keep going after a failure and fail at the end with every signature (the on-demand
#: default), instead of failing the first bad example and letting hypothesis shrink it.
KEEP_GOING = os.environ.get("PLATOON_FUZZ_KEEP_GOING", "1" if TOTAL else "0") == "1"
#: A seed for the on-demand run (default: random); the CI run is derandomized.
SEED = os.environ.get("PLATOON_FUZZ_SEED", "")


def cases_for(generator: str) -> int:
    """How many cases ``generator`` runs this session."""
    if TOTAL:
        return max(1, round(TOTAL * SPLIT[generator]))
    return CI_CASES[generator]


def hypothesis_settings(generator: str) -> Any:
    """Settings for one generator's test: reproducible in CI, as many examples as asked."""
    from hypothesis import HealthCheck, Phase, settings

    phases = list(Phase)
    if KEEP_GOING:
        phases = [p for p in phases if p not in (Phase.shrink, Phase.explain)]
    return settings(
        max_examples=cases_for(generator),
        deadline=None,
        derandomize=not (TOTAL and not SEED),
        database=None,
        phases=phases,
        suppress_health_check=list(HealthCheck),
        print_blob=True,
    )


def maybe_seed(fn: Any) -> Any:
    """Applies PLATOON_FUZZ_SEED to an on-demand run's test."""
    if TOTAL and SEED:
        from hypothesis import seed

        return seed(int(SEED))(fn)
    return fn


class Worker:
    """One ``_worker.py`` subprocess."""

    def __init__(self) -> None:
        env = dict(os.environ)
        env |= {"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), env.get("PYTHONPATH")]))
        self.stderr = tempfile.TemporaryFile()  # noqa: SIM115  (closed by close())
        self.proc = subprocess.Popen(
            [sys.executable, "-u", str(WORKER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            cwd=ROOT,
            env=env,
        )
        self.buffer = b""
        ready = self._read_line(120.0)
        if ready is None or not json.loads(ready).get("ready"):
            raise RuntimeError(f"the fuzz worker did not start: {self.stderr_tail()}")

    def _read_line(self, timeout: float) -> bytes | None:
        """One line from the worker, or None on EOF or timeout (``self.timed_out`` says which)."""
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        self.timed_out = False
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in self.buffer:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.timed_out = True
                    return None
                if not sel.select(left):
                    continue
                chunk = os.read(fd, 1 << 16)
                if not chunk:
                    return None
                self.buffer += chunk
        line, _, self.buffer = self.buffer.partition(b"\n")
        return line

    def stderr_tail(self, since: int | None = None) -> str:
        """What the worker wrote to stderr: from offset ``since`` (its start, 3000 characters)
        or its last 2000 characters."""
        self.stderr.seek(0, os.SEEK_END)
        size = self.stderr.tell()
        self.stderr.seek(max(0, size - 2000) if since is None else since)
        return self.stderr.read(3000).decode("utf-8", "replace")

    def _stderr_size(self) -> int:
        self.stderr.seek(0, os.SEEK_END)
        return self.stderr.tell()

    def run(self, case: dict[str, Any]) -> list[dict[str, Any]] | dict[str, Any]:
        """The case's outcomes, or a dict describing how the worker died on it."""
        assert self.proc.stdin is not None
        start = time.perf_counter()
        since = self._stderr_size()
        try:
            self.proc.stdin.write((json.dumps(case) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass
        hard = float(case.get("hard_timeout", HARD_SECONDS))
        line = self._read_line(hard)
        if line is not None:
            return json.loads(line)["results"]
        elapsed = round(time.perf_counter() - start, 3)
        if self.timed_out:
            self.kill()
            return {
                "outcome": "hang",
                "why": f"no answer in {hard:g} s",
                "elapsed": elapsed,
            }
        rc = self.proc.wait()
        name = (
            signal.Signals(-rc).name if rc < 0 and -rc in signal.Signals._value2member_map_ else rc
        )
        return {
            "outcome": "crash",
            "why": f"the worker died ({name})",
            "stderr": self.stderr_tail(since),
            "elapsed": elapsed,
        }

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        if self.alive():
            self.proc.kill()
        self.proc.wait()

    def close(self) -> None:
        if self.alive():
            assert self.proc.stdin is not None
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.kill()
        self.stderr.close()


class Pool:
    """Worker subprocesses, replaced when one dies; runs cases side by side."""

    def __init__(self, size: int = WORKERS) -> None:
        self.workers: list[Worker | None] = [None] * size
        self.restarts = 0

    def _worker(self, i: int) -> Worker:
        w = self.workers[i]
        if w is None or not w.alive():
            if w is not None:
                w.close()
                self.restarts += 1
            w = self.workers[i] = Worker()
        return w

    def run(self, cases: Sequence[dict[str, Any]]) -> list[list[dict[str, Any]]]:
        """Each case's outcomes (a crash or hang is one outcome with verdict ``fail``)."""
        results: list[Any] = [None] * len(cases)

        def lane(i: int) -> None:
            for j in range(i, len(cases), len(self.workers)):
                got = self._worker(i).run(cases[j])
                if isinstance(got, dict):  # the worker died on it, or was killed
                    got = [{"step": "worker", **got, "verdict": "fail"}]
                results[j] = got

        if len(self.workers) == 1 or len(cases) == 1:
            lane(0)
        else:
            threads = [threading.Thread(target=lane, args=(i,)) for i in range(len(self.workers))]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        return results

    def close(self) -> None:
        for w in self.workers:
            if w is not None:
                w.close()


# --------------------------------------------------------------------------- the tally


def signature(res: dict[str, Any]) -> str:
    """A failure's kind: class, exception type, field and message with numbers and names
    blotted out (so that one defect is one signature)."""
    kind = res.get("outcome")
    if kind in ("crash", "hang"):
        return f"{kind}: {_blot(res.get('why', ''))}"
    if kind == "config_error":  # the rule it broke, and what its message says
        detail = _blot(res.get("message", "")).split("(")[0]
        return f"config_error ({_blot(res.get('why', ''))[:50]}): {detail[:40]}".strip()
    return f"{kind} {res.get('type', '')}: {_blot(res.get('text', ''))[:70]}".strip()


def _blot(text: str) -> str:
    """Numbers, quoted names, long runs and temporary paths blotted out of a message."""
    text = re.sub(r"/tmp/\S+?/", "", short(text, 10_000))
    text = re.sub(r"'[^']*'|\"[^\"]*\"", "'_'", text)
    text = re.sub(r"(\w)\*\d+", r"\1*", text)
    text = re.sub(r"\S*\.(world|inc|toml)(:\d+)+", "FILE:L:C", text)
    return re.sub(r"[-+]?\d[\d_.,]*(e[-+]?\d+)?", "N", text)


class Tally:
    """Counts by generator and class, and the smallest failing case of each signature."""

    def __init__(self) -> None:
        self.counts: dict[str, Counter[str]] = defaultdict(Counter)
        self.steps: dict[str, Counter[str]] = defaultdict(Counter)
        self.errors: dict[str, Counter[str]] = defaultdict(Counter)
        self.failures: dict[str, dict[str, Any]] = {}
        self.fail_counts: Counter[str] = Counter()
        self.seconds: Counter[str] = Counter()
        self.slowest: dict[str, float] = {}

    def add(self, generator: str, case: dict[str, Any], results: list[dict[str, Any]]) -> None:
        worst = _worst(results)
        self.counts[generator][worst["outcome"] if worst["verdict"] == "pass" else "FAIL"] += 1
        self.counts[generator]["cases"] += 1
        for r in results:
            self.steps[generator][f"{r.get('step')}:{r['outcome']}"] += 1
            if r["outcome"] in ("config_error", "simulation_error"):
                self.errors[generator][_error_kind(r)] += 1
        elapsed = max((r.get("elapsed", 0.0) for r in results), default=0.0)
        self.seconds[generator] += elapsed
        self.slowest[generator] = max(self.slowest.get(generator, 0.0), elapsed)
        for r in results:
            if r.get("verdict") != "fail":
                continue
            sig = f"[{generator}] {signature(r)}"
            self.fail_counts[sig] += 1
            size = len(json.dumps(case))
            old = self.failures.get(sig)
            if old is None or size < old["size"]:
                self.failures[sig] = {"size": size, "case": case, "result": r}

    def summary(self) -> dict[str, Any]:
        return {
            "total": TOTAL or None,
            "counts": {g: dict(c) for g, c in self.counts.items()},
            "steps": {g: dict(c) for g, c in self.steps.items()},
            "errors": {g: dict(c.most_common()) for g, c in self.errors.items()},
            "seconds_in_cases": {g: round(s, 1) for g, s in self.seconds.items()},
            "slowest_case_s": {g: round(s, 2) for g, s in self.slowest.items()},
            "failures": [
                {"signature": sig, "count": self.fail_counts[sig], **f}
                for sig, f in sorted(self.failures.items())
            ],
        }

    def write(self, path: Path = SUMMARY) -> None:
        with contextlib.suppress(OSError):
            path.write_text(json.dumps(self.summary(), indent=1, default=str) + "\n")

    def table(self) -> str:
        classes = ["ok", "warning", "config_error", "simulation_error", "FAIL"]
        lines = ["fuzz outcomes: " + " ".join(f"{c:>16}" for c in ["cases", *classes])]
        for g, c in sorted(self.counts.items()):
            row = " ".join(f"{c.get(k, 0):>16}" for k in ["cases", *classes])
            lines.append(f"  {g:<12} {row}")
        for sig, n in sorted(self.fail_counts.items()):
            lines.append(f"  FAIL x{n}: {sig[:150]}")
        return "\n".join(lines)


def _error_kind(r: dict[str, Any]) -> str:
    """An error's field (indexes and file positions blotted out) and its message's start."""
    field = re.sub(r"\[\d+\]", "[i]", r.get("field", r.get("type", "")))
    field = re.sub(r"\S*?([^/\s]+\.(world|inc|toml|png|pgm)):\d+:\d+", r"\1:L:C", field)
    field = re.sub(r"\S*/", "", field)
    msg = re.sub(r"[-+]?\d[\d_.,e+-]*", "N", r.get("message", r.get("text", "")))
    return short(f"{field}: {msg[:40]}", 120)


def _worst(results: list[dict[str, Any]]) -> dict[str, Any]:
    for r in results:
        if r.get("verdict") == "fail":
            return r
    order = ["config_error", "simulation_error", "warning", "ok"]
    return min(results, key=lambda r: order.index(r["outcome"]) if r["outcome"] in order else 0)


TALLY = Tally()


def case_id(case: dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(case, sort_keys=True).encode()).hexdigest()[:12]


class Case(dict):  # type: ignore[type-arg]
    """A worker case whose repr (in hypothesis' report of a failing example) is short."""

    def __repr__(self) -> str:
        files = {k: short(v.get("text", str(v)), 1500) for k, v in self.get("files", {}).items()}
        return f"Case(mode={self.get('mode')!r}, main={self.get('main')!r}, files={files!r})"

    def _repr_pretty_(self, p: Any, cycle: bool) -> None:
        p.text(repr(self))


def describe_failure(case: dict[str, Any], results: list[dict[str, Any]]) -> str:
    """An assertion message: what failed and the input that did it."""
    bad = [r for r in results if r.get("verdict") == "fail"]
    files = {k: (v.get("text", v)) for k, v in case.get("files", {}).items()}
    shown = json.dumps({"mode": case.get("mode"), "main": case.get("main"), "files": files},
                       indent=1)  # fmt: skip
    return (
        "fuzz case failed: "
        + short("; ".join(r.get("why", r["outcome"]) for r in bad), 500)
        + "\n"
        + short(shown)
        + "\n"
        + short(json.dumps(bad, indent=1))
    )


def check(pool: Pool, generator: str, cases: Sequence[dict[str, Any]]) -> None:
    """Runs ``cases``, tallies them and fails (unless keeping going) on a bad outcome."""
    for case in cases:
        case.setdefault("timeout", CASE_SECONDS)
        case["id"] = case_id(case)
    all_results = pool.run(cases)
    bad = []
    for case, results in zip(cases, all_results, strict=True):
        TALLY.add(generator, case, results)
        if any(r.get("verdict") == "fail" for r in results):
            bad.append(describe_failure(case, results))
    if bad and not KEEP_GOING:
        raise AssertionError("\n\n".join(bad))
