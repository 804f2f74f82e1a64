"""What goes into an FMU archive, and how: reproducible zips, content GUIDs, the shipped FMU sources and the
kernels and support module a pythonfmu FMU carries.

:func:`write_zip` writes the same bytes for the same files (sorted names, fixed timestamp, fixed modes,
deflate), atomically; :func:`content_guid` derives an FMU's GUID from its content, so the same design gives
the same FMU. :func:`fmu_source` reads a file of ``fmu_src/`` from the installed package
(``ipoc_cosim._fmu_src``, with :mod:`importlib.resources`: editable installs and wheels alike).
:func:`kernel_package` copies ``plant.py``, ``memberships.py`` and ``pdc.py`` of this package into a private
package ``_ipoc_kernels_<8 hex of their SHA-256>`` and :func:`support_module` names the slaves' runtime
``_ipoc_fmu_support_<8 hex>`` (same content, same name: FMUs built from the same files share them safely in
one process; different versions never collide; the host's ``ipoc_cosim`` is never used by an FMU).
"""
from __future__ import annotations

import ast
import hashlib
import os
import uuid
import zipfile
from pathlib import Path
from typing import BinaryIO, Iterable, Mapping

from ..atomic import atomic_write
from ..errors import FmuBuildError, InputError

__all__ = ["write_zip", "content_guid", "pythonfmu_guid", "native_guid", "guid_of_archive", "PLACEHOLDER_GUID",
           "ZIP_DATE_TIME", "kernel_package", "support_module", "fmu_source",
           "kernel_digest", "check_imports", "check_kernel_imports", "KERNEL_FILES", "KERNEL_PREFIX", "SUPPORT_PREFIX",
           "SUPPORT_ALLOWED_IMPORTS"]

#: Timestamp of every archive entry (the earliest a zip file can hold).
ZIP_DATE_TIME = (1980, 1, 1, 0, 0, 0)
_FILE_MODE = 0o100644  # regular file, rw-r--r--
_EXEC_MODE = 0o100755  # shared libraries and executables


def content_guid(*parts: bytes) -> str:
    """``"{uuid}"`` from the SHA-256 of ``parts`` (each length-prefixed, so the split matters), formatted as
    an RFC 9562 version-8 (custom) UUID."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(len(part).to_bytes(8, "big"))
        digest.update(part)
    n = int.from_bytes(digest.digest()[:16], "big")
    n = (n & ~(0xF << 76)) | (0x8 << 76)      # version 8
    n = (n & ~(0x3 << 62)) | (0x2 << 62)      # RFC variant
    return "{" + str(uuid.UUID(int=n)) + "}"


#: The GUID written while an FMU's content GUID is computed (the real one is derived from everything else).
PLACEHOLDER_GUID = "{00000000-0000-0000-0000-000000000000}"
_NATIVE_GUID_TAG = b"ipoc_cosim native FMU 1"


def pythonfmu_guid(description: bytes, files: Mapping[str, bytes]) -> str:
    """A pythonfmu FMU's GUID: :func:`content_guid` of its modelDescription.xml written with
    :data:`PLACEHOLDER_GUID` and every other archive entry (name and content, sorted by name)."""
    return content_guid(description, *(name.encode() + b"\0" + data for name, data in sorted(files.items())))


def native_guid(description: bytes, sources: Mapping[str, bytes]) -> str:
    """A native FMU's GUID: :func:`content_guid` of a tag, its modelDescription.xml and its ``sources/`` files
    (names relative to ``sources/``, sorted), all written with :data:`PLACEHOLDER_GUID`: what the binary is
    built from."""
    return content_guid(_NATIVE_GUID_TAG, description,
                        *(name.encode() + b"\0" + sources[name] for name in sorted(sources)))


def guid_of_archive(files: Mapping[str, bytes]) -> str | None:
    """The GUID an FMU built here with these entries (archive name -> bytes) must declare, recomputed from its
    content as the builder computed it (:func:`pythonfmu_guid`, :func:`native_guid`), or None for an archive
    that is neither backend's. The declared GUID is replaced by the placeholder wherever it occurs."""
    import re

    md = files.get("modelDescription.xml")
    if md is None:
        return None
    m = re.search(rb'\s(?:guid|instantiationToken)="(\{[0-9a-fA-F-]{36}\})"', md)  # FMI 2.0 | FMI 3.0
    if m is None:
        return None
    guid, placeholder = m.group(1), PLACEHOLDER_GUID.encode()
    description = md.replace(guid, placeholder)
    if "resources/slavemodule.txt" in files:
        return pythonfmu_guid(description, {n: d for n, d in files.items() if n != "modelDescription.xml"})
    if "sources/config.h" in files:
        return native_guid(description, {n.removeprefix("sources/"): d.replace(guid, placeholder)
                                         for n, d in files.items() if n.startswith("sources/")})
    return None


def _mode(name: str) -> int:
    return _EXEC_MODE if name.startswith("binaries/") else _FILE_MODE


def write_zip(path: "str | os.PathLike[str]", files: Mapping[str, bytes]) -> Path:
    """Write ``files`` (archive name -> content) to the zip ``path``, reproducibly and atomically; returns the path.

    Entries are sorted by name, dated 1980-01-01 00:00, mode 644 (755 under ``binaries/``), deflated; no
    directory entries. The archive is written to a temporary file beside ``path`` and renamed into place.
    """
    path = Path(path)
    for name in files:
        if not name or name.startswith("/") or "\\" in name or name.endswith("/") or ".." in name.split("/"):
            raise InputError(f"archive name {name!r} must be a relative file path with '/' separators")

    def write(fh: BinaryIO) -> None:
        with zipfile.ZipFile(fh, "w") as zf:
            for name in sorted(files):
                info = zipfile.ZipInfo(name, date_time=ZIP_DATE_TIME)
                info.external_attr = _mode(name) << 16
                info.create_system = 3  # unix, so the modes are read back
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, files[name], compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)

    return atomic_write(path, write, mode=0o644)  # a fixed mode: the build is reproducible


# ---- what a pythonfmu FMU carries in resources/ -------------------------------------------------------
#: The scalar kernels the slaves compute with, copied from this package.
KERNEL_FILES: tuple[str, ...] = ("plant.py", "memberships.py", "pdc.py", "fuzzy_lyapunov.py")
KERNEL_PREFIX = "_ipoc_kernels_"
SUPPORT_FILE = "_fmu_support.py"
SUPPORT_PREFIX = "_ipoc_fmu_support_"
_KERNEL_INIT = ('"""Private copy of ipoc_cosim\'s scalar kernels (plant.py, memberships.py, pdc.py, '
                'fuzzy_lyapunov.py) bundled in an '
                'FMU.\n\nThe package name carries a hash of the four files: it never collides with another '
                'version."""\n')
_KERNEL_ALLOWED_IMPORTS = frozenset({"__future__", "math", "numpy"})
#: The support module talks to pythonfmu and the interpreter (reference counts): standard library and pythonfmu.
SUPPORT_ALLOWED_IMPORTS = frozenset({"__future__", "ctypes", "importlib", "json", "math", "os", "sys", "types",
                                     "typing", "xml", "pythonfmu"})


def kernel_digest(files: Mapping[str, bytes]) -> str:
    """The 8 hex digits naming a kernel package: SHA-256 over the kernel files' names and contents."""
    digest = hashlib.sha256()
    for name in KERNEL_FILES:
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    return digest.hexdigest()[:8]


def kernel_package() -> tuple[str, dict[str, bytes]]:
    """The private kernel package: its name ``_ipoc_kernels_<8 hex>`` and files (name -> bytes).

    The hash covers the four kernel files (name and content); the package's ``__init__.py`` is constant.
    Raises :class:`FmuBuildError` if a kernel imports anything but math, numpy or its sibling kernels.
    """
    from importlib.resources import files as package_files

    root = package_files("ipoc_cosim")
    out: dict[str, bytes] = {}
    for name in KERNEL_FILES:
        data = root.joinpath(name).read_bytes()
        check_kernel_imports(name, data)
        out[name] = data
    name = KERNEL_PREFIX + kernel_digest(out)
    out["__init__.py"] = _KERNEL_INIT.encode()
    return name, out


def support_module() -> tuple[str, bytes]:
    """The pythonfmu slaves' support module: its name ``_ipoc_fmu_support_<8 hex of its SHA-256>`` and content.

    Raises :class:`FmuBuildError` if it imports anything but the standard modules it needs and pythonfmu.
    """
    data = fmu_source("python", SUPPORT_FILE)
    check_imports(SUPPORT_FILE, data, SUPPORT_ALLOWED_IMPORTS, (),
                  "the FMU support module may import only " + ", ".join(sorted(SUPPORT_ALLOWED_IMPORTS)))
    return f"{SUPPORT_PREFIX}{hashlib.sha256(data).hexdigest()[:8]}", data


def fmu_source(*parts: str) -> bytes:
    """The bytes of the shipped FMU source ``fmu_src/<parts...>`` (installed as ``ipoc_cosim._fmu_src``)."""
    from importlib.resources import files as package_files

    try:
        resource = package_files("ipoc_cosim._fmu_src").joinpath(*parts)
        return resource.read_bytes()
    except (ModuleNotFoundError, FileNotFoundError, OSError) as exc:
        raise FmuBuildError(f"FMU source fmu_src/{'/'.join(parts)} not found in the installed package "
                            f"ipoc_cosim._fmu_src ({exc}); reinstall ipoc-cosim") from None


def check_kernel_imports(name: str, data: bytes) -> None:
    """Raise FmuBuildError if the kernel ``name`` imports anything but math, numpy or its sibling kernels."""
    check_imports(name, data, _KERNEL_ALLOWED_IMPORTS, [Path(n).stem for n in KERNEL_FILES],
                  f"the FMU kernels may import only math, numpy and each other ({', '.join(KERNEL_FILES)})")


def check_imports(name: str, data: bytes, allowed: Iterable[str], siblings: Iterable[str], rule: str) -> None:
    """Raise FmuBuildError if ``data`` (Python source) imports a top-level module outside ``allowed``, or
    a relative one other than ``from .<sibling> import``."""
    allowed, siblings = frozenset(allowed), frozenset(siblings)
    for node in ast.walk(ast.parse(data, filename=name)):
        if isinstance(node, ast.Import):
            bad = [m for m in (a.name.split(".")[0] for a in node.names) if m not in allowed]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                ok = node.level == 1 and (node.module or "") in siblings
                bad = [] if ok else [f"{'.' * node.level}{node.module or ''}"]
            else:
                bad = [] if (node.module or "").split(".")[0] in allowed else [node.module or ""]
        else:
            continue
        if bad:
            raise FmuBuildError(f"{name} imports {', '.join(bad)}: {rule}")
