"""How a closed-loop run is judged: the limits (:class:`Limits`), the rules (:func:`judge`) and the sub-step rule
(:func:`check_substeps`), for every caller: ``run`` and ``simulate`` (through :func:`ipoc_cosim.closed_loop.assess`
on the co-simulation's log), the sweep engines (FMU, reference: :func:`ipoc_cosim.sweep.evaluate.classify`; the
batch engine applies the same rules vectorised, with the same limits and reasons, tested equal), and the plant
FMUs, which refuse a step of more than :data:`ipoc_cosim.plant.MAX_SUBSTEPS` RK4 sub-steps.

The rules, on the samples t_k (s), x_k = (x_d, dx_d, phi, dphi) of one run, in this order:

1. **diverged** at the first sample whose state is non-finite or has |phi| > ``phi_fallen`` (pi/2: the pendulum
   fell below the horizontal); or, when the plant stopped the run because its state became non-finite
   (``blew_up_at``: the step it failed in), there;
2. **diverged** when the run is complete and the Lyapunov value V (the controller's, or the design's V at the
   states) ends above its start value: V(t_end) > V(t_0) + ``v_growth`` (judged at the last sample);
3. **left the box** when some sample (up to the divergence) lies outside the design's modelling box: the
   controller's ``in_box`` output false, or a finite state with |phi| > phi_max or |dphi| > dphi_max; from
   there the T–S model, and its certificate, no longer describe the plant;
4. else **completed**.

``run`` and ``simulate`` report :attr:`Verdict.status`. A sweep's table keeps leaving the box as a column beside
the status, since a point may leave the box and still be stabilised: its ``diverged`` is rules 1–2, ``ok`` is
``completed`` or ``left the box`` (``left_box`` = rule 3, also for diverged points), and ``fmu_error`` a run an
FMU stopped that rule 1 does not call diverged.

Pure functions on numpy arrays (no FMI, no files).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .checks import positive
from .errors import InputError
from .plant import MAX_SUBSTEPS, substep_refusal, substeps

__all__ = ["LIMITS", "Limits", "MAX_SUBSTEPS", "Verdict", "box_reason", "check_substeps", "design_lyapunov",
           "fallen_reason", "judge", "nonfinite_reason", "v_growth_reason"]


@dataclass(frozen=True)
class Limits:
    """phi_fallen (rad): |phi| above it is a fallen pendulum; v_growth: V may end at most this above its start
    value. (The sub-step limit is the plant kernel's :data:`MAX_SUBSTEPS`, which the FMUs carry: not a field here,
    since a run could not change it.)"""

    phi_fallen: float = math.pi / 2
    v_growth: float = 1e-12


#: The limits every caller uses.
LIMITS = Limits()


@dataclass(frozen=True)
class Verdict:
    """How one run ended. status: "completed", "diverged" or "left the box"; rule: the rule that gave it
    ("non-finite", "fallen", "blew up", "V grew", "box"; None when completed); reason: one line ("" when
    completed); k: the sample the divergence was found at (the first bad state, the last sample for V's growth
    or a blown-up plant), None when not diverged; t_diverged (s): t[k] (the failed step's start for a blown-up
    plant), NaN when not diverged; left_box: rule 3 held on the samples up to k; k_box: the first sample outside
    the box (None: none)."""

    status: str
    rule: str | None
    reason: str
    k: int | None
    t_diverged: float
    left_box: bool
    k_box: int | None

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    def judged(self, n: int) -> slice:
        """The samples the verdict covers out of n: up to and including the divergence, else all."""
        return slice(0, n if self.k is None else self.k + 1)


def nonfinite_reason(t: float) -> str:
    return f"non-finite state at t = {t:.6g} s"


def fallen_reason(phi: float, t: float) -> str:
    return f"|phi| = {abs(phi):.6g} rad > pi/2 at t = {t:.6g} s"


def v_growth_reason(v0: float, t0: float, v1: float, t1: float) -> str:
    return f"the Lyapunov value V grew from {v0:.6g} at t = {t0:.6g} s to {v1:.6g} at t = {t1:.6g} s"


def box_reason(t: float, phi: float, dphi: float) -> str:
    return f"left the modelling box at t = {t:.6g} s (phi = {phi:.3g} rad, dphi = {dphi:.3g} rad/s)"


def judge(t: np.ndarray, x: np.ndarray, *, lyapunov: "tuple[float, float] | None" = None,
          in_box: np.ndarray | None = None, box: Any = None, complete: bool = True,
          blew_up_at: float | None = None, limits: Limits = LIMITS) -> Verdict:
    """The verdict on one run (the rules of the module docstring).

    t (N,) s; x (N, 4) states; lyapunov: V at the first and the last sample (None: rule 2 not applied); in_box
    (N,) the controller's flag (>= 0.5: inside); box: the modelling box (attributes phi_max, dphi_max) the states
    are checked against (None: only in_box); complete: the run reached its end (False: an FMU stopped it, rule 2
    is not applied); blew_up_at (s): the plant stopped the run because its state became non-finite in the step
    from this time. N may be 0.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float).reshape(-1, 4)
    n = len(t)
    finite = np.all(np.isfinite(x), axis=1)
    with np.errstate(invalid="ignore"):
        bad = ~finite | (np.abs(x[:, 2]) > limits.phi_fallen)
    k: int | None = None
    rule, reason = None, ""
    t_div = math.nan
    if bad.any():
        k = int(np.argmax(bad))
        t_div = float(t[k])
        rule = "non-finite" if not finite[k] else "fallen"
        reason = nonfinite_reason(t_div) if not finite[k] else fallen_reason(x[k, 2], t_div)
    elif blew_up_at is not None:
        k, t_div, rule = (n - 1 if n else None), float(blew_up_at), "blew up"
        reason = f"the plant state became non-finite in the step from t = {t_div:.6g} s"
    elif complete and lyapunov is not None and n > 1:
        v0, v1 = float(lyapunov[0]), float(lyapunov[1])
        if math.isfinite(v0) and v1 > v0 + limits.v_growth:
            k, t_div, rule = n - 1, float(t[-1]), "V grew"
            reason = v_growth_reason(v0, float(t[0]), v1, t_div)
    upto = n if k is None else k + 1
    out = np.zeros(n, dtype=bool)
    if box is not None:
        with np.errstate(invalid="ignore"):
            out |= finite & ((np.abs(x[:, 2]) > box.phi_max) | (np.abs(x[:, 3]) > box.dphi_max))
    if in_box is not None and len(in_box):
        out |= np.asarray(in_box, dtype=float) < 0.5
    out[upto:] = False
    k_box = int(np.argmax(out)) if out.any() else None
    if rule is not None:
        status = "diverged"
    elif k_box is not None:
        status, rule = "left the box", "box"
        reason = box_reason(float(t[k_box]), float(x[k_box, 2]), float(x[k_box, 3]))
    else:
        status = "completed"
    return Verdict(status, rule, reason, k, t_div, k_box is not None, k_box)


def design_lyapunov(design: Any, x: "np.ndarray | tuple[float, ...]") -> float:
    """V at the state x (4,) as the design's controller FMU outputs it: x^T Q x for a PDC design (Q the design's
    Lyapunov matrix), x^T Z(phi)^-1 x for a fuzzy-Lyapunov one. For the engines that run without a controller
    FMU (reference, batch)."""
    x = np.asarray(x, dtype=float)
    if design.law == "fuzzy-lyapunov":
        from .fuzzy_lyapunov import lyapunov

        return float(lyapunov(x[None, :], *design.lyapunov_vertices, design.bounds)[0])
    return float(x @ design.Q @ x)


def check_substeps(step: float, h_max: float, where: str = "h_max") -> int:
    """The sub-step rule before a run: the plant integrates each step by :func:`ipoc_cosim.plant.substeps` RK4
    sub-steps; more than :data:`MAX_SUBSTEPS` would run for hours without a word, and the plant FMUs refuse them
    (:func:`ipoc_cosim.plant.substep_refusal`, the same words). InputError (one line naming ``where``) then;
    returns the count."""
    h_max = positive(h_max, where, "s")
    why = substep_refusal(step, h_max)
    if why is not None:
        raise InputError(f"{where}: {why}: raise h_max or shorten the step")
    return substeps(step, h_max)
