"""The platforms a native FMU carries binaries for, and the compilers that build each from the FMU's sources.

=================  =====================  ==========================  ==================================
platform (folder)  what it runs on        cross compiler              Debian package that brings it
=================  =====================  ==========================  ==================================
``linux64``        x86-64 Linux           ``x86_64-linux-gnu-gcc``    ``gcc-x86-64-linux-gnu``
``win64``          x86-64 Windows         ``x86_64-w64-mingw32-gcc``  ``gcc-mingw-w64-x86-64``
``aarch64-linux``  64-bit ARM Linux       ``aarch64-linux-gnu-gcc``   ``gcc-aarch64-linux-gnu``
=================  =====================  ==========================  ==================================

``linux64`` and ``win64`` are FMI 2.0's folder names. FMI 2.0 names no ARM platform; the folder is FMI 3.0's
platform tuple, which Reference-FMUs use (docs/native-fmus.md says what fmpy and the FMU Compliance Checker
look for). The platform of this machine is built by the host C compiler through fmpy's CMake project (see
:func:`.native.build_binary`); the others by their cross compiler, called directly, with the same sources and
the same C99 / no-contraction rules. The Windows DLL links libgcc statically and imports only KERNEL32.dll and
msvcrt.dll; the Linux libraries need only libc and libm.
"""
from __future__ import annotations

import os
import platform as _platform
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

from ..errors import FmuBuildError, InputError

__all__ = ["Platform", "PLATFORMS", "PLATFORM_NAMES", "host_platform", "parse_platforms", "available_platforms",
           "cross_compile", "binary_name", "fmpy_binary", "runner"]


@dataclass(frozen=True)
class Platform:
    """One target: its ``binaries/`` folder name, the shared-library suffix, how a cross build calls its
    compiler, and the (sys.platform prefix, machine names) of a host that builds it natively."""

    name: str
    extension: str
    compiler: str
    debian_package: str
    system: str
    machines: tuple[str, ...]
    compile_flags: tuple[str, ...]
    link_flags: tuple[str, ...]
    #: how a Linux x86-64 machine runs a program built for this platform (empty: natively), and the Debian
    #: packages that bring it (the tests and bench/ run each binary so)
    emulator: tuple[str, ...] = ()
    emulator_packages: str = ""
    #: the folder of this platform in an FMI 3.0 FMU (the standard's platform tuple)
    fmi3_folder: str = ""

    def folder(self, fmi: int = 2) -> str:
        """The ``binaries/`` folder name in an FMI ``fmi`` (2 or 3) FMU."""
        return self.fmi3_folder if fmi == 3 else self.name

    def describe_missing(self) -> str:
        """'win64 (no x86_64-w64-mingw32-gcc: Debian package gcc-mingw-w64-x86-64)'."""
        return f"{self.name} (no {self.compiler}: Debian package {self.debian_package})"


_ELF = ("-fPIC",)
PLATFORMS: tuple[Platform, ...] = (
    Platform("linux64", ".so", "x86_64-linux-gnu-gcc", "gcc-x86-64-linux-gnu", "linux", ("x86_64", "amd64"),
             _ELF, ("-lm",), fmi3_folder="x86_64-linux"),
    # -static-libgcc: no libgcc_s_seh-1.dll; no time stamp and no image base hashed from the output's path:
    # same sources, same bytes
    Platform("win64", ".dll", "x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64", "win32", ("amd64", "x86_64"),
             (), ("-static-libgcc", "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base", "-lm"),
             ("wine",), "wine, wine64", "x86_64-windows"),
    Platform("aarch64-linux", ".so", "aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu", "linux",
             ("aarch64", "arm64"), _ELF, ("-lm",), ("qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"),
             "qemu-user, libc6-arm64-cross", "aarch64-linux"),
)
PLATFORM_NAMES: tuple[str, ...] = tuple(p.name for p in PLATFORMS)
_BY_NAME = {p.name: p for p in PLATFORMS}


def host_platform() -> Platform | None:
    """The platform of this machine (built with the host's C compiler and CMake), or None (e.g. macOS)."""
    machine = _platform.machine().lower()
    for p in PLATFORMS:
        if sys.platform.startswith(p.system) and machine in p.machines and sys.maxsize > 2 ** 32:
            return p
    return None


def parse_platforms(text: str | Sequence[str]) -> tuple[Platform, ...]:
    """'linux64,win64' (or a sequence of names) -> the platforms, in the table's order; InputError naming
    an unknown one and the known ones."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    if not names:
        raise InputError(f"--platforms needs at least one of {', '.join(PLATFORM_NAMES)}")
    unknown = [n for n in names if n not in _BY_NAME]
    if unknown:
        raise InputError(f"unknown platform {unknown[0]!r}: choose from {', '.join(PLATFORM_NAMES)}")
    return tuple(p for p in PLATFORMS if p.name in names)


def _compiler(p: Platform) -> str | None:
    return shutil.which(p.compiler)


def available_platforms(candidates: Iterable[Platform] = PLATFORMS) -> tuple[tuple[Platform, ...],
                                                                               tuple[Platform, ...]]:
    """(platforms this machine can build, platforms it cannot: no cross compiler) among ``candidates``."""
    host = host_platform()
    found, missing = [], []
    for p in candidates:
        (found if p == host or _compiler(p) else missing).append(p)
    return tuple(found), tuple(missing)


def binary_name(p: Platform, model_identifier: str, fmi: int = 2) -> str:
    """``binaries/<platform folder>/<model identifier><extension>``, relative to the FMU's root (FMI 3.0: the
    platform tuple, e.g. ``x86_64-windows``)."""
    return f"binaries/{p.folder(fmi)}/{model_identifier}{p.extension}"


def fmpy_binary(model_identifier: str, fmi: int = 2) -> str:
    """The archive path of the shared library fmpy loads on this machine, e.g. ``binaries/linux64/IpocPlant.so``
    (FMI 3.0: ``binaries/x86_64-linux/IpocPlant.so``): fmpy's folder, which on ARM Linux is ``linux64`` for
    FMI 2.0 (FMI 2.0 names no ARM platform), not :func:`host_platform`'s."""
    from fmpy import platform, platform_tuple, sharedLibraryExtension

    return f"binaries/{platform_tuple if fmi == 3 else platform}/{model_identifier}{sharedLibraryExtension}"


def cross_compile(p: Platform, unzipdir: Path, sources: Sequence[str], model_identifier: str,
                  log: Path, fmi: int = 2) -> Path:
    """Compile ``unzipdir/sources/<sources>`` with ``p``'s cross compiler into ``unzipdir/binary_name(...)``;
    the compiler's output goes to ``log``. Raises FmuBuildError (one line) if the compiler is missing or fails."""
    cc = _compiler(p)
    if cc is None:
        raise FmuBuildError(f"cannot build for {p.describe_missing()}")
    out = unzipdir / binary_name(p, model_identifier, fmi)
    out.parent.mkdir(parents=True, exist_ok=True)
    # the flags of fmpy's CMake Release build (-O3 -DNDEBUG), C99 without GNU extensions (no FMA contraction);
    # run in unzipdir with relative paths, so that no temporary folder name reaches the binary
    cmd = [cc, "-std=c99", "-O3", "-DNDEBUG", "-shared", *p.compile_flags,
           f"-ffile-prefix-map={unzipdir.as_posix()}=.", "-Isources", *(f"sources/{s}" for s in sources),
           "-o", binary_name(p, model_identifier, fmi), *p.link_flags]
    with open(log, "ab") as fh:
        fh.write((" ".join(cmd) + "\n").encode())
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, timeout=300, cwd=unzipdir,
                              env={**os.environ, "LC_ALL": "C"})
    if proc.returncode != 0 or not out.is_file():
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if "error" in ln.lower()]
        raise FmuBuildError(f"{p.compiler} failed building {model_identifier} for {p.name}: "
                           f"{(lines or ['exit ' + str(proc.returncode)])[0][:300]}")
    return out


def runner(p: Platform, home: Path) -> tuple[list[str], dict[str, str], "Callable[[Path], str]"] | str:
    """How this machine runs a program built for ``p``: (command prefix, environment, path of a file as the
    program sees it), or one line saying what is missing (the Debian packages). ``home``: a folder for the
    emulator's state (Wine's prefix: created on the first run, slow; reuse it)."""
    base = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    if p == host_platform():
        return [], {}, lambda path: str(path)
    if not p.emulator:
        return f"{p.name} programs cannot be run on this machine"
    exe = shutil.which(p.emulator[0])
    if p.name == "win64":
        exe = exe or shutil.which("wine64")
        if exe is None:
            return f"no wine: Debian packages {p.emulator_packages}"
        # one prefix; no Mono/Gecko installers on its first start; no debug output
        home.mkdir(parents=True, exist_ok=True)
        env = {**base, "HOME": str(home), "WINEPREFIX": str(home / "wine"), "WINEDEBUG": "-all",
               "WINEDLLOVERRIDES": "mscoree,mshtml="}
        return [exe], env, lambda path: "Z:" + str(Path(path).resolve()).replace("/", "\\")  # Wine's Z: is /
    sysroot = Path(p.emulator[-1])
    if exe is None or not (sysroot / "lib").is_dir():
        return f"no {p.emulator[0]} or no {sysroot}: Debian packages {p.emulator_packages}"
    return [exe, *p.emulator[1:]], {}, lambda path: str(path)
