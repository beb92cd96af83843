"""TOML: read with :mod:`tomllib`, written by a small writer that keeps arrays on one line."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ConfigError


def loads(text: str, source: str) -> dict[str, Any]:
    """Parses a TOML document; any failure is a ConfigError naming ``source`` (the file), with
    line and column where tomllib gives them."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(source, f"malformed TOML: {e}") from None
    except RecursionError:
        raise ConfigError(source, "malformed TOML: arrays or tables nested too deeply") from None
    except Exception as e:  # tomllib's own failures (MemoryError, ...) as ConfigErrors too
        raise ConfigError(source, f"cannot read TOML: {type(e).__name__}: {e}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON escapes are valid TOML basic strings
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        if v and isinstance(v[0], (list, tuple)):  # a matrix: one row per line
            return "[\n" + "".join(f"    {_toml_value(row)},\n" for row in v) + "]"
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    """``k`` as a TOML key: bare where TOML allows (A-Z a-z 0-9 _ -), else quoted (``""``)."""
    bare = k != "" and k.isascii() and k.replace("_", "").replace("-", "").isalnum()
    return k if bare else json.dumps(k, ensure_ascii=False)


def dump_toml(data: Mapping[str, Any]) -> str:
    """Writes scenario tables as compact TOML: scalars first, then one ``[table]`` each."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items() if not _is_table(v)]
    for k, v in data.items():
        if _is_table(v):
            lines += ["", f"[{_toml_key(k)}]"]
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)
