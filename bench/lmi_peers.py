"""Peers for the LMI benchmark: a straightforward cvxpy formulation and Clarabel's native API (the floor).

Both solve Theorem 2 (eq. 13–17) for the same model, margin and options as :mod:`ipoc_cosim.lmi`.
"""
from __future__ import annotations

import time

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ipoc_cosim import lmi
from ipoc_cosim.ts_model import TSModel


def straightforward_problem(model: TSModel, lam: float, x0, eps: float = lmi.MARGIN):
    """Theorem 2 written the obvious way: matrix variables, one cvxpy constraint per LMI; alpha a Parameter."""
    Z = cp.Variable((4, 4), symmetric=True)
    G = [cp.Variable((1, 4)) for _ in range(16)]
    a = cp.Parameter(nonneg=True, value=0.0)
    A, B = model.A, model.B
    I4 = np.eye(4)
    cons = [Z >> eps * I4]
    for i in range(16):
        M = -A[i] @ Z - Z @ A[i].T + B[i] @ G[i] + G[i].T @ B[i].T - 2 * a * Z
        cons.append(0.5 * (M + M.T) >> eps * I4)
        for j in range(i + 1, 16):
            M = (-A[i] @ Z - Z @ A[i].T - A[j] @ Z - Z @ A[j].T + B[i] @ G[j] + G[j].T @ B[i].T
                 + B[j] @ G[i] + G[i].T @ B[j].T - 4 * a * Z)
            cons.append(0.5 * (M + M.T) >> eps * I4)
    x = np.asarray(x0, dtype=float)[:, None]
    M = cp.bmat([[np.ones((1, 1)), x.T], [x, Z]])
    cons.append(0.5 * (M + M.T) >> eps * np.eye(5))
    C = model.C[0]
    M = cp.bmat([[Z, Z @ C.T], [C @ Z, lam ** 2 * np.eye(C.shape[0])]])
    cons.append(0.5 * (M + M.T) >> eps * np.eye(4 + C.shape[0]))
    return cp.Problem(cp.Minimize(0), cons), a, Z


def straightforward_max_alpha(model: TSModel, lam: float, x0, tol: float = 1e-3, hi: float = 4.0) -> float:
    """Plain bisection on alpha in [0, hi] with the straightforward formulation."""
    prob, a, _ = straightforward_problem(model, lam, x0)
    lo = 0.0
    while hi - lo > tol:
        a.value = 0.5 * (lo + hi)
        prob.solve(solver="CLARABEL")
        if prob.status == cp.OPTIMAL:
            lo = a.value
        else:
            hi = a.value
    return lo


def _svec_rows(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clarabel's PSD triangle ordering: upper triangle, column-major, off-diagonals scaled by sqrt(2)."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    return r, c, np.where(r == c, 1.0, np.sqrt(2.0))


def clarabel_native(model: TSModel, alpha: float, lam: float, x0) -> tuple[str, np.ndarray, dict[str, float]]:
    """Theorem 2 straight into Clarabel (A x + s = b, s in PSD triangle cones) from the coefficient groups."""
    import clarabel

    t0 = time.perf_counter()
    opts = lmi.LmiOptions(alpha=alpha, lam=lam, x0=tuple(x0))
    A_rows, b_rows, cones = [], [], []
    for g in lmi._coefficient_groups(model, opts):
        n = g.n
        r, c, scale = _svec_rows(n)
        idx = r * n + c
        for b in range(len(g.names)):
            F = g.F[b] + alpha * g.Fa[b]
            const = g.c[b] + lam ** 2 * g.cl[b] + g.cm[b]
            A_rows.append(-(F[idx] * scale[:, None]))
            b_rows.append(const[idx] * scale)
            cones.append(clarabel.PSDTriangleConeT(n) if n > 1 else clarabel.NonnegativeConeT(1))
    A = sp.csc_matrix(np.vstack(A_rows))
    b = np.concatenate(b_rows)
    P = sp.csc_matrix((lmi.NV, lmi.NV))
    q = np.zeros(lmi.NV)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    t1 = time.perf_counter()
    solver = clarabel.DefaultSolver(P, q, A, b, cones, settings)
    sol = solver.solve()
    t2 = time.perf_counter()
    return str(sol.status), np.array(sol.x), {"construct": t1 - t0, "solve": t2 - t1}
