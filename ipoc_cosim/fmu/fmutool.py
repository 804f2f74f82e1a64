"""fmu-manipulation-toolbox's checks of an FMU (``fmutool -input X.fmu -check``), in-process through its Python API
or through its console script, as one-line problems."""
from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from ..archives import ArchiveError, check_archive

__all__ = ["fmutool_check"]


def fmutool_check(path: "str | os.PathLike[str]", *, cli: bool = False) -> list[str]:
    """Errors reported by fmu-manipulation-toolbox's checks (``fmutool -input X.fmu -check``); [] if none.

    By default runs the same checkers in-process through its Python API (collecting ERROR log records);
    ``cli=True`` runs the ``fmutool`` console script instead and also reports a non-zero exit code.
    """
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    try:
        with zipfile.ZipFile(path) as zf:
            check_archive(zf, str(path))  # fmu-manipulation-toolbox extracts the whole archive
    except ArchiveError as exc:
        return [f"fmutool: not run: {exc}"]
    except zipfile.BadZipFile:
        pass  # fmutool reports it in its own words
    if cli:
        return _fmutool_cli(path)
    try:
        from fmu_manipulation_toolbox.checker import get_checkers
        from fmu_manipulation_toolbox.operations import FMU, FMUError, OperationError
    except ImportError as exc:
        return [f"fmu-manipulation-toolbox is not installed: {exc}"]

    class _Collect(logging.Handler):
        def __init__(self) -> None:
            super().__init__(level=logging.ERROR)
            self.messages: list[str] = []

        def emit(self, record: logging.LogRecord) -> None:
            self.messages.append(record.getMessage())

    logger = logging.getLogger("fmu_manipulation_toolbox")
    handler = _Collect()
    logger.addHandler(handler)
    old_propagate = logger.propagate
    logger.propagate = False
    try:
        with FMU(str(path)) as fmu:
            for checker in get_checkers():
                fmu.apply_operation(checker(), None)
    except (FMUError, OperationError) as exc:
        handler.messages.append(f"fmutool: {getattr(exc, 'reason', exc)}")
    finally:
        logger.removeHandler(handler)
        logger.propagate = old_propagate
    return [f"fmutool: {m}" if not m.startswith("fmutool: ") else m for m in handler.messages]


def _fmutool_cli(path: Path) -> list[str]:
    exe = Path(sys.executable).with_name("fmutool")
    cmd = [str(exe)] if exe.exists() else ([shutil.which("fmutool")] if shutil.which("fmutool") else None)
    if cmd is None:
        return ["fmutool console script not found"]
    proc = subprocess.run(cmd + ["-input", str(path), "-check"], capture_output=True, text=True, timeout=120)
    strip = re.compile(r"\x1b\[[0-9;]*m")
    lines = [strip.sub("", ln).strip() for ln in (proc.stdout + proc.stderr).splitlines()]
    problems = [f"fmutool: {ln}" for ln in lines if ln.startswith(("ERROR", "CRITICAL", "FATAL"))]
    if proc.returncode != 0:
        problems.append(f"fmutool exited with code {proc.returncode}")
    return problems
