"""``ipoc-cosim design``: an LMI design (Theorem 1 / 2, or a certified design: fuzzy Lyapunov function, robust,
region containment with an objective) or the LQR baseline → a Design JSON file."""
from __future__ import annotations

import argparse
import dataclasses
import re
from typing import Any

import numpy as np

from ..atomic import check_output_file
from ._args import UsageError, add_plant_args, floats, given, number, params

__all__ = ["add_parser", "cmd_design"]

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_THEOREM2_FLAGS = (("alpha", "--alpha"), ("max_alpha", "--max-alpha"), ("tol", "--tol"), ("lam", "--lam"),
                   ("no_lambda", "--no-lambda"), ("mu", "--mu"), ("region", "--region"), ("C", "--C"),
                   ("x0", "--x0"), ("lyapunov", "--lyapunov"), ("robust", "--robust"), ("objective", "--objective"))


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``design`` to the CLI's sub-parsers."""
    d = sub.add_parser("design", help="LMI design (Theorem 1 / 2) or the LQR baseline → Design JSON")
    d.add_argument("--theorem", choices=("1", "2", "lqr"), default="2")
    a = d.add_mutually_exclusive_group()
    a.add_argument("--alpha", type=number, help="decay rate (1/s) for Theorem 2 (default 0.9)")
    a.add_argument("--max-alpha", action="store_true", default=None, help="find the largest alpha by bisection")
    d.add_argument("--tol", type=number, help="bisection tolerance on alpha for --max-alpha (default 1e-3)")
    lam = d.add_mutually_exclusive_group()
    lam.add_argument("--lam", type=number, help="output bound lambda (default 7)")
    lam.add_argument("--no-lambda", action="store_true", default=None, help="drop the output constraint")
    d.add_argument("--mu", type=number, help="input bound mu (N) for the known x0")
    d.add_argument("--C", help="output matrix rows 'a,b,c,d;...' (default '1,0,0,0;0,0,1,0' = [x_d; phi])")
    d.add_argument("--region", action="store_true", default=None,
                   help="keep the invariant ellipsoid inside the modelling box")
    d.add_argument("--x0", help="initial state x_d,dx_d,phi,dphi (default 0,0,pi/6,0)")
    d.add_argument("--objective", choices=("alpha", "area"),
                   help="region containment with x0 certified, maximising alpha (alpha) or the certified "
                        "(phi, dphi) slice at --alpha (area; --alpha defaults to 0 there)")
    d.add_argument("--lyapunov", choices=("quadratic", "fuzzy"),
                   help="V = x'Z^-1 x (quadratic, default) or x'Z(phi)^-1 x with Z(phi) = w0 Z_a + w1 Z_b (fuzzy; "
                        "law u = -sum h_j G_j Z(phi)^-1 x)")
    d.add_argument("--robust", type=number, metavar="R",
                   help="robust design for m0, m1, l within a factor 1 +- R of the plant's (0 < R < 1): the "
                        "certificate holds at every vertex of the uncertainty box")
    d.add_argument("--box", metavar="PHI_MAX,DPHI_MAX",
                   help="the modelling box |phi| <= PHI_MAX rad, |dphi| <= DPHI_MAX rad/s (default pi/3,6)")
    d.add_argument("--solver", help="CLARABEL (default) or SCS; not for --theorem lqr")
    d.add_argument("--name", help="design name (letters, digits, '_'): the controller FMU is Pdc<Name> "
                                  "(default: the theorem, e.g. theorem2 → PdcTheorem2)")
    d.add_argument("--out", "-o", help="write the Design JSON here")
    add_plant_args(d)
    d.set_defaults(func=cmd_design)
    return d


def _matrix(text: str) -> np.ndarray:
    rows = [floats(r, 4, "each row of --C") for r in text.split(";") if r.strip()]
    if not rows:
        raise UsageError("--C needs at least one row of 4 numbers")
    for k, row in enumerate(rows, start=1):
        if not any(row):
            raise UsageError(f"--C row {k} is all zeros: the output y = C x it bounds would be 0; "
                             f"give each row a nonzero entry (default '1,0,0,0;0,0,1,0')")
    return np.array(rows)


def _check_design_args(args: argparse.Namespace) -> None:
    """Refuse options the chosen design would silently ignore (only those given explicitly)."""
    if args.theorem in ("1", "lqr"):
        found = given(args, _THEOREM2_FLAGS)
        if found:
            one = len(found) == 1
            raise UsageError(f"{', '.join(found)} {'belongs' if one else 'belong'} to Theorem 2 (--theorem 2); "
                             f"--theorem {args.theorem} does not use {'it' if one else 'them'}")
        if args.theorem == "lqr" and args.solver is not None:
            raise UsageError("--solver picks the LMI solver; --theorem lqr solves a Riccati equation (scipy)")
        return
    if args.objective == "alpha" and (args.alpha is not None or args.max_alpha):
        raise UsageError("--objective alpha finds the largest alpha itself: drop --alpha / --max-alpha")
    if args.objective == "area" and args.max_alpha:
        raise UsageError("--objective area maximises the certified slice at a given --alpha; it does not combine "
                         "with --max-alpha (use --objective alpha for the largest alpha)")
    if args.tol is not None and not (args.max_alpha or args.objective == "alpha"):
        raise UsageError("--tol is the bisection tolerance of --max-alpha: give --max-alpha or drop --tol")
    if args.robust is not None and (args.model or "exact") != "exact":
        raise UsageError("--robust writes the exact T–S model over uncertain scalars: it does not combine with "
                         f"--model {args.model}")
    if args.C is not None and args.no_lambda:
        raise UsageError("--C defines the output y = C x bounded by --lam: with --no-lambda it is unused")


def _check_name(name: str) -> str:
    """A design name for --name: identifier-like, giving a legal, unreserved controller model name."""
    from ..fmu.interface import check_model_name, controller_model_name

    if not _NAME.match(name):
        raise UsageError(f"--name must be a letter followed by letters, digits or '_', got {name!r}")
    try:
        check_model_name(controller_model_name(name))
    except ValueError as exc:
        raise UsageError(f"--name {name!r}: {exc}") from None
    return name


def cmd_design(args: argparse.Namespace) -> int:
    """Solve the design, print its summary, write ``--out``."""
    from .. import lmi
    from ..paper import LAM, PAPER
    from ..ts_model import C_DEFAULT, TSModel, linearisation, mismatch

    _check_design_args(args)
    name = _check_name(args.name) if args.name is not None else None
    if args.out:
        check_output_file(args.out, "--out")
    variant = args.model or "exact"
    C = _matrix(args.C) if args.C else C_DEFAULT
    box = _box(args.box) if args.box is not None else PAPER.box
    model = TSModel(params=params(args), box=box, variant=variant, C=C)
    x0 = floats(args.x0, 4, "--x0") if args.x0 is not None else PAPER.x0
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


def _box(text: str) -> Any:
    """--box PHI_MAX,DPHI_MAX → Box (UsageError naming the option)."""
    from ..errors import InputError
    from ..params import Box

    try:
        return Box(*floats(text, 2, "--box"))
    except UsageError:
        raise
    except InputError as exc:
        raise UsageError(f"--box {text}: {exc}") from None


def _relax_hint(args: argparse.Namespace, lam: float | None) -> str:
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
    if args.region or args.objective is not None:
        tips.append("drop --region / --objective (containment)")
    if args.robust is not None:
        tips.append("a smaller --robust")
    if args.x0 is not None:
        tips.append("an --x0 nearer the origin")
    return "relax a bound: " + "; ".join(tips) if tips else "check the plant (--m0 --m1 --l --g)"


def _solve(args: argparse.Namespace, model: Any, x0: Any, lam: float | None, solver: str) -> Any:
    from .. import lmi
    from ..lqr import lqr_design
    from ..paper import ALPHA

    if args.theorem == "lqr":
        return lqr_design(model)
    if args.theorem == "1":
        return lmi.theorem1(model, solver=solver)
    if args.lyapunov is not None or args.robust is not None or args.objective is not None:
        return _solve_certified(args, model, x0, lam, solver)
    if args.max_alpha:
        return lmi.max_alpha(model, lam=lam, x0=x0, mu=args.mu, region=bool(args.region),
                             tol=args.tol if args.tol is not None else 1e-3, solver=solver)
    return lmi.theorem2(model, alpha=args.alpha if args.alpha is not None else ALPHA, lam=lam, x0=x0,
                        mu=args.mu, region=bool(args.region), solver=solver)


def _solve_certified(args: argparse.Namespace, model: Any, x0: Any, lam: float | None, solver: str) -> Any:
    """The certified designs (:mod:`ipoc_cosim.certified_lmi`)."""
    from .. import certified_lmi
    from ..certified_blocks import CertifiedOptions
    from ..paper import ALPHA

    alpha = args.alpha if args.alpha is not None else (0.0 if args.objective == "area" else ALPHA)
    opts = CertifiedOptions(lyapunov=args.lyapunov or "quadratic", robust=args.robust, objective=args.objective,
                            alpha=0.0 if args.max_alpha else alpha, lam=lam, mu=args.mu, region=bool(args.region),
                            x0=tuple(x0))
    tol = args.tol if args.tol is not None else 1e-3
    if args.max_alpha:
        return certified_lmi.max_alpha(model, opts, solver=solver, tol=tol)
    return certified_lmi.design(model, opts, solver=solver, tol=tol)
