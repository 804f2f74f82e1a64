"""ipoc-cosim: T–S fuzzy PDC controllers for the inverted pendulum on a cart, designed from LMIs, packaged as
FMI 2.0 FMUs and co-simulated.

The names a user needs, in the order of the work::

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
import sys
import types
from typing import Any

# public name -> module that defines it (imported on first use)
_EXPORTS: dict[str, str] = {
    "Params": "params",                                            # plant parameters [kg, m, m/s^2]
    "PAPER": "paper",                                              # the paper's case: plant, box, x0
    **dict.fromkeys(("rhs", "rk4_step"), "plant"),                # the plant model, eq. (4): dx/dt and one RK4 step
    "TSModel": "ts_model",                                         # the T–S fuzzy model (16 rules)
    "paper_model": "paper",                                        # the paper's T–S model
    **dict.fromkeys(("theorem1", "theorem2", "max_alpha"), "lmi"),  # PDC design from LMIs
    "lqr": "lqr",                                                  # the LQR baseline (a Design too)
    "Design": "design",                                            # gains, certificate, JSON round trip
    "build_all": "fmu",                                            # plant + controller FMUs
    "closed_loop_system": "closed_loop",                           # two FMUs -> a System
    **dict.fromkeys(("System", "Master", "simulate"), "cosim"),    # the FMI 2.0 co-simulation master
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


class _Package(types.ModuleType):
    """This package's module type: a submodule import does not rebind a public name of the same name.

    Importing ``ipoc_cosim.lqr`` would otherwise set the attribute ``ipoc_cosim.lqr`` to the module, so the
    name would be the function or the module depending on import order. The submodule stays in sys.modules,
    and ``from ipoc_cosim.lqr import ...`` works as usual (``import ipoc_cosim.lqr as m`` gives the function).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and name in _EXPORTS and value.__name__ == f"{__name__}.{name}":
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
