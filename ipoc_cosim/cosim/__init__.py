"""General FMI 2.0 co-simulation master on fmpy.

Describe a system of FMU instances and connections (:class:`System`), then run it
with :func:`simulate` (one shot) or a reusable :class:`Master`::

    system = System(
        instances=(Instance("plant", "Plant.fmu", {"phi0": 0.5}), Instance("ctrl", "Ctrl.fmu")),
        connections=("plant.x -> ctrl.x", Connection("ctrl", "u", "plant", "u")),
    )
    result = simulate(system, stop_time=20.0, step=1e-3, algorithm="gauss-seidel")
    result["plant.x"]
"""

from .errors import CosimError, CosimInterrupted, SystemSpecError
from .master import Master, count_steps, simulate
from .recorder import (
    CosimResult,
    atomic_write,
    read_csv,
    read_npz,
    write_csv,
    write_npz,
)
from .system import ALGORITHMS, Connection, Instance, System

__all__ = [
    "ALGORITHMS",
    "Connection",
    "CosimError",
    "CosimInterrupted",
    "CosimResult",
    "Instance",
    "Master",
    "System",
    "SystemSpecError",
    "atomic_write",
    "count_steps",
    "read_csv",
    "read_npz",
    "simulate",
    "write_csv",
    "write_npz",
]
