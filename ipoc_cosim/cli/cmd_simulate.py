"""``ipoc-cosim simulate``: co-simulate plant + controller FMUs, or any system file, and log the run."""
from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from ..atomic import check_output_file
from ..cosim.system import ALGORITHMS, DEFAULT_ALGORITHM
from ..params import STATE_NAMES
from ._args import (EXIT_DIVERGED, UsageError, add_quiet_arg, add_set_arg, add_system_args, assignments, floats,
                    names, number, progress_setting, resolve_system, spare_inputs)

__all__ = ["add_parser", "cmd_simulate"]


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``simulate`` to the CLI's sub-parsers."""
    s = sub.add_parser("simulate", help="co-simulate plant + controller FMUs, or a system file")
    s.add_argument("files", nargs="+", help="PLANT.fmu CONTROLLER.fmu, or SYSTEM.json / SYSTEM.ssp / SYSTEM.ssd")
    s.add_argument("--algorithm", choices=ALGORITHMS)
    s.add_argument("--step", type=number, help="communication step (s), default 1e-3")
    s.add_argument("--stop", type=number, help="stop time (s), default 20")
    s.add_argument("--start", type=number, help="start time (s), default the system's, else 0")
    s.add_argument("--x0", help="plant initial state x_d,dx_d,phi,dphi (a system file needs an instance 'plant')")
    add_system_args(s)
    add_set_arg(s, "parameter override: a number (pi allowed), true/false or a string (repeatable)")
    s.add_argument("--log-every", type=int, default=1, help="log every Nth communication point")
    s.add_argument("--outputs", metavar="INST.VAR,...", help="log only these outputs / logged inputs (default all)")
    s.add_argument("--log-inputs", metavar="INST.VAR,...", help="also log these inputs, e.g. plant.u")
    s.add_argument("--debug-logging", action="store_true",
                   help="switch the FMUs' debug logging on and print their log messages on stderr")
    s.add_argument("--csv", help="CSV log (default results/simulation.csv)")
    s.add_argument("--npz", help="also write a .npz log")
    s.add_argument("--save-state", metavar="FILE",
                   help="write every FMU's serialized state at --stop to FILE (FMUs that serialize their state: the "
                        "native ones, FMI 2.0 or 3.0)")
    s.add_argument("--load-state", metavar="FILE",
                   help="start from the FMU states of FILE (written by --save-state with the same FMUs), at the "
                        "time it was saved (--start defaults to it)")
    add_quiet_arg(s)
    s.set_defaults(func=cmd_simulate)
    return s


def _plant_h_max(system: Any, sets: dict[str, dict[str, Any]]) -> float | None:
    from ..closed_loop import PLANT

    for inst in system.instances:
        if inst.name == PLANT and "h_max" in inst.parameters:
            value = inst.parameters["h_max"]
            break
    else:
        value = None
    value = sets.get(PLANT, {}).get("h_max", value)
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run the system; print status, final values and (for the closed loop) the metrics; exit 3 if diverged."""
    from ..closed_loop import PLANT, assess, diverged_stop, trajectory_columns, x0_parameters
    from ..judge import check_substeps
    from ..cosim import CosimError, simulate
    from ..metrics import metrics

    csv = args.csv or ("results/simulation.csv" if not args.npz else None)
    from ..cosim.master import partial_path

    outputs = [(value, flag) for value, flag in ((csv, "--csv"), (args.npz, "--npz"), (args.save_state,
                                                                                       "--save-state")) if value]
    for value, flag in outputs:
        check_output_file(value, flag)
    spare_inputs(outputs + [(partial_path(value), flag) for value, flag in outputs], args.files)
    sets = assignments(args.set)
    x0 = floats(args.x0, 4, "--x0") if args.x0 is not None else None
    if x0 is not None:
        twice = sorted(set(x0_parameters(x0)) & set(sets.get(PLANT, {})))
        if twice:
            raise UsageError(f"--x0 and --set {', '.join(f'{PLANT}.{n}' for n in twice)} both set the initial "
                             f"state: give it once")
    system = resolve_system(args.files, "simulate", x0, allow_outside=args.allow_outside)
    stop = args.stop if args.stop is not None else system.stop_time or 20.0
    step = args.step if args.step is not None else system.step or 1e-3
    start = args.start if args.start is not None else system.start_time
    if args.load_state is not None and args.start is None:
        from ..cosim.state_file import read_states

        start = read_states(args.load_state).time
    algorithm = args.algorithm or system.algorithm or DEFAULT_ALGORITHM
    h_max = _plant_h_max(system, sets)
    if h_max is not None:
        check_substeps(step, h_max, f"{PLANT}.h_max")
    sink = (lambda line: print(f"fmu log: {line}", file=sys.stderr)) if args.debug_logging else None
    try:
        result = simulate(system, stop_time=stop, step=step, start_time=start, algorithm=algorithm,
                          parameters=sets or None, log_every=args.log_every,
                          log_inputs=names(args.log_inputs, "--log-inputs") or (),
                          columns=names(args.outputs, "--outputs"), csv=csv, npz=args.npz,
                          progress=progress_setting(args), debug_logging=args.debug_logging,
                          log_sink=sink, save_state=args.save_state, load_state=args.load_state)
    except CosimError as exc:
        diverged = diverged_stop(exc)
        if diverged is None:
            raise
        print(f"diverged: stopped after {diverged.result.steps} macro steps of {step:g} s, {algorithm}")
        print(f"ipoc-cosim simulate: {diverged}", file=sys.stderr)
        return EXIT_DIVERGED
    result = assess(result)
    print(f"{result.status}: {result.steps} macro steps of {step:g} s to t = {stop:g} s, {algorithm}, "
          f"{result.wall_time:.2f} s wall ({result.steps / max(result.wall_time, 1e-9):,.0f} steps/s)")
    last = result.data[-1]
    print("final: " + ", ".join(f"{n} = {float(last[n]):.6g}" for n in result.data.dtype.names))
    cols = result.data.dtype.names
    if all(f"{PLANT}.{n}" in cols for n in STATE_NAMES) and "controller.u" in cols:
        tr = trajectory_columns(result.data)
        m = metrics(tr["time"], np.column_stack([tr[n] for n in STATE_NAMES]), tr["u"])
        print(f"metrics: peak |x_d| {m.peak_xd:.3g} m, peak |phi| {m.peak_phi:.3g} rad, peak |u| {m.peak_u:.3g} N, "
              f"x_d settles {m.settle_xd:.3g} s, phi settles {m.settle_phi:.3g} s (2 % band)")
    for f in (csv, args.npz):
        if f:
            print(f"wrote {f}")
    for name in result.unconnected:
        print(f"ipoc-cosim simulate: note: input {name} is connected to nothing and not set: it kept its start "
              f"value (connect it, or --set {name}=VALUE)", file=sys.stderr)
    if result.status != "completed":
        print(f"ipoc-cosim simulate: {result.message}", file=sys.stderr)
    return EXIT_DIVERGED if result.status == "diverged" else 0
