"""LQR baseline on the linearisation of eq. (4) at the upright equilibrium, as a 16-rule PDC design.

The same gain K sits in all 16 rules, so the PDC law reduces to u = -K x. Z = P^-1 with P the Riccati
solution, so the logged Lyapunov value V = x^T P x is the LQR cost-to-go.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.linalg import solve_continuous_are

from .checks import positive
from .design import Certificate, Design
from .errors import InputError
from .memberships import N_RULES
from .ts_model import TSModel, linearisation

#: Default weights: state cost diag(x_d, dx_d, phi, dphi) and input cost (1/N^2).
Q_DEFAULT = (1.0, 1.0, 10.0, 1.0)
R_DEFAULT = 0.1

__all__ = ["Q_DEFAULT", "R_DEFAULT", "lqr_design"]


def lqr_design(model: TSModel, q: tuple[float, float, float, float] = Q_DEFAULT, r: float = R_DEFAULT) -> Design:
    """LQR gain for the linearisation of ``model.params``; q: diagonal state weights (> 0), r: input weight (> 0)."""
    q_arr = np.asarray(q, dtype=float)
    if q_arr.shape != (4,) or not np.all(np.isfinite(q_arr)) or np.any(q_arr <= 0):
        raise InputError(f"q must be 4 finite weights > 0, got {q!r}")
    r = positive(r, "r")
    t0 = time.perf_counter()
    A, B = linearisation(model.params)
    P = solve_continuous_are(A, B, np.diag(q_arr), np.array([[r]]))
    P = 0.5 * (P + P.T)
    K = (B.T @ P) / r                                               # (1, 4)
    Acl = A - B @ K
    decrease = -(Acl.T @ P + P @ Acl)
    cert = Certificate({"P>0": float(np.linalg.eigvalsh(P)[0]),
                        "linearised decrease": float(np.linalg.eigvalsh(0.5 * (decrease + decrease.T))[0])}, 0.0)
    return Design(theorem="lqr", variant=model.variant, params=model.params, box=model.box,
                  K=np.repeat(K, N_RULES, axis=0), Z=np.linalg.inv(P), bounds=model.bounds, C=model.C[0], x0=(),
                  solver="scipy.linalg.solve_continuous_are", status="optimal",
                  times={"total": time.perf_counter() - t0}, certificate=cert,
                  options={"q": list(map(float, q_arr)), "r": float(r)})
