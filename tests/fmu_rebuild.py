"""Rebuild a native FMU from its shipped sources as another tool would: extract it, drop binaries/, and build
this platform's binary from sources/ per sources/buildDescription.xml, then re-zip modelDescription.xml, sources/
and binaries/. Two tools: fmi-bd2cmake (turns an FMI 2.0 build description into a CMakeLists.txt, then cmake
configures, builds and installs; :func:`rebuild_from_sources`, tests/test_native_platforms.py and
tests/test_external_tools.py) and fmpy's ``fmpy.build.build_platform_binary`` (reads the FMI 3.0 build
description too and builds with its own CMake project, Release; :func:`rebuild_with_fmpy`,
tests/test_native_fmi3.py)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from ipoc_cosim.fmu import native


def bd2cmake() -> str:
    """The fmi-bd2cmake executable (on PATH or beside this Python); skip the calling test where it cannot run."""
    if sys.platform != "linux" or os.uname().machine != "x86_64":
        pytest.skip("the rebuilt binary is checked as binaries/linux64 (x86-64 Linux)")
    found = shutil.which("fmi-bd2cmake") or str(Path(sys.executable).parent / "fmi-bd2cmake")
    if not Path(found).is_file():
        pytest.skip("fmi-bd2cmake is not installed (PyPI package fmi-bd2cmake, in the test extra)")
    return found


def rebuild_from_sources(fmu: Path, folder: Path) -> Path:
    """Extract ``fmu`` into ``folder``, delete its binaries and rebuild them from sources/ with fmi-bd2cmake and
    cmake (Release); each command must succeed. Returns ``folder``."""
    tool = bd2cmake()
    cmake = str(Path(native.find_toolchain()[0]) / "cmake")
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    shutil.rmtree(folder / "binaries")
    for cmd in ([tool], [cmake, "-S", ".", "-B", "build", "-DCMAKE_BUILD_TYPE=Release"],
                [cmake, "--build", "build"], [cmake, "--install", "build"]):
        proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (cmd, proc.stdout[-2000:], proc.stderr[-2000:])
    return folder


def zip_fmu(folder: Path, dest: Path) -> Path:
    """Re-zip an extracted FMU as a tool does after rebuilding: modelDescription.xml, sources/, binaries/."""
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(folder.rglob("*")):
            rel = path.relative_to(folder).as_posix()
            if path.is_file() and (rel == "modelDescription.xml" or rel.startswith(("sources/", "binaries/"))):
                zf.write(path, rel)
    return dest


def rebuild_with_fmpy(fmu: Path, folder: Path) -> Path:
    """Extract ``fmu`` into ``folder``, delete its binaries and rebuild this platform's from sources/ with fmpy's
    ``build_platform_binary`` (cmake, Release; FMI 3.0 installs into ``binaries/x86_64-linux``). Returns
    ``folder``; skips the calling test off x86-64 Linux."""
    from fmpy.build import build_platform_binary

    if sys.platform != "linux" or os.uname().machine != "x86_64":
        pytest.skip("the rebuilt binary is checked as binaries/x86_64-linux (x86-64 Linux)")
    cmake_dir = native.find_toolchain()[0]  # fmpy runs "cmake" from PATH: put the one the builder uses first
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    shutil.rmtree(folder / "binaries")
    build = folder.parent / f"{folder.name}.build"
    build.mkdir()
    path = os.environ.get("PATH", "")
    os.environ["PATH"] = cmake_dir + os.pathsep + path
    try:
        build_platform_binary(folder, build_dir=build)
    finally:
        os.environ["PATH"] = path
    return folder
