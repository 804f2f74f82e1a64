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
the last bits of numpy's sin/cos against libm's (on this machine: bit for bit). Every operation writes into
buffers allocated once per chunk (:class:`_Scratch`; reallocated, smaller, only when points diverge), so
a step allocates nothing; the cost per point falls with the chunk's width (numpy's per-call overhead).

The outcome columns are those of :func:`ipoc_cosim.sweep.evaluate.classify`, computed on the fly (no
trajectory is stored), with the judge's rules (:mod:`ipoc_cosim.judge`) in vectorised form, its limits
(:data:`ipoc_cosim.judge.LIMITS`) and its words: rule 1 (a non-finite state or |phi| > phi_fallen) at every
sample, a diverged point leaving the arrays at its first diverged sample; rule 2 (V(stop) > V(0) + v_growth,
V by :func:`ipoc_cosim.judge.design_lyapunov`, as the reference engine gives the judge) on the points that
reach stop; the box rule on the finite samples up to the divergence (tests/test_judge.py: these verdicts
equal the judge's on the reference engine's trajectories). Peaks are over the finite samples up to and
including the first diverged one, and the settling times use the running
peak: the last sample with |s_k| > band * max_(j<=k) |s_j| is the last one with |s_k| > band * max_j |s_j|
(from the sample where the overall peak is reached on both thresholds are equal, and that sample is
itself outside the band), so one pass is exact.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..design import Design
from ..errors import InputError
from ..judge import LIMITS, design_lyapunov, fallen_reason, nonfinite_reason, v_growth_reason
from ..plant import substeps
from .spec import AXES, SweepSettings

__all__ = ["simulate_batch"]
_SINC_SMALL = 1e-4


def _rhs(p: "_Plant", x: np.ndarray, u: np.ndarray, out: np.ndarray, b: "_Scratch",
         sc: "tuple[np.ndarray, np.ndarray] | None" = None) -> None:
    """Eq. (4) on (4, n) states into out (4, n), in the operation order of :func:`ipoc_cosim.plant.rhs_scalar`
    (its per-point constant products -m1 * g, m1 * l, (m0 + m1) * g formed first, as there); sc: sin and cos
    of x[2] when already known. Every intermediate goes to b's buffers (no allocation)."""
    phi, dphi = x[2], x[3]
    if sc is None:
        s, c = np.sin(phi, out=b.s), np.cos(phi, out=b.c)
    else:
        s, c = sc
    den, w2, t, tmp = b.den, b.w2, b.t, b.tmp
    np.multiply(p.m1, s, out=den)
    np.multiply(den, s, out=den)
    np.add(p.m0, den, out=den)                 # m0 + m1 * s * s
    np.multiply(dphi, dphi, out=w2)
    np.multiply(p.m1l, w2, out=t)
    np.multiply(t, s, out=t)                   # m1 * l * w2 * s
    np.copyto(out[0], x[1])
    o1 = out[1]
    np.multiply(p.nm1g, s, out=o1)
    np.multiply(o1, c, out=o1)
    np.add(o1, t, out=o1)
    np.add(o1, u, out=o1)
    np.divide(o1, den, out=o1)                 # (-m1 g s c + t + u) / den
    np.copyto(out[2], dphi)
    o3 = out[3]
    np.multiply(p.m01g, s, out=o3)
    np.multiply(t, c, out=tmp)
    np.subtract(o3, tmp, out=o3)
    np.multiply(u, c, out=tmp)
    np.subtract(o3, tmp, out=o3)
    np.multiply(p.l, den, out=tmp)
    np.divide(o3, tmp, out=o3)                 # ((m0 + m1) g s - t c - u c) / (l den)


class _Plant:
    """Per-point plant parameters (n,) and eq. (4)'s constant products, formed as rhs_scalar forms them."""

    def __init__(self, m0: np.ndarray, m1: np.ndarray, l: np.ndarray, g: float) -> None:
        self.m0, self.m1, self.l = m0, m1, l
        self.nm1g, self.m1l, self.m01g = -m1 * g, m1 * l, (m0 + m1) * g

    def take(self, keep: np.ndarray) -> "_Plant":
        new = object.__new__(_Plant)
        for k, v in vars(self).items():
            setattr(new, k, v[keep])
        return new


class _Scratch:
    """Work buffers for n live points: RK4 stages, plant and law intermediates (reallocated only when
    points leave)."""

    def __init__(self, n: int) -> None:
        e = np.empty
        self.k1, self.k2, self.k3, self.k4, self.xs, self.acc = (e((4, n)) for _ in range(6))
        self.s, self.c, self.den, self.w2, self.t, self.tmp = (e(n) for _ in range(6))
        self.prem, self.w = e((4, n)), e((2, 4, n))
        self.ab, self.abc, self.h = e((2, 2, n)), e((2, 2, 2, n)), e((2, 2, 2, 2, n))
        self.h16 = self.h.reshape(16, n)
        w, ab, abc, h = self.w, self.ab, self.abc, self.h
        # the rule weights' products as (factor, factor, result) rows, in memberships_scalar's order:
        # h[a, b, c, d] = ((w[a, 0] w[b, 1]) w[c, 2]) w[d, 3]; 1-d products beat broadcasting ones here
        self.products = ([(w[i, 0], w[j, 1], ab[i, j]) for i in (0, 1) for j in (0, 1)]
                         + [(ab[i, j], w[k, 2], abc[i, j, k]) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
                         + [(abc[i, j, k], w[m, 3], h[i, j, k, m]) for i in (0, 1) for j in (0, 1) for k in (0, 1)
                            for m in (0, 1)])
        self.kx, self.kt = e((16, n)), e((16, n))
        self.small, self.b1, self.b2, self.fin4 = e(n, bool), e(n, bool), e(n, bool), e((4, n), bool)
        self.ax, self.au, self.peak_band = e((4, n)), e(n), e(n)


class _Law:
    """The design's PDC law on (4, n) states, in the operation order of :func:`ipoc_cosim.pdc.pdc_scalar`."""

    def __init__(self, design: Design) -> None:
        if design.law != "pdc":
            raise InputError(f"{design.name}: the batch engine runs the PDC law; a {design.law} design needs "
                             "--engine reference")
        self.K = np.asarray(design.K, dtype=float)                    # (16, 4)
        self.Kc = tuple(np.ascontiguousarray(self.K[:, j:j + 1]) for j in range(4))
        b = np.asarray(design.bounds, dtype=float)                    # (4, 2)
        self.lo, self.hi = b[:, 0][:, None], b[:, 1][:, None]
        self.span = self.hi - self.lo
        self.m0, self.m1 = float(design.params.m0), float(design.params.m1)

    def __call__(self, x: np.ndarray, s: np.ndarray, c: np.ndarray, out: np.ndarray, b: _Scratch) -> None:
        """u (n,) into out at states x (4, n); s, c: sin and cos of x[2] (shared with the plant's first RK4
        stage)."""
        phi, dphi = x[2], x[3]
        pr = b.prem
        np.multiply(self.m1, s, out=pr[0])
        np.multiply(pr[0], s, out=pr[0])
        np.add(self.m0, pr[0], out=pr[0])
        np.divide(1.0, pr[0], out=pr[0])                               # 1 / (m0 + m1 s s)
        np.copyto(pr[1], c)
        np.divide(s, phi, out=pr[2])                                   # sinc, |phi| >= 1e-4
        np.abs(phi, out=b.tmp)
        np.less(b.tmp, _SINC_SMALL, out=b.small)
        if b.small.any():                                              # its series below 1e-4
            i = np.flatnonzero(b.small)
            p2 = phi[i] * phi[i]
            pr[2, i] = 1.0 - p2 / 6.0 + p2 * p2 / 120.0
        np.multiply(dphi, s, out=pr[3])
        np.maximum(pr, self.lo, out=pr)
        np.minimum(pr, self.hi, out=pr)
        w = b.w                                                        # (2, 4, n): w[b, k]
        np.subtract(self.hi, pr, out=w[0])
        np.divide(w[0], self.span, out=w[0])
        np.subtract(1.0, w[0], out=w[1])
        for f1, f2, o in b.products:                                   # h (16, n)
            np.multiply(f1, f2, out=o)
        # elementwise only, in the scalar kernel's order: no BLAS product, whose rounding would depend on
        # the chunk's size (a table must not depend on how the points were split into tasks)
        kx, kt = b.kx, b.kt
        np.multiply(self.Kc[0], x[0], out=kx)                          # (16, n)
        for j in (1, 2, 3):
            np.multiply(self.Kc[j], x[j], out=kt)
            np.add(kx, kt, out=kx)
        np.multiply(b.h16, kx, out=kx)
        np.sum(kx, axis=0, out=out)   # rows added in order r = 1..16, as u -= h_r (K_r . x)
        np.negative(out, out=out)


def simulate_batch(design: Design, settings: SweepSettings, points: np.ndarray) -> list[dict[str, Any]]:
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
    jacobi = s.algorithm != "gauss-seidel"
    phi_max, dphi_max = float(design.box.phi_max), float(design.box.dphi_max)
    band = s.band
    phi_fallen = LIMITS.phi_fallen

    # working arrays over the live points (diverged points leave them); idx maps them to rows of the result.
    # Each step works in place in preallocated buffers, reallocated (smaller) only when points leave.
    idx = np.arange(P)
    x = np.stack([col["x_d0"], col["dx_d0"], col["phi0"], col["dphi0"]])
    x0 = x.copy()                     # (4, P): V's start value for the judge's rule 2
    plant = _Plant(col["m0"].copy(), col["m1"].copy(), col["l"].copy(), s.g)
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
    b = _Scratch(P)
    u, prev = np.empty(P), np.empty((4, P))
    sx, cx, sp, cp = (np.empty(P) for _ in range(4))  # sin, cos of this and (Jacobi) the previous state's phi
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            np.sin(x[2], out=sx)
            np.cos(x[2], out=cx)
            if jacobi and k > 0:
                law(prev, sp, cp, u, b)
            else:
                law(x, sx, cx, u, b)
            ax = np.abs(x, out=b.ax)
            np.isfinite(x, out=b.fin4)
            fin = b.fin4.all(axis=0)
            np.less_equal(ax[2], phi_fallen, out=b.b1)
            bad = ~(fin & b.b1)
            if bad.any():
                bi = np.nonzero(bad)[0]
                keep = np.nonzero(~bad)[0]
                fb = fin[bi]
                pk = peak[:, bi]
                pk[:4, fb] = np.maximum(pk[:4, fb], ax[:, bi][:, fb])
                left_b = left[bi] | (fb & ((ax[2, bi] > phi_max) | (ax[3, bi] > dphi_max)))
                ub = np.abs(u[bi])
                uf = np.isfinite(ub)
                pk[4, uf] = np.maximum(pk[4, uf], ub[uf])
                rows = idx[bi]
                seen = k > 0  # with no finite sample at all the peaks stay NaN (as classify)
                r_peak[:, rows] = np.where(seen | fb, pk, np.nan)
                r_peak[4, rows] = np.where(seen | uf, pk[4], np.nan)
                r_left[rows] = left_b
                r_div[rows] = k * h
                for j, row in enumerate(rows):  # the judge's rule 1 and its words
                    r_why[row] = nonfinite_reason(k * h) if not fb[j] else fallen_reason(ax[2, bi[j]], k * h)
                n = len(keep)
                if not n:
                    idx = idx[keep]
                    break
                idx, x, u, sx, cx = idx[keep], x[:, keep], u[keep], sx[keep], cx[keep]
                plant = plant.take(keep)
                peak, left, last_out = peak[:, keep], left[keep], last_out[:, keep]
                b = _Scratch(n)
                ax = b.ax
                np.abs(x, out=ax)
                prev, sp, cp = np.empty((4, n)), np.empty(n), np.empty(n)
            np.maximum(peak[:4], ax, out=peak[:4])
            np.abs(u, out=b.au)
            np.maximum(peak[4], b.au, out=peak[4])
            np.greater(ax[2], phi_max, out=b.b1)
            np.greater(ax[3], dphi_max, out=b.b2)
            np.logical_or(b.b1, b.b2, out=b.b1)
            np.logical_or(left, b.b1, out=left)
            for r, a in ((0, 0), (1, 2)):
                np.multiply(band, peak[a], out=b.peak_band)
                np.greater(ax[a], b.peak_band, out=b.b1)
                np.copyto(last_out[r], k, where=b.b1)
            if k == steps:
                break
            if jacobi:
                np.copyto(prev, x)
            k1, k2, k3, k4, xs, acc = b.k1, b.k2, b.k3, b.k4, b.xs, b.acc
            for j in range(nsub):
                _rhs(plant, x, u, k1, b, (sx, cx) if j == 0 else None)
                np.multiply(half, k1, out=xs)
                np.add(x, xs, out=xs)
                _rhs(plant, xs, u, k2, b)
                np.multiply(half, k2, out=xs)
                np.add(x, xs, out=xs)
                _rhs(plant, xs, u, k3, b)
                np.multiply(dt, k3, out=xs)
                np.add(x, xs, out=xs)
                _rhs(plant, xs, u, k4, b)
                np.add(k2, k3, out=acc)
                np.multiply(2.0, acc, out=acc)
                np.add(k1, acc, out=acc)
                np.add(acc, k4, out=acc)
                np.multiply(sixth, acc, out=acc)
                np.add(x, acc, out=x)      # x + sixth * (k1 + 2 (k2 + k3) + k4)
            sx, sp, cx, cp = sp, sx, cp, cx  # sp, cp: sin, cos of the state the step started from
    if len(idx):  # the points that reached stop
        r_peak[:, idx] = peak
        r_left[idx] = left
        r_final[:, idx] = x
        r_last[:, idx] = last_out
        r_peak_end[:, idx] = peak[[0, 2]]
        for row in idx:  # the judge's rule 2: V(stop) > V(0) + v_growth, V the design's at the states
            v0, v1 = design_lyapunov(design, x0[:, row]), design_lyapunov(design, r_final[:, row])
            if steps > 0 and math.isfinite(v0) and v1 > v0 + LIMITS.v_growth:
                r_div[row] = steps * h
                r_why[row] = v_growth_reason(v0, 0.0, v1, steps * h)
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
        message = why[i]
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
