"""Sampled-data stability at the origin: the PDC loop with u held over each step h, linearised.

The PDC law's linearisation at x = 0 is u = -K0 x with K0 = sum_r h_r(0) K_r (the weights' own derivative
multiplies x and vanishes there). With Phi = e^{A h} and Gamma = int_0^h e^{A s} ds B of the plant's
linearisation, the loop is x_{k+1} = (Phi - Gamma K0) x_k (Gauss–Seidel) or, with the one-step delay of
Jacobi, [x_{k+1}; x_k] = [[Phi, -Gamma K0], [I, 0]] [x_k; x_{k-1}]. Spectral radius < 1 ⇔ locally stable.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .design import Design
from .errors import InputError
from .ts_model import linearisation
from .memberships import memberships, premises
from .params import Params
from .reference import SEMANTICS

__all__ = ["discretise", "largest_stable_step", "origin_gain", "spectral_radius"]


def origin_gain(design: Design) -> np.ndarray:
    """K0 (4,) = sum_r h_r(0) K_r."""
    h, _ = memberships(premises(design.params.m0, design.params.m1, 0.0, 0.0), design.bounds)
    return h @ design.K


def discretise(plant: Params, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Phi (4, 4), Gamma (4, 1)) of the linearisation over h (s)."""
    A, B = linearisation(plant)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * h)
    return E[:4, :4], E[:4, 4:]


def spectral_radius(plant: Params, design: Design, h: float, semantics: str = "gauss-seidel") -> float:
    """Spectral radius of the linearised sampled-data loop at step h (s)."""
    if semantics not in SEMANTICS:
        raise InputError(f"semantics must be one of {', '.join(SEMANTICS)}, got {semantics!r}")
    Phi, Gam = discretise(plant, h)
    GK = Gam @ origin_gain(design)[None, :]
    if semantics == "gauss-seidel":
        M = Phi - GK
    else:
        M = np.block([[Phi, -GK], [np.eye(4), np.zeros((4, 4))]])
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def largest_stable_step(plant: Params, design: Design, semantics: str = "gauss-seidel",
                        h_hi: float = 0.5, tol: float = 1e-5) -> float:
    """The smallest h (s) at which the spectral radius reaches 1 (bisection from 0; the loop is stable below)."""
    lo, hi = 1e-6, h_hi
    if spectral_radius(plant, design, lo, semantics) >= 1.0:
        return 0.0
    # scan coarsely first: the radius need not be monotone in h
    grid = np.geomspace(lo, h_hi, 200)
    for a, b in zip(grid[:-1], grid[1:]):
        if spectral_radius(plant, design, b, semantics) >= 1.0:
            lo, hi = float(a), float(b)
            break
    else:
        return h_hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if spectral_radius(plant, design, mid, semantics) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo
