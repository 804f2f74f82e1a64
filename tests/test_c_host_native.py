"""The native FMUs in a plain C host (tests/c_host/native_host.c): no Python linked, no environment set, each
binary loaded with dlopen(RTLD_NOW | RTLD_LOCAL); the closed loop it runs against the Python RK4/PDC reference,
and valgrind memcheck over 100 instantiate/free cycles.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import memcheck
from c_hosts import HostFmu, compile_host, extract, host_args
from ipoc_cosim import reference as R
from ipoc_cosim.paper import PAPER

pytestmark = pytest.mark.slow  # compiles C, builds FMUs, runs valgrind
pytest_plugins = ("fmu_fixtures",)  # native_fmus

SOURCE = Path(__file__).resolve().parent / "c_host" / "native_host.c"
H, STEPS = 1e-3, 2000


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    exe = compile_host(SOURCE, tmp_path_factory.mktemp("native_host") / "native_host",
                       "-O1", "-g", "-Wall", "-Wextra", "-Werror")
    ldd = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
    assert "python" not in ldd.lower(), ldd       # the host links no Python
    assert "libm." not in ldd, ldd                # nor libm: the FMU binaries bring it (NEEDED)
    return exe


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, native_fmus) -> dict[str, HostFmu]:
    """key -> the native plant and Theorem 2 controller (the session's, tests/fmu_fixtures.py; the host loads
    their linux64 binaries), copied here and extracted beside their copy."""
    dest = tmp_path_factory.mktemp("native_host_fmus")
    built = {"plant": Path(shutil.copy2(native_fmus["plant"], dest)),
             "controller": Path(shutil.copy2(native_fmus["theorem2"], dest))}
    return {key: extract(path, dest / key) for key, path in built.items()}


def _args(host: Path, fmus, repeats: int, steps: int, x0) -> list[str]:
    plant, controller = fmus["plant"], fmus["controller"]
    return [str(host), *host_args(plant, controller, str(plant.binary()), str(controller.binary()), repeats, steps,
                                  H, x0)]


def test_native_host_runs_the_closed_loop_20_times(host, fmus, designs):
    x0 = (0.1, 0.0, 0.4, -0.3)
    proc = subprocess.run(_args(host, fmus, 20, STEPS, x0), capture_output=True, text=True, timeout=300,
                          env={})                                    # no environment at all
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [ln.split() for ln in proc.stdout.splitlines() if ln.startswith("x ")]
    assert [int(r[1]) for r in rows] == list(range(20))
    got = np.array([[float(v) for v in r[2:]] for r in rows])
    assert np.all(got == got[0])                                     # every repeat the same numbers
    ref = R.sampled(PAPER.params, designs["theorem2"], x0, STEPS * H, H)
    assert np.max(np.abs(got[0, :4] - ref.x[-1])) <= 1e-12
    assert abs(got[0, 4] - ref.u[-2]) <= 1e-12                        # the u applied over the last step


def test_native_host_gets_an_error_status_not_a_crash(host, fmus):
    args = _args(host, fmus, 1, 10, (0.0, 0.0, 0.5, 0.0))
    args[7] = "-1e-3"                                                 # a negative step size
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60, env={})
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "communication step size must be finite and > 0 s" in proc.stderr
    assert "plant fmi2DoStep returned status 3" in proc.stderr


def test_valgrind_no_invalid_access_and_no_leak_over_100_cycles(host, fmus):
    exe = memcheck.valgrind()
    proc = subprocess.run([exe, "--leak-check=full", "--error-exitcode=99",
                           *_args(host, fmus, 100, 20, (0.0, 0.0, 0.5, 0.0))],
                          capture_output=True, text=True, timeout=600, env={})
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert len([ln for ln in proc.stdout.splitlines() if ln.startswith("x ")]) == 100
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-4000:]
    assert not re.search(r"Invalid (read|write|free)|uninitialised|Mismatched free", proc.stderr)
    # glibc's loader keeps a few blocks of dlopen (still reachable); nothing of ours may be lost
    assert ("All heap blocks were freed" in proc.stderr
            or re.search(r"definitely lost: 0 bytes in 0 blocks", proc.stderr)), proc.stderr[-4000:]
    assert not re.search(r"(indirectly|possibly) lost: [1-9]", proc.stderr), proc.stderr[-4000:]
    print("\n".join(re.sub(r"^==\d+== +", "valgrind: ", ln) for ln in proc.stderr.splitlines()
                    if re.search(r"in use at exit|total heap usage|ERROR SUMMARY|definitely lost", ln)))


def test_a_rebuild_without_libm_is_what_the_shipped_binary_avoids(host, fmus, tmp_path, monkeypatch):
    """fmpy's CMake project links no libm: a binary rebuilt with its defaults leaves sin/cos to the host, and this
    host (no libm) cannot load it; the shipped binary names libm itself. Importers: link libm (buildDescription's
    Library element says so)."""
    import os

    from fmpy import extract
    from fmpy.build import build_platform_binary

    from ipoc_cosim.fmu import native

    cmake_dir, _ = native.find_toolchain()
    monkeypatch.setenv("PATH", cmake_dir + os.pathsep + os.environ.get("PATH", ""))
    lib = fmus["plant"].binary()
    folder = fmus["plant"].folder
    copy = Path(extract(str(folder.parent / "IpocPlant.fmu"), unzipdir=str(tmp_path / "plain")))
    shutil.rmtree(copy / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(copy, tmp_path / "build")
    plain = copy / "binaries" / "linux64" / "IpocPlant.so"
    args = _args(host, fmus, 1, 10, (0.0, 0.0, 0.5, 0.0))
    args[1] = str(plain)
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60, env={})
    assert proc.returncode == 3 and "undefined symbol" in proc.stderr, proc.stderr
    args[1] = str(lib)
    assert subprocess.run(args, capture_output=True, text=True, timeout=60, env={}).returncode == 0
