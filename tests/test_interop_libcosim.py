"""libcosim (OSP's C++ engine, via libcosimpy) as a second, independent importer of the FMUs.

libcosim steps Jacobi-style; its observer reports at t_{k+1} what the instances return right after the step
that ended there, which is what our Jacobi master logs at t_{k+1} (see ipoc_cosim.interop.libcosim).
"""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

from ipoc_cosim import reference  # noqa: E402
from ipoc_cosim.cosim import CosimResult, Instance, System, simulate  # noqa: E402
from ipoc_cosim.errors import SystemSpecError  # noqa: E402
from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters  # noqa: E402
from ipoc_cosim.interop import libcosim  # noqa: E402
from ipoc_cosim.paper import PAPER  # noqa: E402
from ipoc_cosim.params import STATE_NAMES  # noqa: E402
from ipoc_cosim.pdc import pdc  # noqa: E402
from ipoc_cosim.plant import rk4_step_scalar  # noqa: E402

pytestmark = pytest.mark.slow  # builds the paper FMUs, runs libcosim in subprocesses

pytest_plugins = ("fmu_fixtures",)  # built_fmus

STOP, STEP = 20.0, 1e-3


@pytest.fixture(scope="module")
def system(built_fmus):
    return closed_loop_system(built_fmus["plant"], built_fmus["theorem2"], x0_parameters(PAPER.x0))


@pytest.fixture(scope="module")
def runs(system):
    """libcosim and our master (Jacobi, Gauss-Seidel), 20 s at 1 ms, logging the plant's input u too."""
    lc = libcosim.run_system(system, STOP, step=STEP, log_inputs=["plant.u"])
    jac = simulate(system, STOP, step=STEP, algorithm="jacobi", log_inputs=("plant.u",))
    gs = simulate(system, STOP, step=STEP, algorithm="gauss-seidel")
    return lc, jac, gs


def test_library_is_there():
    assert libcosim.available()
    assert tuple(int(p) for p in libcosim.version().split(".")) >= (0, 10, 0)


def test_result_has_the_masters_shape(runs):
    lc, jac, _ = runs
    assert lc.columns == jac.columns
    assert lc.status == "completed" and lc.algorithm == "jacobi" and lc.steps == 20000
    assert len(lc) == 20001
    assert np.max(np.abs(lc.time - jac.time)) <= 1e-12
    assert lc.time[0] == 0.0 and lc.time[-1] == pytest.approx(STOP, abs=1e-12)


def test_matches_our_jacobi_master(runs):
    lc, jac, _ = runs
    outputs = [c for c in jac.columns if c not in ("time", "plant.u")]
    dev = {c: float(np.max(np.abs(lc[c] - jac[c]))) for c in outputs}
    assert max(dev.values()) <= 1e-9, dev
    assert np.array_equal(lc["controller.in_box"], jac["controller.in_box"])
    assert set(np.unique(lc["controller.in_box"])) <= {0.0, 1.0}


def test_a_logged_input_is_the_masters_column_shifted_by_one_row(runs):
    lc, jac, _ = runs
    # libcosim: row t_{k+1} = the input used over [t_k, t_{k+1}]; our master: row t_k = that value
    assert lc["plant.u"][0] == pytest.approx(jac["plant.u"][0], abs=1e-12)
    assert np.max(np.abs(lc["plant.u"][1:] - jac["plant.u"][:-1])) <= 1e-9
    # and the input used over [t_k, t_{k+1}] is the controller's output observed at t_k (Jacobi)
    assert np.array_equal(lc["plant.u"][1:], lc["controller.u"][:-1])


def test_matches_the_sampled_jacobi_reference(runs, designs):
    lc, _, _ = runs
    ref = reference.sampled(PAPER.params, designs["theorem2"], PAPER.x0, STOP, STEP, semantics="jacobi")
    for i, n in enumerate(STATE_NAMES):
        assert np.max(np.abs(lc[f"plant.{n}"] - ref.x[:, i])) <= 1e-8, n
    # ref.u[k] is the force over [t_k, t_{k+1}] = what libcosim shows for the plant's input at t_{k+1}
    assert np.max(np.abs(lc["plant.u"][1:] - ref.u[:-1])) <= 1e-8


def test_the_first_step_uses_the_initial_values(runs, designs):
    lc, _, _ = runs
    d = designs["theorem2"]
    x0 = np.array(PAPER.x0)
    u0 = float(pdc(d.K, d.bounds, d.params.m0, d.params.m1, x0))
    assert lc["controller.u"][0] == pytest.approx(u0, abs=1e-12)
    assert lc["controller.u"][1] == pytest.approx(u0, abs=1e-12)   # over [t_0, t_1] the inputs were x0
    assert lc["plant.u"][1] == pytest.approx(u0, abs=1e-12)        # the plant's first step used u(x0)
    p = PAPER.params
    x1 = rk4_step_scalar(p.m0, p.m1, p.l, p.g, tuple(x0), u0, STEP, 1)
    for i, n in enumerate(STATE_NAMES):
        assert lc[f"plant.{n}"][1] == pytest.approx(x1[i], abs=1e-14)


def test_the_comparison_tells_jacobi_from_gauss_seidel(runs):
    lc, _, gs = runs
    assert np.max(np.abs(lc["plant.x_d"] - gs["plant.x_d"])) > 1e-6


def test_fmus_as_bytes_and_parameter_overrides(built_fmus):
    system = closed_loop_system(built_fmus["plant"].read_bytes(), built_fmus["theorem1"], {"phi0": 0.3})
    params = {"plant": {"x_d0": 0.1}, "controller": {"K[1,1]": -2.0}}
    lc = libcosim.run_system(system, 1.0, step=2e-3, parameters=params)
    jac = simulate(system, 1.0, step=2e-3, algorithm="jacobi", parameters=params)
    assert lc["plant.phi"][0] == 0.3 and lc["plant.x_d"][0] == 0.1
    assert max(float(np.max(np.abs(lc[c] - jac[c]))) for c in jac.columns) <= 1e-9


def test_the_masters_fmu_checks_run_before_libcosim_opens_an_fmu(built_fmus, tmp_path):
    """cosim.binding.read_fmu: a non-FMU, a missing file and an FMU without this platform's binary get the master's
    one-line SystemSpecError, before libcosim extracts anything."""
    import io
    import zipfile

    def system_with(plant):
        return closed_loop_system(plant, built_fmus["theorem2"])

    with pytest.raises(SystemSpecError, match=r"instance 'plant' \(FMU given as 5 bytes\) is not an FMU: not a zip"):
        libcosim.run_system(system_with(b"hello"), 0.1, step=1e-3, isolate=False)
    with pytest.raises(SystemSpecError, match="instance 'plant': FMU file .* does not exist"):
        libcosim.run_system(system_with(tmp_path / "missing.fmu"), 0.1, step=1e-3, isolate=False)
    buf = io.BytesIO()
    with zipfile.ZipFile(built_fmus["plant"]) as zin, zipfile.ZipFile(buf, "w") as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/"):
                zout.writestr(info, zin.read(info))
    with pytest.raises(SystemSpecError, match="no binary for this platform"):
        libcosim.run_system(system_with(buf.getvalue()), 0.1, step=1e-3, isolate=False)


def test_bad_arguments_are_refused(system):
    with pytest.raises(SystemSpecError, match="whole number of ns"):
        libcosim.run_system(system, 1.0, step=1.0000005e-3)
    with pytest.raises(SystemSpecError, match="does not divide"):
        libcosim.run_system(system, 1.0, step=3e-3)
    with pytest.raises(SystemSpecError, match="no variable 'nope'"):
        libcosim.run_system(system, 0.1, step=1e-3, parameters={"plant": {"nope": 1.0}})
    with pytest.raises(SystemSpecError, match="cannot be set"):
        libcosim.run_system(system, 0.1, step=1e-3, parameters={"plant": {"u": 1.0}})  # connected input
    with pytest.raises(SystemSpecError, match="log_inputs"):
        libcosim.run_system(system, 0.1, step=1e-3, log_inputs=["plant.x_d"])


@pytest.fixture(scope="module")
def fault_fmu(tmp_path_factory):
    """The master tests' toy FMU that fails in doStep at t >= fail_time (mode 0: discard, 1: raise)."""
    path = Path(__file__).resolve().parent / "fixtures" / "toy_fmus" / "__init__.py"
    spec = importlib.util.spec_from_file_location("ipoc_cosim_test_toy_fmus_lc", path)
    toys = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(toys)
    folder = tmp_path_factory.mktemp("toy_fault")
    target = folder / "fault.fmu"
    from pythonfmu import FmuBuilder

    FmuBuilder.build_FMU(toys.HERE / "cosim_toy_fault.py", dest=target, needsExecutionTool="false")
    return target


@pytest.mark.parametrize("mode, message", [(0, "Step not complete"), (1, "toy fault raised at t=0.5")])
def test_an_fmu_error_while_stepping_is_reported(fault_fmu, mode, message):
    system = System(instances=(Instance("f", fault_fmu, {"fail_time": 0.5, "mode": mode}),))
    with pytest.raises(libcosim.LibcosimError, match=r"(?s)stopped at t=0.5 s: .*f: .*" + message):
        libcosim.run_system(system, 1.0, step=1e-3)


def test_an_fmu_error_during_initialization_is_reported_from_the_worker(system):
    """libcosim 0.11 does not catch an FMU's error in its initialization thread pool: std::terminate. The
    isolated run (default) survives it and reports the FMU's message."""
    with pytest.raises(libcosim.LibcosimError, match=r"(?s)worker process died .*parameter m0 must be > 0 kg"):
        libcosim.run_system(system, 0.1, step=1e-3, parameters={"plant": {"m0": -1.0}})


def test_in_process_run_equals_the_isolated_one(built_fmus, runs, tmp_path):
    """isolate=False, in a child of its own: this test process also loads the FMUs through fmpy, and the two
    together make an exit-time heap corruption possible (see ipoc_cosim.interop.libcosim)."""
    npz = tmp_path / "in_process.npz"
    code = ("import sys\n"
            "from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters\n"
            "from ipoc_cosim.interop import libcosim\n"
            "from ipoc_cosim.paper import PAPER\n"
            "s = closed_loop_system(sys.argv[1], sys.argv[2], x0_parameters(PAPER.x0))\n"
            "libcosim.run_system(s, 0.5, step=1e-3, log_inputs=['plant.u'], isolate=False).to_npz(sys.argv[3])\n")
    proc = subprocess.run([sys.executable, "-c", code, str(built_fmus["plant"]), str(built_fmus["theorem2"]),
                           str(npz)], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lc = CosimResult.from_npz(npz)
    n = len(lc)
    assert n == 501 and lc.algorithm == "jacobi"
    assert lc.columns == runs[0].columns
    assert all(np.array_equal(lc[c], runs[0][c][:n]) for c in lc.columns)


def test_osp_schema_is_found():
    from ipoc_cosim.ssp.osp import osp_schema

    schema = osp_schema()
    assert schema is not None and schema.startswith(b"<xs:schema") and b"OspSystemStructure" in schema
