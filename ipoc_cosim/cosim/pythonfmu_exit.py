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

:class:`~ipoc_cosim.cosim.binding.Slave` calls :func:`release` when it closes an instance; importing this
module registers :func:`release_all` with :mod:`atexit` for FMUs other code loaded (fmpy's
``simulate_fmu``, say), since Python's atexit handlers run before the C runtime's. Only pythonfmu binaries
are touched (:func:`is_pythonfmu_binary`).
"""
from __future__ import annotations

import atexit
import ctypes
import os
from typing import Any

EXPORT = "finalizePythonInterpreter"


#: pythonfmu::createInstance(pythonfmu::fmu_data), exported by pythonfmu 0.7's binary: tells it from any other
#: library that happens to export a function of the generic name above (e.g. one that calls Py_Finalize).
MARKER = "_ZN9pythonfmu14createInstanceENS_8fmu_dataE"


def is_pythonfmu_binary(dll: ctypes.CDLL) -> bool:
    """Whether a loaded library is a pythonfmu 0.7 FMU binary (exports fmi2Instantiate, the reset, the marker)."""
    return all(hasattr(dll, name) for name in ("fmi2Instantiate", EXPORT, MARKER))


def release(dll: ctypes.CDLL) -> bool:
    """Reset a loaded FMU binary's pythonfmu interpreter state; False (and nothing called) if it is not one."""
    if not is_pythonfmu_binary(dll):
        return False
    reset = getattr(dll, EXPORT)
    reset.restype = None
    reset.argtypes = []
    reset()
    return True


class _DlPhdrInfo(ctypes.Structure):
    _fields_ = [("dlpi_addr", ctypes.c_void_p), ("dlpi_name", ctypes.c_char_p)]  # the leading fields only


_PHDR_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(_DlPhdrInfo), ctypes.c_size_t, ctypes.c_void_p)


def loaded_libraries() -> list[str]:
    """The shared objects loaded in this process, by the names the dynamic loader knows them under
    (``dl_iterate_phdr``; what ``dlopen(name, RTLD_NOLOAD)`` matches, even once the file is deleted or was
    reached through a symlink). An empty list where the C library has no ``dl_iterate_phdr``."""
    try:
        iterate = ctypes.CDLL(None).dl_iterate_phdr
    except (OSError, AttributeError):
        return []
    names: list[str] = []

    def collect(info: Any, _size: int, _data: Any) -> int:
        name = info.contents.dlpi_name
        if name:
            names.append(os.fsdecode(name))
        return 0

    callback = _PHDR_CALLBACK(collect)  # kept alive for the call
    iterate.argtypes = [_PHDR_CALLBACK, ctypes.c_void_p]
    iterate.restype = ctypes.c_int
    iterate(callback, None)
    return list(dict.fromkeys(names))


def release_all() -> int:
    """:func:`release` every loaded pythonfmu binary; how many."""
    count = 0
    for name in loaded_libraries():
        try:  # RTLD_NOLOAD: a handle to a library already loaded, never a new load
            dll = ctypes.CDLL(name, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        count += release(dll)
    return count


atexit.register(release_all)
