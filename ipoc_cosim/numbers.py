"""The number syntax every command accepts: a decimal number, ``pi``, or a product/quotient of them with a sign.

``0.5``, ``-1e-3``, ``pi``, ``pi/6``, ``-pi/3``, ``2*pi``, ``3.5*pi/4``, ``inf`` only where a caller allows it.
Nothing else is evaluated (no general expressions). Standard library only.
"""
from __future__ import annotations

import math
import re

from .errors import InputError

__all__ = ["SYNTAX", "parse_number", "parse_numbers", "show"]

_FACTOR = r"(?:\d+(?:\.\d*)?(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|pi|π)"
_NUMBER = re.compile(rf"\s*([+-]?)\s*({_FACTOR}(?:\s*[*/]\s*{_FACTOR})*)\s*\Z")
_TOKEN = re.compile(rf"([*/]?)\s*({_FACTOR})")
SYNTAX = "a number such as 0.5, -1e-3, pi, pi/6 or 2*pi"


def parse_number(text: str, what: str = "value") -> float:
    """``text`` → float (finite). Raises InputError: ``<what> must be <SYNTAX>, got '<text>'``."""
    m = _NUMBER.match(str(text))
    if not m:
        raise InputError(f"{what} must be {SYNTAX}, got {text!r}")
    value = 1.0
    for op, factor in _TOKEN.findall(m.group(2)):
        f = math.pi if factor in ("pi", "π") else float(factor)
        if op == "/":
            if f == 0:
                raise InputError(f"{what}: division by zero in {text!r}")
            value /= f
        else:
            value *= f
    value = -value if m.group(1) == "-" else value
    if not math.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {text!r}")
    return value


def parse_numbers(text: str, n: int | None, what: str) -> list[float]:
    """A comma-separated list of numbers (``;`` also separates), exactly ``n`` of them unless n is None.

    An empty list is refused (``what needs n numbers, got 0``); a leading '-' needs ``--opt=-0.1,…`` on the
    command line, which the message for a non-number says.
    """
    parts = [p for p in str(text).replace(";", ",").split(",")]
    if any(not p.strip() for p in parts) and str(text).strip():
        raise InputError(f"{what}: empty entry in {text!r} (give {n or 'the'} comma-separated numbers)")
    vals = [parse_number(p, what) for p in parts if p.strip()]
    if n is not None and len(vals) != n:
        raise InputError(f"{what} needs {n} comma-separated numbers, got {len(vals)} in {text!r}")
    if not vals:
        raise InputError(f"{what} needs at least one number, got {text!r}")
    return vals


def show(value: object) -> str:
    """``repr`` for messages, without numpy's wrapper: ``np.float64(nan)`` → ``nan``, ``np.int64(3)`` → ``3``."""
    item = getattr(value, "item", None)
    if callable(item) and type(value).__module__ == "numpy" and getattr(value, "ndim", 1) == 0:
        value = item()
    return repr(value)
