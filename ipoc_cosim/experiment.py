"""The main job: design Theorem 1, Theorem 2 and the LQR baseline for the paper's case, build the FMUs,
co-simulate each controller FMU with the plant FMU, compare with the sampled-data reference, and write
CSV logs, ``summary.json`` and figures 2–6.

The wiring itself lives in :mod:`ipoc_cosim.closed_loop` (the master knows only FMI).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import reference
from .atomic import atomic_write_text, check_output_dir
from .closed_loop import PLANT, closed_loop_system, trajectory_columns, x0_parameters
from .cosim import count_steps, simulate
from .design import Design
from .fmu.build import build_all
from .metrics import metrics
from .paper import REPORTED, paper_designs
from .params import PAPER, STATE_NAMES, Params
from .plots import plot_runs

ALGORITHM_SEMANTICS = {"gauss-seidel": "gauss-seidel", "jacobi": "jacobi"}


def compare(cols: Mapping[str, np.ndarray], ref: reference.Trajectory) -> dict[str, float]:
    """Largest |FMU − reference| per state and for u over the common time grid ('states': the largest of the four)."""
    if len(cols["time"]) != len(ref.t) or np.max(np.abs(cols["time"] - ref.t)) > 1e-9:
        raise ValueError("the co-simulation and reference time grids differ")
    dev = {n: float(np.max(np.abs(cols[n] - ref.x[:, i]))) for i, n in enumerate(STATE_NAMES)}
    dev["u"] = float(np.max(np.abs(cols["u"] - ref.u)))
    dev["states"] = max(dev[n] for n in STATE_NAMES)
    return dev


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def check_horizon(stop_time: float, step: float) -> int:
    """The master's check of a run from t = 0: step finite > 0, stop finite, a whole number of steps.

    Returns the number of macro steps; raises ValueError (one line) otherwise.
    """
    for name, v in (("step", step), ("stop_time", stop_time)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number of seconds, got {v!r}")
    if step <= 0:
        raise ValueError(f"step must be a finite number > 0 s, got {step!r}")
    return count_steps(0.0, float(stop_time), float(step))


def run_paper(out_dir: "str | Path" = "results", variant: str = "exact", stop_time: float = 20.0,
              step: float = 1e-3, algorithm: str = "gauss-seidel", params: Params | None = None,
              designs: Mapping[str, Design] | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Run the paper's experiment end to end; returns the summary written to ``out_dir/summary.json``.

    The algorithm, the horizon (:func:`check_horizon`) and ``out_dir`` are checked before any design work.
    """
    if algorithm not in ALGORITHM_SEMANTICS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHM_SEMANTICS)}, got {algorithm!r}")
    check_horizon(stop_time, step)
    out = check_output_dir(out_dir, "out_dir")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    designs = dict(designs) if designs is not None else paper_designs(variant, params=params)
    t_design = time.perf_counter() - t0
    fmus = build_all(out / "fmu", designs)
    t_build = time.perf_counter() - t0 - t_design
    plant_params = params or PAPER.params
    runs: dict[str, dict[str, np.ndarray]] = {}
    summary: dict[str, Any] = {"variant": variant, "g": plant_params.g, "stop_time": stop_time, "step": step,
                               "algorithm": algorithm, "x0": list(PAPER.x0), "designs": {}}
    for name, design in designs.items():
        system = closed_loop_system(fmus["plant"], fmus[name], x0_parameters(PAPER.x0))
        result = simulate(system, stop_time=stop_time, step=step, algorithm=algorithm,
                          log_inputs=(f"{PLANT}.u",), csv=out / f"{name}.csv", progress=progress)
        cols = trajectory_columns(result.data)
        runs[name] = cols
        sem = ALGORITHM_SEMANTICS[algorithm]
        refs = {"sampled_rk4": reference.sampled(plant_params, design, PAPER.x0, stop_time, step, semantics=sem),
                "sampled_solve_ivp": reference.sampled(plant_params, design, PAPER.x0, stop_time, step,
                                                       semantics=sem, integrator="solve_ivp"),
                "continuous": reference.continuous(plant_params, design, PAPER.x0, stop_time, dt_out=step)}
        m = metrics(cols["time"], np.column_stack([cols[n] for n in STATE_NAMES]), cols["u"])
        phi_ext, dphi_ext, inside = design.level_set_extent(PAPER.x0)
        summary["designs"][name] = {
            "theorem": design.theorem, "alpha": design.alpha, "lambda": design.lam,
            "level_set_through_x0": {"phi_max": phi_ext, "dphi_max": dphi_ext, "inside_box": inside},
            "certificate_min_margin": design.certificate.min_margin,
            "metrics": {k: (_finite(v) if isinstance(v, float) else v) for k, v in m.as_dict().items()},
            "paper_reported": REPORTED.get(name),
            "max_deviation_from_reference": {k: compare(cols, r) for k, r in refs.items()},
            "left_box": bool(np.any(cols.get("in_box", np.ones(1)) < 0.5)),
            "csv": f"{name}.csv", "fmu": str(Path(fmus[name]).relative_to(out)),
            "cosim_wall_time": result.wall_time, "macro_steps": result.steps,
        }
    figures = plot_runs(runs, out, title_suffix=f" ({variant} T–S model, g = {plant_params.g:g} m/s²)")
    summary["figures"] = [p.name for p in figures]
    summary["times"] = {"design": t_design, "build": t_build, "total": time.perf_counter() - t0}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def format_table(summary: Mapping[str, Any]) -> str:
    """The run's key numbers beside the paper's (markdown table)."""
    def f(v, unit=""):
        return "—" if v is None else f"{v:.3g}{unit}"

    lines = ["| design | peak abs x_d | paper | x_d settles | paper | phi settles | paper | peak abs u | "
             "max state dev. vs sampled ref. (RK4 / solve_ivp) | vs continuous ref.: x_d, phi |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in summary["designs"].items():
        m, rep, dev = d["metrics"], d["paper_reported"] or {}, d["max_deviation_from_reference"]
        lines.append(f"| {name} | {f(m['peak_xd'], ' m')} | {f(rep.get('peak_xd'), ' m')} | "
                     f"{f(m['settle_xd'], ' s')} | {f(rep.get('settle_xd'), ' s')} | {f(m['settle_phi'], ' s')} | "
                     f"{f(rep.get('settle_phi'), ' s')} | {f(m['peak_u'], ' N')} | "
                     f"{dev['sampled_rk4']['states']:.1e} / {dev['sampled_solve_ivp']['states']:.1e} | "
                     f"{dev['continuous']['x_d']:.1e} m, {dev['continuous']['phi']:.1e} rad |")
    return "\n".join(lines)
