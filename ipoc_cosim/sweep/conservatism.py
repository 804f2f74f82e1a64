"""An honest conservatism measure of a certified design (replacing "converged area / certified area").

For a design with an objective (:mod:`ipoc_cosim.certified_lmi`; its certified set is a maximum, not whatever
point a feasibility solver returned), on the slice x_d = dx_d = 0:

* **fill** = certified slice / box slice (4 phi_max dphi_max): how much of the region where the T–S model is
  exact the certificate covers (:class:`ipoc_cosim.containment.CertifiedSet`);
* a start **converges** when its sampled-data trajectory (u held over each step, RK4 sub-steps: the
  co-simulation's semantics) enters the certified set {V <= c*} within the horizon — from there the certificate
  takes over, so no tolerance on the final state and no slow tail decides it; a start leaving |phi| < pi/2 or
  turning non-finite diverged;
* the **window** of starts begins at the box and is widened (x 1.5 per axis, up to |phi0| <= 1.5 rad and
  |dphi0| <= 8 dphi_max) until no start on its border converges; if that limit is reached first, the count of
  converging border starts is reported (the converged area is then a lower bound);
* **coverage** = certified slice / converged area: the share of the (sampled) region of attraction the
  certificate proves.

Pure numpy (the design core's plant, law and V); no FMI.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

from ..design import Design
from ..fuzzy_lyapunov import lyapunov
from ..judge import LIMITS
from ..plant import rk4_step, substeps
from ..reference import law

__all__ = ["Conservatism", "conservatism", "entered", "conservatism_lines", "WIDEN", "PHI_LIMIT"]

WIDEN = 1.5
PHI_LIMIT = 1.5
DPHI_LIMIT_BOXES = 8.0


def entered(design: Design, starts: np.ndarray, c: float, stop: float = 10.0, step: float = 1e-3,
            h_max: float = 1e-3) -> np.ndarray:
    """Whether each start (n, 4) enters {V <= c} within ``stop`` (s) under the sampled-data loop on the
    design's plant (Gauss–Seidel, u held over ``step``, RK4 with sub-steps <= h_max) → bool (n,)."""
    x = np.array(starts, dtype=float)
    u_of = law(design)
    Za, Zb = design.lyapunov_vertices
    inside = lyapunov(x, Za, Zb, design.bounds) <= c
    live = np.flatnonzero(~inside)
    nsub = substeps(step, h_max)
    for _ in range(int(round(stop / step))):
        if live.size == 0:
            break
        xl = x[live]
        with np.errstate(all="ignore"):
            xl = rk4_step(design.params, xl, u_of(xl), step, nsub)
        x[live] = xl
        ok = np.all(np.isfinite(xl), axis=1) & (np.abs(xl[:, 2]) <= LIMITS.phi_fallen)  # the judge's rule 1
        now = np.zeros(len(live), bool)
        now[ok] = lyapunov(xl[ok], Za, Zb, design.bounds) <= c
        inside[live[now]] = True
        live = live[ok & ~now]
    return inside


@dataclass(frozen=True)
class Conservatism:
    """One design's measure (areas in rad^2/s; window half-widths in rad, rad/s)."""

    controller: str
    objective: str
    fill: float
    certified_area: float
    converged_area: float
    coverage: float
    window_phi: float
    window_dphi: float
    widenings: int
    border_converged: int
    points: int

    @property
    def closed(self) -> bool:
        """No start on the final window's border converged: the window holds the whole converging slice."""
        return self.border_converged == 0


def _grid(wp: float, wd: float, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    phi, dphi = np.meshgrid(np.linspace(-wp, wp, n), np.linspace(-wd, wd, n), indexing="ij")
    starts = np.stack([np.zeros(n * n), np.zeros(n * n), phi.ravel(), dphi.ravel()], axis=1)
    border = np.zeros((n, n), bool)
    border[[0, -1], :] = border[:, [0, -1]] = True
    return starts, border.ravel(), (2 * wp / (n - 1)) * (2 * wd / (n - 1))


def conservatism(name: str, design: Design, n: int = 61, stop: float = 10.0, step: float = 1e-3) -> Conservatism:
    """The measure of one design (see the module docstring) on n x n grids of (phi0, dphi0)."""
    cs = design.certified_set()
    box = design.box
    wp, wd = box.phi_max, box.dphi_max
    widenings = 0
    while True:
        starts, border, cell = _grid(wp, wd, n)
        conv = entered(design, starts, cs.c, stop, step)
        on_border = int(np.sum(conv & border))
        at_limit = wp >= PHI_LIMIT and wd >= DPHI_LIMIT_BOXES * box.dphi_max
        if on_border == 0 or at_limit:
            break
        wp, wd = min(wp * WIDEN, PHI_LIMIT), min(wd * WIDEN, DPHI_LIMIT_BOXES * box.dphi_max)
        widenings += 1
    area = float(np.sum(conv)) * cell
    return Conservatism(name, str(design.objective), cs.fill, cs.area, area, cs.area / area if area else math.nan,
                        wp, wd, widenings, on_border, n * n)


def conservatism_lines(designs: Mapping[str, Design], stop: float = 10.0, step: float = 1e-3,
                       n: int = 61) -> tuple[list[str], list[dict]]:
    """Summary lines and JSON records of the measure for every design with an objective (one line saying why
    for the others)."""
    lines, records = [], []
    for name, d in designs.items():
        if d.objective is None:
            why = "no certificate" if d.theorem == "lqr" else \
                "no objective: its certified set is whatever point the solver returned"
            lines.append(f"  {name:10s} conservatism: not computed ({why})")
            continue
        m = conservatism(name, d, n, stop, step)
        border = "window closed (no border start converges)" if m.closed else \
            f"window at its limit: {m.border_converged} border starts converge, the converged area is a lower bound"
        lines.append(f"  {name:10s} conservatism ({m.objective} objective): fill {100 * m.fill:.1f} % of the box slice; "
                     f"certified {m.certified_area:.4g} of {m.converged_area:.4g} rad^2/s converging into it "
                     f"within {stop:g} s = coverage {100 * m.coverage:.1f} %; window |phi0| <= {m.window_phi:.3g} rad, "
                     f"|dphi0| <= {m.window_dphi:.3g} rad/s after {m.widenings} widening(s), {border}")
        records.append(asdict(m))
    return lines, records
