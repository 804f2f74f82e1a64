"""The T–S fuzzy model eq. (5)–(9): 16 vertex pairs (A_r, B_r) and outputs C_r over the modelling box.

Two variants of the state matrix A(s), B(s) (1-based entries):

* ``exact`` (default): the sector-nonlinearity embedding that reproduces eq. (4) exactly in the box:
  A[2,3] = -m1 g s1 s2 s3, A[2,4] = m1 l s1 s4, A[4,3] = (m0+m1) g s1 s3 / l, A[4,4] = -m1 s1 s2 s4,
  B = [0, s1, 0, -s1 s2 / l]^T.
* ``paper``: eq. (9) as printed, with its three wrong entries
  A[2,4] = m1 l s1 s3 s4, A[4,3] = (m0+m1) g s1 s2 / l, A[4,4] = -m1 s1 s2 s3 s4.

Both are multi-affine in s, so the product memberships interpolate them exactly between the vertices.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errors import InputError
from .memberships import BITS, N_RULES, memberships, premise_bounds, premises
from .params import Box, Params
from .plant import rhs

__all__ = ["C_DEFAULT", "MAX_ENTRY", "TSModel", "VARIANTS", "Variant", "check_variant", "linearisation", "mismatch",
           "state_matrices"]

Variant = Literal["exact", "paper"]
VARIANTS: tuple[str, ...] = ("exact", "paper")

#: Default output y = [x_d, phi].
C_DEFAULT = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def check_variant(variant: str) -> str:
    if variant not in VARIANTS:
        raise InputError(f"model variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    return variant


def state_matrices(p: Params, s: np.ndarray, variant: str = "exact") -> tuple[np.ndarray, np.ndarray]:
    """A(s), B(s) for premises s of shape (..., 4) → shapes (..., 4, 4) and (..., 4, 1)."""
    check_variant(variant)
    s = np.asarray(s, dtype=float)
    s1, s2, s3, s4 = (s[..., k] for k in range(4))
    A = np.zeros(s.shape[:-1] + (4, 4))
    A[..., 0, 1] = 1.0
    A[..., 2, 3] = 1.0
    A[..., 1, 2] = -p.m1 * p.g * s1 * s2 * s3
    if variant == "exact":
        A[..., 1, 3] = p.m1 * p.l * s1 * s4
        A[..., 3, 2] = (p.m0 + p.m1) * p.g * s1 * s3 / p.l
        A[..., 3, 3] = -p.m1 * s1 * s2 * s4
    else:
        A[..., 1, 3] = p.m1 * p.l * s1 * s3 * s4
        A[..., 3, 2] = (p.m0 + p.m1) * p.g * s1 * s2 / p.l
        A[..., 3, 3] = -p.m1 * s1 * s2 * s3 * s4
    B = np.zeros(s.shape[:-1] + (4, 1))
    B[..., 1, 0] = s1
    B[..., 3, 0] = -s1 * s2 / p.l
    return A, B


#: Largest magnitude of a T–S model entry (A, B, premise bounds) that the LMIs can take: their data multiply
#: entries with each other, and a solver's scaling squares them again.
MAX_ENTRY = 1e60


def _check_scale(p: Params, bounds: np.ndarray, A: np.ndarray, B: np.ndarray) -> None:
    """InputError if the plant parameters give model entries that are not finite or beyond :data:`MAX_ENTRY`
    (``--l 1e308``: g/l underflows, (m0 + m1) g overflows), so the LMIs could not be solved in double precision."""
    values = np.concatenate([bounds.ravel(), A.ravel(), B.ravel()])
    big = float(np.max(np.abs(values))) if np.all(np.isfinite(values)) else float("inf")
    if big > MAX_ENTRY:
        raise InputError(f"the plant parameters m0 = {p.m0:g} kg, m1 = {p.m1:g} kg, l = {p.l:g} m, g = {p.g:g} m/s^2 "
                         f"give T–S model entries up to {big:.3g} (at most {MAX_ENTRY:g}): the LMIs cannot be solved "
                         f"in double precision; use physical values")


@dataclass(frozen=True)
class TSModel:
    """The 16-rule T–S model of the plant over a box.

    bounds: (4, 2) premise [min, max]; A: (16, 4, 4); B: (16, 4, 1); C: (16, ny, 4) (the same C in every rule).
    """

    params: Params
    box: Box
    variant: str = "exact"
    C: np.ndarray = field(default_factory=lambda: C_DEFAULT.copy())
    bounds: np.ndarray = field(init=False, repr=False)
    A: np.ndarray = field(init=False, repr=False)
    B: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        check_variant(self.variant)
        C = np.asarray(self.C, dtype=float)
        if C.ndim != 2 or C.shape[1] != 4 or C.shape[0] < 1:
            raise InputError(f"C must have shape (ny, 4) with ny >= 1, got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise InputError("C must be finite")
        bounds = premise_bounds(self.params.m0, self.params.m1, self.box.phi_max, self.box.dphi_max)
        # Vertex r takes s_k = bounds[k, 0] when b_k = 0 (w_k0 = 1 there) and bounds[k, 1] when b_k = 1.
        vertices = bounds[np.arange(4), BITS]  # (16, 4)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            A, B = state_matrices(self.params, vertices, self.variant)
        _check_scale(self.params, bounds, A, B)
        object.__setattr__(self, "C", np.broadcast_to(C, (N_RULES,) + C.shape).copy())
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    def weights(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rule weights h (..., 16) at states x (..., 4) and the clipped flags (...)."""
        x = np.asarray(x, dtype=float)
        return memberships(premises(self.params.m0, self.params.m1, x[..., 2], x[..., 3]), self.bounds)

    def rhs(self, x: np.ndarray, u: "np.ndarray | float") -> np.ndarray:
        """sum_r h_r (A_r x + B_r u) for x (..., 4), u (...) → (..., 4)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        h, _ = self.weights(x)
        ax = np.einsum("...r,rij,...j->...i", h, self.A, x)
        bu = np.einsum("...r,ri->...i", h, self.B[..., 0]) * u[..., None]
        return ax + bu


def mismatch(model: TSModel, n: int = 20_000, u_max: float = 50.0, seed: int = 0) -> float:
    """Largest |sum_r h_r (A_r x + B_r u) - f(x, u)| of eq. (4) over random states in the box and |u| <= u_max."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([
        rng.uniform(-2, 2, n), rng.uniform(-3, 3, n),
        rng.uniform(-model.box.phi_max, model.box.phi_max, n),
        rng.uniform(-model.box.dphi_max, model.box.dphi_max, n),
    ])
    u = rng.uniform(-u_max, u_max, n)
    return float(np.max(np.abs(model.rhs(x, u) - rhs(model.params, x, u))))


def linearisation(p: Params) -> tuple[np.ndarray, np.ndarray]:
    """A (4, 4), B (4, 1) of eq. (4) at x = 0, u = 0."""
    A = np.array([[0, 1, 0, 0],
                  [0, 0, -p.m1 * p.g / p.m0, 0],
                  [0, 0, 0, 1],
                  [0, 0, (p.m0 + p.m1) * p.g / (p.m0 * p.l), 0]], dtype=float)
    B = np.array([[0.0], [1.0 / p.m0], [0.0], [-1.0 / (p.m0 * p.l)]])
    return A, B
