"""Eq. (4): the inverted pendulum on a cart, vectorised (numpy) and scalar (math) right-hand sides, RK4.

State x = [x_d (m), dx_d (m/s), phi (rad), dphi (rad/s)], input u = force on the cart (N).
Parameters m0, m1 (kg), l (m), g (m/s^2).

This module imports nothing from the package: the plant FMU bundles it and calls the scalar path.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["DEFAULT_H_MAX", "MAX_SUBSTEPS", "rhs", "rhs_scalar", "rk4_step", "rk4_step_scalar", "substep_refusal", "substeps"]


def rhs_scalar(m0: float, m1: float, l: float, g: float,
               x_d: float, dx_d: float, phi: float, dphi: float, u: float) -> tuple[float, float, float, float]:
    """dx/dt of eq. (4) on plain floats (the FMU's inner loop)."""
    s = math.sin(phi)
    c = math.cos(phi)
    den = m0 + m1 * s * s
    w2 = dphi * dphi
    ddx = (-m1 * g * s * c + m1 * l * w2 * s + u) / den
    ddphi = ((m0 + m1) * g * s - m1 * l * w2 * s * c - u * c) / (l * den)
    return dx_d, ddx, dphi, ddphi


def rk4_step_scalar(m0: float, m1: float, l: float, g: float,
                    x: tuple[float, float, float, float], u: float, h: float, n: int
                    ) -> tuple[float, float, float, float]:
    """Integrate eq. (4) over a step h (s) with n classic RK4 sub-steps, u held constant."""
    dt = h / n
    half = 0.5 * dt
    sixth = dt / 6.0
    a, b, c, d = x
    for _ in range(n):
        k1a, k1b, k1c, k1d = rhs_scalar(m0, m1, l, g, a, b, c, d, u)
        k2a, k2b, k2c, k2d = rhs_scalar(m0, m1, l, g, a + half * k1a, b + half * k1b, c + half * k1c, d + half * k1d, u)
        k3a, k3b, k3c, k3d = rhs_scalar(m0, m1, l, g, a + half * k2a, b + half * k2b, c + half * k2c, d + half * k2d, u)
        k4a, k4b, k4c, k4d = rhs_scalar(m0, m1, l, g, a + dt * k3a, b + dt * k3b, c + dt * k3c, d + dt * k3d, u)
        a += sixth * (k1a + 2.0 * (k2a + k3a) + k4a)
        b += sixth * (k1b + 2.0 * (k2b + k3b) + k4b)
        c += sixth * (k1c + 2.0 * (k2c + k3c) + k4c)
        d += sixth * (k1d + 2.0 * (k2d + k3d) + k4d)
    return a, b, c, d


#: Most RK4 sub-steps one communication step may take: every plant FMU refuses a step needing more (the pythonfmu
#: plant in doStep, the native one from the MAX_SUBSTEPS its generated config.h takes from here), and the
#: commands refuse such a step size before running (:func:`ipoc_cosim.judge.check_substeps`).
MAX_SUBSTEPS = 100_000

#: The plant FMU's default longest RK4 sub-step (s): its ``h_max`` parameter's start value, and the reference ODE's.
DEFAULT_H_MAX = 1e-3


def _substep_ratio(h: float, h_max: float) -> float:
    # the 1e-12 forgives h / h_max landing a rounding above a whole number (5e-3 / 1e-3 = 5.000000000000001)
    return h / h_max * (1.0 - 1e-12)


def substeps(h: float, h_max: float) -> int:
    """Number of equal RK4 sub-steps so that each is no longer than h_max (s): max(1, ceil(h / h_max (1 - 1e-12)))."""
    return max(1, math.ceil(_substep_ratio(h, h_max)))


def substep_refusal(h: float, h_max: float) -> "str | None":
    """Why a step h (s) with sub-steps of at most h_max (s) is refused (more than MAX_SUBSTEPS of them), one line;
    None when it is allowed. ceil(q) > MAX_SUBSTEPS exactly when q > MAX_SUBSTEPS (an integer), so the test needs
    no ceil of a huge or infinite q."""
    q = _substep_ratio(h, h_max)
    if q <= MAX_SUBSTEPS:
        return None
    n = f"{math.ceil(q):,}" if math.isfinite(q) else "infinitely many"
    return (f"h = {h!r} s with h_max = {h_max!r} s needs {n} RK4 sub-steps per step "
            f"(at most {MAX_SUBSTEPS:,})")


def rhs(params, x: np.ndarray, u: "np.ndarray | float") -> np.ndarray:
    """dx/dt of eq. (4) for states x of shape (..., 4) and inputs u of shape (...) (broadcast).

    ``params`` has attributes m0, m1, l, g (an :class:`ipoc_cosim.params.Params`).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    m0, m1, l, g = params.m0, params.m1, params.l, params.g
    phi = x[..., 2]
    dphi = x[..., 3]
    s = np.sin(phi)
    c = np.cos(phi)
    den = m0 + m1 * s * s
    w2 = dphi * dphi
    out = np.empty(np.broadcast_shapes(x.shape, u.shape + (4,)))
    out[..., 0] = x[..., 1]
    out[..., 1] = (-m1 * g * s * c + m1 * l * w2 * s + u) / den
    out[..., 2] = dphi
    out[..., 3] = ((m0 + m1) * g * s - m1 * l * w2 * s * c - u * c) / (l * den)
    return out


def rk4_step(params, x: np.ndarray, u: "np.ndarray | float", h: float, n: int = 1) -> np.ndarray:
    """Vectorised RK4 over a step h (s) with n sub-steps; x shape (..., 4), u held constant."""
    x = np.array(x, dtype=float)
    dt = h / n
    for _ in range(n):
        k1 = rhs(params, x, u)
        k2 = rhs(params, x + 0.5 * dt * k1, u)
        k3 = rhs(params, x + 0.5 * dt * k2, u)
        k4 = rhs(params, x + dt * k3, u)
        x = x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return x
