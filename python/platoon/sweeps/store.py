"""A sweep's directory: the manifest, one Parquet file per finished chunk, failed chunks.

Layout of ``DIR``::

    manifest.json               what the sweep is (fingerprint, rollouts, chunks, columns) and,
                                after each run, how far it got
    sweep.toml, base.toml       the description and its base scenario (resolved), runnable again
    rollouts/chunk-000000.parquet ...   one row per rollout: rollout, the axes, the figures
    failed/chunk-000007.json    a chunk that could not run: its rollouts and the message
                                (a rollout's own error is its row's ``error`` column)
    arrays/chunk-000000.npz     kept arrays (``keep.final``, ``keep.trajectories``), if asked

Every file is written beside its place under a hidden name and renamed into it, so a chunk is
on disk whole or not at all, and the files are the truth: a chunk is done when its Parquet
file exists. Nothing else records progress, so a killed driver loses only what was in flight.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import _core
from ..errors import ConfigError
from .description import Plan, Sweep

MANIFEST = "manifest.json"
ROLLOUTS = "rollouts"
FAILED = "failed"
ARRAYS = "arrays"
#: The manifest's format; a directory of another format is refused rather than misread.
FORMAT = 1


def _pyarrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError(
            "pyarrow",
            "is needed for sweeps (their table is Parquet): pip install 'platoon[sweep]' "
            "(or 'platoon[dask]' for clusters)",
        ) from None
    return pa, pq


@contextlib.contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """A hidden temporary path beside ``path``, renamed to it once written."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _write_text(path: Path, text: str) -> None:
    with _atomic(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


class Store:
    """The directory of one sweep, opened for running it (made, or checked to hold the same
    sweep when resuming)."""

    def __init__(self, out: str | os.PathLike[str], sweep: Sweep, plan: Plan) -> None:
        pa, _ = _pyarrow()
        self.dir = Path(out)
        self.sweep, self.plan = sweep, plan
        width = max(6, len(str(max(plan.chunks - 1, 0))))
        self._name = f"chunk-{{:0{width}d}}"
        types = {"float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_(),
                 "string": pa.string()}  # fmt: skip
        fields = [pa.field("rollout", pa.int64())]
        fields += [pa.field(n, types[t]) for n, t in plan.param_types().items()]
        metric_types = {"order_settled": pa.bool_(), "stuck": pa.bool_(), "stalls": pa.int64(),
                        "waits": pa.int64()}  # fmt: skip
        metric_types |= {m: pa.bool_() for m in plan.metric_names() if m.endswith("_pass")}
        metric_types["error"] = pa.string()  # why a rollout has no figures; null if it ran
        fields += [pa.field(m, metric_types.get(m, pa.float64())) for m in plan.metric_names()]
        self.schema = pa.schema(fields, metadata={"platoon.sweep": sweep.fingerprint()})
        self._open()

    # ----------------------------------------------------------------- opening

    def _open(self) -> None:
        d = self.dir
        if d.exists() and not d.is_dir():
            raise ConfigError("out", f"{d} exists and is not a directory")
        manifest = d / MANIFEST
        if d.is_dir() and not manifest.is_file() and any(d.iterdir()):
            raise ConfigError(
                "out", f"{d} is not empty and holds no sweep ({MANIFEST}); give a new directory"
            )
        if manifest.is_file():
            old = read_manifest(d)
            if old.get("fingerprint") == self.sweep.fingerprint() and old.get("metrics") != list(
                self.plan.metric_names()
            ):
                raise ConfigError(
                    "out",
                    f"{d} holds this sweep written by another version of platoon "
                    f"({old.get('platoon')}), whose rows have other columns: finish it with "
                    "that version, or give another directory",
                )
            if old.get("fingerprint") != self.sweep.fingerprint():
                raise ConfigError(
                    "out",
                    f"{d} holds another sweep ({old.get('name')!r}, fingerprint "
                    f"{old.get('fingerprint')}; this one is {self.sweep.fingerprint()}): give "
                    "another directory, or the same description to resume it",
                )
        try:
            for sub in (ROLLOUTS, FAILED, ARRAYS):
                (d / sub).mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".platoon-", dir=d)
            os.close(fd)
            os.unlink(probe)
            for sub in (ROLLOUTS, FAILED, ARRAYS):  # what a killed run left half-written
                for tmp in (d / sub).glob(".*.tmp"):
                    tmp.unlink()
            if not manifest.is_file():
                _write_text(d / "base.toml", self.sweep.scenario.to_toml(resolved=False))
                _write_text(d / "sweep.toml", self.sweep.to_toml())
                self.write_manifest(done=0, failed=0, complete=False)
        except OSError as e:
            raise ConfigError("out", f"cannot write into {d}: {e.strerror or e}") from None

    # ----------------------------------------------------------------- state

    def chunk_file(self, chunk: int) -> Path:
        """The Parquet file of chunk ``chunk``."""
        return self.dir / ROLLOUTS / f"{self._name.format(chunk)}.parquet"

    def _ids(self, sub: str, suffix: str) -> set[int]:
        out = set()
        for p in (self.dir / sub).glob(f"chunk-*{suffix}"):
            with contextlib.suppress(ValueError):
                out.add(int(p.name[len("chunk-") : -len(suffix)]))
        return out

    def done(self) -> set[int]:
        """The chunks whose rows are on disk."""
        return self._ids(ROLLOUTS, ".parquet")

    def failed(self) -> set[int]:
        """The chunks recorded as failed."""
        return self._ids(FAILED, ".json")

    def forget_failed(self) -> None:
        """Drops the failure records, so that those chunks run again."""
        for c in self.failed():
            (self.dir / FAILED / f"{self._name.format(c)}.json").unlink(missing_ok=True)

    # ----------------------------------------------------------------- writing

    def write_chunk(
        self,
        chunk: int,
        metrics: Mapping[str, np.ndarray],
        arrays: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Writes chunk ``chunk``'s rows (its kept arrays first, so rows never point at
        arrays that are not there)."""
        pa, pq = _pyarrow()
        start, stop = self.plan.chunk_range(chunk)
        if arrays:
            target = self.dir / ARRAYS / f"{self._name.format(chunk)}.npz"
            with _atomic(target) as tmp, tmp.open("wb") as fh:
                np.savez(fh, **dict(arrays))  # type: ignore[arg-type]
        cols: dict[str, Any] = {"rollout": np.arange(start, stop, dtype=np.int64)}
        for n, v in self.plan.params(start, stop).items():
            cols[n] = v.astype(str) if v.dtype == object else v
        cols |= dict(metrics)
        table = pa.table(
            [pa.array(np.asarray(cols[f.name]), type=f.type) for f in self.schema],
            schema=self.schema,
        )
        with _atomic(self.chunk_file(chunk)) as tmp:
            pq.write_table(table, tmp)

    def write_failed(self, chunk: int, message: str) -> None:
        """Records chunk ``chunk`` as failed with ``message``."""
        start, stop = self.plan.chunk_range(chunk)
        record = {"chunk": chunk, "rollouts": [start, stop], "error": message}
        _write_text(self.dir / FAILED / f"{self._name.format(chunk)}.json", json.dumps(record))

    def write_manifest(
        self, *, done: int, failed: int, complete: bool, warnings: Mapping[str, int] | None = None
    ) -> None:
        """The manifest: what the sweep is, and how far it got (``done`` and ``failed``
        chunks; ``warnings``: the scenario checks' messages, with how many chunks gave each)."""
        sw, plan = self.sweep, self.plan
        data = {
            "format": FORMAT,
            "platoon": _core.__version__,
            "name": sw.name,
            "description": sw.description,
            "fingerprint": sw.fingerprint(),
            "rollouts": plan.rollouts,
            "chunk": sw.chunk,
            "chunks": plan.chunks,
            "robot_mode": plan.robot_mode,
            "axes": {
                n: {"size": s.size, "spec": s.to_toml()}
                for n, s in sw.axes.items()  # type: ignore[union-attr]
            },
            "order": list(plan.names),
            "params": plan.param_types(),
            "metrics": list(plan.metric_names()),
            "keep": sw.keep.to_dict(),
            "plot": sw.plot.to_dict(),
            "status": {
                "done_chunks": done,
                "failed_chunks": failed,
                "complete": complete,
                "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            },
            "warnings": dict(warnings or {}),
        }
        _write_text(self.dir / MANIFEST, json.dumps(data, indent=1, default=str))


# --------------------------------------------------------------------------- reading


def read_manifest(out: str | os.PathLike[str]) -> dict[str, Any]:
    """A sweep directory's manifest (a ConfigError naming it if missing or unreadable)."""
    p = Path(out) / MANIFEST
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(out), f"not a sweep directory: {MANIFEST} is missing") from None
    except (OSError, ValueError) as e:
        raise ConfigError(str(p), f"cannot read: {e}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigError(str(p), f"not a sweep manifest of format {FORMAT}")
    return data


def read_table(out: str | os.PathLike[str]) -> Any:
    """The rows of a sweep directory as one ``pyarrow.Table``, sorted by rollout (every
    finished chunk; ``.to_pandas()`` for a DataFrame)."""
    pa, pq = _pyarrow()
    read_manifest(out)
    files = sorted((Path(out) / ROLLOUTS).glob("chunk-*.parquet"))
    if not files:
        raise ConfigError(str(out), "no finished chunk yet: the table is empty")
    table = pa.concat_tables([pq.read_table(f) for f in files])
    return table.sort_by("rollout")


def read_failed(out: str | os.PathLike[str]) -> dict[int, dict[str, Any]]:
    """The failed chunks of a sweep directory: chunk -> {"rollouts": [start, stop], "error"}."""
    out_d = Path(out)
    got = {}
    for p in sorted((out_d / FAILED).glob("chunk-*.json")):
        rec = json.loads(p.read_text(encoding="utf-8"))
        got[int(rec["chunk"])] = rec
    return got


def load_arrays(out: str | os.PathLike[str], rollout: int) -> dict[str, np.ndarray]:
    """The arrays kept for rollout ``rollout`` (``keep.final``: ``final_x``, ``final_w``,
    ``final_w_star``; ``keep.trajectories``: ``t`` and each array recorded)."""
    m = read_manifest(out)
    if not 0 <= rollout < m["rollouts"]:
        raise ConfigError("rollout", f"must be in [0, {m['rollouts']}), got {rollout}")
    chunk = rollout // m["chunk"]
    files = list((Path(out) / ARRAYS).glob(f"chunk-*{chunk}.npz"))
    files = [f for f in files if int(f.name[6:-4]) == chunk]
    if not files:
        raise ConfigError("rollout", f"no arrays kept for rollout {rollout} (chunk {chunk})")
    with np.load(files[0]) as data:
        ids = data["rollout"]
        where = np.flatnonzero(ids == rollout)
        out_arrays: dict[str, np.ndarray] = {}
        for key in data.files:
            if key.endswith(".rollouts") or key == "rollout":
                continue
            name, _, group = key.rpartition("@")
            pos = np.flatnonzero(data[f"@{group}.rollouts"] == rollout)
            if pos.size:
                a = data[key]
                out_arrays[name] = a if name == "t" else a[int(pos[0])]
        if not where.size:
            raise ConfigError("rollout", f"rollout {rollout} is not in its chunk's arrays")
    return out_arrays
