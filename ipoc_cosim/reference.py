"""Closed-loop references (scipy): the plant eq. (4) under the PDC law eq. (10).

* ``continuous``: u = pdc(x(t)) at every instant, ``solve_ivp`` (DOP853) at tight tolerances.
* ``sampled``: u held over each communication step h, as a co-simulation does, with
  Gauss–Seidel semantics (u_k = pdc(x_k)) or Jacobi semantics (u_k = pdc(x_{max(k-1, 0)})),
  each step integrated by fixed-step RK4 (sub-steps <= h_max, as the plant FMU does) or ``solve_ivp``.

The plant parameters may differ from the design's (model mismatch); the law always uses the design's
m0, m1 and premise bounds. A fuzzy-Lyapunov design runs its own law u = -sum h_j G_j Z(phi)^-1 x.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .checks import fits_memory, positive
from .design import Design
from .errors import InputError, RunError
from .fuzzy_lyapunov import fuzzy_law_scalar, law as fuzzy_law
from .params import Params
from .pdc import pdc, pdc_scalar
from .plant import DEFAULT_H_MAX, rhs, rk4_step_scalar, substeps

__all__ = ["INTEGRATORS", "SEMANTICS", "Trajectory", "continuous", "law", "sampled"]

#: The sampled-data semantics of a master step, by the names of the master's algorithms
#: (:data:`ipoc_cosim.cosim.system.ALGORITHMS`, equal by tests/test_layout.py; the design core imports no master).
SEMANTICS: tuple[str, ...] = ("gauss-seidel", "jacobi")
INTEGRATORS: tuple[str, ...] = ("rk4", "solve_ivp")


@dataclass(frozen=True)
class Trajectory:
    """t (N,) s; x (N, 4) states; u (N,) N — for sampled runs u[k] is the force applied over [t_k, t_k+1]."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray


def _steps(t_end: float, h: float) -> int:
    h, t_end = positive(h, "step h", "s"), positive(t_end, "t_end", "s")
    ratio = t_end / h
    if not np.isfinite(ratio) or ratio > 1e15:
        raise InputError(f"the horizon t_end = {t_end:g} s is more than 1e15 steps of h = {h:g} s")
    n = round(ratio)
    if abs(n * h - t_end) > 1e-9 * max(1.0, t_end):
        raise InputError(f"step h = {h:g} s does not divide the horizon t_end = {t_end:g} s")
    # the trajectory: t, x (4 columns) and u, 8 bytes each, per step
    fits_memory(8 * 6 * (n + 1), f"a reference of {n:,} steps of {h:g} s needs",
                "shorten the horizon or lengthen the step")
    return n


def law(design: Design):
    """Vectorised u(x) of the design (its PDC law, or the fuzzy-Lyapunov law): x (..., 4) → (...)."""
    K, bounds, m0, m1 = design.K, design.bounds, design.params.m0, design.params.m1
    if design.law == "fuzzy-lyapunov":
        G, Za, Zb = design.G, design.Z, design.Zb
        return lambda x: fuzzy_law(G, Za, Zb, bounds, m0, m1, x)
    return lambda x: pdc(K, bounds, m0, m1, x)


def _law_scalar(design: Design):
    """u(x_d, dx_d, phi, dphi) on floats: the PDC kernel the controller FMU carries, or the fuzzy law."""
    if design.law == "fuzzy-lyapunov":  # the kernel the fuzzy controller FMU carries (its Cholesky solve)
        G, Za, Zb = design.G.tolist(), design.Z.tolist(), design.Zb.tolist()
        fb, fm0, fm1 = design.bounds.tolist(), design.params.m0, design.params.m1
        return lambda *x: fuzzy_law_scalar(G, Za, Zb, fb, fm0, fm1, *x)[0]
    K, bounds, m0, m1 = design.K.tolist(), design.bounds.tolist(), design.params.m0, design.params.m1
    return lambda *x: pdc_scalar(K, bounds, m0, m1, *x)[0]


def continuous(plant: Params, design: Design, x0, t_end: float, dt_out: float = 1e-3,
               rtol: float = 1e-10, atol: float = 1e-12) -> Trajectory:
    """Continuous-time PDC closed loop, output every dt_out (s)."""
    n = _steps(t_end, dt_out)
    u_of = law(design)
    t_eval = np.linspace(0.0, t_end, n + 1)

    def f(_t, x):
        return rhs(plant, x, u_of(x))

    sol = solve_ivp(f, (0.0, t_end), np.asarray(x0, dtype=float), method="DOP853", t_eval=t_eval,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RunError(f"continuous reference failed: {sol.message}")
    x = sol.y.T
    return Trajectory(sol.t, x, u_of(x))


def sampled(plant: Params, design: Design, x0, t_end: float, h: float = 1e-3, semantics: str = "gauss-seidel",
            integrator: str = "rk4", h_max: float = DEFAULT_H_MAX, rtol: float = 1e-11, atol: float = 1e-13) -> Trajectory:
    """Sampled-data closed loop with u held over each step h (s); see the module docstring for semantics."""
    if semantics not in SEMANTICS:
        raise InputError(f"semantics must be one of {', '.join(SEMANTICS)}, got {semantics!r}")
    if integrator not in INTEGRATORS:
        raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    n = _steps(t_end, h)
    h = float(h)
    u_of = _law_scalar(design)
    m0, m1, l, g = plant.m0, plant.m1, plant.l, plant.g
    nsub = substeps(h, h_max)
    x = np.empty((n + 1, 4))
    u = np.empty(n + 1)
    x[0] = np.asarray(x0, dtype=float)
    state = tuple(float(v) for v in x[0])
    prev = state
    for k in range(n + 1):
        src = state if (semantics == "gauss-seidel" or k == 0) else prev
        uk = u_of(*src)
        u[k] = uk
        if k == n:
            break
        try:
            if integrator == "rk4":
                nxt = rk4_step_scalar(m0, m1, l, g, state, uk, h, nsub)
            else:
                sol = solve_ivp(lambda _t, y, uu: rhs(plant, y, uu), (0.0, h), state, method="DOP853",
                                args=(uk,), rtol=rtol, atol=atol)
                nxt = tuple(float(v) for v in sol.y[:, -1])
        except (ValueError, OverflowError):       # math.sin(inf) and friends: the run diverged
            nxt = (np.nan,) * 4
        if not all(np.isfinite(nxt)):
            x[k + 1:], u[k + 1:] = np.nan, np.nan
            break
        prev, state = state, nxt
        x[k + 1] = state
    return Trajectory(np.arange(n + 1) * h, x, u)
