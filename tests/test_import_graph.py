"""Every dependency between the package's modules points one way: the import graph, built from
the source with ``ast`` and counting imports inside functions and ``TYPE_CHECKING`` blocks, has no
cycle. (Python would run most of these cycles, which is why only a test can keep them out.)

Edges: ``import a.b`` and ``from a.b import c`` make an edge to ``a.b``, or to ``a.b.c`` where
that is a module; the implicit import of the parent packages is not an edge (a package's
``__init__`` re-exporting its submodules would otherwise close a cycle with every one of them).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mapf_env"


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
    return {m for m in found if m in modules and m != name}


@functools.cache
def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_import_graph__sees_function_local_imports():
    graph = import_graph()
    assert "mapf_env.evaluation.runner" in graph["mapf_env.evaluation"]
    # record_episode imports the trajectory log inside the function
    assert "mapf_env.render.trajectory" in graph["mapf_env.evaluation.runner"]


def test_import_graph__finds_a_cycle_when_there_is_one():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_import_graph__has_no_cycles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles (strongly connected modules):\n" + "\n".join(
        " <-> ".join(c) for c in cycles)


@pytest.mark.parametrize(("lower", "upper"), [
    ("mapf_env.planners", "mapf_env.envs"),       # planners never import the env
    ("mapf_env.envs", "mapf_env.planners"),       # the env never imports planners
    ("mapf_env.render", "mapf_env.evaluation"),   # rendering reads state
    ("mapf_env.policies", "mapf_env.rl"),         # learned models come in through loaders
    ("mapf_env.core", "mapf_env.maps"),
    ("mapf_env.maps", "mapf_env.planners"),
    ("mapf_env.planners", "mapf_env.ros2"),       # nothing in the core imports ros2/
    ("mapf_env.envs", "mapf_env.ros2"),
    ("mapf_env.policies", "mapf_env.ros2"),
    ("mapf_env.evaluation", "mapf_env.ros2"),
])
def test_import_graph__layers_point_one_way(lower, upper):
    graph = import_graph()
    wrong = sorted(f"{m} -> {t}" for m, targets in graph.items() if m.startswith(lower)
                   for t in targets if t == upper or t.startswith(upper + "."))
    assert not wrong, f"{lower} must not import {upper}: {wrong}"
