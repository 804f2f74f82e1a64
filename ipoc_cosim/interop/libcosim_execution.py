"""One libcosim execution (:class:`LibcosimRun`: a libcosimpy execution, the slaves and observers kept
alive with it, its variables), libcosim's enum values, time in nanoseconds, the log level and the error
type. The libcosimpy work-arounds it uses are in :mod:`ipoc_cosim._compat.libcosimpy`."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._compat import libcosimpy
from .._compat.libcosimpy import last_error, libcosimc
from ..checks import finite, positive
from ..errors import RunError, SystemSpecError

__all__ = ["BOOLEAN", "CONSTANT", "INPUT", "INTEGER", "NS_PER_S", "OUTPUT", "PARAMETER", "REAL", "STRING",
           "CosimVar", "LibcosimError", "LibcosimRun", "ns_step", "ns_time", "set_log_level"]

NS_PER_S = 1_000_000_000
REAL, INTEGER, STRING, BOOLEAN = 0, 1, 2, 3          # cosim_variable_type
INPUT, PARAMETER, OUTPUT = 0, 1, 2                     # cosim_variable_causality
CONSTANT = 0                                             # cosim_variable_variability
_LOG_LEVELS = {"trace": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


class LibcosimError(RunError):
    """libcosim could not load, connect or run the system (message from libcosim's last error)."""


@dataclass(frozen=True)
class CosimVar:
    name: str
    vr: int
    type: int
    causality: int
    variability: int


class LibcosimRun:
    """A libcosimpy execution plus what we need to observe and read it."""

    def __init__(self, execution_ptr: int | None, what: str) -> None:
        if not execution_ptr:
            raise LibcosimError(f"libcosim could not create the execution for {what}: {last_error()}")
        self.execution = libcosimpy.wrap_execution(execution_ptr)
        self.keep: list[Any] = []        # local slaves and observers, released after the execution
        self.failed = False              # the run stopped on an error: see close()

    def index(self, name: str) -> int:
        for info in self.execution.slave_infos():
            if info.name.decode() == name:
                return int(info.index)
        raise LibcosimError(f"libcosim has no simulator named {name!r}")

    def variables(self, index: int) -> dict[str, CosimVar]:
        return {v.name.decode(): CosimVar(v.name.decode(), int(v.reference), int(v.type), int(v.causality),
                                      int(v.variability)) for v in self.execution.slave_variables(index)}

    def close(self) -> None:
        """Destroy the execution, then the observers (a file observer closes its CSV files when both are
        gone), then drop the slaves. Explicit, as bound methods elsewhere may still hold the wrappers.

        After a failed run the execution is deliberately *not* destroyed (it is leaked, with its FMU
        instances and worker threads, until the process ends): destroying it makes libcosim call
        fmi2Terminate/fmi2FreeInstance on the instance that failed, which corrupts the heap of the process
        with pythonfmu 0.7 FMUs (they report every Python exception as fmi2Fatal, after which FMI 2.0 allows
        no further call)."""
        libcosimpy.release(self.execution, self.keep, destroy_execution=not self.failed)
        self.execution = None
        self.keep.clear()


def set_log_level(level: str) -> None:
    """libcosim's console log level (a global setting of the library)."""
    if level not in _LOG_LEVELS:
        raise SystemSpecError(f"log_level must be one of {', '.join(_LOG_LEVELS)}, got {level!r}")
    libcosimc().cosim_log_set_output_level(_LOG_LEVELS[level])


def ns_step(step: float) -> int:
    step = positive(step, "step", "s", error=SystemSpecError)
    ns = round(step * NS_PER_S)
    if ns < 1 or abs(ns - step * NS_PER_S) > 1e-3:
        raise SystemSpecError(f"libcosim counts time in nanoseconds: step {step!r} s is not a whole number of ns")
    return ns


def ns_time(t: float, what: str) -> int:
    return round(finite(t, what, "s", error=SystemSpecError) * NS_PER_S)
