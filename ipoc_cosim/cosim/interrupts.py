"""Ctrl-C while FMU code runs: pythonfmu catches the KeyboardInterrupt and fails the call instead.

A SIGINT raises KeyboardInterrupt in the main thread at whatever Python code runs next; inside a pythonfmu
FMU's Python side the wrapper turns it into fmi2Fatal, so without a record of the signal an interrupt would
pass for an FMU failure. :func:`sigint_watch` keeps that record.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def sigint_watch() -> Iterator[list[int]]:
    """Record every SIGINT while the block runs (the list it yields), then call the previous handler as
    usual. Needed in the main thread, where a Ctrl-C raises KeyboardInterrupt inside whatever Python code
    runs, e.g. a pythonfmu FMU's, which catches it and fails the step instead. A plain block (the list
    stays empty) outside the main thread or when SIGINT has no Python handler (Dask workers ignore it)."""
    pressed: list[int] = []
    old = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(old):
        yield pressed
        return

    def handler(signum: int, frame: Any) -> None:
        pressed.append(signum)
        old(signum, frame)

    signal.signal(signal.SIGINT, handler)
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, old)
