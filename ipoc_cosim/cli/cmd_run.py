"""``ipoc-cosim run``: the main job — the paper's case end to end (designs, FMUs, co-simulation, figures)."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from ..atomic import check_output_dir
from ..cosim.system import ALGORITHMS, DEFAULT_ALGORITHM
from ._args import EXIT_DIVERGED, add_plant_args, add_quiet_arg, number, params, progress_setting

__all__ = ["add_parser", "cmd_run"]


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``run`` to the CLI's sub-parsers."""
    r = sub.add_parser("run", help="the main job: paper case end to end → results/")
    r.add_argument("--out", "-o", default="results", help="output folder (default results)")
    r.add_argument("--stop", type=number, default=20.0, help="horizon (s), default 20")
    r.add_argument("--step", type=number, default=1e-3, help="communication step (s), default 1e-3")
    r.add_argument("--algorithm", choices=ALGORITHMS, default=DEFAULT_ALGORITHM)
    r.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version of the native FMUs co-simulated beside the pythonfmu ones: 2 (default) or 3 "
                        "(fmu/native/fmi3/)")
    add_quiet_arg(r)
    add_plant_args(r)
    r.set_defaults(func=cmd_run)
    return r


def cmd_run(args: argparse.Namespace) -> int:
    """Run :func:`ipoc_cosim.experiment.run_paper` into ``--out``; print Table 2's comparison; exit 3 if a run
    diverged."""
    from ..experiment import PAPER_DESIGN_NAMES, check_run_folder, format_table, run_paper

    check_output_dir(args.out, "--out")  # run_paper checks the horizon before any design work
    check_run_folder(args.out, list(PAPER_DESIGN_NAMES), "--out")
    report = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    summary = run_paper(args.out, variant=args.model or "exact", stop_time=args.stop, step=args.step,
                        algorithm=args.algorithm, params=params(args), progress=progress_setting(args),
                        report=report, fmi=args.fmi)
    print(format_table(summary))
    for name, d in summary["designs"].items():
        if d.get("status") not in (None, "completed"):
            print(f"ipoc-cosim run: {name}: {d['status_message']}", file=sys.stderr)
    if any(d.get("status") == "diverged" for d in summary["designs"].values()):
        return EXIT_DIVERGED
    print(f"\nwrote {args.out}/: " + ", ".join([f"{n}.csv" for n in summary["designs"]] + ["summary.json"]
                                             + summary["figures"]))
    return 0
