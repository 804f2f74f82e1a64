"""The native FMI 3.0 FMUs (fmu_src/c/fmi3_glue.c over the FMI 2.0 layer, the same model.c), against the FMI 2.0
FMUs built from the same interface: fmpy's FMI 3.0 validation is clean; the gains, bounds and Q are arrays
with the FMI 2.0 scalars' starts; the closed loop (plant + Theorem 2, fmpy's FMU3Slave), random plant steps and the
Model Exchange derivatives give the same bits as FMI 2.0; a state saved, run on and restored (and serialized
into a second instance) reruns bit for bit; the directional derivatives equal FMI 2.0's; array value references
and nValues are checked; unknown log categories are refused; the same interface gives the same bytes; validate, the master (FMI 2.0 and
3.0 mixed), SSP, --save-state/--load-state and the sweep take them. Rebuilt from their sources/ by fmpy (per the
FMI 3.0 buildDescription.xml), they give the shipped binaries' closed loop and Model Exchange outputs bit for
bit. (Their binaries on other platforms: test_native_platforms.py.)"""
from __future__ import annotations

import random
import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

from fmu_helpers import Fmu
from test_native_fmi2_features import _loop, check_controller_documentation
from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.native import build_native_fmu
from ipoc_cosim.fmu.response import FigureCase
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import STATE_NAMES

#: The controller FMUs' documentation figure: the paper's plant and x0, as build_all gives it for the paper's case.
FIGURE = FigureCase(PAPER.params, PAPER.x0, "paper's")

pytestmark = [pytest.mark.slow,  # builds the native plant and Theorem 2 controller, FMI 2.0 and 3.0
              pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")]
H = 1e-3


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, designs) -> dict[str, tuple[Path, Path]]:
    """'plant2', 'controller2', 'plant3', 'controller3' -> (.fmu, extracted folder); linux64 only."""
    root = tmp_path_factory.mktemp("fmi3")
    d = designs["theorem2"]
    out = {}
    for fmi in (2, 3):
        for key, interface in (("plant", plant_interface(d.params, PAPER.x0, 1e-3)),
                               ("controller", controller_interface(d))):
            path = build_native_fmu(interface, root / f"fmi{fmi}", platforms="linux64", fmi=fmi,
                                    figure=FIGURE if key == "controller" else None)
            with zipfile.ZipFile(path) as zf:
                zf.extractall(root / f"{key}{fmi}")
            out[f"{key}{fmi}"] = (path, root / f"{key}{fmi}")
    return out


class Fmu3:
    """fmpy's FMU3Slave (or FMU3Model) with name-based access; log messages kept in ``logs``."""

    def __init__(self, fmu: Path, folder: Path, name: str, model_exchange: bool = False) -> None:
        self.md = read_model_description(str(fmu))
        self.vars = {v.name: v for v in self.md.modelVariables}
        cls = FMU3Model if model_exchange else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=str(folder),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave = self.fmu  # FMU3Slave.doStep(t, h) as FMU2Slave's: the FMI 2.0 tests' loop drives both
        self.logs: list[tuple[int, str, str]] = []
        self.fmu.instantiate(loggingOn=True, logMessage=self._log)

    def _log(self, env, status, category, message) -> None:
        self.logs.append((int(status), (category or b"").decode(), (message or b"").decode()))

    def init(self) -> "Fmu3":
        self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        return self

    def vr(self, names) -> list[int]:
        return [self.vars[n].valueReference for n in names]

    def get(self, *names: str) -> list[float]:
        return self.fmu.getFloat64(self.vr(names))

    def set(self, **values: float) -> None:
        self.fmu.setFloat64(self.vr(values), [float(v) for v in values.values()])

    def free(self) -> None:
        self.fmu.freeInstance()


def _open(fmus, key: str, name: str, model_exchange: bool = False):
    if key.endswith("2"):
        return Fmu(*fmus[key], name).init()
    return Fmu3(*fmus[key], name, model_exchange).init()


def test_fmi3_validates_and_declares_arrays(fmus, designs):
    for key in ("plant3", "controller3"):
        assert validate_fmu(str(fmus[key][0])) == []
    md3 = read_model_description(str(fmus["controller3"][0]))
    md2 = read_model_description(str(fmus["controller2"][0]))
    assert md3.fmiVersion == "3.0" and md3.coSimulation and md3.modelExchange
    for kind in (md3.coSimulation, md3.modelExchange):  # fmpy's names for FMI 3.0's canGetAndSetFMUState, ...
        assert kind.canGetAndSetFMUstate and kind.canSerializeFMUstate
    with zipfile.ZipFile(fmus["controller3"][0]) as zf:  # fmpy 0.3 does not read FMI 3.0's attribute name
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    assert {el.get("providesDirectionalDerivatives") for el in root if el.tag in ("CoSimulation", "ModelExchange")} \
        == {"true"}
    assert md3.guid != md2.guid  # the token hashes the FMI 3.0 content
    v3 = {v.name: v for v in md3.modelVariables}
    v2 = {v.name: v for v in md2.modelVariables}
    for name, shape in (("K", (16, 4)), ("Q", (4, 4)), ("s_min", (4,)), ("s_max", (4,))):
        dims = tuple(int(d.start) for d in v3[name].dimensions)
        assert dims == shape
        elements = [n for n in v2 if n.startswith(name + "[")]
        assert v3[name].valueReference == v2[elements[0]].valueReference
        starts = [float(s) for s in str(v3[name].start).split()]
        assert starts == [float(v2[n].start) for n in elements]
    assert [v.name for v in md3.modelVariables if v.causality == "independent"] == ["time"]
    assert [c.name for c in md3.logCategories] == [c.name for c in md2.logCategories]


def _closed_loops(pairs, steps: int) -> list[list[list[float]]]:
    """:func:`_loop` over ``steps`` steps for each (plant, controller) that the callables ``pairs`` open; both
    are freed after their loop."""
    runs = []
    for open_pair in pairs:
        plant, ctrl = open_pair()
        try:
            runs.append(_loop(plant, ctrl, 0, steps))
        finally:
            plant.free()
            ctrl.free()
    return runs


def test_closed_loop_fmi3_is_fmi2_bit_for_bit(fmus):
    runs = _closed_loops([lambda fmi=fmi: (_open(fmus, f"plant{fmi}", f"p{fmi}"), _open(fmus, f"controller{fmi}",
                                                                                         f"c{fmi}"))
                          for fmi in (2, 3)], 3000)
    assert runs[0] == runs[1]
    assert abs(runs[0][-1][2]) < abs(runs[0][0][2])  # the loop did something: phi decays


def test_random_plant_steps_and_derivatives_are_fmi2s(fmus):
    rng = random.Random(18)
    p2, p3 = _open(fmus, "plant2", "rp2"), _open(fmus, "plant3", "rp3")
    try:
        t = 0.0
        for _ in range(300):
            u, h = rng.uniform(-40, 40), rng.choice([1e-4, 5e-4, 1e-3])
            p2.set(u=u)
            p3.set(u=u)
            p2.slave.doStep(t, h)
            p3.fmu.doStep(t, h)
            t += h
            assert p2.get(*STATE_NAMES) == p3.get(*STATE_NAMES)
    finally:
        p2.free()
        p3.free()
    # Model Exchange: the derivatives at random states
    m2 = FMU2Model(guid=read_model_description(str(fmus["plant2"][0])).guid, unzipDirectory=str(fmus["plant2"][1]),
                   modelIdentifier="IpocPlant", instanceName="me2")
    m2.instantiate()
    m2.setupExperiment(startTime=0.0)
    m2.enterInitializationMode()
    m2.exitInitializationMode()
    m2.enterContinuousTimeMode()
    m3 = Fmu3(*fmus["plant3"], "me3", model_exchange=True).init()
    m3.fmu.enterContinuousTimeMode()
    try:
        import numpy as np

        for _ in range(50):
            x = np.array([rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-6, 6)])
            u = rng.uniform(-40, 40)
            d2, d3 = np.zeros(4), np.zeros(4)
            m2.setReal([m3.vars["u"].valueReference], [u])
            m3.set(u=u)
            m2.setContinuousStates(x.ctypes.data_as(np.ctypeslib.ctypes.POINTER(np.ctypeslib.ctypes.c_double)), 4)
            m3.fmu.setContinuousStates(x.ctypes.data_as(np.ctypeslib.ctypes.POINTER(np.ctypeslib.ctypes.c_double)), 4)
            m2.getDerivatives(d2.ctypes.data_as(np.ctypeslib.ctypes.POINTER(np.ctypeslib.ctypes.c_double)), 4)
            m3.fmu.getContinuousStateDerivatives(
                d3.ctypes.data_as(np.ctypeslib.ctypes.POINTER(np.ctypeslib.ctypes.c_double)), 4)
            assert d2.tolist() == d3.tolist() and np.any(d3 != 0)
    finally:
        m2.terminate()
        m2.freeInstance()
        m3.free()


def test_fmi3_state_restores_bit_for_bit(fmus):
    plant, ctrl = _open(fmus, "plant3", "sp"), _open(fmus, "controller3", "sc")
    try:
        _loop(plant, ctrl, 0, 500)
        saved = [f.fmu.getFMUState() for f in (plant, ctrl)]
        data = [f.fmu.serializeFMUState(s) for f, s in zip((plant, ctrl), saved)]
        first = _loop(plant, ctrl, 500, 1000)
        for f, s in zip((plant, ctrl), saved):
            f.fmu.setFMUState(s)
        assert _loop(plant, ctrl, 500, 1000) == first
        for f, s in zip((plant, ctrl), saved):
            f.fmu.freeFMUState(s)
    finally:
        plant.free()
        ctrl.free()
    # the serialized state in fresh instances
    plant, ctrl = _open(fmus, "plant3", "sp2"), _open(fmus, "controller3", "sc2")
    try:
        for f, b in zip((plant, ctrl), data):
            s = f.fmu.deserializeFMUState(b)
            f.fmu.setFMUState(s)
            f.fmu.freeFMUState(s)
        assert _loop(plant, ctrl, 500, 1000) == first
        with pytest.raises(FMICallException):  # the plant's bytes are not the controller's state
            ctrl.fmu.deserializeFMUState(data[0])
    finally:
        plant.free()
        ctrl.free()


def test_directional_derivatives_are_fmi2s(fmus):
    rng = random.Random(3)
    for kind, unknowns, knowns in (("plant", ["der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)", "phi"],
                                    [*STATE_NAMES, "u"]),
                                   ("controller", ["u", "V"], list(STATE_NAMES))):
        f2, f3 = _open(fmus, f"{kind}2", f"dd{kind}2"), _open(fmus, f"{kind}3", f"dd{kind}3")
        try:
            for _ in range(20):
                if kind == "controller":
                    x = {"x_d": rng.uniform(-1, 1), "dx_d": rng.uniform(-2, 2), "phi": rng.uniform(-1, 1),
                         "dphi": rng.uniform(-6, 6)}
                    f2.set(**x)
                    f3.set(**x)
                else:
                    u = rng.uniform(-40, 40)
                    f2.set(u=u)
                    f3.set(u=u)
                for j in range(len(knowns)):
                    seed = [1.0 if i == j else 0.0 for i in range(len(knowns))]
                    d2 = f2.slave.getDirectionalDerivative(f2.vr(unknowns), f2.vr(knowns), seed)
                    d3 = f3.fmu.getDirectionalDerivative(f3.vr(unknowns), f3.vr(knowns), seed)
                    assert d2 == d3
                assert any(d2)
        finally:
            f2.free()
            f3.free()


def test_arrays_set_get_and_refuse_elements(fmus):
    c2, c3 = _open(fmus, "controller2", "a2"), _open(fmus, "controller3", "a3")
    try:
        k_vr = c3.vars["K"].valueReference
        k = c3.fmu.getFloat64([k_vr], nValues=64)
        assert k == c2.get(*(f"K[{r},{c}]" for r in range(1, 17) for c in range(1, 5)))
        x = {"x_d": 0.1, "dx_d": -0.2, "phi": 0.3, "dphi": 0.5}
        scaled = [2.0 * v for v in k]
        c3.fmu.setFloat64([k_vr], scaled)
        c2.set(**{f"K[{r},{c}]": scaled[4 * (r - 1) + c - 1] for r in range(1, 17) for c in range(1, 5)})
        c2.set(**x)
        c3.set(**x)
        assert c3.get("u") == c2.get("u")
        with pytest.raises(FMICallException):  # an element's value reference is not an FMI 3.0 variable
            c3.fmu.getFloat64([k_vr + 1], nValues=1)
        assert "array" in c3.logs[-1][2]
    finally:
        c2.free()
        c3.free()
    c3 = _open(fmus, "controller3", "a3b")
    try:
        with pytest.raises(FMICallException):  # K has 64 values, not 4
            c3.fmu.getFloat64([c3.vars["K"].valueReference], nValues=4)
        assert "nValues" in c3.logs[-1][2]
    finally:
        c3.free()


def test_log_categories_and_time(fmus):
    p = _open(fmus, "plant3", "lc")
    try:
        p.fmu.setDebugLogging(True, ["logAll"])
        p.fmu.doStep(0.0, H)
        assert any(cat == "logAll" and "fmi2DoStep" in m for _, cat, m in p.logs)
        assert p.fmu.getFloat64([p.vars["time"].valueReference]) == [H]
        # time among other value references (as fmusim asks for every variable): each value in its place
        t_vr, vrs = p.vars["time"].valueReference, p.vr(["x_d", "phi"])
        assert p.fmu.getFloat64([vrs[0], t_vr, vrs[1], t_vr], nValues=4) == [p.get("x_d")[0], H, p.get("phi")[0], H]
        with pytest.raises(FMICallException):  # four value references, three values
            p.fmu.getFloat64([vrs[0], t_vr, vrs[1], t_vr], nValues=3)
        assert "nValues" in p.logs[-1][2]
        with pytest.raises(FMICallException):
            p.fmu.setDebugLogging(True, ["logNothing"])
        assert "unknown log category" in p.logs[-1][2]
    finally:
        p.free()


def test_fmi3_build_is_reproducible(fmus, designs, tmp_path):
    again = build_native_fmu(plant_interface(designs["theorem2"].params, PAPER.x0, 1e-3), tmp_path,
                             platforms="linux64", fmi=3)
    assert again.read_bytes() == fmus["plant3"][0].read_bytes()
    again = build_native_fmu(controller_interface(designs["theorem2"]), tmp_path, platforms="linux64", fmi=3,
                             figure=FIGURE)
    assert again.read_bytes() == fmus["controller3"][0].read_bytes()  # its documentation/response.svg included


def test_fmi3_documentation_carries_the_design_and_the_response(fmus, designs):
    check_controller_documentation(fmus["controller3"][0], designs["theorem2"])


def test_validate_checks_fmi3_fmus(fmus, tmp_path):
    from ipoc_cosim.fmu.behaviour import behaviour_problems
    from ipoc_cosim.fmu.validate import validate_fmu
    from ipoc_cosim.fmu.validate3 import scalar_view

    for key in ("plant3", "controller3"):
        assert validate_fmu(fmus[key][0]) == []
    # an edited start value: the token no longer is the content's
    src = fmus["controller3"][0]
    bad = tmp_path / src.name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                k = read_model_description(str(src)).modelVariables
                k_start = next(v for v in k if v.name == "K").start.split()[0]
                data = text.replace(f'start="{k_start} ', f'start="{float(k_start) * 2!r} ', 1).encode()
            zout.writestr(info, data)
    problems = validate_fmu(bad)
    assert any("does not match the FMU's content" in p for p in problems)
    # what the binary computes against the declared gains, through the FMI 3.0 instance
    view = scalar_view(read_model_description(str(src)))
    assert behaviour_problems(src, view) == []
    first = next(v for v in view.modelVariables if v.name == "K[1,1]")
    first.start = repr(2.0 * float(first.start) + 1.0)
    assert any("PDC law" in p for p in behaviour_problems(src, view))


def _system(fmus, plant: int, ctrl: int):
    from ipoc_cosim.cosim import Instance, System

    wires = [f"plant.{s} -> controller.{s}" for s in STATE_NAMES] + ["controller.u -> plant.u"]
    return System(instances=(Instance("plant", fmus[f"plant{plant}"][0], {"phi0": 0.4}),
                             Instance("controller", fmus[f"controller{ctrl}"][0])), connections=tuple(wires))


def test_master_runs_fmi3_and_mixed_pairs_bit_for_bit(fmus):
    import numpy as np

    from ipoc_cosim.cosim import simulate

    results = {pair: simulate(_system(fmus, *pair), 2.0, step=H, algorithm="gauss-seidel", progress=False)
               for pair in ((2, 2), (3, 3), (2, 3), (3, 2))}
    ref = results[(2, 2)]
    assert ref["plant.phi"][0] == 0.4 and abs(ref["plant.phi"][-1]) < 0.1  # the override reached the plant
    for pair, result in results.items():
        for column in ("plant.x_d", "plant.phi", "controller.u", "controller.V", "controller.in_box"):
            assert np.array_equal(result[column], ref[column]), (pair, column)


def test_ssp_of_fmi3_fmus_runs_as_the_fmi2_pair(fmus, tmp_path):
    import numpy as np

    from ipoc_cosim.cosim import simulate
    from ipoc_cosim.ssp import export_ssp, load_system

    ssp = tmp_path / "fmi3.ssp"
    export_ssp(_system(fmus, 3, 3), ssp, step=H, stop_time=1.0)
    got = simulate(load_system(ssp), 1.0, step=H, progress=False)
    ref = simulate(_system(fmus, 2, 2), 1.0, step=H, algorithm="gauss-seidel", progress=False)
    assert got["plant.phi"][0] == 0.4  # the parameter set travelled in the SSP's parameter set
    for column in ("plant.phi", "controller.u"):
        assert np.array_equal(got[column], ref[column])


@pytest.mark.parametrize("pair", [(2, 2), (3, 3), (3, 2)])
def test_simulate_saves_and_loads_fmu_states(fmus, tmp_path, pair):
    import numpy as np

    from ipoc_cosim.cosim import SystemSpecError, simulate

    full = simulate(_system(fmus, 2, 2), 1.0, step=H, progress=False)
    state = tmp_path / "state.json"
    simulate(_system(fmus, *pair), 0.5, step=H, progress=False, save_state=state)
    rest = simulate(_system(fmus, *pair), 1.0, step=H, start_time=0.5, progress=False, load_state=state)
    assert len(rest) == 501 and rest["time"][0] == 0.5
    for column in ("plant.x_d", "plant.dx_d", "plant.phi", "plant.dphi", "controller.u", "controller.V"):
        assert np.array_equal(rest[column], full[column][500:]), column  # bit for bit from the restored state
    other = (5 - pair[0], 5 - pair[1])  # the other FMI version's FMUs: another GUID / token
    with pytest.raises(SystemSpecError, match="another build"):
        simulate(_system(fmus, *other), 1.0, step=H, start_time=0.5, progress=False, load_state=state)
    with pytest.raises(SystemSpecError, match="must start there"):
        simulate(_system(fmus, *pair), 1.0, step=H, progress=False, load_state=state)


def test_sweep_runs_on_the_fmi3_fmus(tmp_path, capsys):
    """`sweep --backend native-fmi3` builds the FMI 3.0 FMUs into OUT/fmu/native/fmi3/ and gives the results table
    of the batch engine (the same loop in numpy, no FMU; the FMI 2.0 FMUs give it too: bench/README.md)."""
    from ipoc_cosim.cli import main

    tables = {}
    for name, engine in (("fmi3", ["--backend", "native-fmi3"]), ("batch", ["--engine", "batch"])):
        out = tmp_path / name
        assert main(["sweep", "--out", str(out), "--controllers", "lqr", "--phi0", "0.2,0.4", "--dphi0", "0",
                     "--stop", "0.5", "--serial", "--quiet", "--no-figure", *engine]) == 0
        tables[name] = (out / "sweep_results.csv").read_text()
    assert "FMU engine on the native-fmi3 FMUs" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "fmi3" / "fmu" / "native" / "fmi3").glob("*.fmu")) == [
        "IpocPlant.fmu", "PdcLqr.fmu"]
    assert tables["fmi3"].count("\n") == 3 and tables["fmi3"] == tables["batch"]


# ---- rebuilt from sources/ -----------------------------------------------------------------------------------
# fmpy 0.3's fmpy.build.build_platform_binary reads FMI 3.0 build descriptions (fmi-bd2cmake reads FMI 2.0 ones
# only: tests/test_native_platforms.py rebuilds those). Reference: the shipped binary of the same FMU.
@pytest.fixture(scope="module")
def rebuilt(fmus, tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """'plant3', 'controller3' with their binaries deleted and rebuilt by fmpy from sources/, re-zipped ->
    (.fmu, folder)."""
    from fmu_rebuild import rebuild_with_fmpy, zip_fmu

    root = tmp_path_factory.mktemp("fmi3_rebuilt")
    out = {}
    for key in ("plant3", "controller3"):
        folder = rebuild_with_fmpy(fmus[key][0], root / key)
        out[key] = (zip_fmu(folder, root / f"{key}.fmu"), folder)
    return out


def _binaries(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in (folder / "binaries").rglob("*") if p.is_file())


@pytest.mark.parametrize("key", ["plant3", "controller3"])
def test_fmpy_rebuilds_the_fmi3_binary_from_the_build_description(fmus, rebuilt, key):
    identifier = read_model_description(str(fmus[key][0])).coSimulation.modelIdentifier
    with zipfile.ZipFile(fmus[key][0]) as zf:
        bd = zf.read("sources/buildDescription.xml").decode()
    assert 'fmiVersion="3.0"' in bd and '<SourceFile name="fmi3_glue.c"/>' in bd
    assert _binaries(fmus[key][1]) == _binaries(rebuilt[key][1]) == [f"binaries/x86_64-linux/{identifier}.so"]
    assert validate_fmu(str(rebuilt[key][0])) == []


def test_rebuilt_fmi3_closed_loop_is_the_shipped_one_bit_for_bit(fmus, rebuilt):
    runs = _closed_loops([lambda s=source: (Fmu3(*s["plant3"], "rp").init(), Fmu3(*s["controller3"], "rc").init())
                          for source in (fmus, rebuilt)], 1000)
    assert runs[0] == runs[1]
    assert abs(runs[0][-1][2]) < 0.5 * abs(runs[0][0][2])  # the loop did something: phi decays


def test_rebuilt_fmi3_model_exchange_is_the_shipped_one_bit_for_bit(fmus, rebuilt):
    import numpy as np

    def ptr(a):
        return a.ctypes.data_as(np.ctypeslib.ctypes.POINTER(np.ctypeslib.ctypes.c_double))

    rng = random.Random(318)
    plants = [Fmu3(*s["plant3"], f"mp{k}", model_exchange=True).init() for k, s in enumerate((fmus, rebuilt))]
    ctrls = [Fmu3(*s["controller3"], f"mc{k}", model_exchange=True).init() for k, s in enumerate((fmus, rebuilt))]
    try:
        for f in plants + ctrls:
            f.fmu.enterContinuousTimeMode()
        for _ in range(50):
            x = np.array([rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-6, 6)])
            u = rng.uniform(-40, 40)
            ders, outs = [], []
            for plant, ctrl in zip(plants, ctrls):
                d = np.zeros(4)
                plant.set(u=u)
                plant.fmu.setContinuousStates(ptr(x), 4)
                plant.fmu.getContinuousStateDerivatives(ptr(d), 4)
                ders.append(d.tolist())
                ctrl.set(**dict(zip(STATE_NAMES, x.tolist())))
                outs.append(ctrl.get("u", "V"))
            assert ders[0] == ders[1] and any(ders[0])
            assert outs[0] == outs[1]
    finally:
        for f in plants + ctrls:
            f.free()
