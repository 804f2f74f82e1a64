"""The native backend from an installed wheel: its C sources ship as package data of ipoc_cosim._fmu_src and
the builder finds them there, with no source tree in sight (the wheel unpacked on sys.path, run from an empty
folder), and builds the same bytes as from the checkout."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from ipoc_cosim.fmu import native

pytest_plugins = ("fmu_fixtures",)  # native_fmus

REPO = Path(__file__).resolve().parent.parent
C_FILES = ("fmi2_glue.c", "model.h", "fp_strict.h", "fmi2_api.h", "plant/model.c", "pdc/model.c")


@pytest.mark.slow
def test_native_build_from_the_wheel(tmp_path, native_fmus):
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "wheels"),
                    str(REPO)], cwd=tmp_path, env=env, check=True, capture_output=True, timeout=600)
    (wheel,) = (tmp_path / "wheels").glob("ipoc_cosim-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(site)
    for name in C_FILES:
        assert f"ipoc_cosim/_fmu_src/c/{name}" in names, name
    work = tmp_path / "work"
    work.mkdir()
    code = ("import sys, json; sys.path.insert(0, sys.argv[1]); "
            "import ipoc_cosim; from ipoc_cosim.fmu import native; "
            "from ipoc_cosim.fmu.interface import plant_interface; from ipoc_cosim.paper import PAPER; "
            "p = native.build_native_fmu(plant_interface(PAPER.params, PAPER.x0, 1e-3), sys.argv[2]); "
            "print(json.dumps([ipoc_cosim.__file__, str(native._c_source_dir()), str(p)]))")
    proc = subprocess.run([sys.executable, "-c", code, str(site), str(work / "out")], cwd=work, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    package, sources, fmu = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(package).is_relative_to(site) and Path(sources).is_relative_to(site)
    here = native_fmus["plant"]  # the session's, built from the checkout (tests/fmu_fixtures.py): same interface
    assert Path(fmu).read_bytes() == here.read_bytes()
    found, _ = native.plan_platforms()          # every platform buildable here, in the wheel's FMU too
    with zipfile.ZipFile(fmu) as zf:
        assert {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/")} == {p.name for p in found}
