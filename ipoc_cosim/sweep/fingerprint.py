"""The code fingerprint of a sweep's results: the package version and a hash of the code that makes a row.

``code_fingerprint()`` = ``"<version>+<16 hex>"``: the installed ``ipoc-cosim`` version and the SHA-256 of
the files that determine a result row, read from the installed package (``ipoc_cosim/``) in this process:

* the kernels the FMUs bundle (``plant.py``, ``memberships.py``, ``pdc.py``) and the reference;
* the sweep's evaluation (``sweep/evaluate.py``, ``sweep/batch.py``, ``sweep/spec.py``);
* the FMU sources: every file under ``fmu_src/`` beside the package (source tree / editable install) and
  under ``ipoc_cosim/fmu_src`` or ``ipoc_cosim/fmu`` when present.

Every worker computes its own and must match the client's before it evaluates a point
(:mod:`ipoc_cosim.sweep.probe`); every journal row stores the fingerprint of the process that computed it.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

#: Package files (relative to ``ipoc_cosim/``) that enter the fingerprint.
FILES: tuple[str, ...] = ("plant.py", "memberships.py", "pdc.py", "reference.py", "params.py",
                          "sweep/evaluate.py", "sweep/batch.py", "sweep/spec.py")
#: Folders whose files (recursively, sorted) enter the fingerprint when they exist, with the name they are
#: hashed under: the FMU sources sit beside the package in a source tree (``../fmu_src``) and inside it as
#: ``_fmu_src`` in a wheel install; both hash as ``fmu_src/...`` so the two installs of one commit agree.
SOURCE_DIRS: tuple[tuple[str, str], ...] = (("../fmu_src", "fmu_src"), ("_fmu_src", "fmu_src"), ("fmu", "ipoc_cosim/fmu"))
_SUFFIXES = (".py", ".c", ".h", ".txt", ".xml", ".json")
_CACHED: str | None = None


def package_version() -> str:
    """The installed distribution's version ("unknown" when it is not installed)."""
    try:
        from importlib.metadata import version

        return version("ipoc-cosim")
    except Exception:  # noqa: BLE001 — not installed (source tree on sys.path)
        return "unknown"


def code_hash(root: "Path | None" = None) -> str:
    """SHA-256 (16 hex) over the names and contents of :data:`FILES` and the :data:`SOURCE_DIRS` files
    under the package folder ``root`` (default: this process's ``ipoc_cosim``)."""
    root = Path(root) if root is not None else Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    named = [(f"ipoc_cosim/{f}", root / f) for f in FILES]
    for d, label in SOURCE_DIRS:
        folder = (root / d).resolve()
        if folder.is_dir():
            named += sorted((f"{label}/{p.relative_to(folder).as_posix()}", p) for p in folder.rglob("*")
                            if p.is_file() and p.suffix in _SUFFIXES and "__pycache__" not in p.parts)
    for name, p in named:
        try:
            data = p.read_bytes()
        except OSError:
            data = b"<missing>"
        digest.update(name.encode() + b"\0" + data + b"\0")
    return digest.hexdigest()[:16]


def code_fingerprint() -> str:
    """``"<version>+<code hash>"`` of this process, computed once."""
    global _CACHED
    if _CACHED is None:
        _CACHED = f"{package_version()}+{code_hash()}"
    return _CACHED
