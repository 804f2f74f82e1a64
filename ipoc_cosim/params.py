"""Physical parameters, the modelling box and a problem set-up (:class:`Preset`); the paper's own preset is
:data:`ipoc_cosim.paper.PAPER`, and only there: none of these has the paper's numbers as defaults (g defaults to
standard gravity, a physical constant).

State order everywhere: x = [x_d (m), dx_d (m/s), phi (rad), dphi (rad/s)].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import finite, positive
from .errors import InputError
from .numbers import show

__all__ = ["Box", "G_EARTH", "Params", "Preset", "STATE_NAMES", "STATE_UNITS", "initial_state"]

STATE_NAMES: tuple[str, ...] = ("x_d", "dx_d", "phi", "dphi")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "rad", "rad/s")

#: Standard gravity. The paper prints g = 0.3 m/s^2, a typo (docs/design.md, "The paper's errors").
G_EARTH = 9.81


@dataclass(frozen=True)
class Params:
    """Plant parameters of eq. (4): cart mass m0 (kg), pendulum mass m1 (kg), length l (m), gravity g (m/s^2)."""

    m0: float
    m1: float
    l: float
    g: float = G_EARTH

    def __post_init__(self) -> None:
        for name, unit in (("m0", "kg"), ("m1", "kg"), ("l", "m"), ("g", "m/s^2")):
            object.__setattr__(self, name, positive(getattr(self, name), name, unit))

    def as_dict(self) -> dict[str, float]:
        return {"m0": self.m0, "m1": self.m1, "l": self.l, "g": self.g}


@dataclass(frozen=True)
class Box:
    """Modelling box |phi| <= phi_max (rad), |dphi| <= dphi_max (rad/s), where the T–S model is exact."""

    phi_max: float
    dphi_max: float

    def __post_init__(self) -> None:
        phi_max = positive(self.phi_max, "phi_max", "rad")
        if phi_max >= math.pi / 2:
            raise InputError(f"phi_max must be in (0, pi/2) rad so that cos(phi_max) > 0, got {show(self.phi_max)}")
        object.__setattr__(self, "phi_max", phi_max)
        object.__setattr__(self, "dphi_max", positive(self.dphi_max, "dphi_max", "rad/s"))

    def contains(self, x: np.ndarray) -> np.ndarray:
        """True where the state(s) x (shape (..., 4)) lie inside the box (boundary included)."""
        x = np.asarray(x, dtype=float)
        return (np.abs(x[..., 2]) <= self.phi_max) & (np.abs(x[..., 3]) <= self.dphi_max)

    def as_dict(self) -> dict[str, float]:
        return {"phi_max": self.phi_max, "dphi_max": self.dphi_max}


def initial_state(x0: "np.ndarray | list[float] | tuple[float, ...]", box: Box) -> np.ndarray:
    """Validate an initial state (shape (4,)): finite and inside the modelling box."""
    arr = np.asarray(x0, dtype=float)
    if arr.shape != (4,):
        raise InputError(f"x0 must have 4 entries (x_d, dx_d, phi, dphi), got shape {arr.shape}")
    for name, v in zip(STATE_NAMES, arr):
        finite(v, f"x0.{name}")
    if not bool(box.contains(arr)):
        raise InputError(
            f"x0 must lie in the modelling box |phi| <= {box.phi_max:.6g} rad, |dphi| <= {box.dphi_max:.6g} rad/s, "
            f"got phi={arr[2]:.6g}, dphi={arr[3]:.6g}"
        )
    return arr


@dataclass(frozen=True)
class Preset:
    """A complete problem set-up: plant, box and initial state."""

    params: Params
    box: Box
    x0: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "x0", tuple(float(v) for v in initial_state(self.x0, self.box)))
