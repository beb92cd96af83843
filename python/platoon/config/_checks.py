"""Value checks shared by every scenario section: each raises a :class:`ConfigError` naming the
field (dotted as in the TOML file) and what is allowed."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, fields
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import ConfigError


def _suggest(name: str, allowed: Sequence[str]) -> str:
    lowered = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.6)
    return f"; did you mean '{lowered[close[0]]}'?" if close else ""


def _number(field_: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(field_, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(field_, f"must be a finite number, got {v}")
    return v


def _positive(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v <= 0:
        raise ConfigError(field_, f"must be > 0, got {v}")
    return v


def _non_negative(field_: str, value: Any) -> float:
    v = _number(field_, value)
    if v < 0:
        raise ConfigError(field_, f"must be >= 0, got {v}")
    return v


def _int(field_: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(field_, f"must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ConfigError(field_, f"must be an integer >= {minimum}, got {value}")
    return int(value)


def _choice(field_: str, value: Any, allowed: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        hint = _suggest(value, allowed) if isinstance(value, str) else ""
        allowed_s = ", ".join(f"'{a}'" for a in allowed)
        raise ConfigError(field_, f"unknown value {value!r}; allowed: {allowed_s}{hint}")
    return value


def _vector(field_: str, value: Any, length: int | None = None) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(field_, f"must be a list of numbers, got {value!r}")
    out = tuple(_number(f"{field_}[{i}]", v) for i, v in enumerate(value))
    if length is not None and len(out) != length:
        raise ConfigError(field_, f"needs {length} numbers, got {len(out)}")
    return out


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
        raise ConfigError(key, f"must be a table, got {v!r}")
    return dict(v)


def _take(
    table: Mapping[str, Any], prefix: str, allowed: Sequence[str], angles: Sequence[str] = ()
) -> dict[str, Any]:
    """Checks keys against ``allowed`` (plus ``*_deg`` twins of ``angles``), converting degrees."""
    out: dict[str, Any] = {}
    keys = list(allowed) + [f"{a}_deg" for a in angles]
    for k, v in table.items():
        if k not in keys:
            raise ConfigError(
                f"{prefix}.{k}" if prefix else k,
                f"unknown key{_suggest(k, keys)} (allowed: {', '.join(keys)})",
            )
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
