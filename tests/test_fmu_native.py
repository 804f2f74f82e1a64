"""The native (C99) FMUs against independent references: the pythonfmu FMUs and the Python kernels (same
arithmetic: agreement to 1e-12, bit-identical where the operations are the same), scipy's ODE solution for Model
Exchange, fmpy's validator and fmutool, a rebuild from the FMU's own sources, and the FMI error semantics.
"""
from __future__ import annotations

import math
import os
import random
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.model_description import read_build_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from fmu_fixtures import fmu_opener
from fmu_helpers import Fmu, expect_error
from ipoc_cosim import reference as R
from ipoc_cosim.closed_loop import closed_loop_system, trajectory_columns, x0_parameters
from ipoc_cosim.cosim import simulate
from ipoc_cosim.fmu import native
from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.native import NativeBuildError, build_native_fmu
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import STATE_NAMES
from ipoc_cosim.pdc import lyapunov_scalar, pdc_scalar
from ipoc_cosim.plant import rhs, rk4_step_scalar, substeps

pytest_plugins = ("fmu_fixtures",)  # built_fmus (the pythonfmu FMUs), unzipped

CONTROLLERS = ("theorem1", "theorem2", "lqr")
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


@pytest.fixture(scope="session")
def native_fmus(native_fmus, tmp_path_factory, designs) -> dict[str, Path]:
    """Native plant (paper x0, h_max 1 ms) and the three paper controllers through the builder's native
    backend (validated there; the session's, tests/fmu_fixtures.py): key -> .fmu."""
    out = native_fmus
    direct = build_native_fmu(plant_interface(designs["theorem2"].params, PAPER.x0, 1e-3),
                              tmp_path_factory.mktemp("direct"))
    assert direct.read_bytes() == out["plant"].read_bytes()   # the builder adds nothing of its own
    return out


@pytest.fixture(scope="session")
def native_unzipped(native_fmus, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("native_unzipped")
    return {k: Path(extract(str(p), unzipdir=str(root / k))) for k, p in native_fmus.items()}


@pytest.fixture
def open_native(native_fmus, native_unzipped):
    yield from fmu_opener(native_fmus, native_unzipped, prefix="n")


def _bits(a: float, b: float) -> bool:
    return np.float64(a).tobytes() == np.float64(b).tobytes()


# ---- the archive --------------------------------------------------------------------------------------
def _as_fmi3_build_description(xml: bytes, path: Path) -> str:
    """The FMI 2.0 FMU's build description (``fmiVersion="2.0"``: tools pick the FMI 2.0 binary folders from it)
    written with ``fmiVersion="3.0"``, the only value fmpy's reader and the FMI 3.0 schema (which FMI 2.0.4 adopts
    for the rest of the file) accept."""
    assert b'<fmiBuildDescription fmiVersion="2.0">' in xml
    path.write_bytes(xml.replace(b'fmiVersion="2.0"', b'fmiVersion="3.0"', 1))
    return str(path)


@pytest.mark.slow
def test_archive_layout_validator_and_fmutool(native_fmus, tmp_path):
    from ipoc_cosim.fmu.fmutool import fmutool_check
    from ipoc_cosim.fmu.validate import validate_fmu as project_checks

    for key, path in native_fmus.items():
        assert validate_fmu(str(path)) == [], key           # fmpy's validator
        assert project_checks(path) == [], key              # the interface table, the binary for this platform
        assert fmutool_check(path) == [], key
        assert fmutool_check(path, cli=True) == [], key
        md = read_model_description(str(path))
        assert md.coSimulation is not None and md.modelExchange is not None
        assert md.numberOfEventIndicators == 0
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
        for f in ("fmi2_glue.c", "model.c", "model.h", "fp_strict.h", "fmi2_api.h", "config.h",
                  "buildDescription.xml", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
            assert f"sources/{f}" in names, (key, f)
        assert "sources/fmi2Functions.h" not in names      # fmpy's modified copy ignores FMI2_FUNCTION_PREFIX
        assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == list(native.SOURCE_FILES)
        with zipfile.ZipFile(path) as zf:
            xml = zf.read("sources/buildDescription.xml")
        bd = read_build_description(_as_fmi3_build_description(xml, tmp_path / f"{key}.xml"))  # fmpy's schema
        assert bd[0].modelIdentifier == md.coSimulation.modelIdentifier
        assert bd[0].sourceFileSets[0].sourceFiles == list(native.SOURCE_FILES)
    plant_states = [d.variable.name for d in read_model_description(str(native_fmus["plant"])).derivatives]
    assert plant_states == ["der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)"]


@pytest.mark.slow
def test_binary_names_libm_and_exports_only_fmi(native_fmus, tmp_path):
    if shutil.which("readelf") is None or not os.sys.platform.startswith("linux"):
        pytest.skip("readelf (Linux) needed")
    for key, path in native_fmus.items():
        md = read_model_description(str(path))
        with zipfile.ZipFile(path) as zf:
            so = tmp_path / f"{key}.so"
            so.write_bytes(zf.read(f"binaries/linux64/{md.coSimulation.modelIdentifier}.so"))
        dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
        assert "libm.so" in dyn, dyn                       # a host without libm loads it
        syms = subprocess.run(["readelf", "--dyn-syms", "-W", str(so)], capture_output=True, text=True,
                              check=True).stdout
        defined = {ln.split()[-1] for ln in syms.splitlines()
                   if " GLOBAL " in ln and " UND " not in ln and " FUNC " in ln}
        assert len(defined) == 44 and all(s.startswith("fmi2") for s in defined), defined  # FMI 2.0's 44


@pytest.mark.slow
def test_same_interface_same_bytes(designs, native_fmus, tmp_path):
    # the second build of each interface: the session's (built earlier, in another folder, through build_all)
    from ipoc_cosim.fmu.response import FigureCase
    from ipoc_cosim.paper import PAPER

    iface = controller_interface(designs["theorem2"])
    figure = FigureCase(designs["theorem2"].params, PAPER.x0, "paper's")  # what build_all gave the session's
    a = build_native_fmu(iface, tmp_path / "a", figure=figure)
    assert a.read_bytes() == native_fmus["theorem2"].read_bytes()
    other = build_native_fmu(plant_interface(designs["theorem2"].params, (0.0, 0.0, 0.1, 0.0), 1e-3), tmp_path / "c")
    assert read_model_description(str(other)).guid != read_model_description(str(native_fmus["plant"])).guid


def test_config_header_is_generated_from_the_interface(designs):
    iface = controller_interface(designs["theorem2"])
    text = native.config_header(iface, "{guid}").decode()
    k11 = float(designs["theorem2"].K[0, 0])
    assert f"#define VR_K_1_1 {iface.vr('K[1,1]')}u" in text and float.hex(k11) in text
    assert f"#define N_REALS {len(iface.of_type('Real'))}" in text and '"{guid}"' in text
    assert "#define N_STATES 0" in text
    plant = native.config_header(plant_interface(PAPER.params, PAPER.x0, 1e-3), "{g}").decode()
    assert "#define N_STATES 4" in plant and "#define STATE_VR_LIST 1, 2, 3, 4" in plant
    assert "#define DERIVATIVE_VR_LIST 14, 15, 16, 17" in plant


# ---- toolchain missing ------------------------------------------------------------------------------------
def test_no_compiler_is_one_line_naming_it(monkeypatch, tmp_path, designs):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(NativeBuildError) as info:
        build_native_fmu(plant_interface(PAPER.params, PAPER.x0, 1e-3), tmp_path)
    assert "C compiler" in str(info.value) and "no-such-cc" in str(info.value) and "\n" not in str(info.value)
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(NativeBuildError, match="C compiler: CC is unset and none of cc, gcc, clang"):
        native.find_toolchain()
    assert not list(tmp_path.glob("*.fmu"))


def test_no_cmake_is_one_line_naming_it(monkeypatch, tmp_path):
    monkeypatch.setattr(native, "_cmake_dir", lambda: None)
    with pytest.raises(NativeBuildError) as info:
        build_native_fmu(plant_interface(PAPER.params, PAPER.x0, 1e-3), tmp_path)
    assert "cmake" in str(info.value) and "\n" not in str(info.value)


# ---- same numbers as the pythonfmu FMUs and the kernels -----------------------------------------------------
@pytest.mark.slow
def test_plant_steps_match_pythonfmu_and_kernel(open_native, open_fmu, designs):
    p = designs["theorem2"].params
    rng = random.Random(6577)
    nat, py = open_native("plant"), open_fmu("plant")
    x0 = dict(x_d0=0.3, dx_d0=-0.2, phi0=0.9, dphi0=1.5)
    nat.init(**x0)
    py.init(**x0)
    x = (0.3, -0.2, 0.9, 1.5)
    assert nat.get(*STATE_NAMES) == list(x)
    worst, identical, t = 0.0, True, 0.0
    for _ in range(300):
        u, h = rng.uniform(-40.0, 40.0), rng.choice([1e-3, 2.5e-4, 3.7e-3, 1e-2, 0.05])
        for f in (nat, py):
            f.set(u=u)
            f.slave.doStep(t, h)
        a, b = nat.get(*STATE_NAMES), py.get(*STATE_NAMES)
        x = rk4_step_scalar(p.m0, p.m1, p.l, p.g, x, u, h, substeps(h, 1e-3))
        worst = max(worst, max(abs(i - j) for i, j in zip(a, b)))
        identical &= all(_bits(i, j) for i, j in zip(a, b)) and all(_bits(i, j) for i, j in zip(a, x))
        t += h
    print(f"plant steps: max |native - pythonfmu| = {worst:.3g}, bit-identical incl. kernel: {identical}")
    assert worst <= 1e-12
    assert identical  # same operations, same libm


@pytest.mark.slow
def test_plant_derivatives_are_eq4(open_native, open_fmu, designs):
    p = designs["theorem2"].params
    ders = ("der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)")
    nat = open_native("plant").init(x_d0=0.1, dx_d0=0.2, phi0=-0.4, dphi0=2.0)
    py = open_fmu("plant").init(x_d0=0.1, dx_d0=0.2, phi0=-0.4, dphi0=2.0)
    for f in (nat, py):
        f.set(u=3.5)
    expected = rhs(p, np.array([0.1, 0.2, -0.4, 2.0]), 3.5)
    assert np.max(np.abs(np.array(nat.get(*ders)) - expected)) <= 1e-14
    assert nat.get(*ders) == py.get(*ders)
    for f in (nat, py):                                           # and after a step, at the new state
        f.slave.doStep(0.0, 0.01)
        f.set(u=-1.0)
    x = np.array(nat.get(*STATE_NAMES))
    assert np.max(np.abs(np.array(nat.get(*ders)) - rhs(p, x, -1.0))) <= 1e-14
    assert nat.get(*ders) == py.get(*ders)


@pytest.mark.slow
@pytest.mark.parametrize("key", CONTROLLERS)
def test_controller_outputs_match_pythonfmu_and_kernel(open_native, open_fmu, designs, key):
    d = designs[key]
    K, bounds, Q = d.K.tolist(), d.bounds.tolist(), d.Q.tolist()
    rng = np.random.default_rng(10)
    # inside the box, outside it (premises clipped), tiny angles (the sinc series)
    states = np.vstack([rng.uniform([-2, -3, -1.0, -6], [2, 3, 1.0, 6], (300, 4)),
                        rng.uniform([-5, -8, -3.0, -20], [5, 8, 3.0, 20], (300, 4)),
                        rng.uniform(-1e-5, 1e-5, (50, 4))])
    nat, py = open_native(key).init(), open_fmu(key).init()
    vr_box_n, vr_box_p = nat.vr(["in_box"]), py.vr(["in_box"])
    worst, identical, clipped_seen = 0.0, True, 0
    for x in states:
        vals = dict(zip(STATE_NAMES, x.tolist()))
        nat.set(**vals)
        py.set(**vals)
        un, vn = nat.get("u", "V")
        up, vp = py.get("u", "V")
        u_ref, _, clipped = pdc_scalar(K, bounds, d.params.m0, d.params.m1, *x.tolist())
        v_ref = lyapunov_scalar(Q, tuple(x.tolist()))
        clipped_seen += clipped
        worst = max(worst, abs(un - up), abs(vn - vp))
        identical &= _bits(un, up) and _bits(vn, vp) and _bits(un, u_ref) and _bits(vn, v_ref)
        assert nat.slave.getBoolean(vr_box_n) == py.slave.getBoolean(vr_box_p)
    print(f"{key}: max |native - pythonfmu| (u, V) = {worst:.3g}, bit-identical incl. kernel: {identical}")
    assert clipped_seen > 100
    assert worst <= 1e-12
    assert identical


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_closed_loop_20s_matches_pythonfmu(native_fmus, built_fmus, designs, algorithm):
    x0 = x0_parameters(PAPER.x0)
    runs = {}
    for name, fmus in (("native", native_fmus), ("pythonfmu", built_fmus)):
        res = simulate(closed_loop_system(fmus["plant"], fmus["theorem2"], x0), stop_time=20.0, step=1e-3,
                       algorithm=algorithm, progress=False)
        assert res.status == "completed" and res.steps == 20_000
        cols = trajectory_columns(res.data)
        runs[name] = np.column_stack([cols[n] for n in (*STATE_NAMES, "u")])
    diff = np.max(np.abs(runs["native"] - runs["pythonfmu"]))
    print(f"20 s closed loop ({algorithm}): max |native - pythonfmu| = {diff:.3g}, "
          f"bit-identical: {runs['native'].tobytes() == runs['pythonfmu'].tobytes()}")
    assert diff <= 1e-12
    rk = R.sampled(PAPER.params, designs["theorem2"], PAPER.x0, 20.0, 1e-3, semantics=algorithm)
    assert np.max(np.abs(runs["native"][:, :4] - rk.x)) <= 1e-12


# ---- Model Exchange ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_model_exchange_plant_matches_the_reference_ode(native_fmus):
    """fmpy integrates the plant with its own solver (CVode) through fmi2GetDerivatives; the reference is scipy's
    DOP853 on eq. (4). The input steps (fmpy stops its solver there: an input event), constant in between."""
    p, x0, t_end = PAPER.params, np.array(PAPER.x0, dtype=float), 2.0
    steps = ((0.0, 0.5, 3.0), (0.5, 1.2, -2.0), (1.2, 2.0, 1.0))    # (from, to, u) in s, s, N
    signal = np.array([row for a, b, u in steps for row in ((a, u), (b, u))], dtype=[("time", float), ("u", float)])
    for label, kwargs, segments in (("constant u", {"start_values": {"u": 2.0}}, ((0.0, t_end, 2.0),)),
                                    ("input u", {"input": signal}, steps)):
        res = simulate_fmu(str(native_fmus["plant"]), fmi_type="ModelExchange", stop_time=t_end,
                           output_interval=0.01, relative_tolerance=1e-11, output=list(STATE_NAMES), **kwargs)
        x, t, ref = x0, res["time"], []
        for a, b, u in segments:
            sol = solve_ivp(lambda _t, y, uu=u: rhs(p, y, uu), (a, b), x, method="DOP853", rtol=1e-12, atol=1e-12,
                            dense_output=True)
            ref.append(sol.sol(t[(t >= a) & ((t < b) if b < t_end else (t <= b))]).T)
            x = sol.y[:, -1]
        got = np.column_stack([res[n] for n in STATE_NAMES])
        err = np.max(np.abs(got - np.vstack(ref)))
        print(f"Model Exchange plant ({label}): max |fmpy CVode - solve_ivp| = {err:.3g}")
        assert err <= 1e-6, label


@pytest.mark.slow
def test_model_exchange_controller_is_the_pdc_law(native_fmus, designs):
    d = designs["theorem2"]
    t = np.linspace(0.0, 1.0, 11)
    sig = np.array([(ti, 0.1 * ti, -0.2, 0.5 - ti, 2.0 * ti) for ti in t],
                   dtype=[("time", float)] + [(n, float) for n in STATE_NAMES])
    res = simulate_fmu(str(native_fmus["theorem2"]), fmi_type="ModelExchange", stop_time=1.0, output_interval=0.1,
                       input=sig, output=["u", "V"])
    for row in res:
        x = [np.interp(row["time"], t, sig[n]) for n in STATE_NAMES]
        assert abs(row["u"] - pdc_scalar(d.K.tolist(), d.bounds.tolist(), d.params.m0, d.params.m1, *x)[0]) <= 1e-9


# ---- rebuilt by another tool from the FMU's sources ------------------------------------------------------
@pytest.mark.slow
def test_fmpy_rebuilds_the_binary_from_the_sources(native_fmus, native_unzipped, tmp_path, monkeypatch):
    from fmpy.build import build_platform_binary

    cmake_dir, _ = native.find_toolchain()
    monkeypatch.setenv("PATH", cmake_dir + os.pathsep + os.environ.get("PATH", ""))
    results = {}
    for key in ("plant", "theorem2"):
        folder = Path(extract(str(native_fmus[key]), unzipdir=str(tmp_path / key)))
        shutil.rmtree(folder / "binaries")
        (tmp_path / f"build-{key}").mkdir()
        build_platform_binary(folder, tmp_path / f"build-{key}")  # fmpy's defaults, what an importer does
        assert any((folder / "binaries").rglob("*.so")) or any((folder / "binaries").rglob("*.dll"))
        results[key] = folder
    # same outputs as the shipped binary
    for key, names, init in (("plant", STATE_NAMES, dict(x_d0=0.2, phi0=0.4)), ("theorem2", ("u", "V"), {})):
        shipped = Fmu(native_fmus[key], native_unzipped[key], "shipped").init(**init)
        rebuilt = Fmu(native_fmus[key], results[key], "rebuilt").init(**init)
        try:
            for k in range(50):
                for f in (shipped, rebuilt):
                    if key == "plant":
                        f.set(u=math.sin(k))
                        f.slave.doStep(k * 0.01, 0.01)
                    else:
                        f.set(x_d=0.1 * k, dx_d=-0.05 * k, phi=math.sin(k), dphi=math.cos(3 * k))
                assert shipped.get(*names) == rebuilt.get(*names)
        finally:
            shipped.free()
            rebuilt.free()


# ---- FMI semantics ---------------------------------------------------------------------------------------
def _last_error(f: Fmu) -> str:
    errors = [m for s, m in f.logs if s == 3]
    assert errors, f.logs
    return errors[-1]


@pytest.mark.slow
def test_wrong_state_calls_are_errors_not_crashes(open_native):
    f = open_native("plant")
    expect_error(f.slave.doStep, 0.0, 1e-3)                      # before initialization
    assert "fmi2DoStep: not allowed in state instantiated" in _last_error(f)
    expect_error(f.slave.doStep, 0.0, 1e-3)                      # and refused while in error
    f.slave.reset()
    f.init()
    expect_error(f.slave.enterInitializationMode)
    assert "not allowed in state step complete" in _last_error(f)
    f.slave.reset()
    f.init()
    f.slave.doStep(0.0, 1e-3)                                     # reset made it usable again


@pytest.mark.slow
def test_bad_inputs_and_parameters_are_errors_with_a_message(open_native):
    f = open_native("plant").init()
    expect_error(lambda: f.set(u=float("nan")))
    assert "input u must be finite, got nan" in _last_error(f)
    expect_error(f.slave.doStep, 0.0, 1e-3)                      # the instance refuses to go on
    f.slave.reset()
    f.slave.setupExperiment(startTime=0.0)
    f.slave.enterInitializationMode()
    expect_error(lambda: f.set(m0=-1.0))
    assert "parameter m0 must be > 0 kg, got -1" in _last_error(f)
    f.slave.reset()
    f.init()
    expect_error(lambda: f.set(l=0.5))                                    # fixed after initialization
    assert "l is a fixed parameter" in _last_error(f)
    f.slave.reset()
    f.init()
    f.set(l=f.get("l")[0])                                        # the same value is fine
    expect_error(lambda: f.set(x_d=1.0))
    assert "x_d is an output and cannot be set" in _last_error(f)
    f.slave.reset()
    f.init()
    expect_error(f.slave.setReal, [999], [1.0])
    assert "no Real variable with value reference 999" in _last_error(f)
    f.slave.reset()
    f.init(h_max=1e-9)
    expect_error(f.slave.doStep, 0.0, 1.0)
    msg = _last_error(f)
    assert "h = 1 s" in msg and "h_max = 1.0000000000000001e-09 s" in msg
    f.slave.reset()
    f.init()
    f.slave.doStep(0.0, 1e-3)
    expect_error(f.slave.doStep, 7.5, 1e-3)                      # not where the last step ended
    assert "currentCommunicationPoint 7.5 s is not where the FMU is (t = 0.001 s" in _last_error(f)
    f.slave.reset()
    f.init()
    expect_error(f.slave.doStep, -3.0, 1e-3)                     # a first step before startTime 0
    assert "currentCommunicationPoint -3 s is not where the FMU is (t = 0 s" in _last_error(f)
    f.slave.reset()
    f.init(phi0=3.0, dphi0=1e200)
    f.set(u=1e300)
    expect_error(f.slave.doStep, 0.0, 1e-3)
    assert "the state became non-finite in the step from t = 0 s" in _last_error(f)


@pytest.mark.slow
def test_controller_tunable_gains_and_bound_checks(open_native, designs):
    d = designs["theorem2"]
    f = open_native("theorem2").init()
    f.set(x_d=0.1, dx_d=0.0, phi=0.2, dphi=0.0)
    u0 = f.get("u")[0]
    K = d.K.copy()
    K[:, 0] *= 2.0
    f.set(**{f"K[{r + 1},1]": K[r, 0] for r in range(16)})         # tunable while stepping
    f.slave.doStep(0.0, 1e-3)
    u1 = f.get("u")[0]
    assert u1 == pdc_scalar(K.tolist(), d.bounds.tolist(), d.params.m0, d.params.m1, 0.1, 0.0, 0.2, 0.0)[0]
    assert u1 != u0
    expect_error(lambda: f.set(**{"s_min[2]": 2.0}))                      # s_min[2] >= s_max[2] = 1
    assert "s_min[2] < s_max[2]" in _last_error(f)
    f.slave.reset()
    f.slave.setupExperiment(startTime=0.0)
    f.slave.enterInitializationMode()
    expect_error(lambda: f.set(phi_max=2.0))
    assert "phi_max must be in (0, pi/2)" in _last_error(f)
    f.slave.reset()
    f.init()
    expect_error(f.slave.setString, f.vr(["theorem"]), ["lqr"])
    assert "theorem is a constant and cannot be set" in _last_error(f)
    f.slave.reset()
    f.init()
    assert f.slave.getString(f.vr(["theorem", "variant"])) == [b"theorem2", b"exact"] or \
        f.slave.getString(f.vr(["theorem", "variant"])) == ["theorem2", "exact"]


@pytest.mark.slow
def test_errors_are_logged_without_logging_on(native_fmus, native_unzipped):
    f = Fmu(native_fmus["plant"], native_unzipped["plant"], "quiet")
    try:
        f.slave.setDebugLogging(False, [])
        f.init()
        expect_error(lambda: f.set(u=float("inf")))
        assert "input u must be finite, got inf" in _last_error(f)
    finally:
        f.free()


@pytest.mark.slow
def test_thousand_instantiate_free_cycles_in_process(native_fmus, native_unzipped):
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(native_fmus["theorem2"]))
    vr = [v.valueReference for v in md.modelVariables if v.name in ("phi", "u")]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(native_unzipped["theorem2"]),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cycle")
    first = None
    for k in range(1000):
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.setReal(vr[:1], [0.3])
        u = slave.getReal(vr[1:])[0]
        first = u if first is None else first
        assert u == first
        if k % 2:
            slave.terminate()
        slave.fmi2FreeInstance(slave.component)  # fmpy's freeInstance() would also unload the library
    slave.freeLibrary()


@pytest.mark.slow
def test_states_show_the_baked_in_initial_state(open_native):
    f = open_native("plant")
    f.slave.setupExperiment(startTime=0.0)
    f.slave.enterInitializationMode()
    assert f.get(*STATE_NAMES) == [float(v) for v in PAPER.x0]
    f.set(phi0=0.25)
    assert f.get("phi") == [0.25]
    f.slave.exitInitializationMode()
    f.slave.reset()
    f.init()
    assert f.get(*STATE_NAMES) == [float(v) for v in PAPER.x0]


def _has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text().replace("\n", " ")
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not _has_fma() or shutil.which("objdump") is None, reason="needs an FMA CPU (Linux) and objdump")
def test_no_fma_contraction_even_when_the_importer_asks_for_it(native_fmus, designs, tmp_path, monkeypatch):
    """Rebuilt with -O3 -march=haswell -ffp-contract=fast (a compiler free to fuse a*b+c), the sources still give
    the kernels' bits, thanks to fp_strict.h; with its pragma removed the same build fuses and the bits differ."""
    from fmpy.build import build_platform_binary

    cmake_dir, _ = native.find_toolchain()
    monkeypatch.setenv("PATH", cmake_dir + os.pathsep + os.environ.get("PATH", ""))
    p = designs["theorem2"].params
    rng = random.Random(4)
    cases = [((rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-1.2, 1.2), rng.uniform(-5, 5)),
              rng.uniform(-30, 30)) for _ in range(200)]

    def run(strict: bool) -> tuple[bool, bool]:
        folder = Path(extract(str(native_fmus["plant"]), unzipdir=str(tmp_path / f"plant-{strict}")))
        shutil.rmtree(folder / "binaries")
        if not strict:
            (folder / "sources" / "fp_strict.h").write_text("/* pragma removed */\n")
        (tmp_path / f"build-{strict}").mkdir()
        build_platform_binary(folder, tmp_path / f"build-{strict}",
                              cmake_options={"CMAKE_C_FLAGS:STRING": "-O3 -march=haswell -ffp-contract=fast",
                                             "CMAKE_C_STANDARD_LIBRARIES:STRING": "-lm"})
        so = next((folder / "binaries").rglob("*.so"))
        code = subprocess.run(["objdump", "-d", str(so)], capture_output=True, text=True, check=True).stdout
        fused = any(op in code for op in ("vfmadd", "vfmsub", "vfnmadd", "vfnmsub"))
        f = Fmu(native_fmus["plant"], folder, f"fma{strict}")
        try:
            f.init()
            same = True
            for x, u in cases:
                f.slave.reset()
                f.init(**{f"{n}0": v for n, v in zip(STATE_NAMES, x)})
                f.set(u=u)
                f.slave.doStep(0.0, 2e-3)
                same &= f.get(*STATE_NAMES) == list(rk4_step_scalar(p.m0, p.m1, p.l, p.g, x, u, 2e-3, 2))
        finally:
            f.free()
        return fused, same

    assert run(strict=True) == (False, True)
    fused, same = run(strict=False)
    assert fused and not same   # the check above can fail: without the pragma the compiler fuses


@pytest.mark.slow
@pytest.mark.parametrize("key", ("plant", *CONTROLLERS))
def test_cross_check_artefacts_of_the_native_fmus(native_fmus, key):
    """The build writes <Model>_ref.opt/_in.csv/_ref.csv beside the native FMUs too (references from the design
    core); fmpy's simulate_fmu reruns each native FMU on them: the cross-check band rule and 1e-9 (as the
    pythonfmu FMUs in tests/test_crosscheck.py)."""
    import warnings

    from ipoc_cosim.fmu.crosscheck import read_crosscheck

    fmu = native_fmus[key]
    opts, inputs, ref = read_crosscheck(fmu.parent, fmu.stem)
    res = simulate_fmu(str(fmu), fmi_type="CoSimulation", start_time=opts["StartTime"], stop_time=opts["StopTime"],
                       output_interval=opts["StepSize"], relative_tolerance=opts["RelTol"], input=inputs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from fmpy.cross_check import validate_result
        assert validate_result(res, ref, opts["StartTime"], opts["StopTime"]) is None
    assert len(res) == len(ref)
    for name in ref.dtype.names[1:]:
        assert np.max(np.abs(res[name].astype(float) - ref[name])) <= 1e-9, name


@pytest.mark.slow
def test_libcosim_runs_the_native_fmus_like_our_jacobi_master(native_fmus):
    pytest.importorskip("libcosimpy")
    from ipoc_cosim.interop import libcosim

    if not libcosim.available():
        pytest.skip("libcosim is not available here")
    system = closed_loop_system(native_fmus["plant"], native_fmus["theorem2"], x0_parameters(PAPER.x0))
    lc = libcosim.run_system(system, 20.0, step=1e-3)
    jac = simulate(system, 20.0, step=1e-3, algorithm="jacobi", progress=False)
    assert lc.status == "completed" and lc.steps == 20_000
    dev = {c: float(np.max(np.abs(lc[c] - jac[c]))) for c in jac.columns if c != "time"}
    print(f"libcosim vs our Jacobi master on the native FMUs: max deviation {max(dev.values()):.3g}")
    assert max(dev.values()) <= 1e-9, dev


@pytest.mark.slow
def test_ssp_export_of_the_native_closed_loop(native_fmus, built_fmus, tmp_path):
    """An SSP of the native closed loop runs in our master as the direct run, and so does the same SSP with the
    pythonfmu FMUs: same names, value references and start values, so the system file works with either."""
    from ipoc_cosim.ssp import export_ssp, load_system

    results = {}
    for name, fmus in (("native", native_fmus), ("pythonfmu", built_fmus)):
        system = closed_loop_system(fmus["plant"], fmus["theorem2"], x0_parameters(PAPER.x0) | {"phi0": 0.4})
        ssp = export_ssp(system, tmp_path / f"{name}.ssp", step=1e-3, stop_time=2.0, algorithm="gauss-seidel")
        results[name] = simulate(load_system(ssp), progress=False)
        direct = simulate(system, 2.0, step=1e-3, progress=False)
        assert max(float(np.max(np.abs(results[name][c] - direct[c]))) for c in direct.columns) == 0.0
    assert all(np.array_equal(results["native"][c], results["pythonfmu"][c]) for c in results["native"].columns)


@pytest.mark.slow
def test_model_exchange_call_sequence_and_errors(native_fmus, native_unzipped, designs):
    """The ME interface driven by hand: states and derivatives are eq. (4); wrong sizes and states are errors."""
    from ctypes import byref, c_double

    import fmpy as _fmpy
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Model, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    p = designs["theorem2"].params
    md = read_model_description(str(native_fmus["plant"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    logs: list[str] = []
    fmu = FMU2Model(guid=md.guid, unzipDirectory=str(native_unzipped["plant"]),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: logs.append(msg.decode()))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_fmpy.calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_fmpy.free)
    addLoggerProxy(byref(cb))                                     # formats the printf-style message
    fmu.instantiate(callbacks=cb)
    try:
        x, dx = (c_double * 4)(), (c_double * 4)()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["u"]], [1.5])
        fmu.exitInitializationMode()
        with pytest.raises(FMICallException):                     # event mode: states are set in CT mode
            fmu.setContinuousStates(x, 4)
        assert "fmi2SetContinuousStates: not allowed in state event mode" in logs[-1]
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["u"]], [1.5])
        fmu.exitInitializationMode()
        assert fmu.newDiscreteStates()[0] is False                 # no discrete states: converged
        fmu.enterContinuousTimeMode()
        fmu.getContinuousStates(x, 4)
        assert list(x) == [float(v) for v in PAPER.x0]
        x[:] = [0.2, -0.1, 0.3, 0.7]
        fmu.setContinuousStates(x, 4)
        fmu.setTime(0.5)
        fmu.getDerivatives(dx, 4)
        assert list(dx) == list(rhs(p, np.array([0.2, -0.1, 0.3, 0.7]), 1.5))
        assert fmu.completedIntegratorStep() == (False, False)
        assert fmu.getReal([vr["phi"]]) == [0.3]                    # the states are the outputs
        with pytest.raises(FMICallException):
            fmu.getDerivatives(dx, 3)
        assert "nx = 3, this FMU has 4 continuous states" in logs[-1]
    finally:
        fmu.fmi2FreeInstance(fmu.component)
        fmu.freeLibrary()


@pytest.mark.slow
def test_both_plants_take_a_step_at_the_sub_step_limit_and_refuse_one_above(open_native, open_fmu):
    """One limit for both backends (ipoc_cosim/plant.py's MAX_SUBSTEPS; the C plant's from its config.h): a step of
    exactly MAX_SUBSTEPS sub-steps runs and gives the kernel's rk4_step_scalar bit for bit, one more sub-step fails
    the step with one line naming h, h_max and the limit."""
    from ipoc_cosim.plant import MAX_SUBSTEPS

    h, case = 0.01, dict(m0=1.4, m1=0.25, l=0.5, g=9.8, x_d0=0.1, dx_d0=-0.2, phi0=0.3, dphi0=0.4)
    want = rk4_step_scalar(case["m0"], case["m1"], case["l"], case["g"], (0.1, -0.2, 0.3, 0.4), 2.0, h, MAX_SUBSTEPS)
    for backend, opener in (("native", open_native), ("pythonfmu", open_fmu)):
        f = opener("plant").init(h_max=h / MAX_SUBSTEPS, **case)
        f.set(u=2.0)
        f.slave.doStep(0.0, h)
        assert all(_bits(a, b) for a, b in zip(f.get("x_d", "dx_d", "phi", "dphi"), want)), backend
        g = opener("plant").init(h_max=h / (MAX_SUBSTEPS + 1), **case)
        expect_error(g.slave.doStep, 0.0, h)
        msg = g.log_text() if backend == "pythonfmu" else _last_error(g)
        assert "RK4 sub-steps" in msg and "h = 0.01" in msg and "h_max = 9.9999" in msg, (backend, msg)
        assert f"{MAX_SUBSTEPS:,}" in msg or f"more than {MAX_SUBSTEPS}" in msg, (backend, msg)
