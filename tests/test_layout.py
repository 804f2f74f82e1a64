"""The package's layout rules, checked on the source: no two modules share a name, the kernels import
nothing from the package, one CLI module per command, and the paper's case, the closed-loop wiring and the
main job each in its own module with nothing re-exported from the others."""
from __future__ import annotations

import ast
import importlib
from collections import defaultdict

import pytest

from test_imports import MODULES, PACKAGE, imports_of

#: Module names more than one subpackage uses on purpose, and why.
SHARED_ON_PURPOSE = {
    "errors": "each layer's exceptions (ipoc_cosim.errors holds the two roots every other one derives from)",
}
KERNELS = ("ipoc_cosim.plant", "ipoc_cosim.memberships", "ipoc_cosim.pdc")


def _names() -> dict[str, list[str]]:
    """Last name component → the modules and packages that carry it (``__init__``/``__main__`` aside)."""
    found: dict[str, list[str]] = defaultdict(list)
    for name in MODULES:
        leaf = name.rsplit(".", 1)[-1]
        if leaf not in ("__main__",) and name != "ipoc_cosim":
            found[leaf].append(name)
    return found


def test_no_two_modules_share_a_name():
    shared = {leaf: sorted(mods) for leaf, mods in _names().items() if len(mods) > 1}
    unexplained = {leaf: mods for leaf, mods in shared.items() if leaf not in SHARED_ON_PURPOSE}
    assert unexplained == {}, f"modules sharing a name: {unexplained}"
    stale = sorted(set(SHARED_ON_PURPOSE) - set(shared))
    assert stale == [], f"no longer shared, drop from SHARED_ON_PURPOSE: {stale}"


def test_the_name_check_sees_packages_and_modules():
    names = _names()
    assert names["ssp"] == ["ipoc_cosim.ssp"] and names["fmu"] == ["ipoc_cosim.fmu"]
    assert sorted(names["errors"]) == ["ipoc_cosim.cosim.errors", "ipoc_cosim.errors", "ipoc_cosim.fmu.errors"]


@pytest.mark.parametrize("kernel", KERNELS)
def test_the_kernels_import_nothing_from_the_package(kernel):
    # plant, memberships, pdc are copied into every pythonfmu FMU: they may import one another, math and numpy
    assert imports_of(kernel) <= set(KERNELS), imports_of(kernel)
    tree = ast.parse(MODULES[kernel].read_text(encoding="utf-8"))
    roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    roots |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and not n.level}
    assert roots <= {"__future__", "math", "numpy"}, roots


def test_one_cli_module_per_command():
    from ipoc_cosim.cli import COMMANDS, build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict))
    commands = set(sub.choices)
    modules = {m.__name__.rsplit(".", 1)[-1] for m in COMMANDS}
    assert modules == {"cmd_" + c.replace("-", "_") for c in commands}
    on_disk = {p.stem for p in (PACKAGE / "cli").glob("cmd_*.py")}
    assert on_disk == modules


def _top_level_definitions(module: str) -> set[str]:
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                names.update(e.id for e in ast.walk(t) if isinstance(e, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


@pytest.mark.parametrize("module", ["ipoc_cosim.paper", "ipoc_cosim.closed_loop", "ipoc_cosim.experiment"])
def test_paper_closed_loop_and_experiment_export_only_their_own_names(module):
    public = importlib.import_module(module).__all__
    assert set(public) <= _top_level_definitions(module) - {"__all__"}, module


def test_the_paper_case_lives_in_paper():
    import ipoc_cosim.params as params
    import ipoc_cosim.paper as paper

    assert not hasattr(params, "PAPER")
    assert {"PAPER", "ALPHA", "LAM", "REPORTED", "paper_designs"} <= set(paper.__all__)
    # section IV's plant with the corrected g; the defaults of params.Preset are the same numbers
    assert paper.PAPER.params.as_dict() == {"m0": 1.5, "m1": 0.3, "l": 0.3, "g": 9.81}
    assert paper.PAPER == params.Preset()
