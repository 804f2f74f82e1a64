"""The package's import graph has no cycle, and every module imports first in a fresh interpreter.

The static check reads every ``import`` in ``ipoc_cosim/`` with :mod:`ast` — function-level (lazy) imports
and ``if TYPE_CHECKING:`` blocks included (a cycle of type hints is still a cycle of ideas), and string
imports: ``importlib.import_module("name")`` with a literal, with an f-string such as ``f".{name}"`` every
module that the f-string's literal parts and a string constant of the same file name, and the submodules a
package's lazy exports (``_EXPORTS``, :mod:`ipoc_cosim._lazy`) name — and fails on any strongly connected component of more than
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

def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
#: What can be imported without running a command (``python -m`` entry points run on import).
IMPORTABLE = sorted(n for n in MODULES if not n.endswith(".__main__"))


def _resolve(package: list[str], level: int, module: str | None) -> str:
    """The absolute name of a relative import (``level`` dots) from a module of ``package``."""
    if not level:
        return module or ""
    base = package[: len(package) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _string_imports(call: ast.Call, name: str, package: list[str], constants: set[str]) -> set[str]:
    """The modules an ``importlib.import_module(...)`` call can import (see the module docstring)."""
    if not call.args:
        return set()
    arg = call.args[0]
    # a relative name is relative to the package the second argument names (__name__ of an __init__,
    # or __package__): the module's own package either way
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        text = arg.value
        level = len(text) - len(text.lstrip("."))
        return {_resolve(package, level, text[level:] or None)} if level else {text}
    if isinstance(arg, ast.JoinedStr):
        parts = ["{}" if isinstance(v, ast.FormattedValue) else str(v.value) for v in arg.values]
        pattern = "".join(parts)
        if pattern.startswith("{}.") and isinstance(arg.values[0], ast.FormattedValue) \
                and ast.unparse(arg.values[0].value) == "__name__":
            pattern = name + pattern[2:]
        if pattern.count("{}") != 1:
            return set()
        found = set()
        for c in constants:
            text = pattern.format(c)
            level = len(text) - len(text.lstrip("."))
            found.add(_resolve(package, level, text[level:] or None) if level else text)
        return {m for m in found if m in MODULES}
    return set()


def imports_of(name: str) -> set[str]:
    """The package modules that module ``name`` imports (anywhere in its body)."""
    path = MODULES[name]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    constants = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
                 and all(part.isidentifier() for part in n.value.split("."))}  # names, never "." or ".."
    for child in ast.walk(tree):
        if isinstance(child, ast.Import):
            found.update(a.name for a in child.names)
        elif isinstance(child, ast.ImportFrom):
            target = _resolve(package, child.level, child.module)
            subs = {f"{target}.{a.name}" for a in child.names if f"{target}.{a.name}" in MODULES}
            found.update(subs)
            if len(subs) < len(child.names):
                found.add(target)
        elif isinstance(child, ast.Call) and ast.unparse(child.func) in ("importlib.import_module", "import_module"):
            found.update(_string_imports(child, name, package, constants))
        elif isinstance(child, (ast.Assign, ast.AnnAssign)) and "_EXPORTS" in ast.unparse(child).split("=")[0]:
            # a package's lazy exports (ipoc_cosim._lazy): each value names a submodule it imports on use
            found.update(f"{name}.{n.value}" for n in ast.walk(child.value) if isinstance(n, ast.Constant)
                         and isinstance(n.value, str) and f"{name}.{n.value}" in MODULES)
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


def test_the_import_graph_sees_type_checking_and_string_imports():
    assert "ipoc_cosim.design" in imports_of("ipoc_cosim.fmu.interface")         # under TYPE_CHECKING
    assert "ipoc_cosim.fmu.native" in imports_of("ipoc_cosim.fmu.build")          # import_module(".native", ...)
    assert "ipoc_cosim.cosim.master" in imports_of("ipoc_cosim.cosim")            # f".{module}" over _EXPORTS
    assert "ipoc_cosim.sweep.runner" in imports_of("ipoc_cosim.sweep")
    assert "ipoc_cosim.cli.cmd_sweep" in imports_of("ipoc_cosim.cli")             # f"{__name__}.{m}"


def test_no_import_cycle():
    graph = {name: imports_of(name) for name in MODULES}
    cycles = [sorted(c) for c in import_cycles(graph)]
    assert cycles == [], f"import cycles: {cycles}"


def test_the_master_does_not_import_the_ssp_package():
    for name in MODULES:
        if name.startswith("ipoc_cosim.cosim"):
            assert not {m for m in imports_of(name) if m.startswith("ipoc_cosim.ssp")}, name


#: The layers that must not know the paper's case: the FMU builder and the co-simulation master take the plant's
#: parameters and x0 as arguments; the callers that mean the paper pass ``ipoc_cosim.paper.PAPER``'s.
PAPER_FREE = ("ipoc_cosim.fmu", "ipoc_cosim.cosim")


def paper_importers(prefixes: tuple[str, ...] = PAPER_FREE) -> list[str]:
    """The modules under ``prefixes`` that import ipoc_cosim.paper (lazily, under TYPE_CHECKING or by string)."""
    return sorted(name for name in MODULES if name.startswith(prefixes) and "ipoc_cosim.paper" in imports_of(name))


def test_nothing_under_fmu_or_cosim_imports_the_paper():
    assert paper_importers() == []
    # the same check sees the modules that do import it, lazily too (cli.cmd_build imports it in a function)
    assert {"ipoc_cosim.experiment", "ipoc_cosim.cli.cmd_build"} <= set(paper_importers(("ipoc_cosim.experiment",
                                                                                         "ipoc_cosim.cli")))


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
