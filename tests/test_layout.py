"""The Rust core's module graph has no cycles (issue 15: field -> neighbors -> simd -> field and
sim/point <-> lanes <-> sorted were circles).

Reads the `use crate::...` and `use super::...` lines of every module outside the Python
bindings (`rust/python/`) and the test modules, and checks that the graph of the core's
modules, with `sim`'s submodules as nodes of their own, is a DAG.
"""

from __future__ import annotations

import re
from pathlib import Path

RUST = Path(__file__).resolve().parent.parent / "rust"
#: A path into the crate (in a `use` or inline, as `crate::sim::sorted::X`), or `use super::x`.
PATH = re.compile(
    r"\b(crate|(?<=use )super)::([A-Za-z_][A-Za-z0-9_]*)(?:::([A-Za-z_][A-Za-z0-9_]*))?"
)


def _node(path: Path) -> str:
    """The graph node of a source file: the top-level module, or `sim::<sub>` under sim/."""
    parts = path.relative_to(RUST).with_suffix("").parts
    if parts[-1] == "mod":
        parts = parts[:-1]
    if parts[0] == "sim" and len(parts) > 1:
        return f"sim::{parts[1]}"
    return parts[0]


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in sorted(RUST.rglob("*.rs")):
        rel = path.relative_to(RUST).parts
        if rel[0] in ("python", "lib.rs") or path.name == "tests.rs" or "tests" in rel[:-1]:
            continue
        node = _node(path)
        edges = graph.setdefault(node, set())
        text = path.read_text()
        # Test modules may import anything.
        text = text.split("#[cfg(test)]\nmod tests {")[0]
        for line in text.splitlines():
            # Doc links and comments are not dependencies.
            code = line.split("//")[0]
            for m in PATH.finditer(code):
                root, first, second = m.groups()
                _add(edges, node, root, first, second)
    return graph


def _add(edges: set[str], node: str, root: str, first: str, second: str | None) -> None:
    """The edge from `node` of a path `root::first::second`, if it leaves the node."""
    if root == "crate":
        target = f"sim::{second}" if first == "sim" and second else first
    elif node.startswith("sim::"):
        # `super::x` from a submodule of sim (sim/point.rs, ...) names sim's x.
        target = f"sim::{first}"
    else:
        return
    if target not in (node, "python"):
        edges.add(target)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return [*stack[stack.index(m) :], m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_core_module_graph_has_no_cycles():
    graph = _graph()
    # The graph is what it claims to be: the modules the issue named are in it, with edges.
    for node in (
        "field",
        "neighbors",
        "law",
        "lane",
        "sim::point",
        "sim::lanes",
        "sim::sorted",
    ):
        assert node in graph, node
    assert "law" in graph["field"] and "lane" in graph["neighbors"]
    assert {"sim::lanes", "sim::sorted", "sim::record"} <= graph["sim::point"]
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a"}}) is None
