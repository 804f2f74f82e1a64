"""``ipoc-cosim``: a thin command-line shell over the library.

Exit codes: 0 success, 2 usage or input errors, 1 failures (infeasible design, FMU error, …).
Errors are one line on stderr; ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import traceback
from pathlib import Path
from typing import Any, NoReturn, Sequence

import numpy as np

from .atomic import check_output_dir, check_output_file

EXIT_FAILURE, EXIT_USAGE = 1, 2
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


class UsageError(ValueError):
    """Bad command-line input."""


class CliParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``<prog>: error: <msg> (see <prog> --help)``, exit code 2.

    Sub-parsers inherit it (argparse makes them of the parent's class); unrecognised arguments are reported
    by the sub-command's parser.
    """

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {msg} (see {self.prog} --help)\n")

    def parse_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> argparse.Namespace:
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            self._command_parser(getattr(ns, "command", None)).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns

    def _command_parser(self, command: str | None) -> argparse.ArgumentParser:
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction) and command in action.choices:
                return action.choices[command]
        return self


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
    g.add_argument("--model", choices=("exact", "paper"),
                   help="T–S model variant: exact embedding of eq. (4) or eq. (9) as printed (default exact)")
    for k, unit in (("m0", "kg"), ("m1", "kg"), ("l", "m"), ("g", "m/s^2")):
        g.add_argument(f"--{k}", type=float, help=f"{k} ({unit}); default: the paper preset, g = 9.81")


_PLANT_FLAGS = (("model", "--model"), ("m0", "--m0"), ("m1", "--m1"), ("l", "--l"), ("g", "--g"))


def _given(args: argparse.Namespace, flags: Sequence[tuple[str, str]]) -> list[str]:
    """The flags among ``(dest, flag)`` that the user gave (their defaults are None)."""
    return [flag for dest, flag in flags if getattr(args, dest, None) is not None]


_THEOREM2_FLAGS = (("alpha", "--alpha"), ("max_alpha", "--max-alpha"), ("tol", "--tol"), ("lam", "--lam"),
                   ("no_lambda", "--no-lambda"), ("mu", "--mu"), ("region", "--region"), ("C", "--C"),
                   ("x0", "--x0"))


def _check_design_args(args: argparse.Namespace) -> None:
    """Refuse options the chosen design would silently ignore (only those given explicitly)."""
    if args.theorem in ("1", "lqr"):
        given = _given(args, _THEOREM2_FLAGS)
        if given:
            one = len(given) == 1
            raise UsageError(f"{', '.join(given)} {'belongs' if one else 'belong'} to Theorem 2 (--theorem 2); "
                             f"--theorem {args.theorem} does not use {'it' if one else 'them'}")
        if args.theorem == "lqr" and args.solver is not None:
            raise UsageError("--solver picks the LMI solver; --theorem lqr solves a Riccati equation (scipy)")
        return
    if args.tol is not None and not args.max_alpha:
        raise UsageError("--tol is the bisection tolerance of --max-alpha: give --max-alpha or drop --tol")
    if args.C is not None and args.no_lambda:
        raise UsageError("--C defines the output y = C x bounded by --lam: with --no-lambda it is unused")


def _check_name(name: str) -> str:
    """A design name for --name: identifier-like, giving a legal, unreserved controller model name."""
    from .fmu.interface import check_model_name, controller_model_name

    if not _NAME.match(name):
        raise UsageError(f"--name must be a letter followed by letters, digits or '_', got {name!r}")
    try:
        check_model_name(controller_model_name(name))
    except ValueError as exc:
        raise UsageError(f"--name {name!r}: {exc}") from None
    return name


# ---- commands --------------------------------------------------------------------------------------

def cmd_design(args) -> int:
    from . import lmi
    from .lqr import linearisation, lqr
    from .paper import ALPHA, LAM
    from .params import PAPER
    from .ts_model import C_DEFAULT, TSModel, mismatch

    _check_design_args(args)
    name = _check_name(args.name) if args.name is not None else None
    if args.out:
        check_output_file(args.out, "--out")
    variant = args.model or "exact"
    C = _matrix(args.C) if args.C else C_DEFAULT
    model = TSModel(params=_params(args), box=PAPER.box, variant=variant, C=C)
    x0 = _floats(args.x0, 4, "--x0") if args.x0 else PAPER.x0
    lam = None if args.no_lambda else (args.lam if args.lam is not None else LAM)
    solver = args.solver or "CLARABEL"
    if args.theorem == "lqr":
        design = lqr(model)
    elif args.theorem == "1":
        design = lmi.theorem1(model, solver=solver)
    elif args.max_alpha:
        design = lmi.max_alpha(model, lam=lam, x0=x0, mu=args.mu, region=bool(args.region),
                               tol=args.tol if args.tol is not None else 1e-3, solver=solver)
    else:
        design = lmi.theorem2(model, alpha=args.alpha if args.alpha is not None else ALPHA, lam=lam, x0=x0,
                              mu=args.mu, region=bool(args.region), solver=solver)
    if name is not None:
        design = dataclasses.replace(design, options={**design.options, "name": name})
    print(design.summary())
    print(f"  T–S model ({variant}): largest |sum h_r (A_r x + B_r u) - eq. (4)| over the box "
          f"{mismatch(model):.1e}")
    poles = np.linalg.eigvals(linearisation(model.params)[0])
    print("  open-loop poles of the linearisation at the origin (1/s): "
          + ", ".join(f"{p.real:+.3g}" for p in sorted(poles, key=lambda p: p.real)))
    if args.out:
        print(f"wrote {design.save(args.out)}")
    return 0


def cmd_build(args) -> int:
    from .design import Design
    from .fmu.build import build_all
    from .fmu.interface import PLANT_MODEL_NAME, controller_model_name
    from .paper import paper_designs

    check_output_dir(args.out, "--out")
    if args.design:
        given = _given(args, _PLANT_FLAGS)
        if given:
            one = len(given) == 1
            raise UsageError(f"{', '.join(given)} {'chooses' if one else 'choose'} the paper designs to build; "
                             f"with --design the design files carry their own model: drop {'it' if one else 'them'}")
        designs, models = {}, {}
        for p in args.design:
            key = Path(p).stem
            if key in designs or key == "plant":
                why = "is used twice" if key in designs else "is reserved for the plant FMU"
                raise UsageError(f"--design {p}: the file stem {key!r} {why}; rename the file")
            try:
                d = Design.load(p)
            except ValueError as exc:
                raise UsageError(str(exc) if str(p) in str(exc) else f"--design {p}: {exc}") from None
            model = controller_model_name(d)
            if model in models or model == PLANT_MODEL_NAME:
                raise UsageError(f"--design {p} and {models.get(model, 'the plant')} would both build {model}.fmu: "
                                 f"give the designs distinct names (ipoc-cosim design --name)")
            designs[key], models[model] = d, p
    else:
        designs = paper_designs(args.model or "exact", params=_params(args))
    built = build_all(args.out, designs)
    for name, path in built.items():
        line = f"{name:10s} {path}"
        if name in designs:
            d = designs[name]
            extra = [f"alpha={d.alpha:g}" if d.alpha is not None else "", f"lambda={d.lam:g}" if d.lam else "",
                     f"mu={d.mu:g}" if d.mu is not None else "", "region" if d.region else "",
                     f"certificate margin {d.certificate.min_margin:.2e}"]
            line += "  (" + ", ".join(e for e in [d.theorem, d.variant] + extra if e) + ")"
        print(line)
    return 0


def _system_from_args(args):
    from .cosim import System
    from .closed_loop import PLANT, closed_loop_system, x0_parameters

    files = [Path(f) for f in args.files]
    for f in files:
        if not f.exists():
            raise UsageError(f"file not found: {f}")
    sets = _assignments(args.set)
    x0 = x0_parameters(_floats(args.x0, 4, "--x0")) if args.x0 else {}
    if len(files) == 1 and (files[0].suffix.lower() in (".json", ".ssp", ".ssd") or files[0].is_dir()):
        system = System.from_file(files[0])
        if x0:
            names = [i.name for i in system.instances]
            if PLANT not in names:
                raise UsageError(f"--x0 sets the initial state of an instance named {PLANT!r}, and {files[0]} has "
                                 f"none (instances: {', '.join(names)}); use --set INST.VAR=VALUE instead")
            system = dataclasses.replace(system, instances=tuple(
                dataclasses.replace(i, parameters={**i.parameters, **x0}) if i.name == PLANT else i
                for i in system.instances))
    elif len(files) == 2:
        system = closed_loop_system(files[0], files[1], x0)
    else:
        raise UsageError("simulate takes a plant FMU and a controller FMU, or one system (.json, .ssp, .ssd, or a "
                         "folder holding SystemStructure.ssd)")
    return system, sets


def cmd_simulate(args) -> int:
    from .cosim import simulate

    csv = args.csv or ("results/simulation.csv" if not args.npz else None)
    for value, flag in ((csv, "--csv"), (args.npz, "--npz")):
        if value:
            check_output_file(value, flag)
    system, sets = _system_from_args(args)
    stop = args.stop if args.stop is not None else system.stop_time or 20.0
    step = args.step if args.step is not None else system.step or 1e-3
    algorithm = args.algorithm or system.algorithm or "gauss-seidel"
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

    check_output_dir(args.out, "--out")  # run_paper checks the horizon before any design work
    summary = run_paper(args.out, variant=args.model or "exact", stop_time=args.stop, step=args.step,
                        algorithm=args.algorithm, params=_params(args), progress=None if not args.quiet else False)
    print(format_table(summary))
    print(f"\nwrote {args.out}/: " + ", ".join([f"{n}.csv" for n in summary["designs"]] + ["summary.json"]
                                             + summary["figures"]))
    return 0


def cmd_validate(args) -> int:
    from .fmu.validate import fmutool_check, validate_fmu

    bad = 0
    for f in args.fmus:
        if not Path(f).exists():
            raise UsageError(f"FMU not found: {f}")
        if not Path(f).is_file():
            raise UsageError(f"not an FMU file: {f} is a folder")
        problems = validate_fmu(f) + ([] if args.no_fmutool else fmutool_check(f))
        print(f"{f}: " + ("ok" if not problems else f"{len(problems)} problem(s)"))
        for p in problems:
            print(f"  - {p}")
        bad += bool(problems)
    return EXIT_FAILURE if bad else 0


def cmd_plot(args) -> int:
    from .plots import FIGURES, plot_runs, read_csv_columns

    check_output_dir(args.out, "--out")
    signals = [key for _, key, _, _ in FIGURES]
    runs: dict[str, dict[str, np.ndarray]] = {}
    for f in args.csv:
        name = Path(f).stem
        if name in runs:
            raise UsageError(f"two CSV files named {name!r} (runs are named by the file stem): rename one")
        runs[name] = read_csv_columns(f)
        if not any(k in runs[name] for k in signals):
            raise UsageError(f"{f} has none of the plotted columns {', '.join(signals)}")
    for p in plot_runs(runs, args.out):
        print(f"wrote {p}")
    return 0


# ---- parser ----------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = CliParser(prog="ipoc-cosim", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks (also accepted after the command)")
    sub = p.add_subparsers(dest="command", required=True, metavar="command")

    d = sub.add_parser("design", help="LMI design (Theorem 1 / 2) or the LQR baseline → Design JSON")
    d.add_argument("--theorem", choices=("1", "2", "lqr"), default="2")
    a = d.add_mutually_exclusive_group()
    a.add_argument("--alpha", type=float, help="decay rate (1/s) for Theorem 2 (default 0.9)")
    a.add_argument("--max-alpha", action="store_true", default=None, help="find the largest alpha by bisection")
    d.add_argument("--tol", type=float, help="bisection tolerance on alpha for --max-alpha (default 1e-3)")
    lam = d.add_mutually_exclusive_group()
    lam.add_argument("--lam", type=float, help="output bound lambda (default 7)")
    lam.add_argument("--no-lambda", action="store_true", default=None, help="drop the output constraint")
    d.add_argument("--mu", type=float, help="input bound mu (N) for the known x0")
    d.add_argument("--C", help="output matrix rows 'a,b,c,d;...' (default '1,0,0,0;0,0,1,0' = [x_d; phi])")
    d.add_argument("--region", action="store_true", default=None,
                   help="keep the invariant ellipsoid inside the modelling box")
    d.add_argument("--x0", help="initial state x_d,dx_d,phi,dphi (default 0,0,pi/6,0)")
    d.add_argument("--solver", help="CLARABEL (default) or SCS; not for --theorem lqr")
    d.add_argument("--name", help="design name (letters, digits, '_'): the controller FMU is Pdc<Name> "
                                  "(default: the theorem, e.g. theorem2 → PdcTheorem2)")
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
    s.add_argument("--x0", help="plant initial state x_d,dx_d,phi,dphi (a system file needs an instance 'plant')")
    s.add_argument("--set", action="append", metavar="INST.VAR=VALUE", help="parameter override (repeatable)")
    s.add_argument("--log-every", type=int, default=1, help="log every Nth communication point")
    s.add_argument("--csv", help="CSV log (default results/simulation.csv)")
    s.add_argument("--npz", help="also write a .npz log")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("run", help="the main job: paper case end to end → results/")
    r.add_argument("--out", "-o", default="results", help="output folder (default results)")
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
    pl.add_argument("--out", "-o", default="results", help="output folder (default results)")
    pl.set_defaults(func=cmd_plot)

    from .interop.command import add_parser as add_export_ssp
    from .sweep.command import add_parser as add_sweep_parser
    add_export_ssp(sub)
    add_sweep_parser(sub)
    for command in sub.choices.values():
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show tracebacks on errors")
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
        if getattr(args, "debug", False):
            traceback.print_exc()
        code = EXIT_USAGE if isinstance(exc, (ValueError, FileNotFoundError)) else EXIT_FAILURE
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"ipoc-cosim {args.command}: error: {msg}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
