"""The number checks every layer makes, written once: a real number (not a bool, not a string), finite,
> 0 or >= 0, an integer >= 1, and a JSON-safe value.

Each check returns the value as a ``float`` or raises ``error`` (default :class:`~ipoc_cosim.errors.InputError`;
the master passes its :class:`~ipoc_cosim.errors.SystemSpecError`) with one line naming what, the value,
the unit and what is allowed: ``step must be a finite number > 0 s, got 0``. numpy scalars count as real numbers
(numpy registers them with :mod:`numbers`). Imports only :mod:`ipoc_cosim.errors` and :mod:`ipoc_cosim.numbers`.
"""
from __future__ import annotations

import math
import numbers as _numbers
import os
from typing import Any

from .errors import InputError
from .numbers import show

__all__ = ["available_memory", "finite", "finite_or_none", "fits_memory", "is_real", "memory_size", "non_negative",
           "positive",
           "positive_int"]


def is_real(value: Any) -> bool:
    """A real number: int, float or a numpy real scalar — not a bool, a string or an array."""
    return isinstance(value, _numbers.Real) and not isinstance(value, bool)


def _unit(unit: str | None) -> str:
    return f" {unit}" if unit else ""


def finite(value: Any, what: str, unit: str | None = None, *, error: type[Exception] = InputError) -> float:
    """``value`` as a float if it is a finite real number, else ``error('<what> must be a finite number
    [(unit)], got <value>')``."""
    if not is_real(value) or not math.isfinite(value):
        raise error(f"{what} must be a finite number{f' ({unit})' if unit else ''}, got {show(value)}")
    return float(value)


def positive(value: Any, what: str, unit: str | None = None, *, error: type[Exception] = InputError) -> float:
    """``value`` as a float if it is a finite real number > 0, else ``error('<what> must be a finite number
    > 0 <unit>, got <value>')``."""
    if not is_real(value) or not math.isfinite(value) or value <= 0:
        raise error(f"{what} must be a finite number > 0{_unit(unit)}, got {show(value)}")
    return float(value)


def positive_int(value: Any, what: str, *, error: type[Exception] = InputError) -> int:
    """``value`` if it is an int >= 1 (not a bool), else ``error('<what> must be an integer >= 1, got <value>')``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise error(f"{what} must be an integer >= 1, got {value!r}")
    return value


def non_negative(value: Any, what: str, unit: str | None = None, *, error: type[Exception] = InputError) -> float:
    """``value`` as a float if it is a finite real number >= 0, else ``error('<what> must be a finite number
    >= 0 <unit>, got <value>')``."""
    if not is_real(value) or not math.isfinite(value) or value < 0:
        raise error(f"{what} must be a finite number >= 0{_unit(unit)}, got {show(value)}")
    return float(value)


def finite_or_none(value: float) -> float | None:
    """A float for JSON: the value if finite, else None (JSON has no inf or nan). Never raises."""
    return float(value) if math.isfinite(value) else None


# ---- memory ------------------------------------------------------------------------------------------------

def available_memory() -> int | None:
    """Bytes of memory available now (Linux: MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_size(n: float) -> str:
    """Bytes as '1.5 GiB'."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if n < 1e6 else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def fits_memory(nbytes: float, what: str, remedy: str, *, fraction: float = 0.5, error: type[Exception] = InputError,
                limit: int | None = None) -> None:
    """Refuse (``error``, one line: ``<what> about <size> of memory, <available> is available; <remedy>``) a
    request of ``nbytes`` bytes when that is more than ``fraction`` of the memory available now (``limit``:
    bytes, default :func:`available_memory`; unknown: never refused). ``what`` ends with its verb, e.g.
    ``"a reference of 1,000 steps needs"``."""
    avail = available_memory() if limit is None else limit
    if avail is not None and nbytes > fraction * avail:
        raise error(f"{what} about {memory_size(nbytes)} of memory, {memory_size(avail)} is available; {remedy}")
