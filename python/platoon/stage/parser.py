"""The syntax tree of a token stream: properties, entities and ``define`` s (Stage's grammar)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError
from .lexer import _describe, _Tok


@dataclass(slots=True)
class _Prop:
    tok: _Tok  # the name
    values: list[_Tok]
    bracket: _Tok | None  # the '[' of a tuple; None for a single value

    @property
    def name(self) -> str:
        return self.tok.text

    @property
    def value_loc(self) -> str:
        """FILE:LINE:COL of the value: its '[' for a tuple, else its one token."""
        return (self.bracket or self.values[0]).loc


@dataclass(slots=True)
class _Ent:
    tok: _Tok  # the type or macro word
    items: list[_Prop | _Ent]


@dataclass(slots=True)
class _Define:
    name: _Tok
    parent: _Tok
    items: list[_Prop | _Ent]


_MAX_DEPTH = 64


class _Parser:
    def __init__(self, toks: list[_Tok]) -> None:
        last = toks[-1]
        self.toks = [*toks, _Tok("eof", "", last.file, last.line, last.col)]
        self.i = 0

    def parse(self) -> list[_Prop | _Ent | _Define]:
        return self._body(None, 0)

    def _skip_eols(self, j: int) -> int:
        while self.toks[j].kind == "eol":
            j += 1
        return j

    def _body(self, opener: _Tok | None, depth: int) -> list[_Prop | _Ent | _Define]:
        items: list[_Prop | _Ent | _Define] = []
        while True:
            t = self.toks[self.i]
            if t.kind == "eol":
                self.i += 1
                continue
            if t.kind == "eof":
                if opener is not None:
                    raise ConfigError(
                        opener.loc, "unbalanced parentheses: this '(' is never closed"
                    )
                return items
            if t.kind == ")":
                if opener is None:
                    raise ConfigError(t.loc, "unbalanced parentheses: ')' without a matching '('")
                self.i += 1
                return items
            if t.kind != "word":
                raise ConfigError(
                    t.loc, f"syntax error: expected a property or a model, got {_describe(t)}"
                )
            if t.text == "define":
                if opener is not None:
                    raise ConfigError(t.loc, "'define' is only allowed at the top level")
                items.append(self._define(t))
                continue
            nxt = self.toks[self.i + 1]
            if nxt.kind in ("num", "str", "["):
                self.i += 1
                items.append(self._value(t))
                continue
            j = self._skip_eols(self.i + 1)
            if self.toks[j].kind == "(":
                if depth >= _MAX_DEPTH:
                    raise ConfigError(t.loc, "models nested too deeply")
                self.i = j + 1
                body = self._body(self.toks[j], depth + 1)
                items.append(_Ent(t, body))  # type: ignore[arg-type]
                continue
            if nxt.kind == "word":
                raise ConfigError(
                    nxt.loc,
                    f'syntax error: a value must be a number, a "string" or a [tuple]; '
                    f'quote it ({t.text} "{nxt.text}") or add "(" for a model',
                )
            raise ConfigError(
                t.loc,
                f"syntax error: {t.text!r} needs a value on the same line, or '(' for a model; "
                f"got {_describe(nxt)}",
            )

    def _value(self, name: _Tok) -> _Prop:
        t = self.toks[self.i]
        self.i += 1
        if t.kind != "[":
            return _Prop(name, [t], None)
        values: list[_Tok] = []
        while True:
            u = self.toks[self.i]
            if u.kind == "]":
                self.i += 1
                return _Prop(name, values, t)
            if u.kind in ("num", "str"):
                values.append(u)
                self.i += 1
                continue
            if u.kind in ("eol", "eof"):
                raise ConfigError(
                    t.loc,
                    f"unclosed tuple: the '[' of {name.text!r} needs its ']' on the same line",
                )
            raise ConfigError(
                u.loc,
                f'syntax error in the tuple of {name.text!r}: only numbers and "strings", '
                f"got {_describe(u)}",
            )

    def _word(self, what: str) -> _Tok:
        self.i = self._skip_eols(self.i)
        t = self.toks[self.i]
        if t.kind != "word":
            raise ConfigError(t.loc, f"syntax error: expected {what}, got {_describe(t)}")
        self.i += 1
        return t

    def _define(self, t: _Tok) -> _Define:
        self.i += 1
        name = self._word("a macro name after 'define'")
        parent = self._word(f"the parent type of macro {name.text!r}")
        self.i = self._skip_eols(self.i)
        op = self.toks[self.i]
        if op.kind != "(":
            raise ConfigError(
                op.loc,
                f"syntax error: expected '(' to open define {name.text}, got {_describe(op)}",
            )
        self.i += 1
        body = self._body(op, 1)
        return _Define(name, parent, body)  # type: ignore[arg-type]
