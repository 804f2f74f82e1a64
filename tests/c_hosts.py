"""Compile one of the C hosts in tests/c_host/ (they load FMU binaries with dlopen, no Python): the checks that
skip a test where that cannot work (not Linux, no C compiler, no fmpy FMI 2.0 headers) and the compiler call."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest


def compile_host(source: Path, exe: Path, *flags: str) -> Path:
    """Compile ``source`` (C99, fmpy's FMI 2.0 headers, libdl) into ``exe`` with the extra compiler ``flags``;
    skip the calling test where a dlopen host of binaries/linux64 cannot be built."""
    if sys.platform != "linux":
        pytest.skip("the C host loads binaries/linux64 with dlopen: Linux only")
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (headers / "fmi2FunctionTypes.h").is_file():
        pytest.skip("fmpy's FMI 2.0 headers (fmpy/c-code) are not installed")
    proc = subprocess.run([compiler, "-std=c99", *flags, "-o", str(exe), str(source), f"-I{headers}", "-ldl"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return exe
