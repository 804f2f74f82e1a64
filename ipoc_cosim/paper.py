"""The paper's case (section IV): the three designs compared in the figures, and the values it reports."""
from __future__ import annotations

from .design import Design
from .lmi import theorem1, theorem2
from .lqr import lqr
from .params import PAPER, Params, Preset
from .ts_model import TSModel

#: Theorem 2 settings of section IV.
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
                  preset: Preset = PAPER) -> dict[str, Design]:
    """Theorem 1, Theorem 2 (alpha = 0.9, lambda = 7, C = [x_d; phi], x0 of the paper) and the LQR baseline."""
    model = paper_model(variant, params, preset)
    return {
        "theorem1": theorem1(model, solver=solver),
        "theorem2": theorem2(model, alpha=ALPHA, lam=LAM, x0=preset.x0, solver=solver),
        "lqr": lqr(model),
    }
