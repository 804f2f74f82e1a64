"""The in-process libcosim runners: a :class:`~ipoc_cosim.cosim.System` loaded instance by instance and
connected here (:func:`run_system_here`), an OspSystemStructure.xml or an SSP through libcosim's own
loaders (:func:`run_osp_here`, :func:`run_ssp_here`). :data:`RUNNERS` names them for the child process
(:mod:`._libcosim_worker`)."""
from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._compat.libcosimpy import last_error, libcosimc
from ..cosim import CosimResult, System, count_steps
from ..cosim.binding import read_fmu
from ..errors import SystemSpecError
from ..cosim.system import group_parameter_overrides
from .libcosim_execution import (BOOLEAN, CONSTANT, INPUT, INTEGER, OUTPUT, PARAMETER, REAL, STRING, CosimVar,
                                 LibcosimError, LibcosimRun, ns_step, ns_time, set_log_level)
from .libcosim_observers import observe_and_run, result_of

__all__ = ["ParameterOverrides", "RUNNERS", "run_osp_here", "run_ssp_here", "run_system_here"]

ParameterOverrides = Mapping[str, Mapping[str, float | int | bool | str]]


def _set_initial(run: LibcosimRun, name: str, idx: int, variables: Mapping[str, CosimVar], var_name: str, value: Any,
                 connected: set[tuple[str, str]]) -> None:
    var = variables.get(var_name)
    where = f"parameter {name}.{var_name}"
    if var is None:
        raise SystemSpecError(f"{where}: {name} has no variable {var_name!r}")
    if var.causality not in (PARAMETER, INPUT) or var.variability == CONSTANT or (name, var_name) in connected:
        raise SystemSpecError(f"{where}: the variable cannot be set (not a parameter or an unconnected input)")
    ex = run.execution
    if var.type == REAL and isinstance(value, (int, float)) and not isinstance(value, bool):
        ok = ex.real_initial_value(idx, var.vr, float(value))
    elif var.type == INTEGER and isinstance(value, (int, float)) and not isinstance(value, bool) \
            and float(value).is_integer():
        ok = ex.integer_initial_value(idx, var.vr, int(value))
    elif var.type == BOOLEAN and (isinstance(value, bool) or value in (0, 1)):
        ok = ex.boolean_initial_value(idx, var.vr, bool(value))
    elif var.type == STRING and isinstance(value, str):
        ok = ex.string_initial_value(idx, var.vr, value)
    else:
        raise SystemSpecError(f"{where}: cannot set it to {value!r}")
    if not ok:
        raise LibcosimError(f"libcosim refused {where} = {value!r}: {last_error()}")


_CONNECT = {REAL: "connect_real_variables", INTEGER: "connect_integer_variables",
            BOOLEAN: "connect_boolean_variables", STRING: "connect_string_variables"}


def run_system_here(system: System, stop_time: float | None, step: float | None, start_time: float | None,
                parameters: ParameterOverrides | None, log_inputs: Sequence[str], log_level: str) -> CosimResult:
    from libcosimpy.CosimSlave import CosimLocalSlave

    if not isinstance(system, System):
        raise SystemSpecError(f"expected a System, got {type(system).__name__}")
    set_log_level(log_level)
    step = step if step is not None else system.step
    if step is None:
        raise SystemSpecError("no communication step given (argument 'step' or the system's step)")
    stop = stop_time if stop_time is not None else system.stop_time
    if stop is None:
        raise SystemSpecError("no stop_time given (argument or the system's stop_time)")
    start = start_time if start_time is not None else (system.start_time or 0.0)
    step_ns, start_ns = ns_step(step), ns_time(start, "start_time")
    n_steps = count_steps(float(start), float(stop), float(step))
    names = [inst.name for inst in system.instances]
    overrides = group_parameter_overrides(names, parameters)

    with tempfile.TemporaryDirectory(prefix="ipoc_libcosim_fmus_") as tmp:
        run = LibcosimRun(libcosimc().cosim_execution_create(start_ns, step_ns), "a fixed-step execution")
        try:
            indices: dict[str, int] = {}
            for k, inst in enumerate(system.instances):
                # the master's checks (archive limits, modelDescription, a binary here) before libcosim opens it
                read_fmu(inst.fmu if isinstance(inst.fmu, bytes) else Path(inst.fmu), f"instance {inst.name!r}")
                if isinstance(inst.fmu, bytes):
                    path = Path(tmp) / f"{k}_{inst.name}.fmu"
                    path.write_bytes(inst.fmu)
                else:
                    path = Path(inst.fmu).resolve()
                slave = CosimLocalSlave(str(path), inst.name)
                run.keep.append(slave)
                if not slave.ptr():
                    raise LibcosimError(f"libcosim could not load {path} as {inst.name!r}: {last_error()}")
                idx = run.execution.add_local_slave(slave)
                if idx < 0:
                    raise LibcosimError(f"libcosim could not add {inst.name!r}: {last_error()}")
                indices[inst.name] = idx
            variables = {name: run.variables(idx) for name, idx in indices.items()}
            connected = {(c.target_instance, c.target_variable) for c in system.connections}
            for c in system.connections:
                out = variables[c.source_instance].get(c.source_variable)
                inp = variables[c.target_instance].get(c.target_variable)
                if out is None or out.causality != OUTPUT:
                    raise SystemSpecError(f"connection '{c}': {c.source} is not an output")
                if inp is None or inp.causality != INPUT:
                    raise SystemSpecError(f"connection '{c}': {c.target} is not an input")
                if out.type != inp.type:
                    raise SystemSpecError(f"connection '{c}': type mismatch")
                connect = getattr(run.execution, _CONNECT[out.type])
                if connect(indices[c.source_instance], out.vr, indices[c.target_instance], inp.vr) != 0:
                    raise LibcosimError(f"libcosim could not connect {c}: {last_error()}")
            for inst in system.instances:
                values = {**inst.parameters, **overrides.get(inst.name, {})}
                for var_name, value in values.items():
                    _set_initial(run, inst.name, indices[inst.name], variables[inst.name], var_name, value,
                                 connected)
            data, wall = observe_and_run(run, names, log_inputs, start_ns, step_ns, n_steps)
        finally:
            run.close()
    return result_of(data, wall, n_steps, float(step), float(start), float(stop))


def run_osp_here(path: str, stop_time: float | None, log_inputs: Sequence[str], log_level: str) -> CosimResult:
    from lxml import etree

    set_log_level(log_level)
    path = Path(path)
    if path.is_dir():
        path = path / "OspSystemStructure.xml"
    if not path.is_file():
        raise SystemSpecError(f"OSP configuration {str(path)!r} does not exist")
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    root = etree.parse(str(path)).getroot()
    names = [s.get("name") for s in root.findall("o:Simulators/o:Simulator", ns)]

    def number(tag: str, default: float | None) -> float | None:
        el = root.find(f"o:{tag}", ns)
        return float(el.text) if el is not None and el.text else default

    step = number("BaseStepSize", 0.1)          # libcosim's default when the file has none
    start = number("StartTime", 0.0)
    stop = stop_time if stop_time is not None else number("EndTime", None)
    if stop is None:
        raise SystemSpecError(f"{path}: no EndTime in the file and no stop_time given")
    return _run_loaded(libcosimc().cosim_osp_config_execution_create(str(path.resolve()).encode(), False, 0),
                       str(path), names, step, start, stop, log_inputs)


def run_ssp_here(path: str, stop_time: float | None, step: float | None, log_inputs: Sequence[str],
             log_level: str) -> CosimResult:
    from ..ssp.read import read_ssp

    set_log_level(log_level)
    path = Path(path)
    system = read_ssp(path)
    names = [inst.name for inst in system.instances]
    file_step = step if step is not None else system.step
    if file_step is None:
        raise SystemSpecError(f"{path}: no step in the SSP's annotations and no step given")
    stop = stop_time if stop_time is not None else system.stop_time
    if stop is None:
        raise SystemSpecError(f"{path}: no stopTime in the DefaultExperiment and no stop_time given")
    target = str(path.resolve()).encode()
    lib = libcosimc()
    ptr = (lib.cosim_ssp_execution_create(target, False, 0) if step is None
           else lib.cosim_ssp_fixed_step_execution_create(target, False, 0, ns_step(step)))
    return _run_loaded(ptr, str(path), names, file_step, system.start_time or 0.0, stop, log_inputs)


def _run_loaded(ptr: int | None, what: str, names: Sequence[str], step: float, start: float, stop: float,
                log_inputs: Sequence[str]) -> CosimResult:
    step_ns, start_ns = ns_step(step), ns_time(start, "start time")
    n_steps = count_steps(float(start), float(stop), float(step))
    run = LibcosimRun(ptr, what)
    try:
        data, wall = observe_and_run(run, names, log_inputs, start_ns, step_ns, n_steps)
    finally:
        run.close()
    return result_of(data, wall, n_steps, float(step), float(start), float(stop))


RUNNERS = {"system": run_system_here, "osp": run_osp_here, "ssp": run_ssp_here}
