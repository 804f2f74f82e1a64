"""Read an SSP 1.0 system (``.ssp`` archive, ``.ssd`` file or unpacked folder) into a :class:`System`.

Supported subset (what a flat FMU co-simulation needs):

* one ``ssd:System`` whose ``ssd:Elements`` are FMU components (``type`` application/x-fmu-sharedlibrary)
  with relative ``source`` URIs (``resources/X.fmu``), or, when allowed, ``file:`` URIs;
* ``ssd:Connections`` between component connectors (no connections to the system's own connectors, no
  transformations); each connector named in a connection must be declared on its component;
* ``ssd:ParameterBindings`` of type application/x-ssp-parameter-set, from an ``.ssv`` file (``source``,
  relative to the SSD) or inline (``ssd:ParameterValues``), with an optional ``prefix``; the values become
  the instances' start values (Real, Integer, Boolean, String);
* ``ssd:DefaultExperiment`` startTime/stopTime, and the master settings in an annotation: this project's
  (type :data:`MASTER_ANNOTATION`, ``<ipoc:Master stepSize=".." algorithm=".."/>``) or else the OSP one
  (type ``com.opensimulationplatform``, ``osp:FixedStepAlgorithm baseStepSize``, which libcosim runs
  Jacobi-style, so the algorithm read is "jacobi").

The SSD and SSV files are validated against the SSP 1.0 XML schemas that fmpy ships (``fmpy/ssp/schema``)
when they are installed. FMUs packed in an ``.ssp`` are extracted into a content-addressed cache folder
(default ``<tmp>/ipoc_cosim_ssp-<uid>/<sha256[:16]>/<name>.fmu``, a folder of this user's, mode 0700), so
repeated reads reuse the files; a cached file is used only if its SHA-256 is the member's. Components outside
the package (``file:`` URIs, absolute paths) are refused unless the caller allows them (``allow_outside``).
"""
from __future__ import annotations

import hashlib
import io
import os
import stat
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote, urlparse

from ..archives import ArchiveError, check_archive
from ..atomic import atomic_write
from ..errors import SystemSpecError
from ..cosim.system import Connection, Instance, ParameterValue, System, check_algorithm
from .schema import (FMU_MIME, MASTER_ANNOTATION, MASTER_NAMESPACE, NS, OSP_ANNOTATION, OSP_NAMESPACE,
                     PARAMETER_SET_MIME, SSD_NAME, validate_ssd, validate_ssv)

__all__ = ["read_ssp"]

_CACHE_ENV = "IPOC_COSIM_SSP_CACHE"


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


# ---- sources: an archive or a folder -----------------------------------------------------------------
@dataclass
class _Package:
    """Where the SSD's relative URIs point: a zip archive (``.ssp``) or a folder."""

    label: str
    read: Callable[[str], bytes]          # relative POSIX path -> bytes
    local: Callable[[str], Path] | None   # relative path -> file on disk (folders only)
    root: Path | None                     # the folder, resolved (folders only)


def _open_package(path: Path, ssd_name: str) -> tuple[_Package, str]:
    """(package, SSD path inside it) for an .ssp archive, an .ssd file or a folder with the SSD."""
    if path.is_dir():
        folder, ssd = path, ssd_name
    elif path.suffix.lower() == ".ssd":
        folder, ssd = path.parent, path.name
    elif path.is_file():
        if not zipfile.is_zipfile(path):
            raise SystemSpecError(f"{str(path)!r} is not an SSP archive (not a zip file)")
        data = path.read_bytes()
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            try:
                check_archive(zf, f"SSP archive {str(path)!r}")  # size, entries, links: before any member is read
            except ArchiveError as exc:
                raise SystemSpecError(str(exc)) from None
            names = set(zf.namelist())
        if ssd_name not in names:
            raise SystemSpecError(f"SSP archive {str(path)!r} has no {ssd_name}")

        def read_zip(rel: str) -> bytes:
            if rel not in names:
                raise SystemSpecError(f"SSP archive {str(path)!r} has no file {rel!r}")
            with zipfile.ZipFile(io.BytesIO(data)) as zf:
                return zf.read(rel)

        return _Package(str(path), read_zip, None, None), ssd_name
    else:
        raise SystemSpecError(f"system file {str(path)!r} does not exist")

    def read_file(rel: str) -> bytes:
        target = folder / rel
        if not target.is_file():
            raise SystemSpecError(f"{str(folder)!r}: file {rel!r} not found")
        return target.read_bytes()

    return _Package(str(folder), read_file, lambda rel: (folder / rel).resolve(), folder.resolve()), ssd


def _relative(uri: str, base: str, where: str) -> tuple[str | None, Path | None]:
    """A source URI -> (path relative to the package root, None) or (None, absolute local path)."""
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        return None, Path(unquote(parsed.path))
    if parsed.scheme or parsed.netloc:
        raise SystemSpecError(f"{where}: unsupported URI {uri!r} (use a relative path or a file: URI)")
    rel = PurePosixPath(unquote(parsed.path))
    if rel.is_absolute():
        return None, Path(rel)
    joined = PurePosixPath(base).parent / rel
    parts: list[str] = []
    for part in joined.parts:
        if part == "..":
            if not parts:
                raise SystemSpecError(f"{where}: URI {uri!r} leaves the package")
            parts.pop()
        elif part != ".":
            parts.append(part)
    return "/".join(parts), None


def _cache_root() -> Path:
    """``$IPOC_COSIM_SSP_CACHE``, else ``<tmp>/ipoc_cosim_ssp-<uid>``: a folder of this user's, mode 0700
    (created so; an existing one that is another user's or that others may write is refused)."""
    given = os.environ.get(_CACHE_ENV)
    if given:
        return Path(given)
    uid = os.getuid() if hasattr(os, "getuid") else None
    root = Path(tempfile.gettempdir()) / (f"ipoc_cosim_ssp-{uid}" if uid is not None else "ipoc_cosim_ssp")
    try:
        root.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(root)
    if not stat.S_ISDIR(st.st_mode) or (uid is not None and (st.st_uid != uid or st.st_mode & 0o022)):
        raise SystemSpecError(f"the SSP extraction cache {root} is not a folder of this user's that only this "
                              f"user may write: remove it, or set {_CACHE_ENV} to a private folder")
    return root


def _cached_fmu(data: bytes, name: str, root: Path | None) -> Path:
    """``data`` saved as ``<root>/<sha256[:16]>/<name>``: a file already there is used only if its content has
    the same SHA-256 (else it is replaced), so a planted or damaged file never runs."""
    digest = hashlib.sha256(data).hexdigest()
    target = (root or _cache_root()) / digest[:16] / name
    try:
        same = (target.is_file() and not target.is_symlink()
                and hashlib.sha256(target.read_bytes()).hexdigest() == digest)
    except OSError:
        same = False
    if not same:
        if target.is_symlink():
            target.unlink()
        atomic_write(target, lambda handle: handle.write(data))
    return target


def _inside(path: Path, package: _Package, where: str, uri: str, allow_outside: bool) -> Path:
    """``path`` if it lies inside the package (the resolved folder; an archive's members always do), else
    SystemSpecError unless ``allow_outside``."""
    if allow_outside:
        return path
    resolved = path.resolve()
    if package.root is not None and resolved.is_relative_to(package.root):
        return resolved
    raise SystemSpecError(f"{where}: source {uri!r} is outside the SSP package ({resolved}); an SSP runs only the "
                          f"files it holds unless you allow it: --allow-outside (API: allow_outside=True), and "
                          f"only for files you trust")


# ---- parsing ------------------------------------------------------------------------------------------
def _parse(xml: bytes, what: str, validate: Callable[[bytes, str], list[str]] | None) -> Any:
    from lxml import etree

    if validate is not None:
        problems = validate(xml, what)
        if problems:
            more = f" (+{len(problems) - 3} more)" if len(problems) > 3 else ""
            raise SystemSpecError(f"{what} is not valid SSP 1.0: " + "; ".join(problems[:3]) + more)
    try:
        return etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        raise SystemSpecError(f"{what} is not well-formed XML: {exc}") from None


def _float(text: str | None, what: str) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise SystemSpecError(f"{what} must be a number, got {text!r}") from None


def _parameter_set(root: Any, what: str) -> dict[str, ParameterValue]:
    """An ssv:ParameterSet element -> {name: value}."""
    if root.tag != _q("ssv", "ParameterSet"):
        raise SystemSpecError(f"{what}: expected an ssv:ParameterSet, got {root.tag}")
    values: dict[str, ParameterValue] = {}
    params = root.find(_q("ssv", "Parameters"))
    for p in params if params is not None else ():
        if p.tag != _q("ssv", "Parameter"):
            continue
        name = p.get("name")
        typed = next((c for c in p if c.tag.startswith("{" + NS["ssv"] + "}")), None)
        if typed is None:
            raise SystemSpecError(f"{what}: parameter {name!r} has no value element")
        kind, text = typed.tag.split("}")[1], typed.get("value")
        if kind == "Real":
            values[name] = float(text)
        elif kind == "Integer":
            values[name] = int(text)
        elif kind == "Boolean":
            values[name] = text.strip() in ("true", "1")
        elif kind == "String":
            values[name] = text
        else:
            raise SystemSpecError(f"{what}: parameter {name!r} has unsupported type {kind}")
    return values


def _bindings(component: Any, package: _Package, ssd_path: str, label: str,
              validate: bool, allow_outside: bool = False) -> dict[str, ParameterValue]:
    values: dict[str, ParameterValue] = {}
    bindings = component.find(_q("ssd", "ParameterBindings"))
    for binding in bindings if bindings is not None else ():
        if binding.tag != _q("ssd", "ParameterBinding"):
            continue
        if (binding.get("type") or PARAMETER_SET_MIME) != PARAMETER_SET_MIME:
            raise SystemSpecError(f"{label}: parameter binding of type {binding.get('type')!r} is not supported")
        if (binding.get("sourceBase") or "SSD") != "SSD":
            raise SystemSpecError(f"{label}: parameter binding with sourceBase={binding.get('sourceBase')!r} "
                                  f"is not supported")
        if binding.find(_q("ssd", "ParameterMapping")) is not None:
            raise SystemSpecError(f"{label}: parameter mappings (ssd:ParameterMapping) are not supported")
        prefix = binding.get("prefix") or ""
        source = binding.get("source")
        if source:
            rel, absolute = _relative(source, ssd_path, label)
            if absolute is not None:
                data = _inside(absolute, package, label, source, allow_outside).read_bytes()
            else:
                if package.local is not None:  # a link out of an unpacked folder is outside too
                    _inside(package.local(rel), package, label, source, allow_outside)
                data = package.read(rel)
            root = _parse(data, f"{label}: {source}", validate_ssv if validate else None)
        else:
            inline = binding.find(_q("ssd", "ParameterValues"))
            root = None if inline is None else inline.find(_q("ssv", "ParameterSet"))
            if root is None:
                continue
        for name, value in _parameter_set(root, f"{label}: parameter set").items():
            values[prefix + name] = value
    return values


def _master_settings(root: Any) -> tuple[float | None, str | None]:
    """(step, algorithm) from the DefaultExperiment annotations: ours first, else the OSP one."""
    step: float | None = None
    algorithm: str | None = None
    osp_step: float | None = None
    de = root.find(_q("ssd", "DefaultExperiment"))
    annotations = None if de is None else de.find(_q("ssd", "Annotations"))
    for ann in annotations if annotations is not None else ():
        kind = ann.get("type")
        if kind == MASTER_ANNOTATION:
            master = ann.find(f"{{{MASTER_NAMESPACE}}}Master")
            if master is None:
                raise SystemSpecError(f"annotation {MASTER_ANNOTATION!r} has no ipoc:Master element")
            step = _float(master.get("stepSize"), f"{MASTER_ANNOTATION} stepSize")
            algorithm = master.get("algorithm")
            if algorithm is not None:
                check_algorithm(algorithm, f"annotation {MASTER_ANNOTATION!r}")
        elif kind == OSP_ANNOTATION:
            fixed = ann.find(f"{{{OSP_NAMESPACE}}}Algorithm/{{{OSP_NAMESPACE}}}FixedStepAlgorithm")
            if fixed is not None:
                osp_step = _float(fixed.get("baseStepSize"), "osp:FixedStepAlgorithm baseStepSize")
    if step is None and osp_step is not None:
        return osp_step, algorithm or "jacobi"
    return step, algorithm


def read_ssp(path: "str | os.PathLike[str]", *, ssd_name: str = SSD_NAME, extract_dir: "str | os.PathLike[str] | None" = None,
             validate: bool = True, allow_outside: bool = False) -> System:
    """Read an SSP system: ``.ssp`` archive, ``.ssd`` file, or a folder holding ``ssd_name``.

    Returns a :class:`System` with one Instance per component (start values from its parameter bindings),
    the connections, and step [s] / stop_time [s] / start_time [s] / algorithm from the DefaultExperiment
    and its annotations. FMUs inside an archive are extracted under ``extract_dir`` (default: a cache
    folder in the temp dir, or ``$IPOC_COSIM_SSP_CACHE``). ``validate`` checks the SSD/SSV files against
    the SSP 1.0 schemas first. A component or parameter file outside the package (a ``file:`` URI, an
    absolute path, a link out of an unpacked folder) is refused unless ``allow_outside`` (docs/security.md).
    The archive is checked against :func:`ipoc_cosim.archives.limits` before any member is read. Raises
    :class:`SystemSpecError` (an InputError) on unreadable or unsupported content.
    """
    path = Path(path)
    package, ssd_path = _open_package(path, ssd_name)
    label = f"{path.name}:{ssd_path}" if package.local is None else str(path)
    root = _parse(package.read(ssd_path), label, validate_ssd if validate else None)
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SystemSpecError(f"{label}: the root element is not ssd:SystemStructureDescription")
    system_el = root.find(_q("ssd", "System"))
    elements = system_el.find(_q("ssd", "Elements"))
    if elements is None or not len(elements):
        raise SystemSpecError(f"{label}: the system has no elements")

    instances: list[Instance] = []
    connectors: dict[str, set[str]] = {}
    cache = Path(extract_dir) if extract_dir is not None else None
    for element in elements:
        if element.tag == _q("ssd", "System"):
            raise SystemSpecError(f"{label}: nested systems are not supported")
        if element.tag != _q("ssd", "Component"):
            raise SystemSpecError(f"{label}: unsupported element {element.tag.split('}')[-1]}")
        name = element.get("name")
        where = f"{label}: component {name!r}"
        if (element.get("type") or FMU_MIME) != FMU_MIME:
            raise SystemSpecError(f"{where}: type {element.get('type')!r} is not an FMU")
        if element.get("implementation", "any") == "ModelExchange":
            raise SystemSpecError(f"{where}: implementation ModelExchange is not supported (co-simulation only)")
        rel, absolute = _relative(element.get("source"), ssd_path, where)
        if absolute is not None:
            fmu: Path = _inside(absolute, package, where, element.get("source"), allow_outside)
        elif package.local is not None:
            fmu = _inside(package.local(rel), package, where, element.get("source"), allow_outside)
        else:
            fmu = _cached_fmu(package.read(rel), PurePosixPath(rel).name, cache)
        conns = element.find(_q("ssd", "Connectors"))
        connectors[name] = {c.get("name") for c in (conns if conns is not None else ())
                            if c.tag == _q("ssd", "Connector")}
        params = _bindings(element, package, ssd_path, where, validate, allow_outside)
        instances.append(Instance(name=name, fmu=fmu, parameters=params))

    connections: list[Connection] = []
    conn_el = system_el.find(_q("ssd", "Connections"))
    for c in conn_el if conn_el is not None else ():
        if c.tag != _q("ssd", "Connection"):
            continue
        start, end = c.get("startElement"), c.get("endElement")
        text = f"{start}.{c.get('startConnector')} -> {end}.{c.get('endConnector')}"
        if start is None or end is None:
            raise SystemSpecError(f"{label}: connection {text!r}: connections to the system's own connectors "
                                  f"are not supported")
        if any(t.tag in (_q("ssc", "LinearTransformation"), _q("ssc", "BooleanMappingTransformation"),
                         _q("ssc", "IntegerMappingTransformation"), _q("ssc", "EnumerationMappingTransformation"))
               for t in c):
            raise SystemSpecError(f"{label}: connection {text!r}: transformations are not supported")
        for inst, conn in ((start, c.get("startConnector")), (end, c.get("endConnector"))):
            if inst not in connectors:
                raise SystemSpecError(f"{label}: connection {text!r}: no component named {inst!r}")
            if conn not in connectors[inst]:
                raise SystemSpecError(f"{label}: connection {text!r}: component {inst!r} declares no connector "
                                      f"{conn!r}")
        connections.append(Connection(start, c.get("startConnector"), end, c.get("endConnector")))

    step, algorithm = _master_settings(root)
    de = root.find(_q("ssd", "DefaultExperiment"))
    start_time = _float(de.get("startTime"), "startTime") if de is not None else None
    stop_time = _float(de.get("stopTime"), "stopTime") if de is not None else None
    return System(instances=tuple(instances), connections=tuple(connections), step=step, stop_time=stop_time,
                  start_time=start_time, algorithm=algorithm)

