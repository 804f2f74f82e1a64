"""LMI synthesis of PDC gains: Theorem 1 (eq. 11), Theorem 2 (eq. 13–17), largest decay rate, input constraint.

Decision variables: Z = Z^T (4, 4) > 0 and G_r = K_r Z (1, 4), r = 1..16, stacked in one vector v of length
10 + 64. Every LMI block is affine in v with coefficients built in numpy once per model (vectorised), so
cvxpy only sees ``reshape(F_b v + c_b + alpha Fa_b v + lam^2 l_b + mu^2 m_b) >> 0`` per block: fast to
compile, and alpha, lam^2, mu^2 are cvxpy Parameters (DPP), so a re-solve skips compilation.

Strictness: every block, the paper's strict and non-strict ones alike, is imposed as ``>= eps I`` with
eps = ``MARGIN`` (1e-6); this only strengthens the paper's conditions. The certificate re-evaluates every
block from A_r, B_r, Z, G_r with plain matrix products and reports its smallest eigenvalue.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Iterable

import cvxpy as cp
import numpy as np

from .bisection import MIN_BRACKET, largest_feasible  # noqa: F401 (MIN_BRACKET public here too)
from .checks import positive
from .design import Design
from .errors import InputError, RunError
from .memberships import N_RULES
from .params import initial_state
from .lmi_blocks import _TRIU, NZ, PAIRS, Certificate, LmiOptions, _x0, certify, lmi_blocks, split  # noqa: F401 (public here too)
from .ts_model import TSModel

__all__ = ["DesignError", "LmiProblem", "MARGIN", "NV", "SOLVERS", "max_alpha", "synthesize", "theorem1", "theorem2"]

MARGIN = 1e-6
SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
NV = NZ + 4 * N_RULES


class DesignError(RunError):
    """An LMI problem was infeasible, the solver failed, or the certificate did not hold."""

    def __init__(self, theorem: str, options: dict, status: str, detail: str = "") -> None:
        self.theorem, self.options, self.status = theorem, dict(options), status
        opts = ", ".join(f"{k}={v}" for k, v in options.items() if v is not None)
        super().__init__(f"{theorem} ({opts}): {status}" + (f" — {detail}" if detail else ""))


# ---------------------------------------------------------------------------------------------------
# coefficients: block(v) = c + F v + alpha Fa v + lam2 * cl + mu2 * cm, vectorised over blocks

def _z_basis() -> np.ndarray:
    E = np.zeros((NZ, 4, 4))
    for k, (a, b) in enumerate(_TRIU):
        E[k, a, b] = E[k, b, a] = 1.0
    return E


@dataclass
class _Group:
    """Blocks of one size n: arrays over blocks b of F (nb, n*n, NV), Fa, c, cl, cm (nb, n*n)."""

    n: int
    names: list[str] = field(default_factory=list)
    F: list[np.ndarray] = field(default_factory=list)
    Fa: list[np.ndarray] = field(default_factory=list)
    c: list[np.ndarray] = field(default_factory=list)
    cl: list[np.ndarray] = field(default_factory=list)
    cm: list[np.ndarray] = field(default_factory=list)

    def add(self, name: str, F: np.ndarray, Fa=None, c=None, cl=None, cm=None) -> None:
        nn = self.n * self.n
        z = np.zeros(nn)
        self.names.append(name)
        self.F.append(F.reshape(nn, NV))
        self.Fa.append(np.zeros((nn, NV)) if Fa is None else Fa.reshape(nn, NV))
        self.c.append(z if c is None else c.reshape(nn))
        self.cl.append(z if cl is None else cl.reshape(nn))
        self.cm.append(z if cm is None else cm.reshape(nn))


def _coefficient_groups(model: TSModel, opts: LmiOptions) -> list[_Group]:
    A, B = model.A, model.B[..., 0]
    E = _z_basis()                                                     # (10, 4, 4)
    AE = np.einsum("rij,kjl->rkil", A, E)                              # (16, 10, 4, 4)
    T = -(AE + AE.transpose(0, 1, 3, 2))                               # Z-part of D_r
    eye4 = np.eye(4)
    S = np.einsum("ri,cj->rcij", B, eye4)
    S = S + S.transpose(0, 1, 3, 2)                                    # (16, 4, 4, 4): B_r e_c^T + e_c B_r^T
    Ez = np.moveaxis(E, 0, -1)                                         # (4, 4, 10)

    def zcoef(M: np.ndarray) -> np.ndarray:                            # (10, 4, 4) → (4, 4, NV)
        out = np.zeros((4, 4, NV))
        out[..., :NZ] = np.moveaxis(M, 0, -1)
        return out

    def gcoef(out: np.ndarray, rule: int, M: np.ndarray) -> None:      # M (4 c, 4, 4) into G_rule's columns
        out[..., NZ + 4 * rule: NZ + 4 * rule + 4] += np.moveaxis(M, 0, -1)

    g4 = _Group(4)
    eps = MARGIN * eye4
    zF = np.zeros((4, 4, NV))
    zF[..., :NZ] = Ez
    g4.add("Z>0", zF, c=-eps)
    for i in range(N_RULES):
        F = zcoef(T[i])
        gcoef(F, i, S[i])
        g4.add(f"rule {i + 1}", F, Fa=-2 * zF, c=-eps)
    for i, j in PAIRS:
        F = zcoef(T[i] + T[j])
        gcoef(F, j, S[i])
        gcoef(F, i, S[j])
        g4.add(f"pair {i + 1},{j + 1}", F, Fa=-4 * zF, c=-eps)
    groups = [g4]

    if opts.needs_x0 or opts.mu is not None:
        g5 = _Group(5)
        x0 = np.asarray(opts.x0, dtype=float)
        F = np.zeros((5, 5, NV))
        F[1:, 1:, :] = zF
        c = np.zeros((5, 5))
        c[0, 0] = 1.0
        c[0, 1:] = c[1:, 0] = x0
        g5.add("x0 in ellipsoid", F, c=c - MARGIN * np.eye(5))
        if opts.mu is not None:
            for i in range(N_RULES):
                F = np.zeros((5, 5, NV))
                F[:4, :4, :] = zF
                for col in range(4):
                    F[4, col, NZ + 4 * i + col] = F[col, 4, NZ + 4 * i + col] = 1.0
                cm = np.zeros((5, 5))
                cm[4, 4] = 1.0
                g5.add(f"input {i + 1}", F, c=-MARGIN * np.eye(5), cm=cm)
        groups.append(g5)
    if opts.lam is not None:
        C = model.C[0]
        ny = C.shape[0]
        n = 4 + ny
        go = _Group(n)
        F = np.zeros((n, n, NV))
        F[:4, :4, :] = zF
        CE = np.einsum("yi,ijk->yjk", C, zF)                           # (ny, 4, NV): C Z
        F[4:, :4, :] = CE
        F[:4, 4:, :] = np.swapaxes(CE, 0, 1)
        cl = np.zeros((n, n))
        cl[4:, 4:] = np.eye(ny)
        go.add("output", F, c=-MARGIN * np.eye(n), cl=cl)
        groups.append(go)
    if opts.region:
        g1 = _Group(1)
        for name, idx, bound in (("region phi", 2, model.box.phi_max), ("region dphi", 3, model.box.dphi_max)):
            F = np.zeros((1, 1, NV))
            F[0, 0, :] = -zF[idx, idx]
            g1.add(name, F, c=np.array([[bound ** 2 - MARGIN]]))
        groups.append(g1)
    return groups


class LmiProblem:
    """A compiled LMI problem for one model and one option structure; re-solve with new alpha, lam, mu."""

    def __init__(self, model: TSModel, opts: LmiOptions, solver: str = "CLARABEL") -> None:
        solver = solver.upper()
        if solver not in SOLVERS:
            raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        if opts.needs_x0:
            if opts.x0 is None:
                raise InputError("x0 is required with lam, mu or region containment")
            initial_state(opts.x0, model.box)
        self.model, self.structure, self.solver = model, opts.structure(), solver
        t0 = time.perf_counter()
        self.v = cp.Variable(NV)
        self.alpha = cp.Parameter(nonneg=True, value=0.0)
        self.lam2 = cp.Parameter(nonneg=True, value=1.0)
        self.mu2 = cp.Parameter(nonneg=True, value=1.0)
        constraints = []
        for g in _coefficient_groups(model, opts):
            F, Fa = np.concatenate(g.F), np.concatenate(g.Fa)
            expr = F @ self.v + np.concatenate(g.c)
            if np.any(Fa):
                expr = expr + self.alpha * (Fa @ self.v)
            cl, cm = np.concatenate(g.cl), np.concatenate(g.cm)
            if np.any(cl):
                expr = expr + self.lam2 * cl
            if np.any(cm):
                expr = expr + self.mu2 * cm
            nn = g.n * g.n
            for b in range(len(g.names)):
                blk = expr[b * nn:(b + 1) * nn]
                if g.n == 1:
                    constraints.append(blk >= 0)
                else:
                    constraints.append(cp.reshape(blk, (g.n, g.n), order="C") >> 0)
        self.problem = cp.Problem(cp.Minimize(0), constraints)
        self.times = {"construct": time.perf_counter() - t0}
        self.compiled = False

    def solve(self, opts: LmiOptions) -> tuple[str, np.ndarray | None, dict[str, float]]:
        """Solve at opts' alpha/lam/mu → (cvxpy status, v or None, times: compile, solve)."""
        if opts.structure() != self.structure:
            raise InputError("options change the problem structure; build a new LmiProblem")
        self.alpha.value = float(opts.alpha)
        self.lam2.value = float(opts.lam) ** 2 if opts.lam is not None else 1.0
        self.mu2.value = float(opts.mu) ** 2 if opts.mu is not None else 1.0
        t0 = time.perf_counter()
        kwargs = {"max_iters": 50000, "eps_abs": 1e-9, "eps_rel": 1e-9} if self.solver == "SCS" else {}
        try:
            self.problem.solve(solver=self.solver, **kwargs)
        except cp.error.SolverError as exc:
            return f"solver error: {exc}", None, {"solve": time.perf_counter() - t0}
        total = time.perf_counter() - t0
        stats = self.problem.solver_stats
        solve_t = float(stats.solve_time) if stats is not None and stats.solve_time is not None else total
        times = {"compile": max(total - solve_t, 0.0), "solve": solve_t} if not self.compiled else \
            {"solve": total}
        self.compiled = True
        ok = self.problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        return self.problem.status, (np.array(self.v.value) if ok and self.v.value is not None else None), times


# ---------------------------------------------------------------------------------------------------
# public entry points

_CACHE: dict[tuple, LmiProblem] = {}


def _problem(model: TSModel, opts: LmiOptions, solver: str) -> LmiProblem:
    if not isinstance(model, TSModel):
        raise InputError(f"model must be a TSModel (ipoc_cosim.paper_model(...)), got {type(model).__name__}")
    key = (id(model), model.variant, opts.structure(), solver.upper())
    prob = _CACHE.get(key)
    if prob is None or prob.model is not model:
        prob = LmiProblem(model, opts, solver)
        _CACHE[key] = prob
    return prob


def _theorem_name(opts: LmiOptions) -> str:
    return "theorem1" if (opts.alpha == 0 and not opts.needs_x0) else "theorem2"


def _to_design(model: TSModel, opts: LmiOptions, v: np.ndarray, solver: str, status: str,
               times: dict[str, float], theorem: str, extra: dict | None = None) -> Design:
    Z, G = split(v)
    Z = 0.5 * (Z + Z.T)
    cert = certify(model, Z, G, opts)
    if not cert.ok:
        raise DesignError(theorem, _opt_dict(opts, solver), status,
                          f"certificate failed: {cert.worst} has eigenvalue {cert.min_margin:.3e}")
    K = np.linalg.solve(Z, G.T).T          # K_r = G_r Z^-1 (Z symmetric)
    return Design(theorem=theorem, variant=model.variant, params=model.params, box=model.box, K=K, Z=Z,
                  bounds=model.bounds, C=model.C[0],
                  x0=tuple(opts.x0) if opts.x0 is not None else (),
                  alpha=opts.alpha if theorem == "theorem2" else None, lam=opts.lam, mu=opts.mu,
                  region=opts.region, solver=solver.upper(), status=status, times=times, certificate=cert,
                  options={"margin": MARGIN, **(extra or {})})


def _opt_dict(opts: LmiOptions, solver: str) -> dict:
    return {"alpha": opts.alpha, "lambda": opts.lam, "mu": opts.mu, "region": opts.region or None,
            "solver": solver.upper()}


def synthesize(model: TSModel, opts: LmiOptions, solver: str = "CLARABEL") -> Design:
    """Solve Theorem 1 (alpha = 0, no lam/mu/region) or Theorem 2 (eq. 13–17) and certify the result."""
    theorem = _theorem_name(opts)
    t0 = time.perf_counter()
    prob = _problem(model, opts, solver)
    construct = prob.times["construct"] if not prob.compiled else 0.0
    status, v, times = prob.solve(opts)
    if v is None:
        raise DesignError(theorem, _opt_dict(opts, solver), status)
    times = {"construct": construct, **times, "total": time.perf_counter() - t0}
    return _to_design(model, opts, v, solver, status, times, theorem)


def theorem1(model: TSModel, solver: str = "CLARABEL") -> Design:
    """Theorem 1, eq. (11): common Z > 0 and G_r for all rules and all pairs i < j."""
    return synthesize(model, LmiOptions(), solver)


def theorem2(model: TSModel, alpha: float = 0.9, lam: float | None = 7.0, x0: Iterable[float] | None = None,
             mu: float | None = None, region: bool = False, solver: str = "CLARABEL") -> Design:
    """Theorem 2, eq. (13)–(17): decay rate alpha (1/s) and ||y|| <= lam for the known x0 (shape (4,))."""
    x0t = _x0(x0)
    return synthesize(model, LmiOptions(alpha=alpha, lam=lam, mu=mu, region=region, x0=x0t), solver)


def max_alpha(model: TSModel, lam: float | None = 7.0, x0: Iterable[float] | None = None, mu: float | None = None,
              region: bool = False, tol: float = 1e-3, solver: str = "CLARABEL",
              alpha_hi: float = 2.0) -> Design:
    """The largest decay rate (the GEVP "maximise alpha") by bisection on the DPP parameter alpha.

    Returns the design at the largest feasible alpha found, a lower bound of the largest within ``tol``;
    ``options['alpha_tol']`` is the final bracket width (<= tol) and ``options['alpha_upper']`` the smallest
    alpha found infeasible. A coarse ``tol`` still bisects until a positive feasible alpha is found (alpha = 0
    is returned only when no alpha > ``MIN_BRACKET`` is feasible), so ``tol`` never buys a trivial answer.
    """
    positive(tol, "tol")
    x0t = _x0(x0)
    base = LmiOptions(alpha=0.0, lam=lam, mu=mu, region=region, x0=x0t)
    t0 = time.perf_counter()
    prob = _problem(model, base, solver)

    def feasible(a: float) -> np.ndarray | None:
        status, v, _ = prob.solve(replace(base, alpha=a))
        if v is None:
            return None
        Z, G = split(v)
        return v if certify(model, Z, G, replace(base, alpha=a)).ok else None

    try:
        found = largest_feasible(feasible, tol=tol, start=alpha_hi)
    except RunError as exc:
        raise DesignError("theorem2", _opt_dict(base, solver), "unbounded", str(exc)) from None
    if found is None:
        raise DesignError("theorem2", _opt_dict(base, solver), prob.problem.status, "infeasible even at alpha = 0")
    lo, hi, v_lo, steps = found.lo, found.hi, found.point, found.steps
    opts = replace(base, alpha=lo)
    times = {"total": time.perf_counter() - t0}
    return _to_design(model, opts, v_lo, solver, "optimal", times, "theorem2",
                      {"alpha_tol": hi - lo, "alpha_upper": hi, "bisection_steps": steps, "maximised": True})
