"""The LMI blocks of Theorems 1 and 2 evaluated at a point (Z, G) in plain numpy, and their certificate.

Independent of the cvxpy coefficient build in :mod:`.lmi` (which imposes the same blocks): the certificate
re-evaluates every block from A_r, B_r, Z, G_r with matrix products and reports its smallest eigenvalue.
Imports nothing that imports :mod:`.design`, so the design value and the re-check (:mod:`.certify`) can use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from .checks import is_real, non_negative, positive
from .errors import InputError
from .memberships import N_RULES
from .numbers import show
from .ts_model import TSModel

__all__ = ["Certificate", "LmiOptions", "PAIRS", "NZ", "lmi_blocks", "certify", "split"]

PAIRS: tuple[tuple[int, int], ...] = tuple((i, j) for i in range(N_RULES) for j in range(i + 1, N_RULES))
NZ = 10
_TRIU = [(a, b) for a in range(4) for b in range(a, 4)]


@dataclass(frozen=True)
class Certificate:
    """Smallest eigenvalue of every LMI block re-evaluated in numpy at the returned point.

    margins: name → that eigenvalue (> 0: the strict LMI holds); ``ok`` iff every margin > -tol (tol = 0 for
    the LMI designs: strict). The solver is asked for ≥ 1e-6 (``lmi.MARGIN``), so a certified design
    has margins well above 0.
    """

    margins: dict[str, float]
    tol: float

    @property
    def min_margin(self) -> float:
        return min(self.margins.values()) if self.margins else math.inf

    @property
    def worst(self) -> str:
        return min(self.margins, key=self.margins.__getitem__) if self.margins else ""

    @property
    def ok(self) -> bool:
        return all(v > -self.tol for v in self.margins.values())


def _x0(x0: Iterable[float] | None) -> tuple[float, ...] | None:
    """None, or the initial state as 4 finite floats (InputError otherwise)."""
    if x0 is None:
        return None
    try:
        vals = tuple(x0)
    except TypeError:
        raise InputError(f"x0 must be 4 finite numbers (x_d, dx_d, phi, dphi), got {show(x0)}") from None
    if len(vals) != 4 or not all(is_real(v) and math.isfinite(v) for v in vals):
        raise InputError(f"x0 must be 4 finite numbers (x_d, dx_d, phi, dphi), got {', '.join(map(show, vals))}")
    return tuple(float(v) for v in vals)


@dataclass(frozen=True)
class LmiOptions:
    """What to impose. alpha: decay rate (1/s, >= 0); lam: output bound (> 0) for the known x0;
    mu: input bound (N, > 0) for the known x0; region: keep {x^T Z^-1 x <= 1} inside the modelling box."""

    alpha: float = 0.0
    lam: float | None = None
    mu: float | None = None
    region: bool = False
    x0: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        non_negative(self.alpha, "alpha", "1/s")
        for name in ("lam", "mu"):
            if getattr(self, name) is not None:
                positive(getattr(self, name), name)

    @property
    def needs_x0(self) -> bool:
        return self.lam is not None or self.mu is not None or self.region

    def structure(self) -> tuple:
        """Everything that changes the problem's shape (not parameter values)."""
        return (self.lam is not None, self.mu is not None, self.region, self.x0 if self.needs_x0 else None)


def split(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """v (74,) → Z (4, 4), G (16, 4)."""
    Z = np.zeros((4, 4))
    for k, (a, b) in enumerate(_TRIU):
        Z[a, b] = Z[b, a] = v[k]
    return Z, np.asarray(v[NZ:]).reshape(N_RULES, 4)


def lmi_blocks(model: TSModel, Z: np.ndarray, G: np.ndarray, opts: LmiOptions) -> dict[str, np.ndarray]:
    """Every LMI block (symmetric) at (Z, G), required >= 0 (the margin is applied by the caller)."""
    A, B, al = model.A, model.B, opts.alpha
    blocks: dict[str, np.ndarray] = {"Z>0": Z}
    D = [-(A[i] @ Z + Z @ A[i].T) for i in range(N_RULES)]
    BG = [[B[i] @ G[j][None, :] for j in range(N_RULES)] for i in range(N_RULES)]
    for i in range(N_RULES):
        blocks[f"rule {i + 1}"] = D[i] + BG[i][i] + BG[i][i].T - 2 * al * Z
    for i, j in PAIRS:
        blocks[f"pair {i + 1},{j + 1}"] = (D[i] + D[j] + BG[i][j] + BG[i][j].T + BG[j][i] + BG[j][i].T
                                           - 4 * al * Z)
    if opts.needs_x0:
        x0 = np.asarray(opts.x0, dtype=float)[:, None]
        blocks["x0 in ellipsoid"] = np.block([[np.ones((1, 1)), x0.T], [x0, Z]])
    if opts.lam is not None:
        C = model.C[0]
        blocks["output"] = np.block([[Z, Z @ C.T], [C @ Z, opts.lam ** 2 * np.eye(C.shape[0])]])
    if opts.mu is not None:
        for i in range(N_RULES):
            g = G[i][None, :]
            blocks[f"input {i + 1}"] = np.block([[Z, g.T], [g, opts.mu ** 2 * np.eye(1)]])
    if opts.region:
        blocks["region phi"] = np.array([[model.box.phi_max ** 2 - Z[2, 2]]])
        blocks["region dphi"] = np.array([[model.box.dphi_max ** 2 - Z[3, 3]]])
    return {k: 0.5 * (m + m.T) for k, m in blocks.items()}


def certify(model: TSModel, Z: np.ndarray, G: np.ndarray, opts: LmiOptions) -> Certificate:
    """Smallest eigenvalue of every block at (Z, G); ok iff all are > 0 (tol = 0)."""
    return Certificate({k: float(np.linalg.eigvalsh(m)[0]) for k, m in lmi_blocks(model, Z, G, opts).items()}, 0.0)
