"""A closed stdout is the reader's business (``ipoc-cosim design -o d.json | head -1``): output to it is
dropped from then on, the command's work and files go ahead, and its exit code is its own.

Standard library only.
"""
from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Iterator
from typing import Any, TextIO

__all__ = ["ReaderGone", "plug_closed_std_fds", "stdout_reader_may_leave"]


class ReaderGone:
    """A text stream wrapper that swallows EPIPE: after the reader has gone, writes are discarded."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.gone = False

    def _guard(self, call, *args: Any) -> Any:
        if self.gone:
            return None
        try:
            return call(*args)
        except BrokenPipeError:
            self.gone = True
        except OSError as exc:
            if exc.errno != errno.EPIPE:
                raise
            self.gone = True
        return None

    def write(self, text: str) -> int:
        self._guard(self._stream.write, text)
        return len(text)

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def plug_closed_std_fds() -> list[int]:
    """Point each of the file descriptors 0, 1, 2 that is closed (``ipoc-cosim design -o d.json >&-``) at
    /dev/null, and the matching ``sys.std*`` (None then) at a stream to it, so that no file the command opens
    takes descriptor 1 or 2 (an FMU's printf would land in it) and writes to stdout are dropped. Returns the
    descriptors plugged."""
    plugged = []
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            plugged.append(fd)
            if getattr(sys, name) is None:
                setattr(sys, name, open(fd, mode, closefd=False, encoding="utf-8"))
    return plugged


@contextlib.contextmanager
def stdout_reader_may_leave() -> Iterator[ReaderGone]:
    """Run the block with ``sys.stdout`` wrapped in :class:`ReaderGone` (a closed descriptor first plugged,
    :func:`plug_closed_std_fds`); if the reader left, point file descriptor 1 at /dev/null afterwards so the
    interpreter's final flush does not complain either."""
    plug_closed_std_fds()
    original = sys.stdout
    wrapper = ReaderGone(original)
    sys.stdout = wrapper  # type: ignore[assignment]
    try:
        yield wrapper
    finally:
        wrapper.flush()
        sys.stdout = original
        if wrapper.gone:
            with contextlib.suppress(Exception):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, original.fileno())
                os.close(devnull)
