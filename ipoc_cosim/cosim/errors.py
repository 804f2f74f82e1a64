"""Exceptions raised by the co-simulation master."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from ..errors import InputError, RunError

if TYPE_CHECKING:  # pragma: no cover - import for type hints only
    from .recorder import CosimResult


class SystemSpecError(InputError):
    """An invalid system description, FMU, or simulation argument (one-line message)."""


class CosimError(RunError):
    """A co-simulation that started but stopped early.

    Attributes:
        instance: name of the failing instance, or None (e.g. interrupted by the user).
        time: communication point [s] at which the failure happened.
        status: what failed, e.g. "fmi2DoStep returned fmi2Discard".
        fmu_log: the failing instance's log messages of this run (at most LOG_KEEP of them, oldest first).
        result: the partial CosimResult (status "stopped"), or None if no run was started.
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
        result: CosimResult | None = None,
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
