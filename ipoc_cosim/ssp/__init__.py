"""SSP 1.0 and OSP: read a system from an SSP package, write one for other tools.

* :mod:`.read` — :func:`read_ssp`: an ``.ssp`` archive, ``.ssd`` file or unpacked folder → a
  :class:`~ipoc_cosim.cosim.System`;
* :mod:`.write` — :func:`export_ssp`: a System (or a plant/controller FMU pair) → an SSP 1.0 archive;
* :mod:`.osp` — :func:`export_osp`: the same system as libcosim's ``OspSystemStructure.xml``;
* :mod:`.schema` — the namespaces and annotation types, and validation against the XML schemas.

:func:`load_system` reads any system file: JSON (:meth:`System.from_json`) or SSP.
The arrows point one way: this package builds :class:`~ipoc_cosim.cosim.System` objects; the master
(:mod:`ipoc_cosim.cosim`) never imports it.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import SystemSpecError
from ..cosim.system import System
from .osp import OSP_FILE, export_osp, osp_schema, validate_osp
from .read import read_ssp
from .schema import NS, SSD_NAME, schema_dir, validate_ssd, validate_ssv
from .write import export_ssp, resolve_system

__all__ = [
    "NS", "OSP_FILE", "SSD_NAME", "export_osp", "export_ssp", "load_system", "osp_schema", "read_ssp",
    "resolve_system", "schema_dir", "validate_osp", "validate_ssd", "validate_ssv",
]


def load_system(path: str | os.PathLike[str], *, allow_outside: bool = False) -> System:
    """Read a system file by its kind: ``.json`` (:meth:`System.from_json`), or SSP 1.0 — an ``.ssp``
    archive, an ``.ssd`` file or a folder holding ``SystemStructure.ssd`` (:func:`read_ssp`: instances,
    connections, parameter bindings, DefaultExperiment, step/algorithm annotation).

    ``allow_outside``: an SSP may name components outside its package (:func:`read_ssp`). Raises
    :class:`~ipoc_cosim.errors.SystemSpecError` (an input error) for a missing file, an unknown kind or
    unreadable content.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        return System.from_json(path)
    if suffix in (".ssp", ".ssd") or path.is_dir():
        return read_ssp(path, allow_outside=allow_outside)
    if not path.exists():
        raise SystemSpecError(f"system file {str(path)!r} does not exist")
    raise SystemSpecError(f"system file {str(path)!r}: unknown kind {suffix or '(no suffix)'!r}; "
                          f"use .json, .ssp or .ssd")
