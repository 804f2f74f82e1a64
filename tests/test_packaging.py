"""Packaging: pyproject's package list covers the source tree, fmu_src/ is installed as ipoc_cosim._fmu_src
(read with importlib.resources), and (slow) a wheel built from the repo, installed in a fresh venv with no
source tree in sight, builds the FMUs of both backends (the C sources ship) and runs ``ipoc-cosim run``, native
part included."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from importlib.resources import files
from pathlib import Path

import pytest
from setuptools import find_packages

REPO = Path(__file__).resolve().parent.parent


def test_package_list_covers_the_source_tree():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    listed = set(cfg["packages"])
    mapped = {"ipoc_cosim._fmu_src", "ipoc_cosim._fmu_src.python"}
    assert cfg["package-dir"] == {"ipoc_cosim._fmu_src": "fmu_src"}
    assert listed - mapped == set(find_packages(str(REPO), include=["ipoc_cosim*"]))
    assert mapped <= listed and (REPO / "ipoc_cosim" / "py.typed").is_file()


def test_fmu_sources_are_read_from_the_installed_namespace():
    root = files("ipoc_cosim._fmu_src")
    for name in ("_fmu_support.py", "ipoc_plant_fmu.py", "pdc_controller_fmu.py"):
        assert root.joinpath("python", name).read_bytes() == (REPO / "fmu_src" / "python" / name).read_bytes()


def _venv_python(venv: Path) -> Path:
    return venv / ("Scripts" if os.name == "nt" else "bin") / "python"


def _site_packages(python: "str | Path") -> Path:
    """The site-packages folder of the environment of ``python``."""
    return Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())


def _undeclared(modules: set[str], wheel: Path) -> dict[str, list[str]]:
    """The top-level ``modules`` that come from an installed distribution outside the wheel's requirements and
    theirs (markers evaluated here, extras asked for followed): module -> its distributions. Standard-library
    modules belong to no distribution and are skipped."""
    from importlib.metadata import PackageNotFoundError, packages_distributions, requires
    from email.parser import Parser

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    with zipfile.ZipFile(wheel) as zf:
        meta = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        todo = [(r, "") for r in Parser().parsestr(zf.read(meta).decode()).get_all("Requires-Dist") or []]
    needed, seen = {"ipoc-cosim"}, set()
    while todo:
        text, extra = todo.pop()
        req = Requirement(text)
        if (text, extra) in seen or (req.marker is not None and not req.marker.evaluate({"extra": extra})):
            continue
        seen.add((text, extra))
        needed.add(canonicalize_name(req.name))
        try:
            sub = requires(req.name) or []
        except PackageNotFoundError:
            continue
        todo += [(r, e) for r in sub for e in ("", *req.extras)]
    owners = packages_distributions()
    return {m: sorted(owners[m]) for m in sorted(modules) if m in owners
            and not {canonicalize_name(d) for d in owners[m]} & needed}


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_builds_and_runs(tmp_path):
    """pip wheel from a copy of the repo (plus probe files under fmu_src/c/ to check what ships), a fresh venv,
    pip install of the wheel alone, then ``ipoc-cosim build`` and ``ipoc-cosim run`` (both backends) from an empty
    folder with no PYTHONPATH: the FMUs are built from the installed package's ipoc_cosim._fmu_src."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git checkout (git ls-files) to copy the source tree")
    src = tmp_path / "src"
    tracked = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                             capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, tracked):
        if (REPO / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, src / rel)
    probe = src / "fmu_src" / "c" / "_probe"
    probe.mkdir(parents=True)
    for name in ("model.c", "model.h", "CMakeLists.txt", "buildDescription.xml", "notes.md"):
        (probe / name).write_text("/* packaging probe */\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=600)
    (wheel,) = wheels.glob("ipoc_cosim-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    shipped = {n.rsplit("/", 1)[1] for n in names if n.startswith("ipoc_cosim/_fmu_src/c/_probe/")}
    assert shipped == {"model.c", "model.h", "CMakeLists.txt", "buildDescription.xml"}  # not notes.md
    assert "ipoc_cosim/_fmu_src/python/_fmu_support.py" in names and "ipoc_cosim/py.typed" in names
    assert not [n for n in names if n.startswith("fmu_src/")]

    # a fresh venv holding the wheel alone (--no-deps); its dependencies are this environment's, read through a
    # .pth line naming our site-packages: Python does not run the .pth files of a folder a .pth line adds, so the
    # editable install of the checkout (a .pth hook there) stays out. That the wheel declares every distribution
    # the run imports is checked below from the modules it imported (-X importtime), instead of by pip resolving
    # the dependencies from the index again.
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, env=env, timeout=300)
    py = _venv_python(venv)
    ours = _site_packages(sys.executable)
    (_site_packages(py) / "_ipoc_test_dependencies.pth").write_text(f"{ours}\n", encoding="utf-8")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=900)
    work = tmp_path / "work"
    work.mkdir()
    probe_code = ("import importlib.util, json, ipoc_cosim; "
                  "print(json.dumps([ipoc_cosim.__file__, importlib.util.find_spec('fmu_src') is None]))")
    where, no_top_level = json.loads(subprocess.run([str(py), "-c", probe_code], cwd=work, env=env, check=True,
                                                    capture_output=True, text=True).stdout)
    assert Path(where).resolve().is_relative_to(venv.resolve()) and no_top_level
    cli = py.with_name("ipoc-cosim")
    fmus = ["IpocPlant.fmu", "PdcLqr.fmu", "PdcTheorem1.fmu", "PdcTheorem2.fmu"]
    compiler = shutil.which("cc") or shutil.which("gcc")
    # the native FMUs (the C sources must ship) are built from the wheel by the run below: built once, not twice
    build = subprocess.run([str(cli), "build", "-o", str(work / "fmus")], cwd=work, env=env,
                           capture_output=True, text=True, timeout=900)
    assert build.returncode == 0, build.stderr
    assert sorted(p.name for p in (work / "fmus").glob("*.fmu")) == fmus
    run = subprocess.run([str(cli), "run", "--out", str(work / "res"), "--stop", "0.5", "--quiet"], cwd=work,
                         env={**env, "PYTHONPROFILEIMPORTTIME": "1"}, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    imported = {m.group(1).strip().split(".")[0] for m in re.finditer(r"^import time:[^|]*\|[^|]*\|(.*)$",
                                                                       run.stderr, flags=re.M)}
    assert {"ipoc_cosim", "fmpy", "cvxpy", "matplotlib"} <= imported
    undeclared = _undeclared(imported, wheel)
    assert undeclared == {}, f"the run imports modules of distributions the wheel does not require: {undeclared}"
    summary = json.loads((work / "res" / "summary.json").read_text())
    assert set(summary["designs"]) == {"theorem1", "theorem2", "lqr", "certified", "fuzzy"}
    if compiler:  # the run's native part: built from the installed C sources, co-simulated, compared
        assert summary["native"]["status"] == "completed", summary["native"]
        assert summary["native"]["max_difference_vs_pythonfmu"] <= 1e-12
        assert sorted(p.name for p in (work / "res" / "fmu" / "native").glob("*.fmu")) == sorted(
            [*fmus, "PdcCertified.fmu", "PdcFuzzy.fmu"])
        with zipfile.ZipFile(work / "res" / "fmu" / "native" / "PdcTheorem2.fmu") as zf:
            assert {"sources/fmi2_glue.c", "sources/model.c", "sources/config.h"} <= set(zf.namelist())
    else:
        assert summary["native"]["status"] == "skipped" and "C compiler" in summary["native"]["reason"]
