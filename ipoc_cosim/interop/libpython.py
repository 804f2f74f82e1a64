"""What a non-Python host needs to load a pythonfmu FMU (FMI 2.0 C API, e.g. a C/C++ importer).

A pythonfmu 0.7 binary (``binaries/linux64/<model>.so``) leaves every Python C-API symbol undefined and
starts an embedded interpreter through them. The host must therefore

1. ``dlopen`` the shared libpython of a Python >= 3.11 with ``RTLD_NOW | RTLD_GLOBAL`` *before* the FMU's
   library (so its symbols resolve, also for numpy's extension modules);
2. give the interpreter its standard library: ``PYTHONHOME`` = that Python's base prefix;
3. give it numpy: ``PYTHONPATH`` = a site-packages folder holding numpy (e.g. the project's venv);
4. pass the FMU's ``resources`` folder as a ``file://`` URI to ``fmi2Instantiate`` (pythonfmu imports the
   slave module, its bundled pythonfmu package and the kernels from there).

:func:`embedding_environment` reports these for the running interpreter; ``tests/c_host/fmu_host.c`` is a
minimal host that follows the recipe.
"""
from __future__ import annotations

import os
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

__all__ = ["EmbeddingEnvironment", "embedding_environment", "libpython_path"]


def libpython_path() -> Path | None:
    """The running interpreter's shared libpython (e.g. .../lib/libpython3.11.so.1.0), or None if this
    Python is linked statically (then it cannot host a pythonfmu FMU in a foreign process)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    folders = [sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")]
    for folder in filter(None, folders):
        for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
            if name and (Path(folder) / name).is_file():
                return Path(folder) / name
    return None


@dataclass(frozen=True)
class EmbeddingEnvironment:
    """libpython to preload, PYTHONHOME and PYTHONPATH entries, and the numpy found there."""

    libpython: Path | None
    python_home: Path
    python_path: tuple[Path, ...]
    numpy_version: str
    python_version: str

    def env(self) -> dict[str, str]:
        """The two environment variables for the host process."""
        return {"PYTHONHOME": str(self.python_home),
                "PYTHONPATH": os.pathsep.join(str(p) for p in self.python_path)}

    def describe(self) -> str:
        """Human-readable lines (for the README / a terminal)."""
        lib = str(self.libpython) if self.libpython else "(none: this Python is static; use a shared build)"
        return "\n".join([f"Python {self.python_version}, numpy {self.numpy_version}",
                          f"preload (dlopen RTLD_NOW|RTLD_GLOBAL): {lib}",
                          *(f"{k}={v}" for k, v in self.env().items())])


def embedding_environment() -> EmbeddingEnvironment:
    """The environment a non-Python host needs to run this project's FMUs with the current interpreter."""
    import numpy

    site = Path(numpy.__file__).resolve().parent.parent
    return EmbeddingEnvironment(libpython=libpython_path(), python_home=Path(sys.base_prefix),
                                python_path=(site,), numpy_version=numpy.__version__,
                                python_version=".".join(map(str, sys.version_info[:3])))
