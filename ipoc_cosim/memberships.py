"""Premise variables eq. (8), their bounds over the modelling box (Table I) and memberships eq. (6)–(7).

Premises s = (s1, s2, s3, s4) = (1/(m0 + m1 sin^2 phi), cos phi, sin(phi)/phi, dphi sin phi).
Rule numbering (public; the FMUs use it): r = 1 + 8 b1 + 4 b2 + 2 b3 + b4 (r = 1..16), where b_k = 0 selects
w_k0 = (s_k,max - s_k)/(s_k,max - s_k,min) (weight 1 at s_k's lower bound) and b_k = 1 selects w_k1 = 1 - w_k0.
h_r = prod_k w_k,b_k: non-negative and summing to 1.

States outside the box: each premise is clipped to its bounds before weighting (the convex sum stays intact;
the T–S model is then no longer exact) and the functions report that they clipped.

This module imports nothing from the package: the controller FMU bundles it and calls the scalar path.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["BITS", "N_PREMISES", "N_RULES", "memberships", "memberships_scalar", "premise_bounds", "premises",
           "premises_scalar", "sinc"]

N_PREMISES = 4
N_RULES = 16

#: BITS[r-1, k] = b_k of rule r (0-based row r-1), k = 0..3 for s1..s4.
BITS = np.array([[(r >> (3 - k)) & 1 for k in range(N_PREMISES)] for r in range(N_RULES)], dtype=np.int64)


def sinc(phi: float) -> float:
    """sin(phi)/phi, exact (1.0) at phi = 0 and accurate near it."""
    if abs(phi) < 1e-4:
        p2 = phi * phi
        return 1.0 - p2 / 6.0 + p2 * p2 / 120.0
    return math.sin(phi) / phi


def premises_scalar(m0: float, m1: float, phi: float, dphi: float) -> tuple[float, float, float, float]:
    """(s1, s2, s3, s4) of eq. (8) at one state."""
    s = math.sin(phi)
    return 1.0 / (m0 + m1 * s * s), math.cos(phi), sinc(phi), dphi * s


def premises(m0: float, m1: float, phi: np.ndarray, dphi: np.ndarray) -> np.ndarray:
    """Premises of eq. (8) for arrays phi, dphi (broadcast) → shape (..., 4)."""
    phi = np.asarray(phi, dtype=float)
    dphi = np.asarray(dphi, dtype=float)
    s = np.sin(phi)
    small = np.abs(phi) < 1e-4
    p2 = phi * phi
    safe = np.where(small, 1.0, phi)
    s3 = np.where(small, 1.0 - p2 / 6.0 + p2 * p2 / 120.0, s / safe)
    return np.stack(np.broadcast_arrays(1.0 / (m0 + m1 * s * s), np.cos(phi), s3, dphi * s), axis=-1)


def premise_bounds(m0: float, m1: float, phi_max: float, dphi_max: float) -> np.ndarray:
    """Bounds of the premises over |phi| <= phi_max, |dphi| <= dphi_max: array (4, 2) of [min, max] (Table I).

    s1, s2, s3 are even in phi and decrease in |phi| on [0, pi/2); s4 is extreme at the box corners.
    """
    sm = math.sin(phi_max)
    return np.array([
        [1.0 / (m0 + m1 * sm * sm), 1.0 / m0],
        [math.cos(phi_max), 1.0],
        [sinc(phi_max), 1.0],
        [-dphi_max * sm, dphi_max * sm],
    ])


def memberships_scalar(s: tuple[float, float, float, float],
                       bounds: "list[tuple[float, float]] | np.ndarray") -> tuple[list[float], bool]:
    """Rule weights h_1..h_16 (list of 16 floats) at premises s, and whether any premise was clipped."""
    clipped = False
    w0 = [0.0] * N_PREMISES
    for k in range(N_PREMISES):
        lo, hi = bounds[k][0], bounds[k][1]
        v = s[k]
        if v < lo:
            v, clipped = lo, True
        elif v > hi:
            v, clipped = hi, True
        w0[k] = (hi - v) / (hi - lo)
    a0, b0, c0, d0 = w0
    a1, b1, c1, d1 = 1.0 - a0, 1.0 - b0, 1.0 - c0, 1.0 - d0
    h = []
    for wa in (a0, a1):
        for wb in (b0, b1):
            wab = wa * wb
            for wc in (c0, c1):
                wabc = wab * wc
                h.append(wabc * d0)
                h.append(wabc * d1)
    return h, clipped


def memberships(s: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rule weights for premises s of shape (..., 4) → (h of shape (..., 16), clipped flags of shape (...))."""
    s = np.asarray(s, dtype=float)
    bounds = np.asarray(bounds, dtype=float)
    lo, hi = bounds[:, 0], bounds[:, 1]
    sc = np.clip(s, lo, hi)
    clipped = np.any(sc != s, axis=-1)
    w0 = (hi - sc) / (hi - lo)
    w = np.stack([w0, 1.0 - w0], axis=-1)  # (..., 4, 2)
    # h_r = prod_k w[..., k, BITS[r, k]]
    h = np.ones(s.shape[:-1] + (N_RULES,))
    for k in range(N_PREMISES):
        h = h * w[..., k, :][..., BITS[:, k]]
    return h, clipped
