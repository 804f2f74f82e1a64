"""``ipoc-cosim sweep``: :func:`add_parser` adds it to the CLI's sub-parsers, :func:`cmd_sweep` runs it (bad input
raises a one-line UsageError, exit code 2; the sweep itself lives in :mod:`ipoc_cosim.sweep`)."""
from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import Any

from ..atomic import check_output_dir
from ..signals import exit_code
from ._args import UsageError, add_quiet_arg, number, progress_setting
from ..cosim.system import ALGORITHMS
from ..sweep.spec import BATCHES_PER_WORKER, ENGINES, MAX_AUTO_BATCH

__all__ = ["DEFAULT_AXES", "PAPER_CONTROLLERS", "add_parser", "certified_lines", "cmd_sweep"]

#: Axes of the default grid (the modelling box); with --random an axis not given takes its range without N.
DEFAULT_AXES: dict[str, str] = {"phi0": "-pi/3:pi/3:15", "dphi0": "-6:6:15", "x_d0": "0", "dx_d0": "0"}
PAPER_CONTROLLERS = ("theorem1", "theorem2", "lqr")

_EPILOG = """\
axes: a value '0.3', a list '0.8,1.0,1.2', a grid range 'LO:HI:N' (N values, ends included) or, with
--random, a uniform range 'LO:HI'; numbers may use pi. A value starting with '-' needs '=':
--phi0=-pi/3:pi/3:15. Every controller runs on the same points; the plant gets each point's m0, m1, l
while the controllers keep their design model.

per point: status ok / diverged (as run and simulate judge it: a non-finite state or |phi| > pi/2 at
some communication point, or V ending above its start) / fmu_error; stabilised (ok and max|x(stop)| <= --tol); peak |x_d| vs --track-limit, peak |u|, settling
times of x_d and phi, left_box, V0 = x0'Qx0. Output in --out: sweep_results.csv (+ .parquet with pyarrow),
sweep_settings.json, sweep_journal.csv (finished points; rerunning the same command resumes) and
sweep_heatmap.png (a panel per controller over (phi0, dphi0); for the T-S designs the outline of the
largest sublevel set x'Qx <= c* inside the modelling box, sliced at x_d = dx_d = 0). Ctrl-C (exit 130)
or SIGTERM (exit 143) keeps every finished point; rerun the same command to continue. --fresh keeps the
previous sweep's files as *.previous until the new sweep completes.

Dask: every worker must have the same Python and package versions (numpy, scipy, fmpy, pythonfmu,
cloudpickle) and run the same ipoc_cosim code (version and a hash of every module and FMU source); a
worker that does not is refused (one line naming it and why) and gets no task; --wait-workers counts
the accepted workers only. Off a terminal progress is printed as lines (every tenth of the sweep or
minute); the dashboard URL is printed when the scheduler has bokeh (pip install 'ipoc-cosim[dashboard]').
Losing the scheduler stops the sweep (exit 1) with every finished point saved; rerun the same command to
continue.
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand (``func`` = :func:`cmd_sweep`) to ``subparsers``; returns its parser."""
    p = subparsers.add_parser(
        "sweep", help="grid / random sweep over initial states and plant parameters, serial or on Dask",
        description="Sweep controllers over initial states (phi0, dphi0, x_d0, dx_d0) and plant parameters "
                    "(m0, m1, l: mismatch with the design model): region-of-attraction and robustness maps.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    a = p.add_argument_group("points")
    for flag, dest, what in (("--phi0", "phi0", "initial angle (rad)"),
                             ("--dphi0", "dphi0", "initial angular velocity (rad/s)"),
                             ("--x-d0", "x_d0", "initial cart position (m)"),
                             ("--dx-d0", "dx_d0", "initial cart velocity (m/s)")):
        default = DEFAULT_AXES[dest]
        extra = f" (with --random: {_random_default(dest)})" if _random_default(dest) != default else ""
        a.add_argument(flag, dest=dest, help=f"{what}, default {default}{extra}")
    for k, unit in (("m0", "kg"), ("m1", "kg"), ("l", "m")):
        a.add_argument(f"--{k}", help=f"plant {k} ({unit}); default: the design model's")
    a.add_argument("--random", type=int, metavar="N", help="N random points (axes 'LO:HI' uniform) instead of a grid")
    a.add_argument("--seed", type=int, default=0, help="seed of the random sample (default 0)")
    c = p.add_argument_group("controllers")
    c.add_argument("--controllers", default=",".join(PAPER_CONTROLLERS),
                   help="paper designs to sweep, comma-separated (default theorem1,theorem2,lqr)")
    c.add_argument("--design", action="append", metavar="FILE",
                   help="Design JSON (repeatable; named by the file stem) instead of the paper designs")
    c.add_argument("--model", choices=("exact", "paper"), default="exact",
                   help="T–S model variant of the paper designs (default exact)")
    r = p.add_argument_group("simulation and judgement")
    r.add_argument("--engine", choices=ENGINES, default=None,
                   help="fmu: co-simulate the FMUs (default); reference: the sampled-data reference, point by point; "
                        "batch: the same loop vectorised over many points at once (default with --roa)")
    r.add_argument("--backend", choices=("pythonfmu", "native", "native-fmi3"), default=None,
                   help="the FMU engine's FMUs: pythonfmu (default), native (C99; needs a C compiler) or native-fmi3 "
                        "(the native FMUs as FMI 3.0, in OUT/fmu/native/fmi3/)")
    r.add_argument("--algorithm", choices=ALGORITHMS, default="gauss-seidel")
    r.add_argument("--stop", type=number, default=10.0, help="horizon per point (s), default 10")
    r.add_argument("--step", type=number, default=1e-3, help="communication step (s), default 1e-3")
    r.add_argument("--tol", type=number, default=0.05, help="stabilised: max|x(stop)| <= tol (default 0.05)")
    r.add_argument("--track-limit", type=number, default=1.0, help="track limit on |x_d| (m), default 1")
    r.add_argument("--band", type=number, default=0.02, help="settling band, relative to the peak (default 0.02)")
    e = p.add_argument_group("execution and output")
    e.add_argument("--out", "-o", default="results/sweep", help="output folder (default results/sweep)")
    e.add_argument("--serial", action="store_true", help="no Dask: evaluate in this process")
    e.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler: tcp://host:port, host:port or a scheduler file (default: dask's "
                        "config scheduler-address / DASK_SCHEDULER_ADDRESS when set, else a local cluster)")
    e.add_argument("--wait-workers", type=int, metavar="N",
                   help="wait until N workers that can run the sweep (same packages and code) are there "
                        "(default: 1) before starting")
    e.add_argument("--timeout", type=number, metavar="S",
                   help="longest wait (s) for the scheduler and for its workers (default 300)")
    e.add_argument("--retries", type=int, default=2,
                   help="retries of a failing task before its point is stored as fmu_error (default 2)")
    e.add_argument("--workers", type=int,
                   help="local cluster workers (processes), default: the CPUs this process may use")
    e.add_argument("--batch-size", type=int, help=f"points per task (default: about {BATCHES_PER_WORKER} batches "
                                                  f"per worker, <= {MAX_AUTO_BATCH})")
    e.add_argument("--limit", type=int, metavar="N", help="compute at most N pending points, then stop (resumable)")
    e.add_argument("--fresh", action="store_true",
                   help="start over: a previous sweep in --out is kept as *.previous until this one completes")
    e.add_argument("--color", choices=("outcome", "settle_phi", "settle_xd"), default="outcome",
                   help="heat-map colour (default outcome)")
    e.add_argument("--no-figure", action="store_true", help="do not draw the heat map")
    add_quiet_arg(e)
    e.add_argument("--roa", action="store_true",
                   help="region-of-attraction map: a dense (phi0, dphi0) grid per design (default 100 x 100, batch "
                        "engine), the certified set drawn, the ratio converged area / certified area printed and "
                        "stored in sweep_roa.json")
    e.add_argument("--roa-size", type=int, default=None, metavar="N",
                   help="grid values per axis of --roa (default 100)")
    p.set_defaults(func=cmd_sweep)
    return p


def _random_default(axis: str) -> str:
    """The default of ``axis`` for a random sample: a grid range 'LO:HI:N' without its N."""
    text = DEFAULT_AXES[axis]
    return text.rsplit(":", 1)[0] if text.count(":") == 2 else text


def _axis_text(args: argparse.Namespace, axis: str) -> str:
    """The axis as given, else its default (for the grid, or for ``--random``)."""
    given = getattr(args, axis, None)
    if given is not None:
        return given
    return _random_default(axis) if args.random is not None else DEFAULT_AXES[axis]


def _designs(args: argparse.Namespace) -> dict[str, Any]:
    from ..design import Design

    if args.design:
        designs: dict[str, Design] = {}
        for f in args.design:
            path = Path(f)
            if not path.is_file():
                raise UsageError(f"--design: file not found: {path}")
            if path.stem in designs:
                raise UsageError(f"--design: two design files are named {path.stem!r}")
            designs[path.stem] = Design.load(path)
        return designs
    wanted = [c.strip() for c in str(args.controllers).split(",") if c.strip()]
    unknown = [c for c in wanted if c not in PAPER_CONTROLLERS]
    if not wanted or unknown:
        raise UsageError(f"--controllers: unknown controller {unknown[0] if unknown else ''!r}; "
                         f"allowed: {', '.join(PAPER_CONTROLLERS)} (or --design FILE)")
    if len(set(wanted)) != len(wanted):
        raise UsageError(f"--controllers: {args.controllers!r} lists a controller twice")
    all_designs = _paper_designs(args.model)
    return {c: all_designs[c] for c in wanted}


@functools.lru_cache(maxsize=2)
def _paper_designs(variant: str) -> dict[str, Any]:
    """The paper's designs, solved once per process and variant (Designs are immutable)."""
    from ..paper import paper_designs

    return paper_designs(variant)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``ipoc-cosim sweep``; prints a summary. Returns 0 (also when --limit leaves points pending), or
    130 after Ctrl-C / 143 after SIGTERM once the finished points are stored (one line on stderr says how
    many)."""
    from ..sweep.runner import Execution, SweepInterrupted, run_sweep
    from ..sweep.spec import SweepSettings, SweepSpec

    check_output_dir(args.out, "--out")
    designs = _designs(args)
    first = next(iter(designs.values())).params
    roa = bool(getattr(args, "roa", False))
    if getattr(args, "roa_size", None) is not None and not roa:
        raise UsageError("--roa-size needs --roa")
    if roa:
        if args.random is not None:
            raise UsageError("--roa maps a grid; it does not combine with --random")
        from ..sweep.roa import ROA_SIZE, roa_axes

        preset = roa_axes(designs, args.roa_size if args.roa_size is not None else ROA_SIZE)
        for axis, text in preset.items():
            if getattr(args, axis) is None:
                setattr(args, axis, text)
    texts = {**{a: _axis_text(args, a) for a in DEFAULT_AXES},
             "m0": args.m0 if args.m0 is not None else repr(first.m0),
             "m1": args.m1 if args.m1 is not None else repr(first.m1),
             "l": args.l if args.l is not None else repr(first.l)}
    spec = SweepSpec.from_text(texts, samples=args.random, seed=args.seed)
    engine = args.engine or ("batch" if roa else "fmu")
    if args.backend is not None and engine != "fmu":
        raise UsageError(f"--backend chooses the FMU engine's FMUs: it has no effect with --engine {engine}")
    settings = SweepSettings(engine=engine, stop=args.stop, step=args.step, algorithm=args.algorithm,
                             tol=args.tol, track_limit=args.track_limit, band=args.band, g=first.g)
    try:
        ex = Execution(serial=args.serial, scheduler=args.scheduler, workers=args.workers, batch_size=args.batch_size,
                       limit=args.limit, retries=args.retries, wait_workers=args.wait_workers, timeout=args.timeout,
                       progress=progress_setting(args))
        report = run_sweep(spec, designs, args.out, settings=settings, execution=ex, fresh=args.fresh,
                           figure=not args.no_figure, color=args.color, backend=args.backend or "pythonfmu")
    except SweepInterrupted as exc:
        print(f"ipoc-cosim sweep: {exc}", file=sys.stderr)
        return exit_code(exc)  # 130 after Ctrl-C, 143 after SIGTERM
    lines = report.summary() + certified_lines(designs, report.rows)
    if roa:
        from ..sweep.roa import ROA_FILE, roa_areas, roa_lines, write_roa

        from ..sweep.conservatism import conservatism_lines

        areas = roa_areas(spec, designs, report.rows)
        measure, records = conservatism_lines(designs, stop=settings.stop, step=settings.step)
        lines += roa_lines(areas) + measure + [f"wrote {write_roa(Path(args.out) / ROA_FILE, areas, spec, records)}"]
    for line in lines:
        print(line)
    if not report.complete:
        print(f"{report.remaining} point(s) pending: rerun the same command to continue")
    return 0


def certified_lines(designs: dict, rows: list[dict]) -> list[str]:
    """Per T–S design: its certified region (:mod:`.region`) and how the sweep's starts inside it ended.

    Only points whose plant parameters are the design model's count: with a mismatch the certificate says
    nothing. A start inside is certified to converge for the continuous loop, so "stabilised" should be all.
    """
    from ..sweep.region import certified_region

    lines = []
    for name, design in designs.items():
        region = certified_region(design)
        if region is None:
            continue
        nominal = [r for r in rows if r["controller"] == name
                   and all(abs(r[k] - getattr(design.params, k)) <= 1e-12 for k in ("m0", "m1", "l"))]
        inside = [r for r in nominal if r["V0"] <= region.c]
        note = "" if region.certified else " (printed T–S model: not a certificate)"
        lines.append(f"  {name:10s} certified region x'Qx <= c* = {region.c:.4g} (bound by {region.binding}; slice "
                     f"x_d = dx_d = 0: |phi| <= {region.slice_phi:.3g} rad, |dphi| <= {region.slice_dphi:.3g} "
                     f"rad/s): {len(inside)} start(s) inside, {sum(bool(r['stabilised']) for r in inside)} "
                     f"stabilised{note}")
        if design.x0:  # Theorem 2's LMI puts x0 in {x'Qx <= 1}: the paper's "certified" ellipsoid
            in_design = [r for r in nominal if r["V0"] <= 1.0]
            # c* is the largest level inside the box, so {x'Qx <= 1} is inside the box exactly when c* >= 1
            where = ("inside the box, so within the certified region" if region.c >= 1.0
                     else "not inside the box: no certificate outside c*")
            lines.append(f"  {'':10s} design ellipsoid x'Qx <= 1 (holds x0; {where}): {len(in_design)} start(s) inside, "
                         f"{sum(bool(r['stabilised']) for r in in_design)} stabilised")
    return lines
