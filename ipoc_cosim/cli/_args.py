"""What several commands parse the same way, written once: the exit codes, the number syntax (``pi``
everywhere, :mod:`ipoc_cosim.numbers`), the ``--set INST.VAR=VALUE`` parser, the "two FMUs or a system file"
resolver and the plant options (``--model --m0 --m1 --l --g``).

Bad input raises :class:`UsageError` (an :class:`~ipoc_cosim.errors.InputError`: exit code 2).
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any, Sequence

from ..errors import InputError
from ..numbers import parse_number, parse_numbers
from ..signals import EXIT_SIGINT, EXIT_SIGTERM

__all__ = ["EXIT_DIVERGED", "EXIT_FAILURE", "EXIT_SIGINT", "EXIT_SIGTERM", "EXIT_USAGE", "PLANT_FLAGS", "UsageError",
           "add_plant_args", "add_quiet_arg", "add_set_arg", "add_system_args", "assignments", "floats", "given",
           "names", "number", "params", "progress_setting", "resolve_system", "set_value", "spare_inputs"]

#: docs/errors.md: 0 success, 1 a run that failed (or a bug), 2 bad input, 3 a simulation that diverged,
#: 130 / 143 interrupted by SIGINT / SIGTERM (:mod:`ipoc_cosim.signals`).
EXIT_FAILURE, EXIT_USAGE, EXIT_DIVERGED = 1, 2, 3

SYSTEM_SUFFIXES = (".json", ".ssp", ".ssd")


class UsageError(InputError):
    """Bad command-line input."""


# ---- numbers -----------------------------------------------------------------------------------------------

def number(text: str) -> float:
    """argparse type: the shared number syntax (:mod:`ipoc_cosim.numbers`), e.g. 0.5, pi/6."""
    try:
        return parse_number(text, "the value")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def floats(text: str, n: int | None, what: str) -> list[float]:
    """``n`` comma-separated numbers in the shared syntax (``--x0 0,0,pi/6,0``); UsageError otherwise."""
    try:
        return parse_numbers(text, n, what)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def names(text: str | None, what: str) -> list[str] | None:
    """``'a.x,b.y'`` → ``['a.x', 'b.y']`` (None stays None); an empty list is a UsageError."""
    if text is None:
        return None
    out = [n.strip() for n in text.split(",") if n.strip()]
    if not out:
        raise UsageError(f"{what} needs comma-separated instance.variable names, got {text!r}")
    return out


# ---- --set -------------------------------------------------------------------------------------------------

def set_value(text: str) -> float | bool | str:
    """A ``--set`` value: a number in the shared syntax, ``true``/``false`` (any case), else the string as
    given; the master (or the SSP writer) converts it to the variable's type or says why it cannot."""
    try:
        return parse_number(text)
    except ValueError:
        low = text.strip().lower()
        return low == "true" if low in ("true", "false") else text.strip()


def assignments(items: Sequence[str] | None) -> dict[str, dict[str, float | bool | str]]:
    """``['plant.m0=2', 'controller.region=true']`` → ``{'plant': {'m0': 2.0}, 'controller': {'region': True}}``.

    Every command's ``--set`` parses here; a malformed item or a variable given twice is a UsageError.
    """
    out: dict[str, dict[str, float | bool | str]] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        inst, dot, var = (s.strip() for s in name.partition("."))
        if not sep or not dot or not inst or not var:
            raise UsageError(f"--set expects instance.variable=value, got {item!r}")
        if var in out.get(inst, {}):
            raise UsageError(f"--set {inst}.{var} is given twice")
        out.setdefault(inst, {})[var] = set_value(value)
    return out


def add_set_arg(p: argparse.ArgumentParser, help: str) -> None:
    """The repeatable ``--set INST.VAR=VALUE`` option, parsed by :func:`assignments`."""
    p.add_argument("--set", action="append", metavar="INST.VAR=VALUE", help=help)


# ---- outputs are never inputs -------------------------------------------------------------------------------

def spare_inputs(outputs: Sequence[tuple[Any, str]], inputs: Sequence[Any], what: str = "an input file") -> None:
    """Refuse (InputError, before any work) an output that is one of the command's input files: ``outputs``
    ``(path or None, option)``, ``inputs`` the files (or folders, standing for every file in them) it reads.
    The shared check of every command (:func:`ipoc_cosim.atomic.check_spares_inputs`)."""
    from ..atomic import check_spares_inputs, input_files

    check_spares_inputs([(p, option) for p, option in outputs if p], input_files(inputs, what))


# ---- two FMUs or a system file -----------------------------------------------------------------------------

def add_system_args(p: argparse.ArgumentParser) -> None:
    """``--allow-outside``: an SSP may run FMUs (and read parameter files) outside its own package."""
    p.add_argument("--allow-outside", action="store_true",
                   help="let an SSP system use components outside its package (file: URIs, absolute paths); "
                        "only for files you trust (docs/security.md)")


def resolve_system(files: Sequence[str], command: str, x0: Sequence[float] | None = None, *,
                   allow_outside: bool = False) -> Any:
    """``PLANT.fmu CONTROLLER.fmu`` (the closed loop, instances 'plant' and 'controller') or one system file
    (.json, .ssp, .ssd, or a folder holding SystemStructure.ssd) → a :class:`~ipoc_cosim.cosim.System`.

    ``x0`` (x_d, dx_d, phi, dphi) becomes the start state of the instance named 'plant'; ``allow_outside``: an
    SSP may name components outside its package.
    """
    from ..closed_loop import PLANT, closed_loop_system, x0_parameters
    from ..ssp import load_system

    paths = [Path(f) for f in files]
    for p in paths:
        if not p.exists():
            raise UsageError(f"file not found: {p}")
    start = x0_parameters(x0) if x0 is not None else {}
    if len(paths) == 1 and (paths[0].suffix.lower() in SYSTEM_SUFFIXES or paths[0].is_dir()):
        system = load_system(paths[0], allow_outside=allow_outside)
        if not start:
            return system
        inames = [i.name for i in system.instances]
        if PLANT not in inames:
            raise UsageError(f"--x0 sets the initial state of an instance named {PLANT!r}, and {paths[0]} has "
                             f"none (instances: {', '.join(inames)}); use --set INST.VAR=VALUE instead")
        return dataclasses.replace(system, instances=tuple(
            dataclasses.replace(i, parameters={**i.parameters, **start}) if i.name == PLANT else i
            for i in system.instances))
    if len(paths) == 2:
        for p in paths:
            if p.is_dir():
                raise UsageError(f"{p} is a folder; {command} takes two FMU files, or one system")
        return closed_loop_system(paths[0], paths[1], start)
    raise UsageError(f"{command} takes a plant FMU and a controller FMU, or one system (.json, .ssp, .ssd, or a "
                     f"folder holding SystemStructure.ssd)")


# ---- plant options -----------------------------------------------------------------------------------------

PLANT_FLAGS = (("model", "--model"), ("m0", "--m0"), ("m1", "--m1"), ("l", "--l"), ("g", "--g"))


def add_plant_args(p: argparse.ArgumentParser) -> None:
    """``--model exact|paper`` and ``--m0 --m1 --l --g`` (defaults None = the paper preset)."""
    g = p.add_argument_group("plant / design model")
    g.add_argument("--model", choices=("exact", "paper"),
                   help="T–S model variant: exact embedding of eq. (4) or eq. (9) as printed (default exact)")
    for k, unit in (("m0", "kg"), ("m1", "kg"), ("l", "m"), ("g", "m/s^2")):
        g.add_argument(f"--{k}", type=number, help=f"{k} ({unit}); default: the paper preset, g = 9.81")


def params(args: argparse.Namespace) -> Any:
    """The plant parameters: the paper preset with the ``--m0 --m1 --l --g`` given."""
    from ..paper import PAPER
    from ..params import Params

    base = PAPER.params.as_dict()
    for k in ("m0", "m1", "l", "g"):
        if getattr(args, k, None) is not None:
            base[k] = getattr(args, k)
    return Params(**base)


def add_quiet_arg(p: Any) -> None:
    """``--quiet``: no progress bar (read back by :func:`progress_setting`)."""
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def progress_setting(args: argparse.Namespace) -> bool | None:
    """The ``progress`` argument of a library call (:mod:`ipoc_cosim.progress`): False (off) with ``--quiet``,
    else None (a bar when stderr is a terminal)."""
    return False if args.quiet else None


def given(args: argparse.Namespace, flags: Sequence[tuple[str, str]]) -> list[str]:
    """The flags among ``(dest, flag)`` that the user gave (their defaults are None)."""
    return [flag for dest, flag in flags if getattr(args, dest, None) is not None]

