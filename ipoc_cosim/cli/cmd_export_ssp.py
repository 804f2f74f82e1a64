"""``ipoc-cosim export-ssp``: a system → an SSP 1.0 archive (and an OSP configuration for libcosim)."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..atomic import check_output_dir, check_output_file
from ..cosim.system import ALGORITHMS, DEFAULT_ALGORITHM
from ._args import add_set_arg, add_system_args, assignments, number, resolve_system, spare_inputs

__all__ = ["add_parser", "cmd_export_ssp"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``export-ssp`` sub-command to the CLI's sub-parsers; returns it."""
    p = subparsers.add_parser(
        "export-ssp", help="write the system as an SSP 1.0 archive (.ssp) and optionally an OSP configuration",
        description="Package plant + controller FMUs (or a system file) as an SSP 1.0 archive: "
                    "SystemStructure.ssd, resources/*.fmu, parameter values in .ssv files, the DefaultExperiment "
                    "and the step/algorithm annotation. --osp-dir also writes OspSystemStructure.xml for libcosim.")
    p.add_argument("files", nargs="+", help="PLANT.fmu CONTROLLER.fmu, or SYSTEM.json / SYSTEM.ssp")
    p.add_argument("--out", "-o", default="system.ssp", help="the .ssp archive to write (default system.ssp)")
    p.add_argument("--osp-dir", help="also write OspSystemStructure.xml and the FMUs into this folder")
    p.add_argument("--step", type=number, help="communication step (s); default: the system's, else 1e-3")
    p.add_argument("--stop", type=number, help="stop time (s); default: the system's, else 20")
    p.add_argument("--algorithm", choices=ALGORITHMS,
                   help="master algorithm recorded in the annotation; default: the system's, else gauss-seidel")
    add_system_args(p)
    add_set_arg(p, "start value written to the instance's .ssv parameter set: a number (pi allowed), true/false "
                   "or a string (repeatable)")
    p.add_argument("--name", help="system name in the SSD (default: the file stem)")
    p.set_defaults(func=cmd_export_ssp)
    return p


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """Write ``--out`` (.ssp) and, with ``--osp-dir``, OspSystemStructure.xml + FMUs; print what was written."""
    from ..ssp import export_osp, export_ssp

    check_output_file(args.out, "--out")
    if args.osp_dir:
        check_output_dir(args.osp_dir, "--osp-dir")
    sets = assignments(args.set)
    from ..ssp import OSP_FILE

    spare_inputs([(args.out, "--out")] + ([(Path(args.osp_dir) / OSP_FILE, "--osp-dir")] if args.osp_dir else []),
                 args.files)
    system = resolve_system(args.files, "export-ssp", allow_outside=args.allow_outside)
    step = args.step if args.step is not None else (system.step or 1e-3)
    stop = args.stop if args.stop is not None else (system.stop_time or 20.0)
    algorithm = args.algorithm or system.algorithm or DEFAULT_ALGORITHM
    out = export_ssp(system, args.out, step=step, stop_time=stop, algorithm=algorithm, parameters=sets or None,
                     name=args.name)
    inames = ", ".join(i.name for i in system.instances)
    print(f"wrote {out}: {len(system.instances)} components ({inames}), {len(system.connections)} connections, "
          f"step {step:g} s, stop {stop:g} s, {algorithm}")
    if args.osp_dir:
        osp = export_osp(system, args.osp_dir, step=step, stop_time=stop, algorithm=algorithm,
                         parameters=sets or None)
        note = "" if algorithm == "jacobi" else " (libcosim steps it Jacobi-style)"
        print(f"wrote {osp} and the FMUs beside it{note}")
    return 0
