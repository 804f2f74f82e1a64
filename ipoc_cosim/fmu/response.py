"""The closed-loop response figure inside a controller FMU (``documentation/response.svg``): a plant (the
:class:`FigureCase` the builder is given: the plant FMU's l, g and x0) under the law the FMU carries, computed by
the project's reference ODE (:func:`ipoc_cosim.reference.sampled`, u held over each step, Gauss-Seidel, RK4), not
by running the FMU.

The design is rebuilt from the interface's start values (what the FMU bakes in): K, bounds, Q (or G, Z_a, Z_b of
a fuzzy-Lyapunov controller), m0, m1, the box and the theorem. Pure: same interface and case, same bytes.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from ..design import Design
from ..params import Box, Params
from ..reference import Trajectory, sampled
from .interface import BOUND_NAMES, DEFAULT_EXPERIMENT, G_NAMES, K_NAMES, Q_NAMES, STATE_NAMES, ZA_NAMES, Interface

__all__ = ["FIGURE_FILE", "RESPONSE_T_END", "FigureCase", "response", "response_svg"]

FIGURE_FILE = "documentation/response.svg"
#: Horizon (s) of the figure's run; its step is the DefaultExperiment's.
RESPONSE_T_END = 10.0
#: Every how many reference samples a point is drawn (keeps the SVG small).
_DRAW_EVERY = 10


@dataclass(frozen=True)
class FigureCase:
    """The closed loop a controller FMU's figure shows: the plant's parameters (l in m and g in m/s^2 are used; the
    masses are the controller's own), the initial state x0 (4,), and whose case it is as the page names it
    (``whose="paper's"``: "the paper's plant ... from the paper's x0"; "": "the plant ... from x0")."""

    params: Params
    x0: tuple[float, ...]
    whose: str = ""

    def caption(self) -> str:
        """The page's sentence on what the figure shows (its numbers are this case's)."""
        of = f"the {self.whose} " if self.whose else "the "
        x0 = ", ".join(_pi_text(v) for v in self.x0)
        return (f"{of[0].upper() + of[1:]}plant (l = {self.params.l:g} m, g = {self.params.g:g} m/s^2, the "
                f"design's masses) under this controller's law from {of if self.whose else ''}x0 = ({x0}), by the "
                f"project's reference ODE (u held over each step, RK4), not by running this FMU.")


def _pi_text(v: float) -> str:
    """``v`` as the number syntax writes it: 0, pi/6, -2*pi/3 when v is that multiple of pi exactly, else %g."""
    for n in range(1, 13):
        k = round(v * n / math.pi)
        if k and k * math.pi / n == v:  # as parse_number computes pi/6, 2*pi/3
            num = "pi" if abs(k) == 1 else f"{abs(k)}*pi"
            return ("-" if k < 0 else "") + num + (f"/{n}" if n > 1 else "")
    return f"{v:g}"


def _matrix(interface: Interface, names: tuple[str, ...], cols: int) -> np.ndarray:
    return np.array([float(interface.variable(n).start) for n in names]).reshape(-1, cols)  # type: ignore[arg-type]


def _design(interface: Interface, case: FigureCase) -> Design | None:
    """The design the controller ``interface`` carries, on ``case``'s plant (None for an interface that is not a
    controller's)."""
    if "theorem" not in interface or "m0" not in interface:
        return None
    start = lambda n: interface.variable(n).start  # noqa: E731
    params = Params(m0=float(start("m0")), m1=float(start("m1")), l=case.params.l, g=case.params.g)
    bounds = _matrix(interface, BOUND_NAMES, 4).T  # (s_min[1..4], s_max[1..4]) -> 4x2
    common = dict(variant=str(start("variant")), params=params,
                  box=Box(phi_max=float(start("phi_max")), dphi_max=float(start("dphi_max"))),
                  bounds=bounds, C=np.zeros((0, 4)), x0=tuple(case.x0))
    if "G[1,1]" in interface:
        G, Za = _matrix(interface, G_NAMES, 4), _matrix(interface, ZA_NAMES, 4)
        Zb = _matrix(interface, tuple(n.replace("Z_a", "Z_b") for n in ZA_NAMES), 4)
        return Design(theorem="fuzzy", lyapunov="fuzzy", K=G @ np.linalg.inv(Zb), Z=Za, Zb=Zb, G=G, **common)
    return Design(theorem=str(start("theorem")), K=_matrix(interface, K_NAMES, 4),
                  Z=np.linalg.inv(_matrix(interface, Q_NAMES, 4)), **common)


def response(interface: Interface, case: FigureCase, t_end: float = RESPONSE_T_END,
             h: float = DEFAULT_EXPERIMENT[2]) -> Trajectory | None:
    """The reference closed loop (``case``'s plant and x0, step h s, horizon t_end s) under the controller
    ``interface``'s law; None when ``interface`` is not a controller's."""
    design = _design(interface, case)
    if design is None:
        return None
    return sampled(design.params, design, case.x0, t_end, h=h, h_max=h)


def response_svg(traj: Trajectory, title: str) -> bytes:
    """An SVG of the four states and u of ``traj``; fixed metadata and id salt, so the same trajectory gives the
    same bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with matplotlib.rc_context({"svg.hashsalt": "ipoc-cosim", "svg.fonttype": "none"}):
        fig, (ax_x, ax_u) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        t = traj.t[::_DRAW_EVERY]
        for j, name in enumerate(STATE_NAMES):
            ax_x.plot(t, traj.x[::_DRAW_EVERY, j], label=name, linewidth=1)
        ax_x.set_ylabel("state (m, m/s, rad, rad/s)")
        ax_x.legend(loc="upper right")
        ax_x.set_title(title)
        ax_u.plot(t, traj.u[::_DRAW_EVERY], color="k", linewidth=1, label="u")
        ax_u.set_ylabel("u (N)")
        ax_u.set_xlabel("t (s)")
        for ax in (ax_x, ax_u):
            ax.grid(True, linewidth=0.3)
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
        plt.close(fig)
    return buf.getvalue()
