"""The package's layout rules, checked on the source: no two modules and no two public classes share a name,
every public module says what it exports (``__all__``), the kernels import nothing from the package, one CLI
module per command, the paper's case, the closed-loop wiring and the main job each in its own module with
nothing re-exported from the others, and the small facts (the algorithm names) stated once."""
from __future__ import annotations

import ast
import importlib
from collections import defaultdict

import pytest

from test_imports import IMPORTABLE, MODULES, PACKAGE, imports_of

KERNELS = ("ipoc_cosim.plant", "ipoc_cosim.memberships", "ipoc_cosim.pdc")


def _names() -> dict[str, list[str]]:
    """Last name component → the modules and packages that carry it (``__init__``/``__main__`` aside)."""
    found: dict[str, list[str]] = defaultdict(list)
    for name in MODULES:
        leaf = name.rsplit(".", 1)[-1]
        if leaf not in ("__main__",) and name != "ipoc_cosim":
            found[leaf].append(name)
    return found


def _shared(found: dict[str, list[str]]) -> dict[str, list[str]]:
    return {leaf: sorted(where) for leaf, where in found.items() if len(where) > 1}


def test_no_two_modules_share_a_name():
    assert _shared(_names()) == {}, "modules sharing a name"


def test_the_name_check_sees_packages_and_modules():
    names = _names()
    assert names["ssp"] == ["ipoc_cosim.ssp"] and names["fmu"] == ["ipoc_cosim.fmu"]
    assert names["pythonfmu"] == ["ipoc_cosim._compat.pythonfmu"] and names["errors"] == ["ipoc_cosim.errors"]
    assert _shared({"a": ["x.a", "y.a"], "b": ["x.b"]}) == {"a": ["x.a", "y.a"]}  # the check can fail


def _classes() -> dict[str, list[str]]:
    """Public class name → the modules that define one (at their top level) by that name."""
    found: dict[str, list[str]] = defaultdict(list)
    for name, path in MODULES.items():
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                found[node.name].append(name)
    return found


def test_no_two_public_classes_share_a_name():
    classes = _classes()
    assert _shared(classes) == {}, "public classes sharing a name"
    # the two variable classes, the two interfaces: one declared (what we build), one read (what the master sees)
    assert classes["Variable"] == ["ipoc_cosim.fmu.interface"] and classes["Interface"] == ["ipoc_cosim.fmu.interface"]
    assert classes["ModelVariable"] == classes["FmuDescription"] == ["ipoc_cosim.cosim.binding"]


def _public_modules() -> list[str]:
    """Every module and package no part of whose name starts with an underscore (``__init__`` aside)."""
    return [n for n in IMPORTABLE if not any(part.startswith("_") for part in n.split("."))]


def test_every_public_module_has_an_all_of_names_it_holds():
    missing, unknown = [], {}
    for name in _public_modules():
        module = importlib.import_module(name)
        if not isinstance(getattr(module, "__all__", None), (list, tuple)):
            missing.append(name)
            continue
        absent = [n for n in module.__all__ if not hasattr(module, n)]
        if absent or len(set(module.__all__)) != len(module.__all__):
            unknown[name] = absent or ["(a name twice)"]
    assert missing == [], "modules without __all__"
    assert unknown == {}, "__all__ names that the module lacks"
    assert {"ipoc_cosim", "ipoc_cosim.cosim.master", "ipoc_cosim.plant"} <= set(_public_modules())
    assert not {"ipoc_cosim._compat.pythonfmu", "ipoc_cosim.cli._args"} & set(_public_modules())


def test_the_algorithm_names_are_stated_once():
    # the master's names are the home; the design core's reference, which may not import the master, names
    # its two semantics by the same names (the tuple below is the only other one)
    from ipoc_cosim.cosim.system import ALGORITHMS, DEFAULT_ALGORITHM
    from ipoc_cosim.reference import SEMANTICS

    assert SEMANTICS == ALGORITHMS and DEFAULT_ALGORITHM in ALGORITHMS
    both, found = set(ALGORITHMS), []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set, ast.Dict)):
                values = {getattr(e, "value", None) for e in (node.keys if isinstance(node, ast.Dict) else node.elts)}
                if both <= values:
                    found.append(name)
    assert sorted(found) == ["ipoc_cosim.cosim.system", "ipoc_cosim.reference"]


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
    # section IV's plant with the corrected g, stated in paper.py alone: params.py's classes have no paper defaults
    import dataclasses

    assert paper.PAPER.params.as_dict() == {"m0": 1.5, "m1": 0.3, "l": 0.3, "g": 9.81}
    from ipoc_cosim.ts_model import TSModel

    defaults = {f"{cls.__name__}.{f.name}" for cls in (params.Params, params.Box, params.Preset, TSModel)
                for f in dataclasses.fields(cls) if f.init and f.default is not dataclasses.MISSING
                or f.default_factory is not dataclasses.MISSING}
    # g is standard gravity (physics, not the paper's printed 0.3); variant and C are the model's options
    assert defaults == {"Params.g", "TSModel.variant", "TSModel.C"}, defaults


def _mentions(text: str) -> list[str]:
    """The modules whose source holds ``text``."""
    return sorted(n for n, p in MODULES.items() if text in p.read_text(encoding="utf-8"))


def test_the_version_the_guid_placeholder_and_the_binary_path_are_stated_once():
    # the package's version: version.py (probe.py reads other packages' versions, on workers without ipoc_cosim)
    assert _mentions("importlib.metadata") == ["ipoc_cosim.sweep.probe", "ipoc_cosim.version"]
    assert _mentions('"0.1.0"') == ["ipoc_cosim.version"]  # its docstring's example; no fallback elsewhere
    # the GUID placeholder: defined in bundling, exported by it alone
    assert _mentions("PLACEHOLDER_GUID =") == ["ipoc_cosim.fmu.bundling"]
    exporting = [n for n in IMPORTABLE if "PLACEHOLDER_GUID" in getattr(importlib.import_module(n), "__all__", ())]
    assert exporting == ["ipoc_cosim.fmu.bundling"]
    # the archive path of the binary fmpy loads: fmu.platforms.fmpy_binary (the master and the validator call it)
    assert _mentions("sharedLibraryExtension") == ["ipoc_cosim.fmu.platforms"]
