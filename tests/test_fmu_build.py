"""Building the FMUs: file layout, the modelDescription written from the interface table, both validators on
every FMU, the bundled kernels, and the FMUs run from elsewhere with the source checkout not importable."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_helpers import ALL_FMUS, CONTROLLERS, STATES
from ipoc_cosim.design import Design
from ipoc_cosim.fmu import bundling
from ipoc_cosim.fmu.build import build_all, build_controller_fmu, build_plant_fmu
from ipoc_cosim.fmu.bundling import kernel_package, support_module
from ipoc_cosim.errors import FmuBuildError
from ipoc_cosim.fmu.interface import (BOUND_NAMES, K_NAMES, Q_NAMES, controller_interface, controller_model_name,
                                      plant_interface)
from ipoc_cosim.fmu.model_description import model_description_xml
from ipoc_cosim.version import package_version
from ipoc_cosim.fmu.fmutool import fmutool_check
from ipoc_cosim.fmu.validate import validate_fmu
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Params
from ipoc_cosim.pdc import pdc_scalar
from ipoc_cosim.plant import rk4_step_scalar

pytestmark = pytest.mark.slow  # builds the paper FMUs

pytest_plugins = ("fmu_fixtures",)  # built_fmus, unzipped, open_fmu

REPO = Path(__file__).resolve().parent.parent
MODEL_NAMES = {"plant": "IpocPlant", "theorem1": "PdcTheorem1", "theorem2": "PdcTheorem2", "lqr": "PdcLqr"}
PLANT_OUTPUTS = STATES
PLANT_PARAMETERS = ("m0", "m1", "l", "g", "x_d0", "dx_d0", "phi0", "dphi0", "h_max")
CONTROLLER_PARAMETERS = K_NAMES + BOUND_NAMES + ("m0", "m1", "phi_max", "dphi_max") + Q_NAMES


def model_description(path: Path) -> str:
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml").decode("utf-8")


# ---- layout and names ------------------------------------------------------------------------------------
def test_build_all_writes_fmus_and_design_json(built_fmus, designs):
    assert set(built_fmus) == {"plant", *designs}
    for key, path in built_fmus.items():
        assert path.name == f"{MODEL_NAMES[key]}.fmu" and path.is_file()
    for key, d in designs.items():
        saved = Design.load(built_fmus[key].with_suffix(".json"))
        assert np.array_equal(saved.K, d.K) and saved.theorem == d.theorem


def test_controller_model_names():
    assert controller_model_name("theorem1") == "PdcTheorem1"
    assert controller_model_name("theorem2") == "PdcTheorem2"
    assert controller_model_name("lqr") == "PdcLqr"
    assert controller_model_name("theorem2_region-on") == "PdcTheorem2RegionOn"
    with pytest.raises(ValueError):
        controller_model_name("__")


def test_each_fmu_has_unique_module_and_class_and_shares_the_kernels(built_fmus):
    modules, kernels = set(), set()
    expected_kernels, files = kernel_package()
    for key, path in built_fmus.items():
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            module = zf.read("resources/slavemodule.txt").decode().strip()
            script = zf.read(f"resources/{module}.py").decode()
            assert f"\nclass {MODEL_NAMES[key]}(Fmi2Slave):" in script
            pkgs = {n.split("/")[1] for n in names if n.startswith("resources/_ipoc_kernels_")}
            assert pkgs == {expected_kernels}
            for name, data in files.items():  # verbatim copies of the package's kernels
                assert zf.read(f"resources/{expected_kernels}/{name}") == data
            assert f"binaries/linux64/{MODEL_NAMES[key]}.so" in names
        modules.add(module)
        kernels |= pkgs
    assert len(modules) == len(built_fmus) and kernels == {expected_kernels}


def test_every_fmu_carries_the_one_support_module(built_fmus):
    """The slaves' shared support (fmu_src/python/_fmu_support.py) is bundled verbatim in every FMU under the name of
    its hash, and the slave scripts name it and no longer carry its code."""
    name, data = support_module()
    assert data == (REPO / "fmu_src" / "python" / "_fmu_support.py").read_bytes()
    assert name == f"_ipoc_fmu_support_{hashlib.sha256(data).hexdigest()[:8]}" and support_module() == (name, data)
    for key, path in built_fmus.items():
        with zipfile.ZipFile(path) as zf:
            module = zf.read("resources/slavemodule.txt").decode().strip()
            script = zf.read(f"resources/{module}.py").decode()
            assert zf.read(f"resources/{name}.py") == data
            assert [n for n in zf.namelist() if "_fmu_support" in n] == [f"resources/{name}.py"]
        assert f"\nSUPPORT = {name!r}\n" in script
        for shared in ("def give_back_references", "class _ExactReal", "class SlaveError", "def _import_kernel",
                       "Py_IncRef"):
            assert shared not in script
        assert f"\n@_support.fmu_slave\nclass {MODEL_NAMES[key]}(Fmi2Slave):" in script


def test_support_module_imports_are_restricted():
    ok = b"import ctypes, json, os, sys\nfrom pythonfmu import Fmi2Slave\nfrom xml.etree.ElementTree import Element\n"
    bundling.check_imports("ok.py", ok, bundling.SUPPORT_ALLOWED_IMPORTS, (), "rule")
    for bad in (b"import numpy\n", b"from ipoc_cosim import plant\n", b"from . import plant\n"):
        with pytest.raises(FmuBuildError, match="may import only"):
            bundling.check_imports("bad.py", bad, bundling.SUPPORT_ALLOWED_IMPORTS, (), "may import only x")


def test_kernel_package_name_is_the_hash_of_its_content():
    name, files = kernel_package()
    digest = hashlib.sha256()
    for f in ("plant.py", "memberships.py", "pdc.py", "fuzzy_lyapunov.py"):
        assert files[f] == (REPO / "ipoc_cosim" / f).read_bytes()
        digest.update(f.encode() + b"\0" + files[f] + b"\0")
    assert name == f"_ipoc_kernels_{digest.hexdigest()[:8]}"
    assert kernel_package() == (name, files)  # deterministic


def test_kernel_imports_are_restricted():
    bundling.check_kernel_imports("ok.py", b"import math\nimport numpy as np\nfrom .memberships import sinc\n")
    for bad in (b"import ipoc_cosim\n", b"from ipoc_cosim.params import Box\n", b"from .design import Design\n",
                b"import scipy.linalg\n"):
        with pytest.raises(FmuBuildError, match="may import only"):
            bundling.check_kernel_imports("bad.py", bad)


def test_build_restores_sys_path_and_modules(tmp_path, designs):
    path_before, modules_before = list(sys.path), set(sys.modules)
    build_controller_fmu(designs["lqr"], tmp_path, model_name="PdcHygiene")
    assert sys.path == path_before
    new = {m for m in set(sys.modules) - modules_before
           if m.startswith(("_fmu_", "_ipoc_kernels_", "_ipoc_fmu_support_"))}
    assert not new


def test_bad_build_arguments(tmp_path, designs):
    with pytest.raises(ValueError, match="h_max must be a finite number > 0 s"):
        build_plant_fmu(tmp_path, h_max=0.0, params=PAPER.params, x0=PAPER.x0)
    with pytest.raises(ValueError, match="finite"):
        build_plant_fmu(tmp_path, h_max=float("nan"), params=PAPER.params, x0=PAPER.x0)
    with pytest.raises(ValueError, match="identifier"):
        build_controller_fmu(designs["lqr"], tmp_path, model_name="Pdc-Lqr")
    with pytest.raises(ValueError, match="reserved"):
        build_controller_fmu(designs["lqr"], tmp_path, model_name="IpocPlant")
    with pytest.raises(ValueError, match="distinct names"):
        build_all(tmp_path, {"a": designs["lqr"], "b": designs["lqr"]}, x0=PAPER.x0)
    with pytest.raises(ValueError, match="backend must be one of"):
        build_all(tmp_path, designs, backend="fortran", x0=PAPER.x0)
    with pytest.raises(TypeError):
        build_controller_fmu({"K": 1}, tmp_path)
    assert not list(tmp_path.glob("*.fmu"))


def test_plant_start_values_follow_the_build_arguments(tmp_path):
    p = build_plant_fmu(tmp_path, h_max=2e-4, params=Params(m0=2.0, m1=0.4, l=0.5, g=9.7), x0=(0.1, 0, -0.2, 0))
    start = {v.name: v.start for v in read_model_description(str(p)).modelVariables}
    assert [float(start[n]) for n in PLANT_PARAMETERS] == [2.0, 0.4, 0.5, 9.7, 0.1, 0.0, -0.2, 0.0, 2e-4]


# ---- modelDescription content ----------------------------------------------------------------------------
def test_plant_model_description(built_fmus):
    md = read_model_description(str(built_fmus["plant"]))
    v = {x.name: x for x in md.modelVariables}
    assert md.modelName == "IpocPlant" and not md.coSimulation.needsExecutionTool
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 20.0, 1e-3)
    assert v["u"].causality == "input" and v["u"].unit == "N"
    assert [v[n].unit for n in PLANT_OUTPUTS] == ["m", "m/s", "rad", "rad/s"]
    assert all(v[n].causality == "output" and v[n].initial == "calculated" for n in PLANT_OUTPUTS)
    assert all(v[n].causality == "parameter" and v[n].variability == "fixed" for n in PLANT_PARAMETERS)
    assert [v[n].unit for n in ("m0", "m1", "l", "g", "h_max")] == ["kg", "kg", "m", "m/s2", "s"]
    assert float(v["g"].start) == 9.81 and float(v["phi0"].start) == PAPER.x0[2]
    # no direct feedthrough: each output is its own state (a known, FMI 2.0 section 3.2.2), no input
    assert {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs} == {n: [n] for n in PLANT_OUTPUTS}
    assert [u.variable.name for u in md.derivatives] == [f"der({n})" for n in PLANT_OUTPUTS]
    assert [v[f"der({n})"].derivative.name for n in PLANT_OUTPUTS] == list(PLANT_OUTPUTS)
    initial = {u.variable.name: [d.name for d in u.dependencies] for u in md.initialUnknowns}
    assert {n: initial[n] for n in PLANT_OUTPUTS} == {n: [f"{n}0"] for n in PLANT_OUTPUTS}
    assert sorted(initial["der(dx_d)"]) == sorted(["u", "m0", "m1", "l", "g", "phi0", "dphi0"])
    assert all(x.description for x in md.modelVariables) and "eq. (4)" in md.description


@pytest.mark.parametrize("key", CONTROLLERS)
def test_controller_model_description(built_fmus, designs, key):
    d = designs[key]
    md = read_model_description(str(built_fmus[key]))
    v = {x.name: x for x in md.modelVariables}
    assert md.modelName == MODEL_NAMES[key] and not md.coSimulation.needsExecutionTool
    assert all(v[n].causality == "input" for n in STATES)
    assert {u.variable.name: sorted(x.name for x in u.dependencies) for u in md.outputs} \
        == {n: sorted(STATES) for n in ("u", "V", "in_box", "in_region")}  # direct feedthrough declared
    assert v["in_box"].type == "Boolean" and v["in_box"].variability == "discrete"
    assert v["theorem"].type == "String" and (v["theorem"].causality, v["theorem"].variability) == ("local",
                                                                                                  "constant")
    assert all(v[n].variability == "tunable" for n in K_NAMES + BOUND_NAMES)
    assert all(n in v for n in CONTROLLER_PARAMETERS)
    assert [v[f"K[7,{c}]"].unit for c in range(1, 5)] == ["N/m", "N.s/m", "N/rad", "N.s/rad"]
    assert v["u"].unit == "N" and v["Q[1,2]"].unit == "s/m2" and v["Q[3,4]"].unit == "s/rad2"
    assert [v[f"s_min[{k}]"].unit for k in range(1, 5)] == ["1/kg", "1", "1", "rad/s"]
    units = {u.name for u in md.unitDefinitions}
    assert all(x.unit in units for x in md.modelVariables if x.unit)
    assert {u.variable.name for u in md.initialUnknowns} == {"u", "V", "in_box", "in_region"}
    for word in (d.name, d.variant, "alpha" if d.alpha is not None else "region containment"):
        assert word in md.description


# ---- both validators on every built FMU ------------------------------------------------------------------
@pytest.mark.parametrize("key", ALL_FMUS)
def test_validate_fmu_finds_no_problem(built_fmus, key):
    assert validate_fmu(built_fmus[key]) == []


@pytest.mark.parametrize("key", ALL_FMUS)
def test_fmutool_check_finds_no_error(built_fmus, key):
    assert fmutool_check(built_fmus[key]) == []


def test_fmutool_console_script_finds_no_error(built_fmus):
    """``fmutool -input X.fmu -check`` itself (exit code 0, no ERROR line) on every FMU, run in parallel."""
    with ThreadPoolExecutor(4) as pool:
        results = dict(zip(built_fmus, pool.map(lambda p: fmutool_check(p, cli=True), built_fmus.values())))
    assert results == {k: [] for k in built_fmus}


def _corrupt(src: Path, dest: Path, edit, member: str = "modelDescription.xml") -> Path:
    """Copy of the FMU ``src`` at ``dest`` with the text of the archive member ``member`` passed through ``edit``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == member:
                data = edit(data.decode()).encode()
            zout.writestr(info, data)
    return dest


def test_validator_reports_a_tampered_support_module(built_fmus, tmp_path):
    name, _ = support_module()
    bad = _corrupt(built_fmus["plant"], tmp_path / "IpocPlant.fmu", lambda text: text + "\n# edited\n",
                   member=f"resources/{name}.py")
    assert f"the support module {name} does not match the hash of its content" in validate_fmu(bad)


def test_validators_report_broken_model_descriptions(built_fmus, tmp_path):
    """The validators can fail: pythonfmu's own defects put back into a copy of a good FMU are reported."""
    def edit(xml: str) -> str:
        head, rest = xml.split("<InitialUnknowns>")
        xml = head + rest.split("</InitialUnknowns>")[1]                  # no InitialUnknowns
        xml = xml.replace('dependencies="1 2 3 4"', "", 1)                  # an output without dependencies
        xml = xml.replace('causality="output" variability="discrete"', 'causality="output"')  # Boolean continuous
        xml = xml.replace(' unit="N/m"', "", 1)                              # a gain without unit
        return xml.replace('name="K[5,2]"', 'name="Kx[5,2]"')               # a gain missing
    bad = _corrupt(built_fmus["theorem2"], tmp_path / "PdcTheorem2.fmu", edit)
    problems = validate_fmu(bad)
    text = "\n".join(problems)
    assert "InitialUnknowns does not contain the expected set" in text
    assert 'must have variability != "continuous"' in text
    assert "has no unit" in text and "lacks the variable K[5,2]" in text and "unexpected variables: ['Kx[5,2]']" in text
    assert "must declare dependencies" in text
    tool = fmutool_check(bad)
    assert any("cannot be continuous" in p for p in tool)
    assert fmutool_check(tmp_path / "missing.fmu") and validate_fmu(tmp_path / "missing.fmu")


def test_model_description_is_the_interface_table(built_fmus, designs):
    """pythonfmu's own modelDescription is replaced: the one in each FMU is byte for byte what the writer makes
    of the interface table (with the FMU's content GUID)."""
    import pythonfmu

    interfaces = {"plant": plant_interface(PAPER.params, PAPER.x0, 1e-3),
                  **{k: controller_interface(d) for k, d in designs.items()}}
    tool = f"ipoc_cosim {package_version()} (pythonfmu {pythonfmu.__version__} backend)"
    for key, path in built_fmus.items():
        guid = read_model_description(str(path)).guid
        assert model_description(path).encode() == model_description_xml(interfaces[key], guid=guid,
                                                                          generation_tool=tool,
                                                                          version=package_version())
        assert validate_fmu(path, interfaces[key]) == []


def test_validator_compares_with_the_interface(built_fmus, designs, tmp_path):
    """Given the interface it was built from, the validator reports a start value that differs from it; and an
    FMU without a binary for this platform is reported."""
    other = controller_interface(designs["theorem1"], "PdcTheorem2")
    problems = validate_fmu(built_fmus["theorem2"], other)
    assert any(p.startswith("variable K[1,1] has start") for p in problems)
    assert "the model description differs from the interface's" in problems
    src = built_fmus["plant"]
    bad = tmp_path / "IpocPlant.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/linux64/"):
                zout.writestr(info, zin.read(info))
    assert "no binary for this platform: binaries/linux64/IpocPlant.so is missing" in validate_fmu(bad)


# ---- relocation: the FMUs carry their kernels --------------------------------------------------------------
RUNNER = r'''
import importlib.abc, json, os, sys
BLOCKED = "ipoc_cosim"

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == BLOCKED or name.startswith(BLOCKED + "."):
            raise ModuleNotFoundError(f"{name} is blocked in this test")
        return None

CHECKOUT, VENV = os.path.realpath(sys.argv[2]), os.path.realpath(sys.prefix)

def in_checkout(path):
    path = os.path.realpath(path)
    return (path == CHECKOUT or path.startswith(CHECKOUT + os.sep)) and not path.startswith(VENV + os.sep)

sys.meta_path.insert(0, Block())
sys.path[:] = [p for p in sys.path if p and not in_checkout(p)]
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def load(path, name):
    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f, {v.name: v.valueReference for v in md.modelVariables}

fmus = sys.argv[1]
p, pv = load(os.path.join(fmus, "IpocPlant.fmu"), "plant")
c, cv = load(os.path.join(fmus, "PdcTheorem2.fmu"), "ctrl")
xs = [pv[n] for n in ("x_d", "dx_d", "phi", "dphi")]
log = []
for k in range(200):
    x = p.getReal(xs)
    c.setReal([cv[n] for n in ("x_d", "dx_d", "phi", "dphi")], x)
    u = c.getReal([cv["u"]])
    p.setReal([pv["u"]], u)
    p.doStep(k * 1e-3, 1e-3)
    c.doStep(k * 1e-3, 1e-3)
    log.append(x + u)
files = {m: getattr(sys.modules[m], "__file__", None) or "" for m in sys.modules}
print(json.dumps({"log": log, "cwd": os.getcwd(),
                  "ipoc_cosim_loaded": any(m == BLOCKED or m.startswith(BLOCKED + ".") for m in sys.modules),
                  "kernel_files": sorted(f for m, f in files.items() if m.startswith("_ipoc_kernels_")),
                  "support_files": sorted(f for m, f in files.items() if m.startswith("_ipoc_fmu_support_")),
                  "from_checkout": sorted(f for f in files.values() if f and in_checkout(f)),
                  "path": sys.path}))
'''


def test_fmus_run_from_elsewhere_without_the_source_checkout(built_fmus, designs, tmp_path):
    """Copy the FMUs away, run plant + Theorem 2 controller in a fresh interpreter (cwd elsewhere, isolated mode,
    ipoc_cosim import blocked, the checkout removed from sys.path): the result equals the in-process loop."""
    fmus = tmp_path / "moved"
    fmus.mkdir()
    for key in ("plant", "theorem2"):
        shutil.copy(built_fmus[key], fmus)
    work = tmp_path / "elsewhere"
    work.mkdir()
    script = work / "runner.py"
    script.write_text(RUNNER)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run([sys.executable, "-I", str(script), str(fmus), str(REPO)], cwd=work, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(out["cwd"]) == work
    assert not out["ipoc_cosim_loaded"] and out["from_checkout"] == []
    assert out["kernel_files"] and all(str(REPO) not in f for f in out["kernel_files"])
    assert len(out["support_files"]) == 1 and str(REPO) not in out["support_files"][0]
    d, p = designs["theorem2"], PAPER.params
    x, ref = PAPER.x0, []
    for _ in range(200):
        u = pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x)[0]
        ref.append(list(x) + [u])
        x = rk4_step_scalar(p.m0, p.m1, p.l, p.g, x, u, 1e-3, 1)
    assert np.max(np.abs(np.array(out["log"]) - np.array(ref))) <= 1e-12
