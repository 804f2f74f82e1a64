"""Process exit with pythonfmu 0.7 FMU binaries loaded: release their interpreter state first.

A pythonfmu 0.7 binary keeps its interpreter state (``PyState``) in a static ``std::shared_ptr``. When the
process exits, the C++ runtime destroys that static first, and then the library's
``__attribute__((destructor))`` resets the same, already destroyed pointer: it reads and decrements the
freed control block. Depending on the heap layout this is silent or aborts the process after all its work
is done (glibc: "free(): corrupted unsorted chunks", "corrupted double-linked list"). ``dlclose`` cannot
run the two in the safe order: the binary defines GNU unique symbols, so glibc never unloads it.

The binary exports the reset its destructor runs, ``finalizePythonInterpreter``. Called before the C
runtime's exit handlers it drops the static reference (live instances keep their own and free the state
with the last ``fmi2FreeInstance``), and both destructors then find an empty pointer. In a process that
already runs Python the state owns no interpreter, so the call does no more than that. A later
``fmi2Instantiate`` on the same library makes a new state.

:class:`~ipoc_cosim.cosim.fmu.Slave` calls :func:`release` when it closes an instance; importing this
module registers :func:`release_all` with :mod:`atexit` for FMUs other code loaded (fmpy's
``simulate_fmu``, say), since Python's atexit handlers run before the C runtime's.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys
from pathlib import Path

EXPORT = "finalizePythonInterpreter"


def release(dll: ctypes.CDLL) -> bool:
    """Reset a loaded FMU binary's pythonfmu interpreter state; False if it is not a pythonfmu binary."""
    try:
        reset = getattr(dll, EXPORT)
    except AttributeError:
        return False
    reset.restype = None
    reset.argtypes = []
    reset()
    return True


def loaded_libraries() -> list[Path]:
    """Shared objects mapped into this process (Linux: /proc/self/maps; elsewhere an empty list)."""
    maps = Path("/proc/self/maps")
    if not sys.platform.startswith("linux") or not maps.is_file():
        return []
    seen: dict[str, None] = {}
    for line in maps.read_text().splitlines():
        parts = line.split(maxsplit=5)
        if len(parts) == 6 and parts[5].startswith("/"):
            # a deleted file (fmpy removes its extraction folder) is still known to the loader by name
            name = parts[5].removesuffix(" (deleted)")
            if ".so" in Path(name).name:
                seen.setdefault(name, None)
    return [Path(p) for p in seen]


def release_all() -> int:
    """:func:`release` every loaded library that exports ``finalizePythonInterpreter``; how many."""
    count = 0
    for path in loaded_libraries():
        try:  # RTLD_NOLOAD: a handle to a library already loaded, never a new load
            dll = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue  # not a library the loader knows by this name
        if hasattr(dll, EXPORT) and hasattr(dll, "fmi2Instantiate"):
            count += release(dll)
    return count


atexit.register(release_all)
