"""The certified region-of-attraction estimate of a T–S design, as the sweep's figure draws it.

For a Theorem 1 or Theorem 2 design the LMIs make V(x) = x^T Q x decrease along every closed-loop
trajectory of the T–S model, which equals the plant eq. (4) inside the modelling box
|phi| <= phi_max, |dphi| <= dphi_max (the ``exact`` model variant). A sublevel set {x^T Q x <= c} that lies
inside the box is therefore invariant and every trajectory starting in it converges: the largest such c,

    c* = min_i b_i^2 / (e_i^T Q^-1 e_i)   over the box's constraints |e_i^T x| <= b_i

(max of e_i^T x over {x^T Q x <= c} is sqrt(c e_i^T Q^-1 e_i)), gives the certified estimate. The
figure draws its slice at x_d = dx_d = 0, the ellipse {[phi, dphi] Q[2:4, 2:4] [phi, dphi]^T <= c*}.

{x^T Q x <= 1} itself means nothing in general: for Theorem 1 the scale of Q is arbitrary, Theorem 2's
LMI only puts x0 in it (and need not keep it in the box), and the LQR baseline's Q is its Riccati matrix
(no nonlinear certificate, :func:`certified_region` returns None). With the ``paper`` model variant (the
printed eq. 9, which does not reproduce eq. 4) the same set is computed but certifies nothing about the
plant; :attr:`CertifiedRegion.certified` says so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import Design
from ..errors import InputError
from ..params import Box

__all__ = ["BOX_STATES", "CertifiedRegion", "certified_region", "ellipse_slice", "largest_level_in_box",
           "level_extent"]

#: State index and name of each modelling-box constraint |x[i]| <= bound.
BOX_STATES: tuple[tuple[int, str], ...] = ((2, "phi"), (3, "dphi"))


@dataclass(frozen=True)
class CertifiedRegion:
    """{x^T Q x <= c} with c = c*, the largest level inside the modelling box.

    binding: the box constraint it touches ("phi" or "dphi"); phi_max, dphi_max: max |phi| (rad),
    |dphi| (rad/s) over the 4-D set (the binding one equals its box bound); slice_phi, slice_dphi: the
    same over its slice at x_d = dx_d = 0 (what the figure draws); certified: the design's T–S model is
    the exact one (otherwise the set certifies nothing about the plant).
    """

    c: float
    binding: str
    phi_max: float
    dphi_max: float
    slice_phi: float
    slice_dphi: float
    certified: bool


def _spd(Q: np.ndarray, n: int) -> np.ndarray:
    q = np.asarray(Q, dtype=float)
    if q.shape != (n, n) or not np.all(np.isfinite(q)):
        raise InputError(f"Q must be a finite ({n}, {n}) matrix, got shape {q.shape}")
    q = 0.5 * (q + q.T)
    if np.linalg.eigvalsh(q)[0] <= 0:
        raise InputError("Q is not positive definite")
    return q


def level_extent(Q: np.ndarray, c: float, i: int) -> float:
    """max |x_i| over {x^T Q x <= c}: sqrt(c (Q^-1)_ii)."""
    q = _spd(Q, len(np.asarray(Q)))
    return math.sqrt(c * float(np.linalg.inv(q)[i, i]))


def largest_level_in_box(Q: np.ndarray, box: Box) -> tuple[float, str]:
    """(c*, binding constraint name): the largest c with {x^T Q x <= c} (x = (x_d, dx_d, phi, dphi), Q
    (4, 4) positive definite) inside |phi| <= box.phi_max, |dphi| <= box.dphi_max."""
    z = np.linalg.inv(_spd(Q, 4))
    bounds = {"phi": box.phi_max, "dphi": box.dphi_max}
    levels = {name: bounds[name] ** 2 / float(z[i, i]) for i, name in BOX_STATES}
    binding = min(levels, key=levels.__getitem__)
    return levels[binding], binding


def certified_region(design: Design) -> CertifiedRegion | None:
    """The certified estimate of a Theorem 1 / Theorem 2 design (see the module docstring); None for LQR."""
    if design.theorem not in ("theorem1", "theorem2"):
        return None
    Q = design.Q
    c, binding = largest_level_in_box(Q, design.box)
    qs = _spd(Q[2:4, 2:4], 2)
    return CertifiedRegion(c=c, binding=binding, phi_max=level_extent(Q, c, 2), dphi_max=level_extent(Q, c, 3),
                           slice_phi=level_extent(qs, c, 0), slice_dphi=level_extent(qs, c, 1),
                           certified=design.variant == "exact")


def ellipse_slice(Q: np.ndarray, n: int = 241, level: float = 1.0) -> np.ndarray:
    """Boundary of the slice at x_d = dx_d = 0 of {x^T Q x <= level}, i.e. of
    {[phi, dphi] Q[2:4,2:4] [phi, dphi]^T <= level}: shape (n, 2) (rad, rad/s), closed (first = last)."""
    if not (math.isfinite(level) and level > 0):
        raise InputError(f"level must be a finite number > 0, got {level!r}")
    try:
        q = _spd(np.asarray(Q, dtype=float)[2:4, 2:4], 2)
    except ValueError:
        raise InputError("Q[2:4, 2:4] is not positive definite") from None
    w, v = np.linalg.eigh(q)
    theta = np.linspace(0.0, 2.0 * math.pi, n)
    return (v @ np.diag(np.sqrt(level / w)) @ np.vstack([np.cos(theta), np.sin(theta)])).T
