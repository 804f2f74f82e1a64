"""The code fingerprint of a sweep's results: the package version and a hash of all the code that can make
a row.

``code_fingerprint()`` = ``"<version>+<16 hex>"``: the installed ``ipoc-cosim`` version and the SHA-256 of
every source file of the package, read from the installed package (``ipoc_cosim/``) in this process:

* every ``.py`` file of ``ipoc_cosim/`` and its sub-packages (the kernels the FMUs bundle, the reference,
  the metrics, the co-simulation master, the closed loop, the sweep's evaluation, ...). The closure is the
  whole package on purpose: a hand-picked list misses the next module a row comes to depend on (an edited
  ``metrics.py`` once passed), and the files that cannot change a row (the CLI, the plots) cost nothing to
  include;
* the FMU sources: every file under ``fmu_src/`` beside the package (source tree / editable install) or
  ``ipoc_cosim/_fmu_src`` (wheel install), hashed as ``fmu_src/...`` so both installs of one commit agree.

Every worker computes its own and must match the client's before it evaluates a point
(:mod:`ipoc_cosim.sweep.probe`); every journal row stores the fingerprint of the process that computed it.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

from ..version import package_version

__all__ = ["SOURCE_DIRS", "SUFFIXES", "code_fingerprint", "code_hash", "source_files"]

#: Folders (relative to ``ipoc_cosim/``) whose files enter the fingerprint under a label: the package
#: itself, and the FMU sources, beside it in a source tree (``../fmu_src``) or inside it in a wheel.
SOURCE_DIRS: tuple[tuple[str, str], ...] = ((".", "ipoc_cosim"), ("../fmu_src", "fmu_src"), ("_fmu_src", "fmu_src"))
#: File kinds hashed: Python and the C sources, headers, CMake files and model descriptions of the FMUs.
SUFFIXES = (".py", ".c", ".h", ".txt", ".xml", ".json")
_CACHED: str | None = None


def source_files(root: "Path | None" = None) -> list[tuple[str, Path]]:
    """(label, path) of every file the fingerprint hashes, sorted by label; ``root``: the package folder
    (default: this process's ``ipoc_cosim``). The wheel's ``_fmu_src`` is hashed once, as ``fmu_src``."""
    root = Path(root) if root is not None else Path(__file__).resolve().parent.parent
    named: dict[str, Path] = {}
    for d, label in SOURCE_DIRS:
        folder = (root / d).resolve()
        if not folder.is_dir():
            continue
        for p in folder.rglob("*"):
            rel = p.relative_to(folder)
            if (not p.is_file() or p.suffix not in SUFFIXES or "__pycache__" in rel.parts
                    or (label == "ipoc_cosim" and rel.parts[0] == "_fmu_src")):
                continue
            named[f"{label}/{rel.as_posix()}"] = p
    return sorted(named.items())


def code_hash(root: "Path | None" = None) -> str:
    """SHA-256 (16 hex) over the labels and contents of :func:`source_files` under ``root``."""
    digest = hashlib.sha256()
    for name, p in source_files(root):
        try:
            data = p.read_bytes()
        except OSError:
            data = b"<unreadable>"
        digest.update(name.encode() + b"\0" + data + b"\0")
    return digest.hexdigest()[:16]


def code_fingerprint() -> str:
    """``"<version>+<code hash>"`` of this process, computed once."""
    global _CACHED
    if _CACHED is None:
        _CACHED = f"{package_version()}+{code_hash()}"
    return _CACHED
