"""The project's exceptions: two roots, and the family every layer raises under them (one module, as
python-control's ``exception.py``).

* :class:`InputError` (a ``ValueError``): the request itself is wrong — a bad argument, file, system
  description or command line. The message is one line naming what is wrong and what is allowed; the CLI
  exits with code 2. Under it: :class:`SystemSpecError` (the master's input: a system, an FMU, a simulation
  argument).
* :class:`RunError` (a ``RuntimeError``): a valid request that failed while it ran — an infeasible LMI, an
  FMU that returned an error, a tool that could not build or load. The CLI exits with code 1. Under it:
  :class:`CosimError` (a co-simulation that stopped early; :class:`CosimInterrupted` when the user stopped it,
  also a ``KeyboardInterrupt``) and :class:`FmuBuildError` (an FMU that could not be built).

Every exception class the package defines derives from one of the two roots (or, for an interrupt, from
``KeyboardInterrupt``). The package raises Python's own exceptions only where they are the Python contract
(:data:`PYTHON_CONTRACT`, checked on the source by tests/test_error_family.py): ``TypeError`` for a call with an
unknown keyword or an argument of the wrong type (a bug in the calling code, as Python itself reports it),
``KeyError`` / ``IndexError`` for a lookup by name in a mapping-like object or a write past a preallocated
buffer, ``AttributeError`` from a module's ``__getattr__``, ``OSError`` from the file system. The CLI maps an
``OSError`` to exit code 1 and any other exception to exit code 1 as an internal error.

Interrupts (Ctrl-C) stay ``KeyboardInterrupt`` subclasses. :func:`one_line` is how any message is shown
on one line. This module imports nothing of the package, so any layer may import it.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["CosimError", "CosimInterrupted", "FmuBuildError", "InputError", "PYTHON_CONTRACT", "RunError",
           "SystemSpecError", "one_line"]

#: Python's exceptions the package raises itself, each where Python's own contract asks for it (see above).
PYTHON_CONTRACT: tuple[type[Exception], ...] = (TypeError, KeyError, IndexError, AttributeError, OSError)


class InputError(ValueError):
    """The input is invalid (one-line message naming the field, the value and what is allowed)."""


class RunError(RuntimeError):
    """A valid request that failed while running (solver, FMU, build or external tool)."""


class SystemSpecError(InputError):
    """An invalid system description, FMU, or simulation argument of the master (one-line message)."""


class CosimError(RunError):
    """A co-simulation that started but stopped early.

    Attributes:
        instance: name of the failing instance, or None (e.g. interrupted by the user).
        time: communication point [s] at which the failure happened.
        status: what failed, e.g. "fmi2DoStep returned fmi2Discard".
        fmu_log: the failing instance's log messages of this run (at most LOG_KEEP of them, oldest first).
        result: the partial :class:`~ipoc_cosim.cosim.recorder.CosimResult` (status "stopped"), or None if no
            run was started.
        saved: path → rows of the ``*.partial.*`` files the stopped run's rows were written to.
        signum: for an interrupt, the signal number (SIGINT 2, SIGTERM 15).
    """

    def __init__(
        self,
        message: str,
        *,
        instance: str | None,
        time: float,
        status: str,
        fmu_log: Sequence[str] = (),
        result: Any = None,  # a CosimResult or None (not imported: this module imports nothing of the package)
        signum: int = 0,
    ) -> None:
        super().__init__(message)
        self.signum = signum  # for an interrupt: the signal (2 SIGINT, 15 SIGTERM)
        self.saved: dict[str, int] = {}  # files holding the rows so far (path → rows)
        self.instance = instance
        self.time = time
        self.status = status
        self.fmu_log = list(fmu_log)
        self.result = result


class CosimInterrupted(CosimError, KeyboardInterrupt):
    """The run was interrupted (Ctrl-C, or SIGTERM handled as one); also catchable as KeyboardInterrupt."""


class FmuBuildError(RunError):
    """An FMU build could not be completed or produced an FMU that fails validation."""


def one_line(text: object, limit: int | None = None, *, typed: bool = False) -> str:
    """``text`` (a message or an exception's ``str``) on one line: its non-blank lines, stripped, joined
    with " | "; cut to ``limit`` characters (the last one "…") if given. "" for a blank text.

    ``typed``: prefix an exception's class name, ``"ModuleNotFoundError: No module named 'x'"`` (the name
    alone for an exception without a message), for a report that must say what kind of failure it was."""
    line = " | ".join(part.strip() for part in str(text).splitlines() if part.strip())
    if typed and isinstance(text, BaseException):
        line = f"{type(text).__name__}: {line}" if line else type(text).__name__
    return line if limit is None or len(line) <= limit else line[: limit - 1] + "…"
