"""The import graph of ``cellgrip/``, ``planners/`` and ``studies/``: no cycles, and the dependency rule.

The graph is built from the source with :mod:`ast`: every ``import`` and ``from ... import``
statement, at module level or inside a function, is an edge from the importing module to the
imported one (``from a.b import c`` goes to the module ``a.b.c`` when there is one, else to
``a.b``); imports under ``if TYPE_CHECKING:`` count too (a type-only cycle is still a cycle of
concepts). The rule:
studies → planners → cellgrip; cellgrip imports neither planners nor studies, planners no studies.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cellgrip", "planners", "studies")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _import_nodes(tree: ast.AST):
    """Every import statement of ``tree``, at any depth."""
    return (node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom)))


def import_graph() -> dict[str, set[str]]:
    """Module → the project modules it imports."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in _import_nodes(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    prefix = ".".join(base + ([node.module] if node.module else []))
                else:
                    prefix = node.module or ""
                targets = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in mods else prefix for a in node.names]
            for t in targets:
                while t and t not in mods:  # ``import a.b.c`` of a non-module attribute path
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    graph[mod].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]], within: str) -> list[str] | None:
    """One import cycle among the modules named ``within`` or ``within.*``, or ``None``."""
    inside = {m for m in graph if m == within or m.startswith(within + ".")}
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m] & inside):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(inside):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_graph_sees_imports_inside_functions(graph):
    assert "cellgrip.formations" in graph and "planners" in graph and "studies.harness.trials" in graph
    assert "planners" in graph["studies.harness.trials"]  # a function-level import


@pytest.mark.parametrize("within", ["cellgrip", "planners", "studies", "studies.harness"])
def test_no_import_cycle(graph, within):
    cycle = find_cycle(graph, within)
    assert cycle is None, f"import cycle in {within}: {' -> '.join(cycle)}"


@pytest.mark.parametrize("low,high", [("cellgrip", ("planners", "studies")), ("planners", ("studies",))])
def test_the_dependency_rule(graph, low, high):
    bad = sorted(f"{m} imports {t}" for m, ts in graph.items() if m == low or m.startswith(low + ".")
                 for t in ts if any(t == h or t.startswith(h + ".") for h in high))
    assert not bad, f"{low} must not import {', '.join(high)}: " + "; ".join(bad)


STUDIES = ("studies.planner_bench", "studies.figures", "studies.selection", "studies.table2_ablation",
           "studies.identify_mpc", "studies.holograms")
"""Modules that are one study each (or a family of them): the harness runs studies, it depends on none."""


def test_the_harness_is_independent_of_any_one_study(graph):
    bad = sorted(f"{m} imports {t}" for m, ts in graph.items() if m.startswith("studies.harness")
                 for t in ts if any(t == s or t.startswith(s + ".") for s in STUDIES))
    assert not bad, "; ".join(bad)
