"""LMI synthesis speed: ours (vectorised coefficients, DPP) vs a straightforward cvxpy formulation and
Clarabel's native API (the floor). Theorem 2 at alpha = 0.9, lambda = 7 on the exact model."""
from __future__ import annotations

import time

from ipoc_cosim import lmi
from ipoc_cosim.paper import ALPHA, LAM, paper_model
from ipoc_cosim.paper import PAPER

from .common import median_time
from .lmi_peers import clarabel_native, straightforward_max_alpha, straightforward_problem


def run(repeats: int = 5) -> dict:
    model = paper_model("exact")
    opts = lmi.LmiOptions(alpha=ALPHA, lam=LAM, x0=PAPER.x0)
    cold = []
    for _ in range(repeats):
        lmi._CACHE.clear()
        d = lmi.theorem2(model, ALPHA, LAM, PAPER.x0)
        cold.append(d.times)
    med = lambda key: sorted(t[key] for t in cold)[len(cold) // 2]  # noqa: E731
    prob = lmi.LmiProblem(model, opts)
    prob.solve(opts)
    warm, _ = median_time(lambda: prob.solve(lmi.LmiOptions(alpha=0.8, lam=6.5, x0=PAPER.x0)), repeats)
    t1_cold, _ = median_time(lambda: (lmi._CACHE.clear(), lmi.theorem1(model)), repeats)
    lmi._CACHE.clear()
    t0 = time.perf_counter()
    dmax = lmi.max_alpha(model, lam=LAM, x0=PAPER.x0, tol=1e-3)
    t_max = time.perf_counter() - t0

    def straight():
        p, a, _ = straightforward_problem(model, LAM, PAPER.x0)
        a.value = ALPHA
        p.solve(solver="CLARABEL")

    t_straight, _ = median_time(straight, max(2, repeats // 2))
    t0 = time.perf_counter()
    a_straight = straightforward_max_alpha(model, LAM, PAPER.x0, tol=1e-3)
    t_straight_max = time.perf_counter() - t0
    t_native, _ = median_time(lambda: clarabel_native(model, ALPHA, LAM, PAPER.x0), repeats)
    return {
        "theorem1_cold_s": t1_cold,
        "theorem2_cold_s": med("total"), "theorem2_construct_s": med("construct"),
        "theorem2_compile_s": med("compile"), "theorem2_solve_s": med("solve"),
        "theorem2_warm_s": warm,
        "max_alpha_s": t_max, "max_alpha": dmax.alpha, "max_alpha_tol": dmax.options["alpha_tol"],
        "max_alpha_steps": dmax.options["bisection_steps"],
        "straightforward_theorem2_s": t_straight, "straightforward_max_alpha_s": t_straight_max,
        "straightforward_max_alpha": a_straight,
        "clarabel_native_theorem2_s": t_native,
        "speedup_vs_straightforward": t_straight / med("total"),
    }


def table(r: dict) -> list[str]:
    return [
        "| LMI synthesis | ours | straightforward cvxpy | Clarabel native (floor) | target |",
        "|---|---|---|---|---|",
        f"| Theorem 1 cold | {r['theorem1_cold_s']:.3f} s | | | |",
        f"| Theorem 2 cold (construct {r['theorem2_construct_s']:.3f} + compile {r['theorem2_compile_s']:.3f} + "
        f"solve {r['theorem2_solve_s']:.3f}) | {r['theorem2_cold_s']:.3f} s | {r['straightforward_theorem2_s']:.3f} s"
        f" | {r['clarabel_native_theorem2_s']:.3f} s | ≤ 1.0 s |",
        f"| Theorem 2 warm (new alpha, lambda) | {r['theorem2_warm_s']:.3f} s | | | ≤ 0.3 s |",
        f"| max-alpha to 1e-3 ({r['max_alpha_steps']} bisection steps, alpha = {r['max_alpha']:.4f}) | "
        f"{r['max_alpha_s']:.3f} s | {r['straightforward_max_alpha_s']:.3f} s (alpha = "
        f"{r['straightforward_max_alpha']:.4f}) | | ≤ 3 s |",
    ]
