"""ipoc-cosim: T–S fuzzy PDC controllers for the inverted pendulum on a cart, designed from LMIs, packaged as
FMI 2.0 / 3.0 FMUs and co-simulated.

The main job, the paper's case end to end (what ``ipoc-cosim run`` does)::

    from ipoc_cosim import run_paper

    summary = run_paper("results")   # designs, FMUs, co-simulations, references, figures -> results/

The names a user needs for one step at a time, in the order of the work::

    from ipoc_cosim import PAPER, paper_model, theorem2, build_all, closed_loop_system, simulate

    model = paper_model("exact")                                  # the T–S model of eq. (4), g = 9.81 m/s^2
    design = theorem2(model, alpha=0.9, lam=7.0, x0=PAPER.x0)     # Design: K (16, 4), Z, Q, certificate
    fmus = build_all("build/fmu", {"theorem2": design}, x0=PAPER.x0)  # plant (its x0) and controller FMUs
    result = simulate(closed_loop_system(fmus["plant"], fmus["theorem2"]), stop_time=10.0, step=1e-3)

Every name is imported on first use (PEP 562), so ``import ipoc_cosim`` loads neither cvxpy nor fmpy nor dask.
Errors: :class:`InputError` (a ValueError: the request is wrong) and :class:`RunError` (a RuntimeError: a valid
request failed); see :mod:`ipoc_cosim.errors`.
"""
from __future__ import annotations

import importlib
from typing import Any

# public name -> module that defines it (imported on first use)
_EXPORTS: dict[str, str] = {
    "Params": "params",                                            # plant parameters [kg, m, m/s^2]
    "PAPER": "paper",                                              # the paper's case: plant, box, x0
    **dict.fromkeys(("rhs", "rk4_step"), "plant"),                # the plant model, eq. (4): dx/dt and one RK4 step
    "TSModel": "ts_model",                                         # the T–S fuzzy model (16 rules)
    "paper_model": "paper",                                        # the paper's T–S model
    **dict.fromkeys(("theorem1", "theorem2", "max_alpha"), "lmi"),  # PDC design from LMIs
    "lqr_design": "lqr",                                           # the LQR baseline (a Design too)
    "Design": "design",                                            # gains, certificate, JSON round trip
    "build_all": "fmu",                                            # plant + controller FMUs
    "closed_loop_system": "closed_loop",                           # two FMUs -> a System
    "run_paper": "experiment",                                     # the main job: the paper's case end to end
    **dict.fromkeys(("System", "Master", "simulate"), "cosim"),    # the FMI 2.0 / 3.0 co-simulation master
    "load_system": "ssp",                                          # a system file: JSON or SSP 1.0
    **dict.fromkeys(("SweepSpec", "run_sweep"), "sweep"),          # many closed-loop runs, serially or on Dask
    **dict.fromkeys(("InputError", "RunError"), "errors"),
}
__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name == "__version__":
        from .version import package_version

        value: Any = package_version()
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

