"""Progress of a sweep on stderr: a tqdm bar on a terminal, plain lines otherwise (batch jobs, logs).

Off a terminal a line is printed when the count passes the next tenth of the sweep or :data:`INTERVAL` s
after the previous line, whichever comes first, and once at the end:
``sweep: 340/1000 points (34.0 %), 12.3 points/s, about 54 s left``.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

#: Longest time (s) between two progress lines off a terminal.
INTERVAL = 60.0


class Progress:
    """Counts finished points; ``mode``: "bar", "lines" or "off"."""

    def __init__(self, mode: str, total: int, initial: int, label: str, stream: TextIO | None = None) -> None:
        self.mode, self.total, self.done, self.label = mode, total, initial, label
        self.stream = stream if stream is not None else sys.stderr
        self._start_done, self._t0 = initial, time.monotonic()
        self._last_t, self._next_tenth = self._t0, self._tenth_after(initial)
        self._bar: Any = None
        if mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, unit="point", desc=label, file=self.stream,
                             smoothing=0.1, mininterval=0.5)

    @classmethod
    def choose(cls, progress: bool | None, total: int, initial: int, label: str) -> "Progress":
        """progress None: a bar on a terminal, lines otherwise; True: a bar; False: nothing."""
        if progress is False:
            return cls("off", total, initial, label)
        tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
        return cls("bar" if (progress or tty) else "lines", total, initial, label)

    def _tenth_after(self, n: int) -> int:
        step = max(1, math.ceil(self.total / 10))
        return (n // step + 1) * step

    def line(self) -> str:
        elapsed = time.monotonic() - self._t0
        rate = (self.done - self._start_done) / elapsed if elapsed > 0 else math.nan
        left = (self.total - self.done) / rate if rate > 0 else math.nan
        eta = f", about {left:.0f} s left" if math.isfinite(left) and self.done < self.total else ""
        pct = 100.0 * self.done / self.total if self.total else 100.0
        return f"{self.label}: {self.done}/{self.total} points ({pct:.1f} %), {rate:.3g} points/s{eta}"

    def update(self, n: int) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.mode == "lines":
            now = time.monotonic()
            if self.done >= self._next_tenth or now - self._last_t >= INTERVAL:
                print(self.line(), file=self.stream, flush=True)
                self._last_t, self._next_tenth = now, self._tenth_after(self.done)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
