"""The package's import graph has no cycle, and every module imports first in a fresh interpreter.

The static check reads every ``import`` in ``ipoc_cosim/`` with :mod:`ast` — function-level (lazy) imports
included, ``if TYPE_CHECKING:`` blocks excluded — and fails on any strongly connected component of more than
one module. ``from pkg import name`` counts as an edge to the submodule ``pkg.name`` when that is a module,
else to ``pkg`` (its ``__init__``); importing ``a.b`` is not counted as importing ``a``'s ``__init__`` (the
package's own re-exports would otherwise be a cycle with every submodule).
"""
from __future__ import annotations

import ast
import random
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ipoc_cosim"

# Cycles that live in files owned by another branch; the lead empties this after the merge.
KNOWN_CYCLES: set[frozenset[str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
#: What can be imported without running a command (``python -m`` entry points run on import).
IMPORTABLE = sorted(n for n in MODULES if not n.endswith(".__main__"))


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports_of(name: str) -> set[str]:
    """The package modules that module ``name`` imports (anywhere in its body)."""
    path = MODULES[name]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package[: len(package) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                subs = {f"{target}.{a.name}" for a in child.names if f"{target}.{a.name}" in MODULES}
                found.update(subs)
                if len(subs) < len(child.names):
                    found.add(target)
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return {m for m in found if m in MODULES and m != name}


def import_cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[frozenset[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(frozenset(component))
    return cycles


def test_cycle_finder_finds_a_planted_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert import_cycles(graph) == [frozenset({"a", "b", "c"})]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_sees_lazy_and_relative_imports():
    # the CLI's resolver imports the ssp package lazily (inside a function), design lmi via "from .. import lmi"
    assert "ipoc_cosim.ssp" in imports_of("ipoc_cosim.cli._args")
    assert "ipoc_cosim.lmi" in imports_of("ipoc_cosim.cli.cmd_design")
    assert "ipoc_cosim.cosim.system" in imports_of("ipoc_cosim.ssp.read")


def test_no_import_cycle():
    graph = {name: imports_of(name) for name in MODULES}
    found = import_cycles(graph)
    new = [sorted(c) for c in found if c not in KNOWN_CYCLES]
    assert new == [], f"import cycles: {new}"
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert gone == [], f"no longer a cycle, drop it from KNOWN_CYCLES: {gone}"


def test_the_master_does_not_import_the_ssp_package():
    for name in MODULES:
        if name.startswith("ipoc_cosim.cosim"):
            assert not {m for m in imports_of(name) if m.startswith("ipoc_cosim.ssp")}, name


def test_every_module_imports_in_a_fresh_interpreter_in_a_random_order():
    order = list(IMPORTABLE)
    seed = random.randrange(2**32)
    random.Random(seed).shuffle(order)
    code = "import importlib, sys\nfor name in sys.argv[1:]:\n    importlib.import_module(name)\n"
    proc = subprocess.run([sys.executable, "-c", code, *order], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"seed {seed}: {proc.stderr[-2000:]}"


@pytest.mark.slow
@pytest.mark.parametrize("name", IMPORTABLE)
def test_each_module_imports_first(name):
    proc = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
