"""The sweep's figure: one panel per controller over (phi0, dphi0), with the modelling box as a dashed
rectangle and, for a Theorem 1 / Theorem 2 design, its certified region-of-attraction estimate: the
largest Lyapunov sublevel set {x^T Q x <= c*} inside the box (:mod:`ipoc_cosim.sweep.region`), drawn as
its slice at x_d = dx_d = 0, the ellipse [phi, dphi] Q[2:4, 2:4] [phi, dphi]^T <= c*. The certificate is
for the continuous-time loop (the sweep's runs hold u over each step). The LQR baseline has no nonlinear
certificate: nothing is drawn for it.

A grid sweep is drawn as a heat map (one cell per (phi0, dphi0) grid value), a random sample as a
scatter plot. Colours (``color``):

* ``"outcome"``: per point, stabilised / stabilised but over the track limit / not stabilised /
  diverged / FMU error; when a cell holds several points (other axes vary too), the fraction of them
  that were stabilised (0..1).
* ``"settle_phi"`` / ``"settle_xd"``: the longest settling time (s) over the cell's points; grey where a
  point of the cell was not stabilised.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..atomic import atomic_write
from ..design import Design
from ..errors import InputError
from .region import certified_region, ellipse_slice
from .spec import SweepSettings, SweepSpec

__all__ = ["LABELS", "OUTCOMES", "ellipse_slice", "heatmap", "outcome_codes"]

OUTCOMES: tuple[tuple[str, str], ...] = (
    ("stabilised", "#2ca02c"),
    ("stabilised, track limit exceeded", "#bcbd22"),
    ("not stabilised", "#ff7f0e"),
    ("diverged", "#d62728"),
    ("FMU error", "#000000"),
)
LABELS = {"theorem1": "Theorem 1", "theorem2": "Theorem 2", "lqr": "LQR baseline"}


def outcome_codes(table: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per point: 0 stabilised, 1 stabilised but track limit exceeded, 2 not stabilised, 3 diverged, 4 FMU
    error (indices into :data:`OUTCOMES`)."""
    status = np.asarray(table["status"], dtype=object)
    stab = np.asarray(table["stabilised"], dtype=bool)
    track = np.asarray(table["exceeds_track"], dtype=bool)
    code = np.full(len(status), 2)
    code[stab & ~track] = 0
    code[stab & track] = 1
    code[status == "diverged"] = 3
    code[status == "fmu_error"] = 4
    return code


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted grid values (midpoints, the outer cells symmetric)."""
    if len(values) == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def _cells(phi: np.ndarray, dphi: np.ndarray, value: np.ndarray, reduce: str, px: np.ndarray,
           dx: np.ndarray) -> tuple[np.ndarray, int]:
    """Reduce per-point values onto the (dphi, phi) grid: an array (len(dx), len(px)) and the largest
    number of points in a cell. reduce: "first", "mean" or "max" (NaN if any point is NaN)."""
    ix = np.searchsorted(px, phi)
    iy = np.searchsorted(dx, dphi)
    out = np.full((len(dx), len(px)), np.nan)
    counts = np.zeros((len(dx), len(px)), dtype=int)
    buckets: dict[tuple[int, int], list[float]] = {}
    for i, j, v in zip(iy, ix, value):
        buckets.setdefault((int(i), int(j)), []).append(float(v))
    for (i, j), vs in buckets.items():
        counts[i, j] = len(vs)
        arr = np.asarray(vs)
        if reduce == "first":
            out[i, j] = arr[0]
        elif reduce == "mean":
            out[i, j] = float(arr.mean())
        else:
            out[i, j] = math.nan if np.any(np.isnan(arr)) else float(arr.max())
    return out, int(counts.max()) if counts.size else 0


def heatmap(table: Mapping[str, np.ndarray], designs: Mapping[str, Design], path: "str | Path", *,
            spec: SweepSpec | None = None, settings: SweepSettings | None = None, color: str = "outcome",
            n_points: int | None = None) -> Path:
    """Write the figure (PNG, atomically) to ``path``: a panel per controller of ``designs`` present in
    ``table`` (result columns, see :mod:`ipoc_cosim.sweep.store`). Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch, Rectangle

    if color not in ("outcome", "settle_phi", "settle_xd"):
        raise InputError(f"--color must be outcome, settle_phi or settle_xd, got {color!r}")
    controllers = np.asarray(table["controller"], dtype=object)
    names = [k for k in designs if np.any(controllers == k)]
    if not names:
        raise InputError("the results table holds none of the controllers to draw")
    grid = spec.grid if spec is not None else True
    phi_all = np.asarray(table["phi0"], dtype=float)
    dphi_all = np.asarray(table["dphi0"], dtype=float)
    if spec is not None and spec.grid:
        px = np.asarray(sorted(spec.axes["phi0"].values))
        dx = np.asarray(sorted(spec.axes["dphi0"].values))
    else:
        px, dx = np.unique(phi_all), np.unique(dphi_all)
    as_grid = grid and len(px) > 1 and len(dx) > 1
    codes_all = outcome_codes(table)
    cat_cmap = ListedColormap([c for _, c in OUTCOMES])
    cat_norm = BoundaryNorm(np.arange(-0.5, len(OUTCOMES)), len(OUTCOMES))

    ncols = min(3, len(names))
    nrows = math.ceil(len(names) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.6 * nrows + 0.9), squeeze=False,
                             constrained_layout=True)
    mappable: Any = None
    legend_outcomes = False
    what = {"outcome": "outcome", "settle_phi": "settling time of phi (s)", "settle_xd": "settling time of x_d (s)"}
    for k, name in enumerate(names):
        ax = axes[k // ncols][k % ncols]
        sel = controllers == name
        phi, dphi, codes = phi_all[sel], dphi_all[sel], codes_all[sel]
        stab = np.asarray(table["stabilised"], dtype=bool)[sel]
        if color == "outcome":
            if as_grid:
                cells, most = _cells(phi, dphi, codes, "first", px, dx)
                if most <= 1:
                    ax.pcolormesh(_edges(px), _edges(dx), np.ma.masked_invalid(cells), cmap=cat_cmap, norm=cat_norm)
                    legend_outcomes = True
                else:
                    cells, _ = _cells(phi, dphi, stab.astype(float), "mean", px, dx)
                    mappable = ax.pcolormesh(_edges(px), _edges(dx), np.ma.masked_invalid(cells), cmap="RdYlGn",
                                             vmin=0.0, vmax=1.0)
                    what["outcome"] = f"fraction stabilised (up to {most} points per cell)"
            else:
                ax.scatter(phi, dphi, c=codes, cmap=cat_cmap, norm=cat_norm, s=14, edgecolors="none")
                legend_outcomes = True
        else:
            settle = np.asarray(table[color], dtype=float)[sel]
            settle = np.where(stab, settle, np.nan)
            cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
            if as_grid:
                cells, _ = _cells(phi, dphi, settle, "max", px, dx)
                mappable = ax.pcolormesh(_edges(px), _edges(dx), np.ma.masked_invalid(cells), cmap=cmap)
            else:
                ax.scatter(phi[~stab], dphi[~stab], c="0.8", s=14, edgecolors="none")
                mappable = ax.scatter(phi[stab], dphi[stab], c=settle[stab], cmap=cmap, s=14, edgecolors="none")
        design = designs[name]
        region = certified_region(design)
        if region is not None:
            e = ellipse_slice(design.Q, level=region.c)
            label = ("certified: largest {xᵀQx ≤ c*} in the box, slice x_d = dx_d = 0" if region.certified else
                     "largest {xᵀQx ≤ c*} in the box (printed T–S model: not a certificate), slice x_d = dx_d = 0")
            ax.plot(e[:, 0], e[:, 1], color="white", lw=3.0)
            ax.plot(e[:, 0], e[:, 1], color="navy" if region.certified else "purple", lw=1.4, label=label)
        if region is not None and design.x0:
            # the ellipsoid Theorem 2's LMI puts x0 in (what the paper draws); a certificate only inside the box
            e1 = ellipse_slice(design.Q, level=1.0)
            ax.plot(e1[:, 0], e1[:, 1], color="navy", lw=1.0, ls=":",
                    label="design ellipsoid {xᵀQx ≤ 1} ∋ x0 (Theorem 2's LMI), slice x_d = dx_d = 0")
            ax.plot([design.x0[2]], [design.x0[3]], marker="*", ms=9, color="navy", mec="white", ls="none",
                    label="design x0 (phi0, dphi0)")
        if region is None:
            ax.text(0.02, 0.02, "no certified region (LQR: no nonlinear certificate)", transform=ax.transAxes,
                    fontsize=7.5, color="0.15", bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})
        b = design.box
        ax.add_patch(Rectangle((-b.phi_max, -b.dphi_max), 2 * b.phi_max, 2 * b.dphi_max, fill=False, ls="--",
                               lw=1.0, color="0.25", label="modelling box"))
        if as_grid:
            ex, ey = _edges(px), _edges(dx)
        else:
            pad_x = 0.05 * max(np.ptp(phi_all), 1e-3)
            pad_y = 0.05 * max(np.ptp(dphi_all), 1e-3)
            ex = np.array([phi_all.min() - pad_x, phi_all.max() + pad_x])
            ey = np.array([dphi_all.min() - pad_y, dphi_all.max() + pad_y])
        ax.set_xlim(ex[0], ex[-1])
        ax.set_ylim(ey[0], ey[-1])
        n_stab, n_div = int(np.sum(stab)), int(np.sum(codes == 3))
        cstar = f", c* = {region.c:.3g}" if region is not None else ""
        ax.set_title(f"{LABELS.get(name, name)} ({design.theorem}): {n_stab}/{int(np.sum(sel))} stabilised, "
                     f"{n_div} diverged{cstar}", fontsize=9.5)
        ax.set_xlabel("phi0 (rad)")
        ax.set_ylabel("dphi0 (rad/s)")
    for k in range(len(names), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    handles, seen = [], set()
    for k in range(len(names)):
        for h, lab in zip(*axes[k // ncols][k % ncols].get_legend_handles_labels()):
            if lab not in seen:
                seen.add(lab)
                handles.append(h)
    if legend_outcomes:
        handles += [Patch(color=c, label=lab) for lab, c in OUTCOMES]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), fontsize=8, frameon=False)
    if mappable is not None:
        fig.colorbar(mappable, ax=axes.ravel().tolist(), shrink=0.85, label=what[color])
    head = "Sweep over (phi0, dphi0)"
    if settings is not None:
        head += f": {settings.engine} engine, {settings.stop:g} s at {settings.step:g} s ({settings.algorithm}), " \
                f"stabilised = max|x(end)| <= {settings.tol:g}, track limit {settings.track_limit:g} m"
    if n_points is not None and len(controllers) < n_points:
        head += f" — partial: {len(controllers)} of {n_points} points"
    fig.suptitle(head + f"\ncolour: {what[color]}; outline (T–S designs): the largest Lyapunov sublevel set "
                 "{xᵀQx ≤ c*} inside the modelling box (certified region of attraction of the continuous loop), "
                 "its slice at x_d = dx_d = 0; dashed: modelling box", fontsize=9.5)
    path = Path(path)
    try:
        atomic_write(path, lambda handle: fig.savefig(handle, format="png", dpi=110))
    finally:
        plt.close(fig)
    return path
