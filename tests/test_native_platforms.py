"""Every native FMU carries linux64, win64 and aarch64-linux binaries, each run for real here, and sources that
other tools rebuild.

- The Windows DLL runs the 20 s closed loop (plant + Theorem 2, h = 1 ms, the paper's x0) under Wine, loaded with
  LoadLibrary by tests/c_host/native_host.c compiled with mingw-w64; the ARM .so runs it under qemu-aarch64 by
  the same host compiled for ARM. Both agree with the linux64 binary to <= 1e-12 at every step (another libm:
  Wine's msvcrt sin/cos, and on ARM glibc's generic code where x86-64 may pick an FMA variant; the test prints
  the largest difference and how many steps are bit for bit equal).
- The DLL imports only KERNEL32.dll and msvcrt.dll; the ARM .so needs only libc and libm.
- The sources: FMI2_FUNCTION_PREFIX is honoured, two FMUs compiled from source link statically into one program
  (every global symbol carries the model identifier), they compile without a warning under gcc -pedantic, mingw-w64,
  clang and the ARM gcc, and fmi-bd2cmake turns the build description into a binary in binaries/linux64 that
  names libm, loads in fmpy and the plain C host and gives the shipped binary's numbers.

A machine without a cross compiler, Wine or qemu skips the test that needs it with the Debian package to install
(.ci/run installs them all). All but the two option tests are slow (they build FMUs; about 55 s together).
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from c_hosts import NATIVE_HOST, HostFmu, compile_host, extract, host_args, trajectory
from fmu_rebuild import rebuild_from_sources, zip_fmu
from ipoc_cosim.fmu import native
from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.native import NativeBuildError, build_native_fmu
from ipoc_cosim.fmu.platforms import PLATFORMS, Platform, host_platform, runner
from ipoc_cosim.paper import PAPER

H, STEPS = 1e-3, 20000                       # 20 s at the project's step
pytest_plugins = ("fmu_fixtures",)  # native_fmus

HOST_FLAGS = ("-O1", "-Wall", "-Wextra", "-Werror")
BY_NAME = {p.name: p for p in PLATFORMS}


def _need(tool: str, package: str) -> str:
    found = shutil.which(tool)
    if found is None:
        pytest.skip(f"{tool} not found: install Debian's {package} (.ci/run does)")
    return found


def _compiler(name: str) -> tuple[Platform, str]:
    p = BY_NAME[name]
    return p, _need(p.compiler, p.debian_package)


@pytest.fixture(scope="module")
def fmus(request, tmp_path_factory) -> dict[str, HostFmu]:
    """The native plant (paper x0, h_max 1 ms) and Theorem 2 controller with every platform buildable here (the
    session's, tests/fmu_fixtures.py), copied here and extracted beside their copy."""
    if sys.platform != "linux":
        pytest.skip("the platform tests run Linux, Windows (Wine) and ARM (qemu) binaries from Linux")
    dest = tmp_path_factory.mktemp("platforms")
    native_fmus = request.getfixturevalue("native_fmus")
    return {key: extract(Path(shutil.copy2(native_fmus[name], dest)), dest / key)
            for key, name in (("plant", "plant"), ("controller", "theorem2"))}


@pytest.fixture(scope="module")
def linux_host(tmp_path_factory) -> Path:
    return compile_host(NATIVE_HOST, tmp_path_factory.mktemp("linux_host") / "native_host", *HOST_FLAGS)


def _closed_loop(cmd: list[str], env: dict[str, str]) -> tuple[np.ndarray, np.ndarray]:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    steps, values = trajectory(proc.stdout)
    assert list(steps) == list(range(STEPS + 1))
    return steps, values


@pytest.fixture(scope="module")
def linux_loop(fmus, linux_host) -> np.ndarray:
    """The 20 s closed loop of the linux64 binaries: rows [x_d, dx_d, phi, dphi, u] before each step and after
    the last."""
    plant, controller = fmus["plant"], fmus["controller"]
    args = host_args(plant, controller, str(plant.binary()), str(controller.binary()), 1, STEPS, H, PAPER.x0, 1)
    _, values = _closed_loop([str(linux_host), *args], env={})
    assert abs(values[0, 2] - PAPER.x0[2]) == 0 and np.max(np.abs(values[-1, :4])) < 1e-6   # it stabilises
    return values


def _compare(name: str, got: np.ndarray, ref: np.ndarray) -> None:
    diff = np.abs(got - ref)
    same = int(np.sum(np.all(got == ref, axis=1)))
    print(f"\n{name}: 20 s closed loop vs linux64: max |difference| {diff.max():.3g} "
          f"(state {diff[:, :4].max():.3g}, u {diff[:, 4].max():.3g}); {same} of {len(ref)} steps bit for bit")
    assert diff.max() <= 1e-12


# ---- what the FMU holds -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_every_buildable_platform_is_in_the_fmu(fmus):
    found, missing = native.plan_platforms()
    with zipfile.ZipFile(fmus["plant"].folder.parent / "IpocPlant.fmu") as zf:
        binaries = sorted(n for n in zf.namelist() if n.startswith("binaries/"))
    assert binaries == sorted(f"binaries/{p.name}/IpocPlant{p.extension}" for p in found)
    if missing:
        pytest.skip("not built here: " + "; ".join(p.describe_missing() for p in missing))


def test_missing_cross_compiler_is_left_out_or_named(monkeypatch):
    from ipoc_cosim.fmu import platforms

    real = platforms._compiler
    monkeypatch.setattr(platforms, "_compiler", lambda p: None if p.name == "win64" else real(p))
    found, missing = native.plan_platforms()
    assert "win64" not in [p.name for p in found] and [p.name for p in missing] == ["win64"]
    line = native.platforms_line(found, missing)
    assert "left out: win64 (no x86_64-w64-mingw32-gcc: Debian package gcc-mingw-w64-x86-64)" in line
    with pytest.raises(NativeBuildError, match="cannot build for win64 .*gcc-mingw-w64-x86-64") as info:
        native.plan_platforms("linux64,win64")
    assert "\n" not in str(info.value)
    from ipoc_cosim.errors import InputError

    with pytest.raises(InputError, match="unknown platform 'win32': choose from linux64, win64, aarch64-linux"):
        native.plan_platforms("linux64,win32")


@pytest.mark.slow
def test_windows_dll_needs_only_system_dlls_and_exports_fmi2(fmus):
    p, _ = _compiler("win64")
    objdump = _need("x86_64-w64-mingw32-objdump", "binutils-mingw-w64-x86-64")
    for fmu in fmus.values():
        text = subprocess.run([objdump, "-p", str(fmu.binary(p.name, p.extension))], capture_output=True,
                              text=True, check=True).stdout
        dlls = {ln.split(":", 1)[1].strip() for ln in text.splitlines() if "DLL Name:" in ln}
        assert dlls == {"KERNEL32.dll", "msvcrt.dll"}, dlls          # no libgcc_s_seh-1.dll, no libwinpthread
        table = text[text.index("[Ordinal/Name Pointer] Table"):]
        exports = {ln.split("]")[1].strip() for ln in table.splitlines()[1:] if ln.strip().startswith("[")}
        assert len(exports) == 44 and all(e.startswith("fmi2") for e in exports), exports


@pytest.mark.slow
def test_arm_library_needs_only_libc_and_libm(fmus):
    p, _ = _compiler("aarch64-linux")
    readelf = _need("readelf", "binutils")
    for fmu in fmus.values():
        so = str(fmu.binary(p.name, p.extension))
        header = subprocess.run([readelf, "-h", so], capture_output=True, text=True, check=True).stdout
        assert "AArch64" in header
        dyn = subprocess.run([readelf, "-d", so], capture_output=True, text=True, check=True).stdout
        needed = {ln.split("[")[1].rstrip("]") for ln in dyn.splitlines() if "(NEEDED)" in ln}
        assert needed == {"libc.so.6", "libm.so.6"}, needed


# ---- each binary runs the closed loop ---------------------------------------------------------------------
def _host_for(name: str, tmp_path_factory, *flags: str):
    """(platform, command prefix, environment, path as the program sees it, native_host built for the platform with
    ``flags``); skips without the platform's compiler or emulator."""
    p = BY_NAME[name]
    cc = (shutil.which("cc") or shutil.which("gcc")) if p == host_platform() else _compiler(name)[1]
    how = runner(p, tmp_path_factory.mktemp(f"{name}-home"))
    if isinstance(how, str):
        pytest.skip(how + " (.ci/run installs them)")
    prefix, env, as_seen = how
    windows = p.extension == ".dll"
    exe = compile_host(NATIVE_HOST, tmp_path_factory.mktemp(f"{name}-host") / ("native_host.exe" if windows
                                                                               else "native_host"),
                       *HOST_FLAGS, *flags, compiler=cc, libs=() if windows else ("-ldl",))
    return p, prefix, env, as_seen, exe


@pytest.mark.slow
@pytest.mark.parametrize("name", ["win64", "aarch64-linux"])
def test_closed_loop_under_emulation_matches_linux64(fmus, linux_loop, tmp_path_factory, name):
    """The DLL under Wine (one prefix, one Windows process, host compiled with mingw-w64 and loading the DLLs
    with LoadLibrary), the ARM .so under qemu-aarch64 (host compiled for ARM): 20 s, <= 1e-12 at every step."""
    p, prefix, env, as_seen, exe = _host_for(name, tmp_path_factory)
    plant, controller = fmus["plant"], fmus["controller"]
    args = host_args(plant, controller, as_seen(plant.binary(p.name, p.extension)),
                     as_seen(controller.binary(p.name, p.extension)), 1, STEPS, H, PAPER.x0, 1)
    _, values = _closed_loop([*prefix, str(exe), *args], env)
    _compare(f"{name} binary under {Path(prefix[0]).name}", values, linux_loop)


# ---- the sources ------------------------------------------------------------------------------------------
def _sources(fmu: HostFmu) -> list[str]:
    return [str(fmu.folder / "sources" / f) for f in native.SOURCE_FILES]


COMPILERS = (("gcc", "gcc", ("-pedantic",)), ("x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64", ("-pedantic",)),
             ("clang", "clang", ("-pedantic",)), ("aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu", ("-pedantic",)))


@pytest.mark.slow
@pytest.mark.parametrize("compiler,package,flags", COMPILERS, ids=[c[0] for c in COMPILERS])
def test_sources_compile_without_a_warning(fmus, tmp_path, compiler, package, flags):
    """gcc -std=c99 -pedantic -Wall -Wextra, and the same with mingw-w64 (its printf has no %zu: -Wformat),
    clang and the ARM gcc: not one warning, with and without FMI2_FUNCTION_PREFIX."""
    cc = _need(compiler, package)
    for fmu in fmus.values():
        for prefix in ((), (f"-DFMI2_FUNCTION_PREFIX={fmu.identifier}_",)):
            proc = subprocess.run([cc, "-std=c99", *flags, "-Wall", "-Wextra", "-O2", "-c", *prefix,
                                   f"-I{fmu.folder / 'sources'}", *_sources(fmu)], capture_output=True, text=True,
                                  cwd=tmp_path, timeout=120)
            assert proc.returncode == 0 and proc.stderr == "", (fmu.identifier, prefix, proc.stderr[-3000:])


def _global_symbols(objects: list[Path]) -> set[str]:
    out = subprocess.run(["nm", "-g", "--defined-only", *map(str, objects)], capture_output=True, text=True,
                         check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3}


@pytest.mark.slow
def test_two_fmus_link_statically_into_one_program(fmus, linux_loop, tmp_path):
    """Both FMUs' sources compiled with FMI2_FUNCTION_PREFIX=<model identifier>_ (as a tool that imports source
    FMUs does) and linked into one host: every global symbol carries its FMU's prefix (IpocPlant_fmi2DoStep, no
    plain fmi2DoStep, no shared instance_fail or model_*), the link succeeds, and the program runs the closed
    loop with the numbers of the two shared libraries, bit for bit."""
    cc = shutil.which("cc") or _need("gcc", "gcc")
    _need("nm", "binutils")
    objects = []
    for fmu in fmus.values():
        mine = []
        for src in _sources(fmu):
            obj = tmp_path / f"{fmu.identifier}-{Path(src).stem}.o"
            subprocess.run([cc, "-std=c99", "-O2", "-c", f"-DFMI2_FUNCTION_PREFIX={fmu.identifier}_",
                            f"-I{fmu.folder / 'sources'}", src, "-o", str(obj)], check=True, timeout=120)
            mine.append(obj)
        symbols = _global_symbols(mine)
        assert f"{fmu.identifier}_fmi2DoStep" in symbols and "fmi2DoStep" not in symbols
        assert all(s.startswith(f"{fmu.identifier}_") for s in symbols), sorted(symbols)
        objects += mine
    plant, controller = fmus["plant"], fmus["controller"]
    exe = compile_host(NATIVE_HOST, tmp_path / "static_host", *HOST_FLAGS,
                       f"-DPLANT_PREFIX={plant.identifier}_", f"-DCONTROLLER_PREFIX={controller.identifier}_",
                       libs=("-lm",), extra=[str(o) for o in objects])
    _, values = _closed_loop([str(exe), *host_args(plant, controller, "-", "-", 1, STEPS, H, PAPER.x0, 1)], env={})
    assert np.array_equal(values, linux_loop)


@pytest.mark.slow
def test_fmi_bd2cmake_rebuild_lands_in_linux64_names_libm_and_runs(fmus, linux_loop, linux_host, tmp_path):
    """fmi-bd2cmake (the buildDescription.xml -> CMakeLists.txt tool) rebuilds each FMU from sources/ alone:
    the binary lands in binaries/linux64 (fmiVersion="2.0" in the build description; with "3.0" it went to
    x86_64-linux, where no FMI 2.0 importer looks), names libm itself (the Library element), passes fmpy's and
    fmutool's checks re-zipped, simulates in fmpy like the shipped FMU and runs the closed loop in a host without
    libm with the shipped binaries' numbers, bit for bit."""
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    from ipoc_cosim.fmu.fmutool import fmutool_check

    rebuilt = {}
    for key, fmu in fmus.items():
        folder = rebuild_from_sources(fmu.folder.parent / f"{fmu.identifier}.fmu", tmp_path / key)
        binaries = sorted(p.relative_to(folder).as_posix() for p in (folder / "binaries").rglob("*") if p.is_file())
        assert binaries == [f"binaries/linux64/{fmu.identifier}.so"]
        dyn = subprocess.run(["readelf", "-d", binaries[0]], cwd=folder, capture_output=True, text=True,
                             check=True).stdout
        assert "[libm.so.6]" in dyn, dyn
        path = zip_fmu(folder, tmp_path / f"{fmu.identifier}.fmu")
        assert validate_fmu(str(path)) == [] and fmutool_check(path) == [], key
        rebuilt[key] = HostFmu(folder, fmu.guid, fmu.identifier, fmu.vr)
    shipped = simulate_fmu(str(fmus["plant"].folder.parent / "IpocPlant.fmu"), stop_time=1.0, output_interval=1e-2,
                           start_values={"u": 2.0})
    again = simulate_fmu(str(tmp_path / "IpocPlant.fmu"), stop_time=1.0, output_interval=1e-2,
                         start_values={"u": 2.0})
    assert all(np.array_equal(shipped[n], again[n]) for n in shipped.dtype.names)
    plant, controller = rebuilt["plant"], rebuilt["controller"]
    args = host_args(plant, controller, str(plant.binary()), str(controller.binary()), 1, STEPS, H, PAPER.x0, 1)
    _, values = _closed_loop([str(linux_host), *args], env={})       # the host links no libm
    assert np.array_equal(values, linux_loop)


def test_build_platforms_option_errors(capsys, tmp_path):
    from ipoc_cosim.cli import main

    assert main(["build", "--backend", "native", "--platforms", "linux64,win32", "-o", str(tmp_path / "a")]) == 2
    assert "unknown platform 'win32': choose from linux64, win64, aarch64-linux" in capsys.readouterr().err
    assert main(["build", "--platforms", "win64", "-o", str(tmp_path / "b")]) == 2
    assert "use it with --backend native or both" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.fmu"))


@pytest.mark.slow
def test_build_for_another_platform_only(tmp_path, designs):
    """--platforms win64 on Linux: the FMU holds the DLL alone (no cmake, no host compiler needed) and passes the
    builder's validation, which otherwise wants this machine's binary."""
    from ipoc_cosim.fmu.build import build_fmu

    p, _ = _compiler("win64")
    path = build_fmu(controller_interface(designs["lqr"]), tmp_path, backend="native", platforms="win64")
    with zipfile.ZipFile(path) as zf:
        assert [n for n in zf.namelist() if n.startswith("binaries/")] == [f"binaries/win64/PdcLqr{p.extension}"]


# ---- FMI 3.0 ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fmus3(tmp_path_factory, designs) -> dict[str, HostFmu]:
    """The FMI 3.0 versions of ``fmus`` (every platform buildable here), extracted."""
    if sys.platform != "linux":
        pytest.skip("the platform tests run Linux, Windows (Wine) and ARM (qemu) binaries from Linux")
    dest = tmp_path_factory.mktemp("platforms3")
    built = {"plant": build_native_fmu(plant_interface(designs["theorem2"].params, PAPER.x0, 1e-3), dest, fmi=3),
             "controller": build_native_fmu(controller_interface(designs["theorem2"]), dest, fmi=3)}
    return {key: extract(path, dest / key) for key, path in built.items()}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["linux64", "win64", "aarch64-linux"])
def test_fmi3_closed_loop_in_the_c_host(fmus3, linux_loop, tmp_path_factory, name):
    """native_host.c compiled with -DHOST_FMI3 (fmi3InstantiateCoSimulation, fmi3SetFloat64, fmi3DoStep, ...):
    the FMI 3.0 linux64 binaries give the FMI 2.0 ones' 20 s loop bit for bit; the x86_64-windows DLL under Wine
    and the aarch64-linux .so under qemu within 1e-12 of it, as the FMI 2.0 binaries."""
    p, prefix, env, as_seen, exe = _host_for(name, tmp_path_factory, "-DHOST_FMI3",
                                             f"-I{Path(native.__file__).resolve().parents[2] / 'fmu_src' / 'c'}")
    host = p == host_platform()
    plant, controller = fmus3["plant"], fmus3["controller"]
    args = host_args(plant, controller, as_seen(plant.binary(p.folder(3), p.extension)),
                     as_seen(controller.binary(p.folder(3), p.extension)), 1, STEPS, H, PAPER.x0, 1)
    _, values = _closed_loop([*prefix, str(exe), *args], env)
    if host:
        assert np.array_equal(values, linux_loop)
    else:
        _compare(f"FMI 3.0 {name} binary under {Path(prefix[0]).name}", values, linux_loop)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["win64", "aarch64-linux"])
def test_fmi3_binaries_export_only_fmi3(fmus3, name):
    """The FMI 3.0 DLL and ARM library export the 75 fmi3* functions and nothing else (the FMI 2.0 layer inside is
    hidden); the DLL imports only KERNEL32.dll and msvcrt.dll."""
    p = BY_NAME[name]
    tool = _need("x86_64-w64-mingw32-objdump" if name == "win64" else "aarch64-linux-gnu-objdump",
                 p.debian_package)
    binary = fmus3["plant"].binary(p.folder(3), p.extension)
    dump = subprocess.run([tool, "-p" if name == "win64" else "-T", str(binary)], capture_output=True, text=True,
                          check=True).stdout
    if name == "win64":
        table = dump.split("[Ordinal/Name Pointer] Table")[1]
        exported = [ln.split()[-1] for ln in table.splitlines() if ln.strip().startswith("[")]
        assert {ln.split()[-1] for ln in dump.splitlines() if "DLL Name:" in ln} == {"KERNEL32.dll", "msvcrt.dll"}
    else:
        exported = [ln.split()[-1] for ln in dump.splitlines() if " .text" in ln and " g " in ln]
    assert len(exported) == 75 and all(n.startswith("fmi3") for n in exported)


@pytest.mark.slow
@pytest.mark.parametrize("compiler,package,flags", COMPILERS, ids=[c[0] for c in COMPILERS])
def test_fmi3_sources_compile_without_a_warning(fmus3, tmp_path, compiler, package, flags):
    """The FMI 3.0 layer (fmi3_glue.c with fmi2_glue.c inside; model.c is the FMI 2.0 test's), compiled with the
    controller's config.h (Reals, Booleans, Strings): not one warning from any of the compilers, with and without
    FMI3_FUNCTION_PREFIX."""
    cc = _need(compiler, package)
    fmu = fmus3["controller"]
    for prefix in ((), (f"-DFMI3_FUNCTION_PREFIX={fmu.identifier}_",)):
        proc = subprocess.run([cc, "-std=c99", *flags, "-Wall", "-Wextra", "-O2", "-c", *prefix,
                               f"-I{fmu.folder / 'sources'}", str(fmu.folder / "sources" / "fmi3_glue.c")],
                              capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert proc.returncode == 0 and proc.stderr == "", (prefix, proc.stderr[-3000:])
