"""One error family: every exception class the package defines is an InputError (a ValueError), a RunError (a
RuntimeError) or a KeyboardInterrupt (Ctrl-C)."""
from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import ipoc_cosim
from ipoc_cosim.errors import InputError, RunError

def _package_modules() -> list[str]:
    names = [ipoc_cosim.__name__]
    names += [m.name for m in pkgutil.walk_packages(ipoc_cosim.__path__, prefix=ipoc_cosim.__name__ + ".")
              if not m.name.endswith(".__main__")]  # running a __main__ is running a command
    return sorted(names)


def _exception_classes() -> dict[str, type[BaseException]]:
    """{module.qualname: class} for every exception class defined (not just imported) by a package module,
    nested classes included."""
    found: dict[str, type[BaseException]] = {}

    def collect(owner: object, module: str) -> None:
        for _, obj in inspect.getmembers(owner, inspect.isclass):
            if obj.__module__ != module or f"{module}.{obj.__qualname__}" in found:
                continue
            if issubclass(obj, BaseException):
                found[f"{module}.{obj.__qualname__}"] = obj
            collect(obj, module)

    for name in _package_modules():
        collect(importlib.import_module(name), name)
    return found


def test_the_roots():
    assert issubclass(InputError, ValueError) and not issubclass(InputError, RuntimeError)
    assert issubclass(RunError, RuntimeError) and not issubclass(RunError, ValueError)


def test_the_walk_finds_the_known_classes():
    found = _exception_classes()
    # a walk that found nothing would pass the next test vacuously
    assert {"ipoc_cosim.errors.InputError", "ipoc_cosim.errors.RunError", "ipoc_cosim.errors.SystemSpecError",
            "ipoc_cosim.errors.CosimError", "ipoc_cosim.errors.CosimInterrupted",
            "ipoc_cosim.lmi.DesignError", "ipoc_cosim.cli._args.UsageError"} <= set(found)


def test_every_project_exception_is_an_input_error_a_run_error_or_an_interrupt():
    stray = sorted(name for name, cls in _exception_classes().items()
                   if not issubclass(cls, (InputError, RunError, KeyboardInterrupt)))
    assert stray == [], f"re-base these on ipoc_cosim.errors.InputError or RunError: {stray}"


@pytest.mark.parametrize("name, root", [
    ("ipoc_cosim.errors.SystemSpecError", InputError),
    ("ipoc_cosim.cli._args.UsageError", InputError),
    ("ipoc_cosim.errors.CosimError", RunError),
    ("ipoc_cosim.errors.CosimInterrupted", KeyboardInterrupt),
    ("ipoc_cosim.interop.libcosim.LibcosimError", RunError),
    ("ipoc_cosim.lmi.DesignError", RunError),  # an infeasible or uncertified LMI: valid input, failed solve
])
def test_each_named_exception_has_its_root(name, root):
    module, _, cls = name.rpartition(".")
    assert issubclass(getattr(importlib.import_module(module), cls), root)


def test_cosim_interrupted_is_still_a_keyboard_interrupt_and_a_cosim_error():
    from ipoc_cosim.errors import CosimError, CosimInterrupted

    assert issubclass(CosimInterrupted, KeyboardInterrupt) and issubclass(CosimInterrupted, CosimError)


def _builtin_raises() -> dict[str, list[str]]:
    """Python's own exception class → "module:line" of each ``raise <it>`` / ``raise <it>(...)`` in the package
    (``Exception`` subclasses: ``SystemExit`` in a ``__main__`` is an exit status, not an error)."""
    import ast
    import builtins

    from test_imports import MODULES

    found: dict[str, list[str]] = {}
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Raise) and node.exc is not None:
                target = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                cls = getattr(builtins, target.id, None) if isinstance(target, ast.Name) else None
                if isinstance(cls, type) and issubclass(cls, Exception):
                    found.setdefault(cls.__name__, []).append(f"{name}:{node.lineno}")
    return found


def test_python_exceptions_are_raised_only_where_errors_py_says():
    from ipoc_cosim.errors import PYTHON_CONTRACT

    raised = _builtin_raises()
    allowed = {cls.__name__ for cls in PYTHON_CONTRACT}
    assert {k: v for k, v in raised.items() if k not in allowed} == {}, "raise InputError / RunError instead"
    assert "TypeError" in raised and "KeyError" in raised  # the walk sees them (simulate's unknown keywords)
    # errors.py's docstring names each exception of the contract, and docs/errors.md too
    import ipoc_cosim.errors as errors
    from test_imports import ROOT

    doc = (ROOT / "docs" / "errors.md").read_text(encoding="utf-8")
    assert all(f"``{n}``" in errors.__doc__ and f"`{n}`" in doc for n in allowed), allowed
