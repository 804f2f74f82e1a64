"""``ipoc-cosim validate``: fmpy's validator, fmu-manipulation-toolbox's check and the project's own checks."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ._args import EXIT_FAILURE, UsageError

__all__ = ["add_parser", "cmd_validate"]


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``validate`` to the CLI's sub-parsers."""
    v = sub.add_parser("validate", help="validate FMU(s): fmpy's validator, fmutool -check, project checks")
    v.add_argument("fmus", nargs="+")
    v.add_argument("--no-fmutool", action="store_true", help="skip fmu-manipulation-toolbox's check")
    v.set_defaults(func=cmd_validate)
    return v


def cmd_validate(args: argparse.Namespace) -> int:
    """Print each FMU's report on stdout and each problem also as a line on stderr; exit code 1 when any FMU
    has one."""
    from ..fmu.fmutool import fmutool_check
    from ..fmu.validate import validate_fmu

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
            print(f"ipoc-cosim validate: {f}: {p}", file=sys.stderr)  # the report on stdout, each problem on stderr
        bad += bool(problems)
    return EXIT_FAILURE if bad else 0
