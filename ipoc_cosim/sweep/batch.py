"""The batch engine: the sampled-data closed loop of a co-simulation, vectorised over many points at once.

All points of a chunk advance together, as numpy arrays: the state has shape (4, points) internally (rows
x_d m, dx_d m/s, phi rad, dphi rad/s), the plant parameters m0, m1 (kg), l (m) have shape (points,) (model
mismatch per point), the controller is one design. Semantics are those of the FMU co-simulation
(:class:`ipoc_cosim.cosim.Master` with the plant and controller FMUs):

* communication points t_k = k * step, k = 0..steps; the force u_k is held over [t_k, t_k+1];
* Gauss–Seidel: u_k = pdc(x_k); Jacobi: u_k = pdc(x_(k-1)) (u_0 = pdc(x_0));
* each step integrated by classic RK4 with ``substeps(step, h_max)`` equal sub-steps, as the plant FMU does.

The arithmetic repeats the FMUs' scalar kernels (:func:`ipoc_cosim.plant.rhs_scalar`,
:func:`ipoc_cosim.pdc.pdc_scalar`) operation by operation on arrays (elementwise numpy operations only,
so each point's numbers do not depend on the chunk it is in), so the results equal the FMU engine's up to
the last bits of numpy's sin/cos against libm's (on this machine: bit for bit).

The outcome columns are those of :func:`ipoc_cosim.sweep.evaluate.classify`, computed on the fly (no
trajectory is stored): peaks over the finite samples up to and including the first diverged one, a
diverged point leaves the arrays at its first diverged sample, and the settling times use the running
peak: the last sample with |s_k| > band * max_(j<=k) |s_j| is the last one with |s_k| > band * max_j |s_j|
(from the sample where the overall peak is reached on both thresholds are equal, and that sample is
itself outside the band), so one pass is exact.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..design import Design
from ..plant import substeps
from .spec import AXES, SweepSettings

#: |phi| above this (rad): diverged (as :data:`ipoc_cosim.sweep.evaluate.PHI_DIVERGED`).
PHI_DIVERGED = math.pi / 2
_SINC_SMALL = 1e-4


def _rhs(m0: np.ndarray, m1: np.ndarray, l: np.ndarray, c1: tuple[np.ndarray, np.ndarray, np.ndarray],
         x: np.ndarray, u: np.ndarray, out: np.ndarray, sc: "tuple[np.ndarray, np.ndarray] | None" = None
         ) -> np.ndarray:
    """Eq. (4) on (4, P) states, in the operation order of :func:`ipoc_cosim.plant.rhs_scalar`; c1 holds
    its per-point constant products (-m1 * g, m1 * l, (m0 + m1) * g), which it forms first as well; sc:
    sin and cos of x[2] when already known."""
    nm1g, m1l, m01g = c1
    phi, dphi = x[2], x[3]
    s, c = sc if sc is not None else (np.sin(phi), np.cos(phi))
    den = m0 + m1 * s * s
    w2 = dphi * dphi
    t = m1l * w2 * s
    out[0] = x[1]
    out[1] = (nm1g * s * c + t + u) / den
    out[2] = dphi
    out[3] = (m01g * s - t * c - u * c) / (l * den)
    return out


class _Law:
    """The design's PDC law on (4, P) states, in the operation order of :func:`ipoc_cosim.pdc.pdc_scalar`."""

    def __init__(self, design: Design) -> None:
        self.K = np.asarray(design.K, dtype=float)                    # (16, 4)
        b = np.asarray(design.bounds, dtype=float)                    # (4, 2)
        self.lo, self.hi = b[:, 0][:, None], b[:, 1][:, None]
        self.span = self.hi - self.lo
        self.m0, self.m1 = float(design.params.m0), float(design.params.m1)

    def __call__(self, x: np.ndarray, s: np.ndarray, c: np.ndarray) -> np.ndarray:
        """u (P,) at states x (4, P); s, c: sin and cos of x[2] (shared with the plant's first RK4 stage)."""
        phi, dphi = x[2], x[3]
        small = np.abs(phi) < _SINC_SMALL
        p2 = phi * phi
        sinc = np.where(small, 1.0 - p2 / 6.0 + p2 * p2 / 120.0, s / np.where(small, 1.0, phi))
        prem = np.stack([1.0 / (self.m0 + self.m1 * s * s), c, sinc, dphi * s])  # (4, P)
        v = np.minimum(np.maximum(prem, self.lo), self.hi)
        w0 = (self.hi - v) / self.span
        w = np.stack([w0, 1.0 - w0])                                   # (2, 4, P): w[b, k]
        ab = w[:, None, 0] * w[None, :, 1]                             # (2, 2, P)
        abc = ab[:, :, None] * w[None, None, :, 2]                     # (2, 2, 2, P)
        h = (abc[..., None, :] * w[None, None, None, :, 3]).reshape(16, -1)
        # elementwise only, in the scalar kernel's order: no BLAS product, whose rounding would depend on
        # the chunk's size (a table must not depend on how the points were split into tasks)
        K = self.K
        kx = np.multiply(K[:, 0:1], x[0])                              # (16, P)
        tmp = np.empty_like(kx)
        for j in (1, 2, 3):
            np.multiply(K[:, j:j + 1], x[j], out=tmp)
            np.add(kx, tmp, out=kx)
        np.multiply(h, kx, out=kx)
        return -np.sum(kx, axis=0)   # rows added in order r = 1..16, as u -= h_r (K_r . x)


def simulate(design: Design, settings: SweepSettings, points: np.ndarray) -> list[dict[str, Any]]:
    """Outcome columns (as :func:`ipoc_cosim.sweep.evaluate.classify`) of every point of one controller.

    points: (P, 7) in :data:`AXES` order (phi0, dphi0, x_d0, dx_d0 give x0; m0, m1, l the plant). Returns P
    dicts (peaks, flags, settling times, status, stabilised, message; no V0)."""
    pts = np.asarray(points, dtype=float).reshape(-1, len(AXES))
    col = {a: pts[:, i] for i, a in enumerate(AXES)}
    P = len(pts)
    s = settings
    steps, h = s.steps, s.step
    nsub = substeps(h, s.h_max)
    dt = h / nsub
    half, sixth = 0.5 * dt, dt / 6.0
    law = _Law(design)
    phi_max, dphi_max = float(design.box.phi_max), float(design.box.dphi_max)
    band = s.band

    # working arrays over the live points (diverged points leave them); idx maps them to rows of the result
    idx = np.arange(P)
    x = np.stack([col["x_d0"], col["dx_d0"], col["phi0"], col["dphi0"]])
    m0, m1, l = col["m0"].copy(), col["m1"].copy(), col["l"].copy()
    c1 = (-m1 * s.g, m1 * l, (m0 + m1) * s.g)
    prev = x.copy()
    peak = np.zeros((5, P))           # |x_d|, |dx_d|, |phi|, |dphi|, |u|
    left = np.zeros(P, dtype=bool)
    last_out = np.full((2, P), -1)    # last sample outside the settling band of x_d, phi
    # results by point
    r_peak = np.full((5, P), np.nan)
    r_left = np.zeros(P, dtype=bool)
    r_div = np.full(P, np.nan)
    r_why = np.empty(P, dtype=object)
    r_final = np.full((4, P), np.nan)
    r_last = np.full((2, P), -1)
    r_peak_end = np.zeros((2, P))
    k1, k2, k3, k4 = (np.empty((4, P)) for _ in range(4))
    sp = cp = np.empty(0)  # sin, cos of the previous state's phi (Jacobi), set after the first step
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            sx, cx = np.sin(x[2]), np.cos(x[2])
            if s.algorithm == "gauss-seidel" or k == 0:
                u = law(x, sx, cx)
            else:
                u = law(prev, sp, cp)
            ax = np.abs(x)
            fin = np.isfinite(x).all(axis=0)
            bad = ~fin | ~(ax[2] <= PHI_DIVERGED)
            if bad.any():
                b = np.nonzero(bad)[0]
                keep = np.nonzero(~bad)[0]
                fb = fin[b]
                pk = peak[:, b]
                pk[:4, fb] = np.maximum(pk[:4, fb], ax[:, b][:, fb])
                left_b = left[b] | (fb & ((ax[2, b] > phi_max) | (ax[3, b] > dphi_max)))
                ub = np.abs(u[b])
                uf = np.isfinite(ub)
                pk[4, uf] = np.maximum(pk[4, uf], ub[uf])
                rows = idx[b]
                seen = k > 0  # with no finite sample at all the peaks stay NaN (as classify)
                r_peak[:, rows] = np.where(seen | fb, pk, np.nan)
                r_peak[4, rows] = np.where(seen | uf, pk[4], np.nan)
                r_left[rows] = left_b
                r_div[rows] = k * h
                for j, row in enumerate(rows):
                    r_why[row] = ("non-finite state" if not fb[j] else f"|phi| = {ax[2, b[j]]:.6g} rad > pi/2")
                idx, x, prev, u, ax = idx[keep], x[:, keep], prev[:, keep], u[keep], ax[:, keep]
                sx, cx = sx[keep], cx[keep]
                m0, m1, l = m0[keep], m1[keep], l[keep]
                c1 = tuple(a[keep] for a in c1)
                peak, left, last_out = peak[:, keep], left[keep], last_out[:, keep]
                k1, k2, k3, k4 = (a[:, keep] for a in (k1, k2, k3, k4))
                if not len(idx):
                    break
            np.maximum(peak[:4], ax, out=peak[:4])
            np.maximum(peak[4], np.abs(u), out=peak[4])
            left |= (ax[2] > phi_max) | (ax[3] > dphi_max)
            last_out[0] = np.where(ax[0] > band * peak[0], k, last_out[0])
            last_out[1] = np.where(ax[2] > band * peak[2], k, last_out[1])
            if k == steps:
                break
            prev, sp, cp = x, sx, cx
            for j in range(nsub):
                _rhs(m0, m1, l, c1, x, u, k1, (sx, cx) if j == 0 else None)
                _rhs(m0, m1, l, c1, x + half * k1, u, k2)
                _rhs(m0, m1, l, c1, x + half * k2, u, k3)
                _rhs(m0, m1, l, c1, x + dt * k3, u, k4)
                x = x + sixth * (k1 + 2.0 * (k2 + k3) + k4)
    if len(idx):  # the points that reached stop
        r_peak[:, idx] = peak
        r_left[idx] = left
        r_final[:, idx] = x
        r_last[:, idx] = last_out
        r_peak_end[:, idx] = peak[[0, 2]]
    return [_row(i, r_peak, r_left, r_div, r_why, r_final, r_last, r_peak_end, steps, h, s) for i in range(P)]


def _settle(last: int, peak: float, steps: int, h: float) -> float:
    """:func:`ipoc_cosim.metrics.settling_time` from the last sample outside the band and the peak."""
    if peak == 0.0 or last < 0:
        return 0.0
    return math.inf if last == steps else (last + 1) * h


def _row(i: int, peak: np.ndarray, left: np.ndarray, div: np.ndarray, why: np.ndarray, final: np.ndarray,
         last: np.ndarray, peak_end: np.ndarray, steps: int, h: float, s: SweepSettings) -> dict[str, Any]:
    row: dict[str, Any] = {"peak_xd": float(peak[0, i]), "peak_u": float(peak[4, i]),
                           "peak_phi": float(peak[2, i]), "peak_dphi": float(peak[3, i])}
    row["exceeds_track"] = bool(row["peak_xd"] > s.track_limit)
    row["left_box"] = bool(left[i])
    if math.isfinite(div[i]):
        status = "diverged"
        message = f"{why[i]} at t = {div[i]:.6g} s"
        row.update(t_diverged=float(div[i]), final_norm=math.inf, settle_xd=math.inf, settle_phi=math.inf)
    else:
        status, message = "ok", ""
        row.update(t_diverged=math.nan, final_norm=float(np.max(np.abs(final[:, i]))),
                   settle_xd=_settle(int(last[0, i]), float(peak_end[0, i]), steps, h),
                   settle_phi=_settle(int(last[1, i]), float(peak_end[1, i]), steps, h))
    row["status"] = status
    row["stabilised"] = bool(status == "ok" and row["final_norm"] <= s.tol)
    row["message"] = message
    return row
