"""Accuracy vs communication step through the FMUs, and the largest step that still stabilises.

Errors are against the continuous-time reference (solve_ivp, rtol 1e-10) on the common grid. The largest
stabilising step is found by co-simulating the FMUs on a grid of steps (plant sub-steps stay <= 1 ms) and
compared with the bound from the discretised linearisation (spectral radius of the sampled loop at 0).
"""
from __future__ import annotations

import numpy as np

from ipoc_cosim import reference as R
from ipoc_cosim.cosim import Master
from ipoc_cosim.closed_loop import closed_loop_system, trajectory_columns, x0_parameters
from ipoc_cosim.paper import PAPER
from ipoc_cosim.sampling import largest_stable_step

STEPS_MS = (0.5, 1, 2, 5, 10, 20)
STAB_STEPS_MS = (10, 15, 20, 25, 28, 30, 31, 32, 33, 35, 40, 50)
HORIZON = 10.0


def _cosim(system, h: float, stop: float, algorithm: str = "gauss-seidel") -> dict:
    with Master(system, step=h, algorithm=algorithm) as m:
        return trajectory_columns(m.run(stop, progress=False).data)


def _stabilises(cols) -> bool:
    x = np.column_stack([cols[n] for n in ("x_d", "dx_d", "phi", "dphi")])
    return bool(np.all(np.isfinite(x)) and np.max(np.abs(x[-1])) < 1e-3 and np.max(np.abs(x[:, 2])) < np.pi / 2)


def run(fmus, designs) -> dict:
    d = designs["theorem2"]
    x0 = PAPER.x0
    out: dict = {"errors": [], "stability": {}}
    cont = R.continuous(PAPER.params, d, x0, HORIZON, dt_out=5e-4)
    system = closed_loop_system(fmus["plant"], fmus["theorem2"], x0_parameters(x0))
    for ms in STEPS_MS:
        h = ms * 1e-3
        cols = _cosim(system, h, HORIZON)
        k = round(h / 5e-4)
        ref = cont.x[::k]
        out["errors"].append({"step_ms": ms, "phi": float(np.max(np.abs(cols["phi"] - ref[:, 2]))),
                              "x_d": float(np.max(np.abs(cols["x_d"] - ref[:, 0])))})
    for label, start in (("paper x0 (phi0 = pi/6)", x0), ("small x0 (phi0 = 0.05)", (0.0, 0.0, 0.05, 0.0))):
        sysm = closed_loop_system(fmus["plant"], fmus["theorem2"], x0_parameters(start))
        ok = []
        for ms in STAB_STEPS_MS:
            h = ms * 1e-3
            stop = h * round(15.0 / h)
            try:
                ok.append((ms, _stabilises(_cosim(sysm, h, stop))))
            except Exception:                                # an FMU refusing a non-finite state: not stable
                ok.append((ms, False))
        stable = [ms for ms, s in ok if s]
        out["stability"][label] = {"grid": ok, "largest_stable_ms": max(stable) if stable else None}
    out["linear_bound_ms"] = {sem: 1e3 * largest_stable_step(PAPER.params, d, sem)
                              for sem in ("gauss-seidel", "jacobi")}
    return out


def table(r: dict) -> list[str]:
    lines = ["| step (ms) | max abs(phi − phi_ref) (rad) | max abs(x_d − x_d,ref) (m) |", "|---|---|---|"]
    lines += [f"| {e['step_ms']:g} | {e['phi']:.2e} | {e['x_d']:.2e} |" for e in r["errors"]]
    lines += ["", "| largest stabilising step, Theorem 2, Gauss–Seidel | ms |", "|---|---|"]
    for label, s in r["stability"].items():
        lines.append(f"| co-simulation, {label} (grid {', '.join(str(m) for m, _ in s['grid'])} ms) | "
                     f"{s['largest_stable_ms']} |")
    lines.append(f"| linearised sampled loop, spectral radius < 1 (Gauss–Seidel / Jacobi) | "
                 f"{r['linear_bound_ms']['gauss-seidel']:.1f} / {r['linear_bound_ms']['jacobi']:.1f} |")
    return lines
