"""The ``ipoc-cosim export-ssp`` command: a system → an SSP 1.0 archive (and an OSP configuration for libcosim).

Hooked into the CLI by ``ipoc_cosim.cli.build_parser`` with :func:`add_parser`; errors are raised as
ValueError subclasses (exit code 2 in ``ipoc_cosim.cli.main``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..atomic import check_output_dir, check_output_file
from ..cosim.errors import SystemSpecError

__all__ = ["add_parser", "cmd_export_ssp"]


def _value(text: str) -> float | bool | str:
    """A --set value: a number, true/false, or else a string (converted to the variable's type on export)."""
    try:
        return float(text)
    except ValueError:
        low = text.strip().lower()
        return low == "true" if low in ("true", "false") else text


def _overrides(items: list[str] | None) -> dict[str, dict[str, float | bool | str]]:
    """['plant.phi0=0.3', ...] -> {'plant': {'phi0': 0.3}}."""
    out: dict[str, dict[str, float | bool | str]] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        inst, dot, var = name.strip().partition(".")
        if not sep or not dot or not inst or not var:
            raise SystemSpecError(f"--set expects instance.variable=value, got {item!r}")
        out.setdefault(inst, {})[var] = _value(value.strip())
    return out


def _system(files: list[str]):
    from ..ssp import load_system, resolve_system

    paths = [Path(f) for f in files]
    for p in paths:
        if not p.exists():
            raise SystemSpecError(f"file not found: {p}")
    if len(paths) == 1 and (paths[0].suffix.lower() in (".json", ".ssp", ".ssd") or paths[0].is_dir()):
        return load_system(paths[0])
    if len(paths) == 2 and all(p.suffix.lower() == ".fmu" for p in paths):
        return resolve_system((paths[0], paths[1]))
    raise SystemSpecError("export-ssp takes a plant FMU and a controller FMU, or one system file "
                          "(.json, .ssp or .ssd)")


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """Write ``--out`` (.ssp) and, with ``--osp-dir``, OspSystemStructure.xml + FMUs; print what was written."""
    from ..ssp import export_osp, export_ssp

    check_output_file(args.out, "--out")
    if args.osp_dir:
        check_output_dir(args.osp_dir, "--osp-dir")
    system = _system(args.files)
    sets = _overrides(args.set)
    step = args.step if args.step is not None else (system.step or 1e-3)
    stop = args.stop if args.stop is not None else (system.stop_time or 20.0)
    algorithm = args.algorithm or system.algorithm or "gauss-seidel"
    out = export_ssp(system, args.out, step=step, stop_time=stop, algorithm=algorithm, parameters=sets or None,
                     name=args.name)
    names = ", ".join(i.name for i in system.instances)
    print(f"wrote {out}: {len(system.instances)} components ({names}), {len(system.connections)} connections, "
          f"step {step:g} s, stop {stop:g} s, {algorithm}")
    if args.osp_dir:
        osp = export_osp(system, args.osp_dir, step=step, stop_time=stop, algorithm=algorithm,
                         parameters=sets or None)
        note = "" if algorithm == "jacobi" else " (libcosim steps it Jacobi-style)"
        print(f"wrote {osp} and the FMUs beside it{note}")
    return 0


def add_parser(subparsers: "argparse._SubParsersAction[argparse.ArgumentParser]") -> argparse.ArgumentParser:
    """Add the ``export-ssp`` sub-command to the CLI's sub-parsers; returns it."""
    p = subparsers.add_parser(
        "export-ssp", help="write the system as an SSP 1.0 archive (.ssp) and optionally an OSP configuration",
        description="Package plant + controller FMUs (or a system file) as an SSP 1.0 archive: "
                    "SystemStructure.ssd, resources/*.fmu, parameter values in .ssv files, the DefaultExperiment "
                    "and the step/algorithm annotation. --osp-dir also writes OspSystemStructure.xml for libcosim.")
    p.add_argument("files", nargs="+", help="PLANT.fmu CONTROLLER.fmu, or SYSTEM.json / SYSTEM.ssp")
    p.add_argument("--out", "-o", default="system.ssp", help="the .ssp archive to write (default system.ssp)")
    p.add_argument("--osp-dir", help="also write OspSystemStructure.xml and the FMUs into this folder")
    p.add_argument("--step", type=float, help="communication step (s); default: the system's, else 1e-3")
    p.add_argument("--stop", type=float, help="stop time (s); default: the system's, else 20")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                   help="master algorithm recorded in the annotation; default: the system's, else gauss-seidel")
    p.add_argument("--set", action="append", metavar="INST.VAR=VALUE",
                   help="start value written to the instance's .ssv parameter set (repeatable)")
    p.add_argument("--name", help="system name in the SSD (default: the file stem)")
    p.set_defaults(func=cmd_export_ssp)
    return p
