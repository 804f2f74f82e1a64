"""``ipoc-cosim``: a thin command-line shell over the library.

Exit codes: 0 success, 2 usage or input errors, 1 failures (infeasible design, FMU error, …).
Errors are one line on stderr; ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

EXIT_FAILURE, EXIT_USAGE = 1, 2


class UsageError(ValueError):
    """Bad command-line input."""


# ---- argument helpers ------------------------------------------------------------------------------

def _floats(text: str, n: int | None, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise UsageError(f"{what} needs {n} numbers, got {len(vals)} in {text!r}")
    return vals


def _matrix(text: str) -> np.ndarray:
    rows = [_floats(r, 4, "each row of C") for r in text.split(";") if r.strip()]
    if not rows:
        raise UsageError("C needs at least one row of 4 numbers")
    return np.array(rows)


def _assignments(items: Sequence[str]) -> dict[str, dict[str, float | str]]:
    """['plant.m0=2', ...] → {'plant': {'m0': 2.0}}."""
    out: dict[str, dict[str, float | str]] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        inst, dot, var = name.strip().partition(".")
        if not sep or not dot or not var:
            raise UsageError(f"--set expects instance.variable=value, got {item!r}")
        try:
            val: float | str = float(value)
        except ValueError:
            val = value
        out.setdefault(inst, {})[var] = val
    return out


def _params(args):
    from .params import PAPER, Params
    base = PAPER.params.as_dict()
    for k in ("m0", "m1", "l", "g"):
        if getattr(args, k, None) is not None:
            base[k] = getattr(args, k)
    return Params(**base)


def _add_plant_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant / design model")
    g.add_argument("--model", choices=("exact", "paper"), default="exact",
                   help="T–S model variant: exact embedding of eq. (4) or eq. (9) as printed (default exact)")
    for k, unit in (("m0", "kg"), ("m1", "kg"), ("l", "m"), ("g", "m/s^2")):
        g.add_argument(f"--{k}", type=float, help=f"{k} ({unit}); default: the paper preset, g = 9.81")


# ---- commands --------------------------------------------------------------------------------------

def cmd_design(args) -> int:
    from . import lmi
    from .lqr import linearisation, lqr
    from .params import PAPER
    from .ts_model import C_DEFAULT, TSModel, mismatch

    C = _matrix(args.C) if args.C else C_DEFAULT
    model = TSModel(params=_params(args), box=PAPER.box, variant=args.model, C=C)
    x0 = _floats(args.x0, 4, "--x0") if args.x0 else PAPER.x0
    lam = None if args.no_lambda else args.lam
    if args.theorem == "lqr":
        design = lqr(model)
    elif args.theorem == "1":
        design = lmi.theorem1(model, solver=args.solver)
    elif args.max_alpha:
        design = lmi.max_alpha(model, lam=lam, x0=x0, mu=args.mu,
                               region=args.region, tol=args.tol, solver=args.solver)
    else:
        design = lmi.theorem2(model, alpha=args.alpha, lam=lam, x0=x0, mu=args.mu,
                              region=args.region, solver=args.solver)
    print(design.summary())
    print(f"  T–S model ({args.model}): largest |sum h_r (A_r x + B_r u) - eq. (4)| over the box "
          f"{mismatch(model):.1e}")
    poles = np.linalg.eigvals(linearisation(model.params)[0])
    print("  open-loop poles of the linearisation at the origin (1/s): "
          + ", ".join(f"{p.real:+.3g}" for p in sorted(poles, key=lambda p: p.real)))
    if args.out:
        print(f"wrote {design.save(args.out)}")
    return 0


def cmd_build(args) -> int:
    from .design import Design
    from .fmu_build import build_all
    from .paper import paper_designs

    if args.design:
        designs = {}
        for p in args.design:
            d = Design.load(p)
            designs[Path(p).stem] = d
    else:
        designs = paper_designs(args.model, params=_params(args))
    built = build_all(args.out, designs)
    for name, path in built.items():
        line = f"{name:10s} {path}"
        if name in designs:
            d = designs[name]
            extra = [f"alpha={d.alpha:g}" if d.alpha is not None else "", f"lambda={d.lam:g}" if d.lam else "",
                     f"certificate margin {d.certificate.min_margin:.2e}"]
            line += "  (" + ", ".join(e for e in [d.theorem, d.variant] + extra if e) + ")"
        print(line)
    return 0


def _system_from_args(args):
    from .cosim import System
    from .closed_loop import closed_loop_system, x0_parameters

    files = [Path(f) for f in args.files]
    for f in files:
        if not f.exists():
            raise UsageError(f"file not found: {f}")
    sets = _assignments(args.set)
    if len(files) == 1 and files[0].suffix.lower() in (".json", ".ssp", ".ssd"):
        system = System.from_file(files[0])
    elif len(files) == 2:
        plant_params = x0_parameters(_floats(args.x0, 4, "--x0")) if args.x0 else {}
        system = closed_loop_system(files[0], files[1], plant_params)
    else:
        raise UsageError("simulate takes a plant FMU and a controller FMU, or one system file (.json or .ssp)")
    return system, sets


def cmd_simulate(args) -> int:
    from .cosim import simulate

    system, sets = _system_from_args(args)
    stop = args.stop if args.stop is not None else system.stop_time or 20.0
    step = args.step if args.step is not None else system.step or 1e-3
    algorithm = args.algorithm or system.algorithm or "gauss-seidel"
    csv = args.csv or ("results/simulation.csv" if not args.npz else None)
    result = simulate(system, stop_time=stop, step=step, algorithm=algorithm, parameters=sets or None,
                      log_every=args.log_every,
                      csv=csv, npz=args.npz, progress=None if not args.quiet else False)
    print(f"{result.status}: {result.steps} macro steps of {step:g} s to t = {stop:g} s, {algorithm}, "
          f"{result.wall_time:.2f} s wall ({result.steps / max(result.wall_time, 1e-9):,.0f} steps/s)")
    last = result.data[-1]
    print("final: " + ", ".join(f"{n} = {float(last[n]):.6g}" for n in result.data.dtype.names))
    for f in (csv, args.npz):
        if f:
            print(f"wrote {f}")
    return 0


def cmd_run(args) -> int:
    from .experiment import format_table, run_paper

    summary = run_paper(args.out, variant=args.model, stop_time=args.stop, step=args.step,
                        algorithm=args.algorithm, params=_params(args), progress=None if not args.quiet else False)
    print(format_table(summary))
    print(f"\nwrote {args.out}/: " + ", ".join([f"{n}.csv" for n in summary["designs"]] + ["summary.json"]
                                             + summary["figures"]))
    return 0


def cmd_validate(args) -> int:
    from .fmu_build import fmutool_check, validate_fmu

    bad = 0
    for f in args.fmus:
        if not Path(f).is_file():
            raise UsageError(f"FMU not found: {f}")
        problems = validate_fmu(f) + ([] if args.no_fmutool else fmutool_check(f))
        print(f"{f}: " + ("ok" if not problems else f"{len(problems)} problem(s)"))
        for p in problems:
            print(f"  - {p}")
        bad += bool(problems)
    return EXIT_FAILURE if bad else 0


def cmd_plot(args) -> int:
    from .plots import plot_runs, read_csv_columns

    runs = {Path(f).stem: read_csv_columns(f) for f in args.csv}
    for p in plot_runs(runs, args.out):
        print(f"wrote {p}")
    return 0


# ---- parser ----------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ipoc-cosim", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True, metavar="command")

    d = sub.add_parser("design", help="LMI design (Theorem 1 / 2) or the LQR baseline → Design JSON")
    d.add_argument("--theorem", choices=("1", "2", "lqr"), default="2")
    d.add_argument("--alpha", type=float, default=0.9, help="decay rate (1/s) for Theorem 2 (default 0.9)")
    d.add_argument("--max-alpha", action="store_true", help="find the largest alpha by bisection")
    d.add_argument("--tol", type=float, default=1e-3, help="bisection tolerance on alpha (default 1e-3)")
    d.add_argument("--lam", type=float, default=7.0, help="output bound lambda (default 7)")
    d.add_argument("--no-lambda", action="store_true", help="drop the output constraint")
    d.add_argument("--mu", type=float, help="input bound mu (N) for the known x0")
    d.add_argument("--C", help="output matrix rows 'a,b,c,d;...' (default '1,0,0,0;0,0,1,0' = [x_d; phi])")
    d.add_argument("--region", action="store_true", help="keep the invariant ellipsoid inside the modelling box")
    d.add_argument("--x0", help="initial state x_d,dx_d,phi,dphi (default 0,0,pi/6,0)")
    d.add_argument("--solver", default="CLARABEL", help="CLARABEL (default) or SCS")
    d.add_argument("--out", "-o", help="write the Design JSON here")
    _add_plant_args(d)
    d.set_defaults(func=cmd_design)

    b = sub.add_parser("build", help="build the plant FMU and controller FMUs (same as build_fmu.py)")
    b.add_argument("--design", action="append", help="Design JSON file (repeatable); default: the paper's designs")
    b.add_argument("--out", "-o", default="build/fmu", help="output folder (default build/fmu)")
    _add_plant_args(b)
    b.set_defaults(func=cmd_build)

    s = sub.add_parser("simulate", help="co-simulate plant + controller FMUs, or a system file")
    s.add_argument("files", nargs="+", help="PLANT.fmu CONTROLLER.fmu, or SYSTEM.json / SYSTEM.ssp / SYSTEM.ssd")
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"))
    s.add_argument("--step", type=float, help="communication step (s), default 1e-3")
    s.add_argument("--stop", type=float, help="stop time (s), default 20")
    s.add_argument("--x0", help="plant initial state x_d,dx_d,phi,dphi")
    s.add_argument("--set", action="append", metavar="INST.VAR=VALUE", help="parameter override (repeatable)")
    s.add_argument("--log-every", type=int, default=1, help="log every Nth communication point")
    s.add_argument("--csv", help="CSV log (default results/simulation.csv)")
    s.add_argument("--npz", help="also write a .npz log")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("run", help="the main job: paper case end to end → results/")
    r.add_argument("--out", "-o", default="results")
    r.add_argument("--stop", type=float, default=20.0, help="horizon (s), default 20")
    r.add_argument("--step", type=float, default=1e-3, help="communication step (s), default 1e-3")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_plant_args(r)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="validate FMU(s): fmpy's validator, fmutool -check, project checks")
    v.add_argument("fmus", nargs="+")
    v.add_argument("--no-fmutool", action="store_true", help="skip fmu-manipulation-toolbox's check")
    v.set_defaults(func=cmd_validate)

    pl = sub.add_parser("plot", help="CSV log(s) → figures 2–6 (names from the file stems)")
    pl.add_argument("csv", nargs="+")
    pl.add_argument("--out", "-o", default="results")
    pl.set_defaults(func=cmd_plot)

    from .interop.command import add_parser as add_export_ssp
    from .sweep.command import add_parser as add_sweep_parser
    add_export_ssp(sub)
    add_sweep_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("ipoc-cosim: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 — one line for the user, traceback with --debug
        if args.debug:
            raise
        code = EXIT_USAGE if isinstance(exc, (ValueError, FileNotFoundError)) else EXIT_FAILURE
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"ipoc-cosim {args.command}: error: {msg}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
