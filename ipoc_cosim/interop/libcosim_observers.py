"""What a libcosim run records: the columns (every Real/Integer/Boolean output, then the logged inputs), a
time-series observer for Real and Integer values read through libcosimc (bit-exact), a file observer for
the Boolean ones (libcosim's time-series observer has none), and the run itself between them."""
from __future__ import annotations

import ctypes
import tempfile
import time as _time
from collections.abc import Mapping, Sequence
from ctypes import c_double, c_int, c_int64, c_void_p
from pathlib import Path

import numpy as np

from .._compat import libcosimpy
from .._compat.libcosimpy import last_error, libcosimc
from ..cosim import CosimResult
from ..errors import SystemSpecError
from .libcosim_execution import (BOOLEAN, INPUT, INTEGER, NS_PER_S, OUTPUT, REAL, CosimVar, LibcosimError,
                                 LibcosimRun)

__all__ = ["columns", "observe_and_run", "result_of"]


def columns(run: LibcosimRun, names: Sequence[str], log_inputs: Sequence[str]) -> list[tuple[str, int, CosimVar]]:
    """(column name, slave index, variable) for every logged output, then the logged inputs."""
    cols: list[tuple[str, int, CosimVar]] = []
    variables: dict[str, tuple[int, dict[str, CosimVar]]] = {}
    for name in names:
        idx = run.index(name)
        variables[name] = (idx, run.variables(idx))
        for var in variables[name][1].values():
            if var.causality == OUTPUT and var.type in (REAL, INTEGER, BOOLEAN):
                cols.append((f"{name}.{var.name}", idx, var))
    if isinstance(log_inputs, str):
        log_inputs = (log_inputs,)
    for item in log_inputs:
        inst, dot, var_name = str(item).partition(".")
        if not dot or inst not in variables:
            raise SystemSpecError(f"log_inputs: {item!r} is not 'instance.input'; instances: {', '.join(names)}")
        idx, vars_ = variables[inst]
        var = vars_.get(var_name)
        if var is None or var.causality != INPUT or var.type not in (REAL, INTEGER, BOOLEAN):
            raise SystemSpecError(f"log_inputs: {item} is not a Real, Integer or Boolean input")
        cols.append((str(item), idx, var))
    return cols


def observe_and_run(run: LibcosimRun, names: Sequence[str], log_inputs: Sequence[str], start_ns: int, step_ns: int,
                     n_steps: int) -> tuple[np.ndarray, float]:
    """Attach observers, simulate N steps, read the samples: (structured array, wall time [s])."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    lib = libcosimc()
    cols = columns(run, names, log_inputs)
    n_rows = n_steps + 1
    series = CosimObserver.create_time_series(buffer_size=n_rows)
    run.keep.append(series)
    if not run.execution.add_observer(series):
        raise LibcosimError(f"libcosim could not add a time-series observer: {last_error()}")
    for _, idx, var in cols:
        if var.type in (REAL, INTEGER):
            kind = CosimVariableType.REAL if var.type == REAL else CosimVariableType.INTEGER
            if not series.start_time_series(idx, var.vr, kind):
                raise LibcosimError(f"libcosim cannot observe {var.name}: {last_error()}")
    booleans = [(c, idx, var) for c, idx, var in cols if var.type == BOOLEAN]
    with tempfile.TemporaryDirectory(prefix="ipoc_libcosim_") as tmp:
        log_dir = Path(tmp) / "log"
        if booleans:
            cfg = Path(tmp) / "LogConfig.xml"
            by_sim: dict[str, list[str]] = {}
            for column, _, var in booleans:
                by_sim.setdefault(column.split(".", 1)[0], []).append(var.name)
            cfg.write_text(_log_config(by_sim), encoding="utf-8")
            ptr = lib.cosim_file_observer_create_from_cfg(str(log_dir).encode(), str(cfg).encode())
            if not ptr:
                raise LibcosimError(f"libcosim could not create a file observer: {last_error()}")
            # held only by run.keep: run.close() must release it for libcosim to close the CSV files
            run.keep.append(libcosimpy.wrap_observer(ptr))
            if not run.execution.add_observer(run.keep[-1]):
                raise LibcosimError(f"libcosim could not add a file observer: {last_error()}")
        started = _time.perf_counter()
        ok = run.execution.simulate_until(start_ns + n_steps * step_ns)
        wall = _time.perf_counter() - started
        if not ok:
            run.failed = True
            status = run.execution.status()
            t = status.current_time / NS_PER_S
            raise LibcosimError(f"libcosim stopped at t={t:g} s: {last_error()}")

        data = np.empty(n_rows, dtype=[("time", np.float64)] + [(c, np.float64) for c, _, _ in cols])
        times: np.ndarray | None = None
        observer = ctypes.cast(series.ptr(), c_void_p)
        steps_buf = (c_int64 * n_rows)()
        times_buf = (c_int64 * n_rows)()
        real_buf = (c_double * n_rows)()
        int_buf = (c_int * n_rows)()
        for column, idx, var in cols:
            if var.type == BOOLEAN:
                continue
            if var.type == REAL:
                got = lib.cosim_observer_slave_get_real_samples(observer, idx, var.vr, 0, n_rows, real_buf,
                                                                steps_buf, times_buf)
                values = np.frombuffer(real_buf, dtype=np.float64)
            else:
                got = lib.cosim_observer_slave_get_integer_samples(observer, idx, var.vr, 0, n_rows, int_buf,
                                                                   steps_buf, times_buf)
                values = np.frombuffer(int_buf, dtype=np.int32)
            steps = np.frombuffer(steps_buf, dtype=np.int64)
            if got != n_rows or not np.array_equal(steps, np.arange(n_rows)):
                raise LibcosimError(f"libcosim returned {got} samples of {column}, expected steps 0..{n_steps}")
            data[column] = values
            if times is None:
                times = np.frombuffer(times_buf, dtype=np.int64).copy()
        run.close()
        if booleans:
            _read_boolean_logs(log_dir, booleans, data, n_rows)
    if times is None:
        times = start_ns + step_ns * np.arange(n_rows, dtype=np.int64)
    expected = start_ns + step_ns * np.arange(n_rows, dtype=np.int64)
    if not np.array_equal(times, expected):
        k = int(np.argmax(times != expected))
        raise LibcosimError(f"libcosim's time points differ from t0 + k*h: sample {k} at {times[k]} ns, "
                            f"expected {expected[k]} ns (step {step_ns} ns)")
    data["time"] = times / NS_PER_S
    return data, wall


def _log_config(by_sim: Mapping[str, Sequence[str]]) -> str:
    from xml.sax.saxutils import quoteattr

    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<simulators>"]
    for sim, variables in by_sim.items():
        lines.append(f'  <simulator name={quoteattr(sim)} decimationFactor="1">')
        lines += [f"    <variable name={quoteattr(v)}/>" for v in variables]
        lines.append("  </simulator>")
    lines.append("</simulators>")
    return "\n".join(lines) + "\n"


def _read_boolean_logs(log_dir: Path, booleans: Sequence[tuple[str, int, CosimVar]], data: np.ndarray,
                       n_rows: int) -> None:
    """Boolean columns from libcosim's file observer CSVs (<simulator>_<timestamp>.csv: Time, StepCount, ...)."""
    import csv

    by_sim: dict[str, list[tuple[str, str]]] = {}
    for column, _, var in booleans:
        by_sim.setdefault(column.split(".", 1)[0], []).append((column, var.name))
    for sim, wanted in by_sim.items():
        found = [p for p in log_dir.glob(f"{sim}_*.csv")
                 if p.stem[len(sim) + 1:].replace("_", "").isdigit()]
        if len(found) != 1:
            raise LibcosimError(f"libcosim's file observer wrote {len(found)} logs for {sim!r} in {log_dir}")
        with open(found[0], newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
        header = [h.strip() for h in rows[0]]
        body = [r for r in rows[1:] if r]
        if len(body) != n_rows:
            raise LibcosimError(f"libcosim's file log of {sim!r} has {len(body)} rows, expected {n_rows}")
        step_col = header.index("StepCount")
        if [int(r[step_col]) for r in body] != list(range(n_rows)):
            raise LibcosimError(f"libcosim's file log of {sim!r} does not hold steps 0..{n_rows - 1}")
        for column, name in wanted:
            j = header.index(name)
            data[column] = [1.0 if r[j].strip() in ("1", "true") else 0.0 for r in body]


def result_of(data: np.ndarray, wall: float, n_steps: int, step: float, start: float, stop: float) -> CosimResult:
    return CosimResult(data=data, status="completed", message=None, steps=n_steps, wall_time=wall, step=step,
                       algorithm="jacobi", start_time=start, stop_time=stop)
