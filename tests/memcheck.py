"""Valgrind memcheck for the exit-time tests: run a command under it, pick out errors raised while exiting."""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest


def valgrind() -> str:
    """The valgrind executable, or skip the test."""
    exe = shutil.which("valgrind")
    if exe is None:
        pytest.skip("valgrind is not installed")
    return exe


def run(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    """``args`` under memcheck (quiet: only errors on stderr), text output captured."""
    return subprocess.run([valgrind(), "--quiet", *args], capture_output=True, text=True, timeout=600, **kwargs)


def exit_time_errors(report: str) -> list[str]:
    """Memcheck's invalid-access records (read, write, free) raised while the process exits.

    Errors elsewhere (the loader's own false positives, CPython's small-object allocator) are not asked about.
    """
    records = re.split(r"\n==\d+== \n", report)
    return [r for r in records if re.search(r"== (Invalid (read|write|free)|Mismatched free)", r)
            and re.search(r"__run_exit_handlers|_dl_fini|__cxa_finalize", r)]
