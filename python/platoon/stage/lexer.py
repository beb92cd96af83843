"""Stage's lexer: tokens with their FILE:LINE:COL, ``include`` spliced in, warnings collected."""

from __future__ import annotations

import os
import re
import string
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from ..errors import ConfigError

_WORD_CHARS = frozenset(string.ascii_letters + string.digits + ".-_[]")
_NUM_CHARS = frozenset("+-.0123456789")
_NUM_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INDEXED_RE = re.compile(r"[A-Za-z][A-Za-z0-9._-]*\[\d+\]\Z")
_CHAR_HINTS = {
    ",": " (separate tuple values with blanks, not commas)",
    ";": " (statements need no terminator)",
    "=": " (write 'name value', without '=')",
    "{": " (entities use '(' and ')')",
    "}": " (entities use '(' and ')')",
    "'": " (strings use double quotes)",
}


class _Tok(NamedTuple):
    kind: str  # word num str ( ) [ ] eol eof
    text: str
    file: str
    line: int
    col: int

    @property
    def loc(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


def _describe(t: _Tok) -> str:
    return {
        "eol": "the end of the line",
        "eof": "the end of the file",
        "word": f"the word {t.text!r}",
        "num": f"the number {t.text}",
        "str": f'the string "{t.text}"',
    }.get(t.kind, f"{t.text!r}")


class _Warnings:
    def __init__(self) -> None:
        self.items: dict[str, tuple[str, int, int]] = {}  # message -> (file, line, col)

    def add(self, where: str, message: str) -> None:
        file, line, col = [*where.rsplit(":", 2), "0", "0"][:3]
        ok = line.isdigit() and col.isdigit()
        key = (file, int(line), int(col)) if ok else (where, 0, 0)
        self.items.setdefault(f"{where}: {message}", key)

    def sorted(self, files: Sequence[Path]) -> list[str]:
        """Messages in file order (the world, then includes as read), then line and column."""
        order = {str(f): i for i, f in reversed(list(enumerate(files)))}
        return sorted(
            self.items, key=lambda m: (order.get(self.items[m][0], -1), *self.items[m][1:])
        )


def is_file(path: Path) -> bool:
    """Whether ``path`` is a file; False for names no file can have (too long, NUL bytes), which
    ``Path.is_file`` raises on in Python 3.11."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def shown(name: str) -> str:
    """A file name for a message: whole when short, else its start and its length."""
    return name if len(name) <= 80 else f"{name[:72]}... ({len(name)} characters)"


def _resolve_path(
    name: str, top_dir: Path, from_file: Path, where: str, what: str, strict: bool, warn: _Warnings
) -> Path:
    """Stage's rule: relative to the top-level world's folder, then STAGEPATH with the basename."""
    p = Path(name)
    cands: list[Path] = []
    if p.is_absolute():
        cands.append(p)
    else:
        cands.append(top_dir / p)
        if not strict and from_file.parent != top_dir:
            cands.append(from_file.parent / p)
    cands += [Path(d) / p.name for d in os.environ.get("STAGEPATH", "").split(os.pathsep) if d]
    found = [c for c in cands if is_file(c)]
    if not found:
        looked = ", ".join(shown(str(c)) for c in cands)
        raise ConfigError(where, f"{what} {shown(name)!r} not found (looked for {looked})")
    both = len(cands) > 1 and not p.is_absolute() and cands[0] in found and cands[1] in found
    if both and not cands[0].samefile(cands[1]):
        warn.add(
            where,
            f"{what} {name!r} is read from {cands[0]} (relative to the top-level world, as "
            f"Stage does), not from {cands[1]} beside the including file",
        )
    return Path(os.path.normpath(found[0]))


class _Lexer:
    def __init__(self, top: Path, strict: bool, warn: _Warnings) -> None:
        self.top_dir = top.parent
        self.strict = strict
        self.warn = warn
        self.files: list[Path] = []

    def lex_file(self, path: Path, stack: tuple[Path, ...], where: str) -> list[_Tok]:
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ConfigError(where, f"cannot read {str(path)!r}: {e.strerror or e}") from e
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = data.decode("latin-1")
        self.files.append(path)
        return self._lex(text, path, stack)

    def _lex(self, text: str, path: Path, stack: tuple[Path, ...]) -> list[_Tok]:
        fname = str(path)
        toks: list[_Tok] = []
        n = len(text)
        i = lstart = 1 if text.startswith("\ufeff") else 0
        line = 1
        while i < n:
            c = text[i]
            col = i - lstart + 1
            if c in " \t":
                i += 1
            elif c in "\r\n":
                toks.append(_Tok("eol", "", fname, line, col))
                i += 2 if i + 1 < n and text[i + 1] in "\r\n" and text[i + 1] != c else 1
                line += 1
                lstart = i
            elif c == "#":
                while i < n and text[i] not in "\r\n":
                    i += 1
            elif c == '"':
                j = i + 1
                while j < n and text[j] not in '"\r\n':
                    j += 1
                if j >= n or text[j] != '"':
                    raise ConfigError(
                        f"{fname}:{line}:{col}",
                        "unterminated string: a string must be closed by '\"' on the same line",
                    )
                toks.append(_Tok("str", text[i + 1 : j], fname, line, col))
                i = j + 1
            elif c in "()[]":
                toks.append(_Tok(c, c, fname, line, col))
                i += 1
            elif c.isascii() and c.isalpha():
                j = i + 1
                while j < n and text[j] in _WORD_CHARS:
                    j += 1
                word = text[i:j]
                tok = _Tok("word", word, fname, line, col)
                if word == "include":
                    i = self._include(text, j, tok, toks, path, stack, line, lstart)
                    continue
                if ("[" in word or "]" in word) and not _INDEXED_RE.match(word):
                    raise ConfigError(
                        tok.loc,
                        f"syntax error: {word!r} is not a name (a name may only end in [index]); "
                        "put a blank between a property name and its '['",
                    )
                toks.append(tok)
                i = j
            elif c in _NUM_CHARS:
                j = i + 1
                while j < n and text[j] in _NUM_CHARS:
                    j += 1
                if re.match(r"[eE][+-]?\d", text[j : j + 3]):
                    if self.strict:
                        raise ConfigError(
                            f"{fname}:{line}:{col}",
                            f"syntax error: Stage reads no exponents ({text[i : j + 3]}...); "
                            "write the number out",
                        )
                    j += 2 if text[j + 1] in "+-" else 1
                    while j < n and text[j].isdigit():
                        j += 1
                num = text[i:j]
                if not _NUM_RE.match(num):
                    raise ConfigError(f"{fname}:{line}:{col}", f"malformed number {num!r}")
                toks.append(_Tok("num", num, fname, line, col))
                i = j
            else:
                raise ConfigError(
                    f"{fname}:{line}:{col}",
                    f"syntax error: unexpected character {c!r}{_CHAR_HINTS.get(c, '')}",
                )
        toks.append(_Tok("eol", "", fname, line, n - lstart + 1))
        return toks

    def _include(
        self,
        text: str,
        j: int,
        tok: _Tok,
        toks: list[_Tok],
        path: Path,
        stack: tuple[Path, ...],
        line: int,
        lstart: int,
    ) -> int:
        n = len(text)
        k = j
        while k < n and text[k] in " \t":
            k += 1
        if k == j or k >= n or text[k] != '"':
            raise ConfigError(
                tok.loc, 'include needs a blank and a quoted path: include "file.inc"'
            )
        e = k + 1
        while e < n and text[e] not in '"\r\n':
            e += 1
        where = f"{tok.file}:{line}:{k - lstart + 1}"
        if e >= n or text[e] != '"':
            raise ConfigError(where, "unterminated string: the include path must be closed by '\"'")
        name = text[k + 1 : e]
        target = _resolve_path(
            name, self.top_dir, path, where, "include file", self.strict, self.warn
        )
        if any(target.resolve() == s.resolve() for s in (*stack, path)):
            raise ConfigError(where, f"include cycle: {name!r} includes itself")
        if len(stack) > 32:
            raise ConfigError(where, "includes nested too deeply")
        toks.extend(self.lex_file(target, (*stack, path), where))
        while e < n and text[e] not in "\r\n":  # Stage discards the rest of the line
            e += 1
        return e
