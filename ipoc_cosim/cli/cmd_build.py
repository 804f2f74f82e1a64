"""``ipoc-cosim build``: the plant FMU and controller FMUs (the paper's designs, or Design JSON files)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..atomic import check_output_dir
from ._args import PLANT_FLAGS, UsageError, add_plant_args, given, params, spare_inputs

__all__ = ["add_parser", "cmd_build"]


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``build`` to the CLI's sub-parsers."""
    b = sub.add_parser("build", help="build the plant FMU and controller FMUs (same as build_fmu.py)")
    b.add_argument("--design", action="append", help="Design JSON file (repeatable); default: the paper's designs")
    b.add_argument("--out", "-o", default="build/fmu", help="output folder (default build/fmu)")
    from ..fmu.build import BACKENDS, DEFAULT_BACKEND, NATIVE_SUBDIR

    b.add_argument("--backend", choices=BACKENDS, default=DEFAULT_BACKEND,
                   help=f"pythonfmu (default; needs only pip), native (C99, loads in any FMI importer; needs a C "
                        f"compiler; FMUs in OUT/{NATIVE_SUBDIR}/) or both")
    from ..fmu.platforms import PLATFORM_NAMES

    b.add_argument("--platforms", metavar="LIST",
                   help=f"native FMUs: comma-separated binaries to build, from {','.join(PLATFORM_NAMES)} "
                        f"(default: every platform whose compiler is found here)")
    from ..fmu.build import FMI3_SUBDIR, FMI_CHOICES

    b.add_argument("--fmi", choices=FMI_CHOICES, default="2",
                   help=f"native FMUs: FMI version 2 (default), 3 (FMUs in OUT/{NATIVE_SUBDIR}/{FMI3_SUBDIR}/, same "
                        f"file names) or both; the pythonfmu FMUs are FMI 2.0")
    add_plant_args(b)
    b.set_defaults(func=cmd_build)
    return b


def _designs_from_files(files: list[str]) -> dict[str, Any]:
    """``--design`` files → {file stem: Design}; stems and controller model names must be distinct."""
    from ..design import Design
    from ..fmu.interface import PLANT_MODEL_NAME, controller_model_name

    designs: dict[str, Any] = {}
    models: dict[str, str] = {}
    for p in files:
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
    return designs


def _spare_designs(out: str, designs: dict[str, Any], files: list[str]) -> None:
    """The --design files are not among the files build writes into ``out`` (each model's .fmu, .json and
    cross-check files, in ``out`` and ``out/native``)."""
    from ..fmu.build import FMI3_SUBDIR, NATIVE_SUBDIR
    from ..fmu.interface import PLANT_MODEL_NAME, controller_model_name

    models = [PLANT_MODEL_NAME] + [controller_model_name(d) for d in designs.values()]
    spare_inputs([(Path(out, sub, m + ext), "--out") for m in models
                  for sub in ("", NATIVE_SUBDIR, f"{NATIVE_SUBDIR}/{FMI3_SUBDIR}")
                  for ext in (".fmu", ".json", "_in.csv", "_ref.csv", "_ref.opt")], files, "a --design file")


def cmd_build(args: argparse.Namespace) -> int:
    """Build into ``--out``; print one line per FMU (the design's theorem, bounds and certificate margin; a native
    FMU's platforms), and on stderr one line naming the platforms left out (no cross compiler) with their
    Debian packages."""
    from ..fmu.build import FMI3_SUBDIR, NATIVE_SUBDIR, build_all
    from ..paper import PAPER, paper_designs, whose

    check_output_dir(args.out, "--out")
    if args.platforms is not None and args.backend == "pythonfmu":
        raise UsageError("--platforms chooses the native FMUs' binaries: use it with --backend native or both")
    if args.fmi != "2" and args.backend == "pythonfmu":
        raise UsageError(f"--fmi {args.fmi}: the pythonfmu backend writes FMI 2.0 FMUs only; FMI 3.0 FMUs are "
                         f"native: use --backend native or both")
    binaries = binaries3 = ""
    if args.backend != "pythonfmu":  # which binaries, before any design work
        from ..fmu.native import plan_platforms

        found, missing = plan_platforms(args.platforms)
        binaries = "  [binaries: " + ", ".join(p.name for p in found) + "]"
        binaries3 = "  [FMI 3.0, binaries: " + ", ".join(p.folder(3) for p in found) + "]"
        if missing:
            print("ipoc-cosim build: native binaries left out: " + "; ".join(p.describe_missing() for p in missing),
                  file=sys.stderr)
    if args.design:
        found = given(args, PLANT_FLAGS)
        if found:
            one = len(found) == 1
            raise UsageError(f"{', '.join(found)} {'chooses' if one else 'choose'} the paper designs to build; "
                             f"with --design the design files carry their own model: drop {'it' if one else 'them'}")
        designs = _designs_from_files(args.design)
        _spare_designs(args.out, designs, args.design)
    else:
        designs = paper_designs(args.model or "exact", params=params(args))
    plant = next(iter(designs.values())).params  # the plant FMU: the first design's plant, the paper's x0
    built = build_all(args.out, designs, params=plant, x0=PAPER.x0, whose=whose(plant), backend=args.backend,
                      platforms=args.platforms, fmi=args.fmi)
    width = max(10, *map(len, built))
    for name, path in built.items():
        line = f"{name:{width}s} {path}"
        key = name.removeprefix(f"{NATIVE_SUBDIR}/").removeprefix(f"{FMI3_SUBDIR}/")
        if key in designs:
            d = designs[key]
            extra = [f"alpha={d.alpha:g}" if d.alpha is not None else "", f"lambda={d.lam:g}" if d.lam else "",
                     f"mu={d.mu:g}" if d.mu is not None else "", "region" if d.region else "",
                     f"certificate margin {d.certificate.min_margin:.2e}"]
            line += "  (" + ", ".join(e for e in [d.theorem, d.variant] + extra if e) + ")"
        if name.startswith(f"{NATIVE_SUBDIR}/") or args.backend == "native":
            line += binaries if not name.removeprefix(f"{NATIVE_SUBDIR}/").startswith(f"{FMI3_SUBDIR}/") else binaries3
        print(line)
    return 0
