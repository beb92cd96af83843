"""Value checks shared by every scenario section: each raises a :class:`ConfigError` naming the
field (dotted as in the TOML file) and what is allowed."""

from __future__ import annotations

import contextlib
import difflib
import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import MISSING, fields
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import ConfigError
from .toml import _toml_key

#: The largest integer a count or index may be: the core's u64 and numpy's int64 both hold it.
MAX_INT = 2**63 - 1
#: Most robots the core takes: it orders them with 32-bit indices.
MAX_ROBOTS = 2**32 - 1


def _fmt(v: Any) -> str:
    """A number for a message: short (%g-style) however large, exact when that is short."""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        s = str(int(v))
        digits = s.lstrip("-")
        if len(digits) <= 12:
            return s
        if len(digits) < 300:
            return f"{float(v):.6g}"
        mantissa = f"{digits[0]}.{digits[1:6]}".rstrip("0").rstrip(".")
        return f"{'-' if s.startswith('-') else ''}{mantissa}e+{len(digits) - 1}"
    if isinstance(v, (float, np.floating)):
        r = repr(float(v))
        return r if len(r) <= 12 else f"{float(v):.6g}"
    return repr(v)


# Runs of 16 digits or more, shortened in messages: Rust prints floats in full (1e308 as
# 309 digits), and reprs of lists and tables hold integers as given.
_LONG_NUMBER = re.compile(r"-?\d{16,}(?:\.\d*)?")


def _short_numbers(text: str) -> str:
    return _LONG_NUMBER.sub(lambda m: _fmt(float(m.group())), text)


def _show(value: Any) -> str:
    """A value for a message: numbers as :func:`_fmt` writes them, anything else as its repr,
    cut to 60 characters (a 10^4-element list is not echoed whole)."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return _fmt(value)
    r = _short_numbers(repr(value))
    return r if len(r) <= 60 else r[:57] + "..."


#: Keys and names longer than this are shown cut in fields and messages (a 5000-character key
#: is not echoed whole, nor looked up for a "did you mean").
NAME_SHOWN = 40


def _cut(name: str) -> str:
    """``name`` whole when short, else its start and its length."""
    if len(name) <= NAME_SHOWN:
        return name
    return f"{name[: NAME_SHOWN - 8]}... ({len(name)} characters)"


def _key(prefix: str, key: str) -> str:
    """``prefix.key``, the key quoted as TOML writes it where it is not a bare key (``""``), cut
    when long."""
    shown = _toml_key(key) if len(key) <= NAME_SHOWN else json.dumps(_cut(key))
    return f"{prefix}.{shown}" if prefix else shown


def _suggest(name: str, allowed: Sequence[str]) -> str:
    if len(name) > NAME_SHOWN:  # not a typo of anything; difflib would cost its length squared
        return ""
    lowered = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.6)
    return f"; did you mean '{lowered[close[0]]}'?" if close else ""


def _real(field_: str, value: Any) -> float:
    """A number of any value (inf and NaN too): for values whose range the core checks."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(field_, f"must be a number, got {_show(value)}")
    try:
        return float(value)
    except OverflowError:  # an integer past float range
        raise ConfigError(field_, f"must be a finite number, got {_fmt(value)}") from None


def _number(field_: str, value: Any) -> float:
    v = _real(field_, value)
    if not math.isfinite(v):
        raise ConfigError(field_, f"must be a finite number, got {_fmt(v)}")
    return v


def _positive(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v <= 0:
        raise ConfigError(field_, f"must be > 0, got {_fmt(v)}")
    return v


def _non_negative(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v < 0:
        raise ConfigError(field_, f"must be >= 0, got {_fmt(v)}")
    return v


def _int(field_: str, value: Any, minimum: int, maximum: int = MAX_INT) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(field_, f"must be an integer >= {minimum}, got {_show(value)}")
    if value < minimum:
        raise ConfigError(field_, f"must be an integer >= {minimum}, got {_fmt(value)}")
    if value > maximum:
        raise ConfigError(
            field_, f"must be an integer <= {_fmt(maximum)} ({maximum}), got {_fmt(value)}"
        )
    return int(value)


def _integer(field_: str, value: Any) -> int:
    """An integer of any value: for counts whose range the core checks."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(field_, f"must be an integer, got {_show(value)}")
    return int(value)


def _bool(field_: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(field_, f"must be true or false, got {_show(value)}")
    return bool(value)


def _mapping(field_: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(field_, f"must be a table, got {_show(value)}")
    return dict(value)


def _choice(field_: str, value: Any, allowed: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        hint = _suggest(value, allowed) if isinstance(value, str) else ""
        allowed_s = ", ".join(f"'{a}'" for a in allowed)
        raise ConfigError(field_, f"unknown value {_show(value)}; allowed: {allowed_s}{hint}")
    return value


def _vector(
    field_: str, value: Any, length: int | None = None, *, finite: bool = True
) -> tuple[float, ...]:
    """A list of numbers (``finite``: each one finite; else the core checks their values)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(field_, f"must be a list of numbers, got {_show(value)}")
    num = _number if finite else _real
    out = tuple(num(f"{field_}[{i}]", v) for i, v in enumerate(value))
    if length is not None and len(out) != length:
        raise ConfigError(field_, f"needs {length} numbers, got {len(out)}")
    return out


def _points(field_: str, value: Any) -> tuple[tuple[float, float], ...]:
    """A list of [x, y] points (their values checked by the core)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(field_, f"must be a list of [x, y] points, got {_show(value)}")
    return tuple(
        _vector(f"{field_}[{i}]", p, 2, finite=False)  # type: ignore[misc]
        for i, p in enumerate(value)
    )


def _array(field_: str, value: Any, ndim: int) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(field_, "must be an array of numbers of equal-length rows") from None
    if a.ndim != ndim:
        raise ConfigError(field_, f"must be {ndim}-dimensional, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(field_, "must contain only finite numbers (found NaN or inf)")
    a.setflags(write=False)
    return a


class _PicklesFields:
    """Pickles (and deep-copies) without the values cached on the instance (each
    ``cached_property``: Rust objects, arrays and memos derived from the fields), which are
    rebuilt on first use after loading: so scenarios travel to worker processes."""

    def __getstate__(self) -> dict[str, Any]:
        cls = type(self)
        return {
            k: v
            for k, v in self.__dict__.items()
            if not isinstance(getattr(cls, k, None), cached_property)
        }


# --------------------------------------------------------------------------- tables


def _table(data: Mapping[str, Any], key: str, required: bool) -> dict[str, Any]:
    v = data.get(key)
    if v is None:
        if required:
            raise ConfigError(key, f"the [{key}] table is required")
        return {}
    if not isinstance(v, Mapping):
        raise ConfigError(key, f"must be a table, got {_show(v)}")
    return dict(v)


def _located_at(field_: str, origins: Mapping[str, str]) -> str | None:
    """Where ``field_``'s value came from: its own entry, else its nearest enclosing one's."""
    while True:
        if field_ in origins:
            return origins[field_]
        cut = max(field_.rfind("."), field_.rfind("["))
        if cut <= 0:
            return None
        field_ = field_[:cut]


@contextlib.contextmanager
def _located(origins: Mapping[str, str]) -> Iterator[None]:
    """Adds to a ConfigError raised inside the place its value came from (a Stage world's
    ``file:line:col``, looked up by field in ``origins``), with its numbers shortened."""
    try:
        yield
    except ConfigError as e:
        origin = e.origin or _located_at(e.field, origins)
        message = _short_numbers(e.message)
        if origin == e.origin and message == e.message:
            raise
        raise ConfigError(e.field, message, origin=origin) from None


@contextlib.contextmanager
def _renamed(old: str, new: str) -> Iterator[None]:
    """Renames the ``old`` prefix of a ConfigError's field raised inside to ``new``."""
    try:
        yield
    except ConfigError as e:
        if e.field != old and not e.field.startswith((old + ".", old + "[")):
            raise
        raise ConfigError(new + e.field[len(old) :], e.message, origin=e.origin) from None


# --------------------------------------------------------------------------- memory


def memory() -> tuple[int | None, int | None]:
    """This machine's physical memory, total and available now, in bytes (None if unknown)."""
    total = available = None
    with contextlib.suppress(AttributeError, ValueError, OSError):
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    # Less where a cgroup or the address-space limit (ulimit -v) allows less, as the core counts.
    limits = [total] if total is not None else []
    with contextlib.suppress(OSError, ValueError), open("/sys/fs/cgroup/memory.max") as f:
        limits.append(int(f.read().strip()))
    with contextlib.suppress(ImportError, OSError, ValueError):
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            limits.append(soft)
    if limits:
        total = min(limits)
    try:  # MemAvailable counts the page cache the kernel would give back; SC_AVPHYS_PAGES not
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        with contextlib.suppress(AttributeError, ValueError, OSError):
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if available is not None and total is not None:
        available = min(available, total)
    return total, available


def human_bytes(n: int) -> str:
    """``n`` bytes for a person, as the core writes them: ``13.194 TB``, ``512 B``."""
    units = ("B", "kB", "MB", "GB", "TB", "PB", "EB")
    v, u = float(n), 0
    while v >= 1000.0 and u + 1 < len(units):
        v /= 1000.0
        u += 1
    return f"{n} B" if u == 0 else f"{v:.3f} {units[u]}"


def check_allocation(field_: str, nbytes: int, what: str) -> None:
    """Refuses ``nbytes`` of memory for ``what`` (e.g. "the initial state of 10^9 robots")
    before anything is allocated when they exceed this machine's physical memory (the core's
    rule and wording): a ConfigError naming ``field_``, the size and the machine's memory,
    instead of a MemoryError, or an allocation that swaps the machine to a halt, later."""
    total, available = memory()
    if total is not None and nbytes <= total:
        return
    if total is None and nbytes < 2**63:  # unknown memory: only what no machine has
        return
    has = "unknown memory" if total is None else f"{human_bytes(total)} of memory"
    if available is not None and total is not None:
        has += f" ({human_bytes(available)} available)"
    raise ConfigError(
        field_,
        f"{what} would need {human_bytes(nbytes)} ({nbytes} bytes); this machine has {has}",
    )


def _take(
    table: Mapping[str, Any], prefix: str, allowed: Sequence[str], angles: Sequence[str] = ()
) -> dict[str, Any]:
    """Checks keys against ``allowed`` (plus ``*_deg`` twins of ``angles``), converting degrees."""
    out: dict[str, Any] = {}
    keys = list(allowed) + [f"{a}_deg" for a in angles]
    for k, v in table.items():
        if k not in keys:
            what = "unknown key: the key is empty" if k == "" else f"unknown key{_suggest(k, keys)}"
            raise ConfigError(_key(prefix, k), f"{what} (allowed: {', '.join(keys)})")
        if k.endswith("_deg") and k[:-4] in angles:
            base = k[:-4]
            if base in table:
                raise ConfigError(f"{prefix}.{k}", f"give {base} or {k}, not both")
            out[base] = math.radians(_number(f"{prefix}.{k}", v))
        else:
            out[k] = v
    return out


def _init(cls: type, prefix: str, kwargs: dict[str, Any]) -> Any:
    try:
        return cls(**kwargs)
    except TypeError as e:
        required = [
            f.name
            for f in fields(cls)
            if f.name not in kwargs and f.default is MISSING and f.default_factory is MISSING
        ]
        if required:
            raise ConfigError(f"{prefix}.{required[0]}", "is required") from None
        raise ConfigError(prefix, str(e)) from None
