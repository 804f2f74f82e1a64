"""A non-Python FMI host: tests/c_host/fmu_host.c, compiled with the system C compiler, loads a controller FMU's
binary with libpython preloaded (RTLD_GLOBAL), sets states through fmi2SetReal and reads u through fmi2GetReal.
"""
from __future__ import annotations

import os
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import memcheck
from c_hosts import compile_host
from ipoc_cosim.interop.libpython import embedding_environment, libpython_path
from ipoc_cosim.pdc import pdc

pytestmark = pytest.mark.slow  # compiles a C host, runs valgrind, builds the paper FMUs

pytest_plugins = ("fmu_fixtures",)  # built_fmus

SOURCE = Path(__file__).resolve().parent / "c_host" / "fmu_host.c"
HEAP_CHECKS = "glibc.malloc.tcache_count=0:glibc.malloc.mxfast=0"
STATES = np.array([
    [0.0, 0.0, np.pi / 6, 0.0],
    [0.1, -0.2, 0.3, 0.4],
    [-1.5, 2.0, -0.9, 5.5],          # near the box edge (|phi| <= pi/3, |dphi| <= 6)
    [0.0, 0.0, 0.0, 0.0],
    [2.0, -3.0, 1.2, -7.0],          # outside the box: premises clipped
    [1e-9, -1e-9, 1e-7, -1e-7],
    [0.35, 0.0, -0.05, 0.8],
])


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return compile_host(SOURCE, tmp_path_factory.mktemp("c_host") / "fmu_host", "-O1", "-Wall", "-Wextra")


@pytest.fixture(scope="module")
def environment():
    env = embedding_environment()
    if env.libpython is None:
        pytest.skip("this Python has no shared libpython (built without --enable-shared): it cannot be "
                    "embedded by a non-Python host")
    return env


def _host_args(host: Path, env, fmu: Path, folder: Path, states) -> tuple[list[str], dict[str, str]]:
    """Extract ``fmu`` into ``folder``; the host's command line and a clean environment for it: only what
    the README says a non-Python importer needs (plus PATH)."""
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    lib = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    args = [str(host), str(env.libpython), str(lib), (folder / "resources").resolve().as_uri(), md.guid,
            *(str(vr[n]) for n in ("x_d", "dx_d", "phi", "dphi", "u"))]
    args += [repr(float(v)) for row in states for v in row]
    return args, {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **env.env()}


def _run(host: Path, env, fmu: Path, folder: Path, states) -> list[subprocess.CompletedProcess]:
    """Run the host twice on one extracted FMU: once compiling the slave's .pyc files, once loading them.

    The two runs lay out the heap differently, and glibc tunables send freed blocks to the unsorted bin, whose
    links a use-after-free corrupts visibly; pythonfmu's use-after-free at exit (see fmu_host.c) aborted
    runs like these now and then. The memcheck test below is the deterministic check.
    """
    args, child_env = _host_args(host, env, fmu, folder, states)
    child_env["GLIBC_TUNABLES"] = HEAP_CHECKS
    return [subprocess.run(args, capture_output=True, text=True, timeout=120, env=child_env, cwd=folder)
            for _ in range(2)]


def test_environment_description(environment):
    text = environment.describe()
    assert str(environment.libpython) in text and "PYTHONHOME=" in text and "PYTHONPATH=" in text
    assert environment.libpython == libpython_path() and environment.libpython.is_file()
    assert any((p / "numpy").is_dir() for p in environment.python_path)


@pytest.mark.parametrize("key", ["theorem2", "theorem1", "lqr"])
def test_c_host_reads_the_pdc_law(host, environment, built_fmus, designs, key, tmp_path):
    d = designs[key]
    expected = pdc(d.K, d.bounds, d.params.m0, d.params.m1, STATES)
    for proc in _run(host, environment, built_fmus[key], tmp_path / "fmu", STATES):
        assert proc.returncode == 0, proc.stderr[-3000:]
        rows = [line.split() for line in proc.stdout.splitlines() if line.startswith("u ")]
        assert len(rows) == len(STATES)
        got = np.array([[float(v) for v in r[1:]] for r in rows])
        assert np.array_equal(got[:, :4], STATES)          # the states went through unchanged
        assert np.max(np.abs(got[:, 4] - expected)) <= 1e-12


def test_c_host_gets_an_error_status_for_a_bad_input(host, environment, built_fmus, tmp_path):
    for proc in _run(host, environment, built_fmus["theorem2"], tmp_path / "fmu", [[0.0, 0.0, float("nan"), 0.0]]):
        assert proc.returncode == 1, proc.stderr[-3000:]    # an FMI error status, not a crash
        assert "fmi2SetReal returned status" in proc.stderr and "must be finite" in proc.stderr


def test_c_host_exits_without_touching_freed_memory(host, environment, built_fmus, tmp_path):
    """Memcheck sees every access to a freed block, whatever the heap layout.

    The pythonfmu 0.7 binary resets its static interpreter state in a library destructor after that state's
    own C++ destructor has freed it; the host must release the state (finalizePythonInterpreter) first.
    """
    args, child_env = _host_args(host, environment, built_fmus["theorem2"], tmp_path / "fmu", STATES[:1])
    proc = memcheck.run(args, env=child_env, cwd=tmp_path / "fmu")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("u ")
    errors = memcheck.exit_time_errors(proc.stderr)
    assert errors == [], "\n\n".join(errors)[:3000]
