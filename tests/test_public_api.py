"""The public API in ``ipoc_cosim/__init__.py``: every name resolves, and importing the package is cheap."""
from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import ipoc_cosim

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("cvxpy", "fmpy", "dask", "distributed", "matplotlib", "scipy", "lxml", "pythonfmu")


def _fresh(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_every_public_name_resolves_to_what_its_module_defines():
    import ipoc_cosim.lmi
    import ipoc_cosim.lqr  # the module does not shadow a public name: none is called lqr

    assert len(ipoc_cosim.__all__) == len(set(ipoc_cosim.__all__))
    for name in ipoc_cosim.__all__:
        assert getattr(ipoc_cosim, name) is not None, name
    assert ipoc_cosim.theorem2 is ipoc_cosim.lmi.theorem2
    assert ipoc_cosim.lqr_design is sys.modules["ipoc_cosim.lqr"].lqr_design
    assert ipoc_cosim.run_paper is sys.modules["ipoc_cosim.experiment"].run_paper
    assert issubclass(ipoc_cosim.InputError, ValueError) and issubclass(ipoc_cosim.RunError, RuntimeError)
    assert set(ipoc_cosim.__all__) <= set(dir(ipoc_cosim))


def test_an_unknown_name_is_an_attribute_error():
    try:
        ipoc_cosim.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("expected AttributeError")


def test_version_is_the_installed_distributions():
    assert ipoc_cosim.__version__ == importlib.metadata.version("ipoc-cosim")


def test_import_is_cheap():
    loaded = json.loads(_fresh(f"import json, sys, ipoc_cosim; "
                               f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"))
    assert loaded == []


def test_using_a_name_imports_only_what_it_needs():
    loaded = json.loads(_fresh(f"import json, sys, ipoc_cosim; ipoc_cosim.Params; ipoc_cosim.InputError; "
                               f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"))
    assert loaded == []


def test_no_public_name_is_also_a_submodule():
    # importing a submodule binds its name in the package: a public name of the same name would then be the
    # function or the module depending on import order
    submodules = {p.stem for p in (ROOT / "ipoc_cosim").iterdir() if p.suffix == ".py" or (p / "__init__.py").is_file()}
    assert set(ipoc_cosim.__all__) & submodules == set()
