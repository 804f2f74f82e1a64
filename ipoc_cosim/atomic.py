"""Atomic file writes (temp file in the destination folder, fsync, rename): a reader never sees half a file;
and checks of output paths (a file, a folder) that commands run before any work.

Standard library only, so every layer (design core, master, CLI) can use it.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable, Iterable

from .errors import InputError

__all__ = ["INPUT_FOLDER_FILES", "PathLike", "atomic_write", "atomic_write_text", "check_output_dir",
           "check_output_file", "check_spares_inputs", "input_files", "same_file"]

PathLike = "str | os.PathLike[str]"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: "str | os.PathLike[str]", write: Callable[[BinaryIO], None], *,
                 mode: int | None = None) -> Path:
    """``write(fileobj)`` fills a temp file that then replaces ``path``; the temp file is removed on error.

    The result gets ``mode``, by default the usual permissions (0666 minus the umask), not mkstemp's 0600.
    Every atomic replacement in the package goes through here (FMU zips, logs, JSON, the libcosim worker's
    reply).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o666 & ~_umask() if mode is None else mode)
        os.replace(tmp_name, path)
    except BaseException as exc:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            # a full disk or quota says "[Errno 28] No space left on device" without a name: add the file's
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    _fsync_dir(folder)
    return path


def atomic_write_text(path: "str | os.PathLike[str]", text: str) -> Path:
    """Atomically write UTF-8 text to ``path``."""
    return atomic_write(path, lambda handle: handle.write(text.encode("utf-8")))


def _fsync_dir(folder: Path) -> None:
    """Best-effort fsync of a directory so the rename itself is durable."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ---- checking output paths before any work ----------------------------------------------------------

def _check_creatable(folder: Path, what: str, path: Path) -> None:
    """``folder`` exists as a writable folder, or its nearest existing ancestor is one (so it can be made)."""
    existing = Path(os.path.abspath(folder))
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{what} {path}: cannot create its folder, {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path}: folder {existing} is not writable")


def _named(path: "str | os.PathLike[str]", what: str) -> Path:
    """``Path(path)``, or the one-line ``InputError`` naming ``what`` for an empty (or blank) path."""
    if not str(path).strip():
        raise InputError(f"{what}: empty path")
    return Path(path)


def check_output_file(path: "str | os.PathLike[str]", what: str) -> Path:
    """Check that ``path`` can be written as a file (not a folder; its folder exists or can be created).

    ``what`` names the option in the one-line ``InputError`` (e.g. ``"--csv"``); returns ``Path(path)``.
    Nothing is created.
    """
    p = _named(path, what)
    if p.is_dir():
        raise InputError(f"{what} {p}: is a folder, expected a file name")
    _check_creatable(p.parent if str(p.parent) else Path("."), what, p)
    return p


def check_output_dir(path: "str | os.PathLike[str]", what: str) -> Path:
    """Check that ``path`` can be used as an output folder (an existing folder, or creatable; not a file).

    ``what`` names the option in the one-line ``InputError`` (e.g. ``"--out"``); returns ``Path(path)``.
    Nothing is created.
    """
    p = _named(path, what)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {p}: exists and is not a folder")
    _check_creatable(p, what, p)
    return p


# ---- an output must never be one of the inputs -----------------------------------------------------

def same_file(a: "str | os.PathLike[str]", b: "str | os.PathLike[str]") -> bool:
    """Whether two paths name the same file: equal once resolved (symlinks, ``..``), or the same inode (a hard
    link). A path that does not exist is only compared by its resolved name."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.resolve() == pb.resolve():
            return True
        return pa.exists() and pb.exists() and os.path.samefile(pa, pb)
    except (OSError, RuntimeError):  # a symlink loop, a path too long: not the same as anything we can read
        return False


#: How many files of an input folder :func:`input_files` lists at most (an SSP folder holds a handful).
INPUT_FOLDER_FILES = 10_000


def input_files(paths: "Iterable[str | os.PathLike[str]]", what: str = "an input file") -> list[tuple[Path, str]]:
    """``(path, description)`` of every input file among ``paths``; a folder (an unpacked SSP) stands for every
    file under it (at most :data:`INPUT_FOLDER_FILES`)."""
    out: list[tuple[Path, str]] = []
    for p in map(Path, paths):
        if p.is_dir():
            for k, f in enumerate(q for q in p.rglob("*") if q.is_file()):
                if k >= INPUT_FOLDER_FILES:
                    break
                out.append((f, f"{what} (in {p})"))
        else:
            out.append((p, what))
    return out


def check_spares_inputs(outputs: "Iterable[tuple[str | os.PathLike[str], str]]",
                        inputs: "Iterable[tuple[str | os.PathLike[str], str]]") -> None:
    """Refuse, before any work, an output file that is one of the inputs (docs/security.md).

    ``outputs``: ``(path, option)`` of every file the command may write (``("sys.json", "--csv")``, its
    ``.partial`` sibling too); ``inputs``: ``(path, what it is)`` of every file it reads (``("sys.json", "the
    system file")``). Compared by :func:`same_file`. Raises a one-line InputError naming both; every command
    and the API's writers (``simulate(csv=…)``, ``export_ssp``) go through here.
    """
    ins = [(Path(p), what) for p, what in inputs]
    for out, option in outputs:
        for inp, what in ins:
            if same_file(out, inp):
                raise InputError(f"{option} {out}: is {what} ({inp}), which this command reads; writing it would "
                                 f"replace it: choose another output")
