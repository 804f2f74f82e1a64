"""The PDC law eq. (10): u = -sum_r h_r(s(x)) K_r x, vectorised and scalar.

K has shape (16, 4) in the public rule numbering (see :mod:`ipoc_cosim.memberships`), columns in state
order x_d, dx_d, phi, dphi. The premises use the design model's m0, m1 and the design's premise bounds.

Imports only :mod:`.memberships` (relative), so the controller FMU can bundle both modules.
"""
from __future__ import annotations

import numpy as np

from .memberships import memberships, memberships_scalar, premises, premises_scalar

__all__ = ["lyapunov_scalar", "pdc", "pdc_scalar"]


def pdc_scalar(K: "list[list[float]]", bounds: "list[tuple[float, float]]", m0: float, m1: float,
               x_d: float, dx_d: float, phi: float, dphi: float) -> tuple[float, list[float], bool]:
    """Control force u (N) at one state, the rule weights h (16) and whether a premise was clipped."""
    h, clipped = memberships_scalar(premises_scalar(m0, m1, phi, dphi), bounds)
    u = 0.0
    for hr, kr in zip(h, K):
        u -= hr * (kr[0] * x_d + kr[1] * dx_d + kr[2] * phi + kr[3] * dphi)
    return u, h, clipped


def pdc(K: np.ndarray, bounds: np.ndarray, m0: float, m1: float, x: np.ndarray) -> np.ndarray:
    """Control force u (N) for states x of shape (..., 4) → shape (...)."""
    x = np.asarray(x, dtype=float)
    h, _ = memberships(premises(m0, m1, x[..., 2], x[..., 3]), bounds)
    return -np.einsum("...r,rc,...c->...", h, np.asarray(K, dtype=float), x)


def lyapunov_scalar(Q: "list[list[float]]", x: tuple[float, float, float, float]) -> float:
    """V = x^T Q x at one state."""
    v = 0.0
    for i in range(4):
        row = Q[i]
        v += x[i] * (row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3])
    return v
