"""Reproducible FMU archives and content GUIDs.

:func:`write_zip` writes the same bytes for the same files (sorted names, fixed timestamp, fixed modes,
deflate), atomically; :func:`content_guid` derives an FMU's GUID from its content, so the same design gives
the same FMU.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Mapping

__all__ = ["write_zip", "content_guid", "ZIP_DATE_TIME"]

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
            raise ValueError(f"archive name {name!r} must be a relative file path with '/' separators")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, part = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w") as zf:
            for name in sorted(files):
                info = zipfile.ZipInfo(name, date_time=ZIP_DATE_TIME)
                info.external_attr = _mode(name) << 16
                info.create_system = 3  # unix, so the modes are read back
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, files[name], compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
        os.chmod(part, 0o644)  # mkstemp makes 0600
        os.replace(part, path)
    except BaseException:
        Path(part).unlink(missing_ok=True)
        raise
    return path
