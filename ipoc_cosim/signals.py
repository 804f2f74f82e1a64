"""The process's signal policy, in one place: SIGTERM (a job scheduler, ``timeout``) is handled like Ctrl-C.

* Inside :func:`terminate_as_interrupt` (the CLI's ``main``), SIGTERM raises :class:`Terminated`, a
  KeyboardInterrupt, so every ``except KeyboardInterrupt``/``finally`` that cleans up after Ctrl-C (rows so
  far written, extracted FMU folders removed) runs for SIGTERM too.
* :func:`sigint_watch` (the master's run) records SIGINT and SIGTERM while FMU code runs: a pythonfmu FMU
  catches the KeyboardInterrupt and fails the call instead, and the record tells an interrupt from an FMU
  failure.
* :func:`sigint_deferred` holds a Ctrl-C (or SIGTERM) that arrives while a block runs (a journal write) and delivers it
  after; :func:`sigint_ignored` ignores it while a block runs (spawning a local cluster's workers, which
  inherit the disposition); :func:`ignore_sigint` is for processes that are the main process's to stop (the
  sweep's Dask workers).
* :func:`exit_code` gives the shell's convention, 128 + signal number: 130 for SIGINT, 143 for SIGTERM.

Standard library only, so every layer may import it.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["EXIT_SIGINT", "EXIT_SIGTERM", "Terminated", "WATCHED", "describe", "exit_code", "ignore_sigint",
           "sigint_deferred", "sigint_ignored", "sigint_watch", "signal_of", "terminate_as_interrupt"]

EXIT_SIGINT = 128 + signal.SIGINT    # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (raised by the handler :func:`terminate_as_interrupt` installs)."""

    signum = signal.SIGTERM


def signal_of(exc: BaseException) -> int:
    """The signal behind an interrupt: SIGTERM for :class:`Terminated` (or an exception carrying
    ``signum``), else SIGINT."""
    return int(getattr(exc, "signum", signal.SIGINT) or signal.SIGINT)


def exit_code(exc: BaseException) -> int:
    """128 + the signal number of an interrupt (130 Ctrl-C, 143 SIGTERM)."""
    return 128 + signal_of(exc)


def describe(signum: int) -> str:
    """'interrupted (Ctrl-C)' or 'terminated (SIGTERM)'."""
    return "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted (Ctrl-C)"


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated()


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` while the block runs (main thread only; elsewhere a plain block)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


#: The signals :func:`sigint_watch` records.
WATCHED = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def sigint_watch() -> Iterator[list[int]]:
    """Record every watched signal while the block runs (the list it yields, signal numbers), then call the
    previous handler as usual. Needed in the main thread, where a Ctrl-C raises KeyboardInterrupt inside
    whatever Python code runs, e.g. a pythonfmu FMU's, which catches it and fails the step instead (fmi2Fatal).
    A signal without a Python handler (SIG_DFL, SIG_IGN: Dask workers ignore SIGINT) is not watched; outside
    the main thread the block is plain (the list stays empty)."""
    pressed: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pressed
        return
    olds = {s: signal.getsignal(s) for s in WATCHED}
    olds = {s: h for s, h in olds.items() if callable(h)}

    def handler(signum: int, frame: Any) -> None:
        pressed.append(signum)
        olds[signum](signum, frame)

    for s in olds:
        signal.signal(s, handler)
    try:
        yield pressed
    finally:
        for s, h in olds.items():
            signal.signal(s, h)


def _python_handler() -> Any:
    """The SIGINT handler if this is the main thread and it is a Python callable, else None."""
    if threading.current_thread() is not threading.main_thread():
        return None
    old = signal.getsignal(signal.SIGINT)
    return old if callable(old) else None


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a SIGINT (Ctrl-C) or SIGTERM that arrives while the block runs and deliver it to the previous
    handler when the block ends. A plain block outside the main thread; a signal without a Python handler
    is left alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in WATCHED}
    old = {s: h for s, h in old.items() if callable(h)}
    held: list[tuple[int, Any]] = []
    for s in old:
        signal.signal(s, lambda signum, frame: held.append((signum, frame)))
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if held:
            old[held[0][0]](*held[0])


@contextlib.contextmanager
def sigint_ignored() -> Iterator[bool]:
    """SIGINT ignored while the block runs (processes started in it inherit that), restored after; yields
    True. A plain block yielding False outside the main thread or when SIGINT has no Python handler."""
    old = _python_handler()
    if old is None:
        yield False
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield True
    finally:
        signal.signal(signal.SIGINT, old)


def ignore_sigint() -> bool:
    """Set SIGINT to SIG_IGN for the rest of this process's life; False (nothing done) outside the main
    thread, where Python cannot change signal handlers."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return True
