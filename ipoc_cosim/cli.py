"""``ipoc-cosim``: a thin command-line shell over the library.

Exit codes: 0 success, 2 usage or input errors, 1 failures (infeasible design, FMU error, …), 3 a simulation
that ran to the end but diverged, 130 Ctrl-C, 143 SIGTERM (docs/errors.md).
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
from .errors import InputError
from .numbers import parse_number, parse_numbers

EXIT_FAILURE, EXIT_USAGE, EXIT_DIVERGED = 1, 2, 3
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


class UsageError(InputError):
    """Bad command-line input."""


class CliParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``<prog>: error: <msg> (see <prog> --help)``, exit code 2.

    Sub-parsers inherit it (argparse makes them of the parent's class); unrecognised arguments are reported
    by the sub-command's parser.
    """

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        if msg.endswith("expected one argument"):
            msg += " (a value starting with '-' needs '=', e.g. --x0=-0.1,0,0.2,0)"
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
        return parse_numbers(text, n, what)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _number(text: str) -> float:
    """argparse type: the shared number syntax (:mod:`ipoc_cosim.numbers`), e.g. 0.5, pi/6."""
    try:
        return parse_number(text, "the value")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _matrix(text: str) -> np.ndarray:
    rows = [_floats(r, 4, "each row of --C") for r in text.split(";") if r.strip()]
    if not rows:
        raise UsageError("--C needs at least one row of 4 numbers")
    for k, row in enumerate(rows, start=1):
        if not any(row):
            raise UsageError(f"--C row {k} is all zeros: the output y = C x it bounds would be 0; "
                             f"give each row a nonzero entry (default '1,0,0,0;0,0,1,0')")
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
            val: float | str = parse_number(value)
        except ValueError:
            val = value.strip()
        if var.strip() in out.get(inst.strip(), {}):
            raise UsageError(f"--set {inst.strip()}.{var.strip()} is given twice")
        out.setdefault(inst.strip(), {})[var.strip()] = val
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
        g.add_argument(f"--{k}", type=_number, help=f"{k} ({unit}); default: the paper preset, g = 9.81")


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
    from .lqr import linearisation
    from .paper import LAM
    from .params import PAPER
    from .ts_model import C_DEFAULT, TSModel, mismatch

    _check_design_args(args)
    name = _check_name(args.name) if args.name is not None else None
    if args.out:
        check_output_file(args.out, "--out")
    variant = args.model or "exact"
    C = _matrix(args.C) if args.C else C_DEFAULT
    model = TSModel(params=_params(args), box=PAPER.box, variant=variant, C=C)
    x0 = _floats(args.x0, 4, "--x0") if args.x0 is not None else PAPER.x0
    lam = None if args.no_lambda else (args.lam if args.lam is not None else LAM)
    solver = args.solver or "CLARABEL"
    try:
        design = _solve(args, model, x0, lam, solver)
    except lmi.DesignError as exc:
        exc.args = (f"{exc.args[0]}; {_relax_hint(args, lam)}",) + exc.args[1:]
        raise
    if name is not None:
        design = dataclasses.replace(design, options={**design.options, "name": name})
    written = design.save(args.out) if args.out else None  # files first: stdout may be a pipe that closes
    print(design.summary())
    print(f"  T–S model ({variant}): largest |sum h_r (A_r x + B_r u) - eq. (4)| over the box "
          f"{mismatch(model):.1e}")
    poles = np.linalg.eigvals(linearisation(model.params)[0])
    print("  open-loop poles of the linearisation at the origin (1/s): "
          + ", ".join(f"{p.real:+.3g}" for p in sorted(poles, key=lambda p: p.real)))
    if written is not None:
        print(f"wrote {written}")
    return 0


def _relax_hint(args, lam) -> str:
    """What to relax when a design is infeasible."""
    if args.theorem == "1":
        return ("Theorem 1 has no bound to relax: check the plant (--m0 --m1 --l --g) or try --theorem 2 "
                "or --theorem lqr")
    tips = []
    if not args.max_alpha:
        tips.append("a smaller --alpha (or --max-alpha to find the largest feasible)")
    if lam is not None:
        tips.append("a larger --lam or --no-lambda")
    if args.mu is not None:
        tips.append("a larger --mu")
    if args.region:
        tips.append("drop --region")
    if args.x0 is not None:
        tips.append("an --x0 nearer the origin")
    return "relax a bound: " + "; ".join(tips) if tips else "check the plant (--m0 --m1 --l --g)"


def _solve(args, model, x0, lam, solver):
    from . import lmi
    from .lqr import lqr
    from .paper import ALPHA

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
    return design


def cmd_build(args) -> int:
    from .design import Design
    from .fmu.build import NATIVE_SUBDIR, build_all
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
    built = build_all(args.out, designs, backend=args.backend)
    width = max(10, *map(len, built))
    for name, path in built.items():
        line = f"{name:{width}s} {path}"
        key = name.removeprefix(f"{NATIVE_SUBDIR}/")
        if key in designs:
            d = designs[key]
            extra = [f"alpha={d.alpha:g}" if d.alpha is not None else "", f"lambda={d.lam:g}" if d.lam else "",
                     f"mu={d.mu:g}" if d.mu is not None else "", "region" if d.region else "",
                     f"certificate margin {d.certificate.min_margin:.2e}"]
            line += "  (" + ", ".join(e for e in [d.theorem, d.variant] + extra if e) + ")"
        print(line)
    return 0


def _system_from_args(args):
    from .ssp import load_system
    from .closed_loop import PLANT, closed_loop_system, x0_parameters

    files = [Path(f) for f in args.files]
    for f in files:
        if not f.exists():
            raise UsageError(f"file not found: {f}")
    sets = _assignments(args.set)
    x0 = x0_parameters(_floats(args.x0, 4, "--x0")) if args.x0 is not None else {}
    twice = sorted(set(x0) & set(sets.get(PLANT, {})))
    if twice:
        raise UsageError(f"--x0 and --set {', '.join(f'{PLANT}.{n}' for n in twice)} both set the initial state: "
                         f"give it once")
    if len(files) == 1 and (files[0].suffix.lower() in (".json", ".ssp", ".ssd") or files[0].is_dir()):
        system = load_system(files[0])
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


def _names(text: str | None, what: str) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"{what} needs comma-separated instance.variable names, got {text!r}")
    return names


def _plant_h_max(system, sets) -> float | None:
    from .closed_loop import PLANT

    for inst in system.instances:
        if inst.name == PLANT and "h_max" in inst.parameters:
            value = inst.parameters["h_max"]
            break
    else:
        value = None
    value = sets.get(PLANT, {}).get("h_max", value)
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def cmd_simulate(args) -> int:
    from .closed_loop import PLANT, assess, check_substeps, trajectory_columns
    from .cosim import simulate
    from .metrics import metrics

    csv = args.csv or ("results/simulation.csv" if not args.npz else None)
    for value, flag in ((csv, "--csv"), (args.npz, "--npz")):
        if value:
            check_output_file(value, flag)
    system, sets = _system_from_args(args)
    stop = args.stop if args.stop is not None else system.stop_time or 20.0
    step = args.step if args.step is not None else system.step or 1e-3
    start = args.start if args.start is not None else system.start_time
    algorithm = args.algorithm or system.algorithm or "gauss-seidel"
    h_max = _plant_h_max(system, sets)
    if h_max is not None:
        check_substeps(step, h_max, f"{PLANT}.h_max")
    sink = (lambda line: print(f"fmu log: {line}", file=sys.stderr)) if args.debug_logging else None
    result = simulate(system, stop_time=stop, step=step, start_time=start, algorithm=algorithm,
                      parameters=sets or None, log_every=args.log_every,
                      log_inputs=_names(args.log_inputs, "--log-inputs") or (),
                      columns=_names(args.outputs, "--outputs"), csv=csv, npz=args.npz,
                      progress=None if not args.quiet else False, debug_logging=args.debug_logging, log_sink=sink)
    result = assess(result)
    print(f"{result.status}: {result.steps} macro steps of {step:g} s to t = {stop:g} s, {algorithm}, "
          f"{result.wall_time:.2f} s wall ({result.steps / max(result.wall_time, 1e-9):,.0f} steps/s)")
    last = result.data[-1]
    print("final: " + ", ".join(f"{n} = {float(last[n]):.6g}" for n in result.data.dtype.names))
    names = result.data.dtype.names
    if all(f"{PLANT}.{n}" in names for n in ("x_d", "dx_d", "phi", "dphi")) and "controller.u" in names:
        cols = trajectory_columns(result.data)
        m = metrics(cols["time"], np.column_stack([cols[n] for n in ("x_d", "dx_d", "phi", "dphi")]), cols["u"])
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


def cmd_run(args) -> int:
    from .experiment import format_table, run_paper

    check_output_dir(args.out, "--out")  # run_paper checks the horizon before any design work
    report = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    summary = run_paper(args.out, variant=args.model or "exact", stop_time=args.stop, step=args.step,
                        algorithm=args.algorithm, params=_params(args), progress=None if not args.quiet else False,
                        report=report)
    print(format_table(summary))
    for name, d in summary["designs"].items():
        if d.get("status") not in (None, "completed"):
            print(f"ipoc-cosim run: {name}: {d['status_message']}", file=sys.stderr)
    if any(d.get("status") == "diverged" for d in summary["designs"].values()):
        return EXIT_DIVERGED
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
    from .plots import FIGURES, missing_signals, plot_runs, read_csv_columns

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
    for f, name in zip(args.csv, runs):
        missing = missing_signals(runs[name])
        if missing:
            figs = [fig for fig, key, _, _ in FIGURES if key in missing]
            raise UsageError(f"{f} lacks the column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                             f"({', '.join(figs)} would be blank); plot needs {', '.join(signals)} "
                             f"(as 'x_d' or 'instance.x_d'; simulate logs controller.u)")
    for p in plot_runs(runs, args.out):
        print(f"wrote {p}")
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ipoc-cosim")
    except PackageNotFoundError:
        return "unknown (not installed)"


# ---- parser ----------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from .fmu.build import BACKENDS, DEFAULT_BACKEND, NATIVE_SUBDIR

    p = CliParser(prog="ipoc-cosim", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks (also accepted after the command)")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="command")

    d = sub.add_parser("design", help="LMI design (Theorem 1 / 2) or the LQR baseline → Design JSON")
    d.add_argument("--theorem", choices=("1", "2", "lqr"), default="2")
    a = d.add_mutually_exclusive_group()
    a.add_argument("--alpha", type=_number, help="decay rate (1/s) for Theorem 2 (default 0.9)")
    a.add_argument("--max-alpha", action="store_true", default=None, help="find the largest alpha by bisection")
    d.add_argument("--tol", type=_number, help="bisection tolerance on alpha for --max-alpha (default 1e-3)")
    lam = d.add_mutually_exclusive_group()
    lam.add_argument("--lam", type=_number, help="output bound lambda (default 7)")
    lam.add_argument("--no-lambda", action="store_true", default=None, help="drop the output constraint")
    d.add_argument("--mu", type=_number, help="input bound mu (N) for the known x0")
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
    b.add_argument("--backend", choices=BACKENDS, default=DEFAULT_BACKEND,
                   help=f"pythonfmu (default; needs only pip), native (C99, loads in any FMI importer; needs a C "
                        f"compiler; FMUs in OUT/{NATIVE_SUBDIR}/) or both")
    _add_plant_args(b)
    b.set_defaults(func=cmd_build)

    s = sub.add_parser("simulate", help="co-simulate plant + controller FMUs, or a system file")
    s.add_argument("files", nargs="+", help="PLANT.fmu CONTROLLER.fmu, or SYSTEM.json / SYSTEM.ssp / SYSTEM.ssd")
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"))
    s.add_argument("--step", type=_number, help="communication step (s), default 1e-3")
    s.add_argument("--stop", type=_number, help="stop time (s), default 20")
    s.add_argument("--start", type=_number, help="start time (s), default the system's, else 0")
    s.add_argument("--x0", help="plant initial state x_d,dx_d,phi,dphi (a system file needs an instance 'plant')")
    s.add_argument("--set", action="append", metavar="INST.VAR=VALUE", help="parameter override (repeatable)")
    s.add_argument("--log-every", type=int, default=1, help="log every Nth communication point")
    s.add_argument("--outputs", metavar="INST.VAR,...", help="log only these outputs / logged inputs (default all)")
    s.add_argument("--log-inputs", metavar="INST.VAR,...", help="also log these inputs, e.g. plant.u")
    s.add_argument("--debug-logging", action="store_true",
                   help="switch the FMUs' debug logging on and print their log messages on stderr")
    s.add_argument("--csv", help="CSV log (default results/simulation.csv)")
    s.add_argument("--npz", help="also write a .npz log")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("run", help="the main job: paper case end to end → results/")
    r.add_argument("--out", "-o", default="results", help="output folder (default results)")
    r.add_argument("--stop", type=_number, default=20.0, help="horizon (s), default 20")
    r.add_argument("--step", type=_number, default=1e-3, help="communication step (s), default 1e-3")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_plant_args(r)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="validate FMU(s): fmpy's validator, fmutool -check, project checks")
    v.add_argument("fmus", nargs="+")
    v.add_argument("--no-fmutool", action="store_true", help="skip fmu-manipulation-toolbox's check")
    v.set_defaults(func=cmd_validate)

    pl = sub.add_parser("plot", help="CSV log(s) → figures 2–6 (names from the file stems)")
    pl.add_argument("csv", nargs="+", help="result CSV (simulate's, fmpy's) or simulate's .npz")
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


_NUMPY_REPR = re.compile(r"np\.(?:float|int|bool_?)\d*\(([^()]*)\)")


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    msg = text.splitlines()[0] if text else type(exc).__name__
    return _NUMPY_REPR.sub(r"\1", msg)


def main(argv: Sequence[str] | None = None) -> int:
    """The CLI: parse ``argv``, run the command; returns the exit code (module docstring)."""
    from .pipes import stdout_reader_may_leave
    from .signals import terminate_as_interrupt

    parser = build_parser()
    args = parser.parse_args(argv)
    with stdout_reader_may_leave(), terminate_as_interrupt():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    import warnings

    from .signals import describe, exit_code, signal_of

    debug = getattr(args, "debug", False)
    try:
        with warnings.catch_warnings():
            if not debug:  # library warnings (cvxpy, numpy) are not the user's messages
                warnings.simplefilter("ignore")
            return args.func(args)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (signals.terminate_as_interrupt)
        if debug:
            traceback.print_exc()
        msg = _one_line(exc) if str(exc).strip() else describe(signal_of(exc))
        print(f"ipoc-cosim {args.command}: {msg}", file=sys.stderr)
        return exit_code(exc)
    except Exception as exc:  # noqa: BLE001 — one line for the user, traceback with --debug
        if debug:
            traceback.print_exc()
        code = EXIT_USAGE if isinstance(exc, (ValueError, FileNotFoundError)) else EXIT_FAILURE
        print(f"ipoc-cosim {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
