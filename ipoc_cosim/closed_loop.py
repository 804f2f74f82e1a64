"""The plant ↔ controller wiring of a closed loop, as a co-simulation System (light: no LMI or build imports),
and the judge's verdict (:mod:`ipoc_cosim.judge`, the rules and limits) on its co-simulation log (:func:`assess`,
:func:`diverged_stop`). The paper's own case is :mod:`ipoc_cosim.paper`; the
end-to-end run is :mod:`ipoc_cosim.experiment`.

Instances are named "plant" and "controller"; the log columns are "plant.x_d", …, "controller.u".
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Mapping

import numpy as np

from .checks import is_real
from .cosim import Connection, CosimError, CosimResult, Instance, System
from .errors import InputError, RunError
from .judge import Verdict, judge
from .params import STATE_NAMES

__all__ = ["CONTROLLER", "Diverged", "PLANT", "assess", "closed_loop_system", "diverged_stop", "judge_log",
           "plant_blew_up",
           "trajectory_columns", "x0_parameters"]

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
    """Initial state (4,) → the plant FMU's start parameters. Raises InputError unless 4 finite numbers."""
    values = list(x0)
    if len(values) != len(STATE_NAMES):
        raise InputError(f"x0 needs {len(STATE_NAMES)} numbers ({', '.join(STATE_NAMES)}), got {len(values)}")
    if not all(is_real(v) and math.isfinite(v) for v in values):
        raise InputError(f"x0 must be 4 finite numbers, got {', '.join(map(str, values))}")
    return {f"{n}0": float(v) for n, v in zip(STATE_NAMES, values)}


def trajectory_columns(data: np.ndarray) -> dict[str, np.ndarray]:
    """A master log (structured array) → time, x_d, dx_d, phi, dphi, u (+ V, in_box, in_region) columns."""
    cols = {"time": np.asarray(data["time"])}
    for n in STATE_NAMES:
        cols[n] = np.asarray(data[f"{PLANT}.{n}"])
    for n in ("u", "V", "in_box", "in_region"):
        key = f"{CONTROLLER}.{n}"
        if key in data.dtype.names:
            cols[n] = np.asarray(data[key])
    return cols


class Diverged(RunError):
    """A closed-loop run that diverged so far that an FMU stopped it (the CLI's exit code 3, as for a completed
    run that diverged); ``result`` is the assessed partial run."""

    def __init__(self, message: str, result: CosimResult) -> None:
        super().__init__(message)
        self.result = result


def plant_blew_up(error: CosimError) -> float | None:
    """The start (s) of the step in which the plant FMU stopped the run because its state became non-finite
    (its error says so), else None."""
    return error.time if error.instance == PLANT and "non-finite" in str(error) else None


def judge_log(data: np.ndarray, complete: bool = True, blew_up_at: float | None = None) -> Verdict | None:
    """The judge's verdict on a master log (None: the log lacks the plant's state columns). V is the controller's
    output (rule 2 only when complete), the box its in_box output."""
    names = data.dtype.names or ()
    if any(f"{PLANT}.{n}" not in names for n in STATE_NAMES):
        return None
    x = np.column_stack([data[f"{PLANT}.{n}"] for n in STATE_NAMES])
    v = data[f"{CONTROLLER}.V"] if f"{CONTROLLER}.V" in names and len(data) else None
    in_box = data[f"{CONTROLLER}.in_box"] if f"{CONTROLLER}.in_box" in names else None
    return judge(data["time"], x, lyapunov=None if v is None else (v[0], v[-1]), in_box=in_box,
                 complete=complete, blew_up_at=blew_up_at)


def _end_state(data: np.ndarray) -> str:
    last = data[-1]
    return f"at the end |x_d| = {abs(last[f'{PLANT}.x_d']):.3g} m, |phi| = {abs(last[f'{PLANT}.phi']):.3g} rad"


def diverged_stop(error: BaseException) -> Diverged | None:
    """A :class:`Diverged` for a run an FMU stopped because the closed loop diverged: the judge (:mod:`.judge`,
    rule 1: a non-finite state, |phi| > pi/2 in the rows so far, or the plant stopping on a non-finite state;
    V is not judged, the run is cut). None for anything else (an interrupt, another failure)."""
    if not isinstance(error, CosimError) or isinstance(error, KeyboardInterrupt) or error.result is None:
        return None
    stopped = error.result
    blew_up_at = plant_blew_up(error)
    verdict = judge_log(stopped.data, complete=False, blew_up_at=blew_up_at)
    if verdict is None and blew_up_at is not None:  # no state columns logged: the plant's word alone
        verdict = judge(np.empty(0), np.empty((0, 4)), complete=False, blew_up_at=blew_up_at)
    if verdict is None or not verdict.diverged:
        return None
    message = f"diverged: {verdict.reason}; the run then stopped: {error}"
    return Diverged(message, dataclasses.replace(stopped, status="diverged", message=message))


def assess(result: CosimResult) -> CosimResult:
    """A completed closed-loop run with its status from the judge (:func:`ipoc_cosim.judge.judge` on its log: V
    is the controller's output, the box its in_box output): "diverged", "left the box", else unchanged
    ("completed"). Results without the plant's state columns, or already stopped, are returned as they are."""
    verdict = judge_log(result.data, complete=True) if result.status == "completed" else None
    if verdict is None or verdict.status == "completed":
        return result
    if verdict.diverged:
        message = f"diverged: {verdict.reason}"
        if verdict.rule in ("fallen", "V grew"):
            message += f"; {_end_state(result.data)}"
    else:
        message = f"{verdict.reason}: the T–S certificate does not cover the run from there"
    return dataclasses.replace(result, status=verdict.status, message=message)
