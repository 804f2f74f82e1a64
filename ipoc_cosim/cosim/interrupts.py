"""Ctrl-C (or SIGTERM handled as an interrupt) while FMU code runs: pythonfmu catches the KeyboardInterrupt
and fails the call instead.

A SIGINT raises KeyboardInterrupt in the main thread at whatever Python code runs next; inside a pythonfmu
FMU's Python side the wrapper turns it into fmi2Fatal, so without a record of the signal an interrupt would
pass for an FMU failure. :func:`sigint_watch` keeps that record, for SIGINT and for SIGTERM when it has a
Python handler (the CLI's :func:`ipoc_cosim.signals.terminate_as_interrupt`).
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

WATCHED = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def sigint_watch() -> Iterator[list[int]]:
    """Record every watched signal while the block runs (the list it yields, signal numbers), then call the
    previous handler as usual. Needed in the main thread, where a Ctrl-C raises KeyboardInterrupt inside
    whatever Python code runs, e.g. a pythonfmu FMU's, which catches it and fails the step instead. A signal
    without a Python handler (SIG_DFL, SIG_IGN: Dask workers ignore SIGINT) is not watched; outside the main
    thread the block is plain (the list stays empty)."""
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
