"""General co-simulation master on fmpy for FMI 2.0 and FMI 3.0 co-simulation FMUs (FMI only, no pendulum).

Describe a system of FMU instances and connections (:class:`System`), then run it
with :func:`simulate` (one shot) or a reusable :class:`Master`::

    system = System(
        instances=(Instance("plant", "Plant.fmu", {"phi0": 0.5}), Instance("ctrl", "Ctrl.fmu")),
        connections=("plant.x -> ctrl.x", Connection("ctrl", "u", "plant", "u")),
    )
    result = simulate(system, stop_time=20.0, step=1e-3, algorithm="gauss-seidel")
    result["plant.x"]

Names are imported on first use (PEP 562): ``ipoc_cosim.cosim.system`` (the algorithm names, the system
description) loads without the master and fmpy.
"""

from __future__ import annotations

from .._lazy import lazy_exports
from ..errors import CosimError, CosimInterrupted, SystemSpecError  # the master's exceptions (a leaf module)

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("Master", "count_steps", "simulate"), "master"),
    **dict.fromkeys(("CosimResult", "atomic_write", "read_csv", "read_npz", "write_csv", "write_npz"), "recorder"),
    **dict.fromkeys(("ALGORITHMS", "Connection", "DEFAULT_ALGORITHM", "Instance", "System"), "system"),
}
__all__ = sorted([*_EXPORTS, "CosimError", "CosimInterrupted", "SystemSpecError"])


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
