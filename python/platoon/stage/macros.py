"""``define`` macros expanded into a tree of typed nodes (inheritance, shadowing, first wins)."""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass, field

from ..errors import ConfigError
from .lexer import _Tok, _Warnings
from .parser import _MAX_DEPTH, _Define, _Ent, _Prop

_MODEL_TYPES = frozenset(
    {
        "model",
        "position",
        "ranger",
        "camera",
        "fiducial",
        "blobfinder",
        "blinkenlight",
        "bumper",
        "gripper",
        "actuator",
        "lightindicator",
    }
)
_BUILTINS = _MODEL_TYPES | {"window", "block", "sensor"}
# Lenient mode only: Stage 2/3 or convention names read as a built-in (Stage 4.3 stops on them).
_LEGACY_TYPES = {
    "laser": ("laser", "Stage 2/3 type 'laser' (Stage 4.3: ranger with a sensor( ... ))"),
    "floorplan": ("model", "'floorplan' is not built in (define it or include map.inc)"),
}
_MAX_NODES = 200_000


def _suggest(name: str, choices: Sequence[str]) -> str:
    if len(name) > 40:  # not a typo of anything; difflib would cost its length squared
        return ""
    close = difflib.get_close_matches(name, sorted(choices), n=1, cutoff=0.75)
    return f"; did you mean {close[0]!r}?" if close else ""


@dataclass(slots=True, eq=False)
class _Node:
    type: str
    tok: _Tok
    macro: str | None
    props: dict[str, _Prop] = field(default_factory=dict)
    children: list[_Node] = field(default_factory=list)


class _Expander:
    def __init__(self, strict: bool, warn: _Warnings, all_defines: set[str]) -> None:
        self.strict = strict
        self.warn = warn
        self.macros: dict[str, _Define] = {}
        self.all_defines = all_defines
        self.count = 0

    def run(self, items: list[_Prop | _Ent | _Define]) -> tuple[dict[str, _Prop], list[_Node]]:
        globals_: dict[str, _Prop] = {}
        nodes: list[_Node] = []
        for it in items:
            if isinstance(it, _Define):
                first = self.macros.get(it.name.text)
                if first is None:
                    self.macros[it.name.text] = it
                else:
                    self.warn.add(
                        it.name.loc,
                        f"macro {it.name.text!r} is already defined at {first.name.loc}; "
                        "this second define is ignored (the first wins, as in Stage)",
                    )
            elif isinstance(it, _Prop):
                globals_[it.name] = it
            else:
                node = self.instantiate(it, 0)
                if node is not None:
                    nodes.append(node)
        for d in self.macros.values():  # a define with an unknown parent is an error even unused
            self._chain(d.name)
        return globals_, nodes

    def _chain(self, word: _Tok) -> tuple[str, list[_Define]] | None:
        chain: list[_Define] = []
        name = word.text
        while name in self.macros:
            d = self.macros[name]
            if d in chain:
                loop = " -> ".join([c.name.text for c in chain] + [name])
                raise ConfigError(d.name.loc, f"macro inheritance cycle: {loop}")
            chain.append(d)
            name = d.parent.text
        chain.reverse()
        if name in _BUILTINS:
            return name, chain
        at = chain[0].parent if chain else word
        if name in _LEGACY_TYPES and not self.strict:
            root, why = _LEGACY_TYPES[name]
            self.warn.add(at.loc, f"{why}; read as {root!r}")
            return root, chain
        if chain:
            known = sorted(_BUILTINS | set(self.macros))
            raise ConfigError(
                at.loc,
                f"define {chain[0].name.text}: unknown parent type {name!r} (neither a built-in "
                f"Stage type nor a macro){_suggest(name, known)}",
            )
        return None

    def instantiate(self, ent: _Ent, depth: int) -> _Node | None:
        if depth > _MAX_DEPTH:
            raise ConfigError(ent.tok.loc, "models nested too deeply (a macro that uses itself?)")
        self.count += 1
        if self.count > _MAX_NODES:
            raise ConfigError(ent.tok.loc, f"more than {_MAX_NODES} entities after macro expansion")
        res = self._chain(ent.tok)
        if res is None:
            word = ent.tok.text
            if word in self.all_defines:
                hint = "; it is defined further down, and Stage needs the define before its use"
            else:
                hint = _suggest(word, sorted(_BUILTINS | set(self.macros)))
            msg = f"unknown model type {word!r}{hint}"
            if self.strict:
                raise ConfigError(ent.tok.loc, msg)
            self.warn.add(ent.tok.loc, msg + "; ignored with its contents")
            return None
        root, chain = res
        node = _Node(root, ent.tok, ent.tok.text if chain else None)
        for body in [*(d.items for d in chain), ent.items]:
            for it in body:
                if isinstance(it, _Prop):
                    node.props[it.name] = it
                else:
                    child = self.instantiate(it, depth + 1)
                    if child is not None:
                        node.children.append(child)
        return node
