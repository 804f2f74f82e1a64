"""The plant ↔ controller wiring of a closed loop, as a co-simulation System (light: no LMI or build imports).

Instances are named "plant" and "controller"; the log columns are "plant.x_d", …, "controller.u".
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from .cosim import Connection, Instance, System
from .params import STATE_NAMES

PLANT, CONTROLLER = "plant", "controller"


def closed_loop_system(plant_fmu: "str | Path | bytes", controller_fmu: "str | Path | bytes",
                       plant_parameters: Mapping[str, float] | None = None,
                       controller_parameters: Mapping[str, float] | None = None) -> System:
    """Plant FMU outputs x_d, dx_d, phi, dphi → controller inputs; controller u → plant u."""
    conns = tuple(Connection.parse(f"{PLANT}.{n} -> {CONTROLLER}.{n}") for n in STATE_NAMES)
    conns += (Connection.parse(f"{CONTROLLER}.u -> {PLANT}.u"),)
    return System(instances=(Instance(name=PLANT, fmu=plant_fmu, parameters=dict(plant_parameters or {})),
                             Instance(name=CONTROLLER, fmu=controller_fmu,
                                      parameters=dict(controller_parameters or {}))),
                  connections=conns)


def x0_parameters(x0) -> dict[str, float]:
    """Initial state (4,) → the plant FMU's start parameters. Raises ValueError unless 4 finite numbers."""
    values = list(x0)
    if len(values) != len(STATE_NAMES):
        raise ValueError(f"x0 needs {len(STATE_NAMES)} numbers ({', '.join(STATE_NAMES)}), got {len(values)}")
    if not all(isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
               and np.isfinite(v) for v in values):
        raise ValueError(f"x0 must be 4 finite numbers, got {', '.join(map(str, values))}")
    return {f"{n}0": float(v) for n, v in zip(STATE_NAMES, values)}


def trajectory_columns(data: np.ndarray) -> dict[str, np.ndarray]:
    """A master log (structured array) → time, x_d, dx_d, phi, dphi, u (+ V, in_box) columns."""
    cols = {"time": np.asarray(data["time"])}
    for n in STATE_NAMES:
        cols[n] = np.asarray(data[f"{PLANT}.{n}"])
    for n in ("u", "V", "in_box"):
        key = f"{CONTROLLER}.{n}"
        if key in data.dtype.names:
            cols[n] = np.asarray(data[key])
    return cols
