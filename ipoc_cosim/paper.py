"""The paper's case (section IV), in one place: its plant, box and initial state (:data:`PAPER`), the Theorem 2
settings (:data:`ALPHA`, :data:`LAM`), the paper's three designs (:func:`paper_designs`), the two certified designs
``run`` adds beside them (:func:`certified_designs`, :func:`run_designs`) and the numbers the paper reports
(:data:`REPORTED`).

The wiring of a closed loop is :mod:`ipoc_cosim.closed_loop`; the end-to-end run (designs → FMUs →
co-simulations → figures) is :mod:`ipoc_cosim.experiment`. Light to import: the LMI solver loads only when
:func:`paper_designs` runs.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .params import G_EARTH, Box, Params, Preset
from .ts_model import TSModel

if TYPE_CHECKING:
    from .design import Design

__all__ = ["ALPHA", "CERTIFIED_TOL", "LAM", "PAPER", "REPORTED", "certified_designs", "paper_designs", "paper_model",
           "run_designs", "whose"]

#: Section IV: cart m0 = 1.5 kg, pendulum m1 = 0.3 kg, l = 0.3 m, the modelling box |phi| <= pi/3 rad,
#: |dphi| <= 6 rad/s and x0 = (0, 0, pi/6, 0), with g = 9.81 m/s^2 instead of the printed 0.3 (docs/design.md).
PAPER = Preset(params=Params(m0=1.5, m1=0.3, l=0.3, g=G_EARTH), box=Box(phi_max=math.pi / 3, dphi_max=6.0),
               x0=(0.0, 0.0, math.pi / 6, 0.0))



def whose(params: Params) -> str:
    """How the FMUs' documentation names a plant built with ``params`` (``build_all(whose=...)``): "paper's" for
    the paper's own (``PAPER.params``), else "" (a plant of its own)."""
    return "paper's" if params == PAPER.params else ""


#: Theorem 2 settings of section IV: decay rate alpha (1/s) and output bound lambda on y = [x_d; phi].
ALPHA = 0.9
LAM = 7.0

#: What the paper reports for figures 2 and 4 (read off its text): peak |x_d| (m), settling of x_d and phi (s).
REPORTED: dict[str, dict[str, float]] = {
    "theorem1": {"peak_xd": 1.7, "settle_xd": 30.0, "settle_phi": 5.0},
    "theorem2": {"peak_xd": 0.6, "settle_xd": 2.0, "settle_phi": 2.5},
}


def paper_model(variant: str = "exact", params: Params | None = None, preset: Preset = PAPER) -> TSModel:
    """The T–S model of the paper's plant and box (g = 9.81 unless params say otherwise)."""
    return TSModel(params=params or preset.params, box=preset.box, variant=variant)


def paper_designs(variant: str = "exact", params: Params | None = None, solver: str = "CLARABEL",
                  preset: Preset = PAPER) -> "dict[str, Design]":
    """Theorem 1, Theorem 2 (alpha = 0.9, lambda = 7, C = [x_d; phi], x0 of the paper) and the LQR baseline."""
    from .lmi import theorem1, theorem2
    from .lqr import lqr_design

    model = paper_model(variant, params, preset)
    return {
        "theorem1": theorem1(model, solver=solver),
        "theorem2": theorem2(model, alpha=ALPHA, lam=LAM, x0=preset.x0, solver=solver),
        "lqr": lqr_design(model),
    }


def run_designs(variant: str = "exact", params: Params | None = None, preset: Preset = PAPER) -> "dict[str, Design]":
    """What ``ipoc-cosim run`` compares: :func:`paper_designs` and the two certified designs
    (:func:`certified_designs`) beside them."""
    return {**paper_designs(variant, params, preset=preset),
            **certified_designs(paper_model(variant, params, preset), preset.x0)}


#: Bisection tolerance (1/s) on the largest decay rate of the certified designs :func:`run_designs` adds.
CERTIFIED_TOL = 1e-2


def certified_designs(model: TSModel, x0: "tuple[float, ...]") -> "dict[str, Design]":
    """The certified designs ``run`` compares with the paper's: "certified" (quadratic V, x0 inside the certified
    set, the largest decay rate alpha; no lambda) and "fuzzy" (the fuzzy Lyapunov function with the same
    objective), each bisected to :data:`CERTIFIED_TOL` (about a second each)."""
    from dataclasses import replace

    from .certified_blocks import CertifiedOptions
    from .certified_lmi import design

    out = {}
    for name, lyap in (("certified", "quadratic"), ("fuzzy", "fuzzy")):
        d = design(model, CertifiedOptions(lyapunov=lyap, objective="alpha", x0=tuple(x0)), tol=CERTIFIED_TOL)
        out[name] = replace(d, options={**d.options, "name": name})
    return out
