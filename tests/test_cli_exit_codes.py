"""The CLI maps exceptions onto exit codes on the two bases only (ipoc_cosim.errors), through main():
InputError → 2, RunError (or an OS error) → 1, interrupts → 130 / 143; anything else is a bug: exit 1 and one
line saying so (a traceback with --debug), never 2. And the options several commands share parse alike."""
from __future__ import annotations

import math
import signal

import numpy as np
import pytest

import ipoc_cosim.cli as cli
from ipoc_cosim.cli import _args, cmd_export_ssp, cmd_simulate, main
from ipoc_cosim.errors import CosimError, InputError, RunError, SystemSpecError
from ipoc_cosim.signals import Terminated

pytest_plugins = ("fmu_fixtures",)  # built_fmus


def _raising(monkeypatch, exc: BaseException) -> None:
    """Make ``ipoc-cosim plot`` raise ``exc``."""
    parser = cli.build_parser

    def build():
        p = parser()
        for action in p._actions:
            if hasattr(action, "choices") and isinstance(action.choices, dict) and "plot" in action.choices:
                action.choices["plot"].set_defaults(func=lambda args: (_ for _ in ()).throw(exc))
        return p

    monkeypatch.setattr(cli, "build_parser", build)


@pytest.mark.parametrize("exc, code", [
    (InputError("--x is wrong"), 2),
    (SystemSpecError("system file: bad"), 2),
    (_args.UsageError("bad flag"), 2),
    (RunError("the solver failed"), 1),
    (CosimError("an FMU failed", instance="plant", time=0.5, status="fmi2Error"), 1),
    (PermissionError(13, "Permission denied", "results/x.csv"), 1),
    (KeyboardInterrupt(), 130),
    (Terminated(), 143),
])
def test_the_two_bases_and_the_interrupts(monkeypatch, capsys, exc, code):
    _raising(monkeypatch, exc)
    assert main(["plot", "x.csv"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ipoc-cosim plot: ") and "Traceback" not in err
    assert "internal error" not in err


@pytest.mark.parametrize("exc", [np.linalg.LinAlgError("Singular matrix"), ValueError("a bug"),
                                 TypeError("unsupported operand"), ZeroDivisionError("float division by zero")])
def test_any_other_exception_is_an_internal_error_exit_1_never_2(monkeypatch, capsys, exc):
    _raising(monkeypatch, exc)
    assert main(["plot", "x.csv"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"ipoc-cosim plot: internal error ({type(exc).__name__}: {exc}); ")
    assert "rerun with --debug" in err


def test_an_internal_error_with_debug_shows_the_traceback(monkeypatch, capsys):
    _raising(monkeypatch, np.linalg.LinAlgError("Singular matrix"))
    assert main(["plot", "x.csv", "--debug"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback") and "LinAlgError: Singular matrix" in err
    assert err.splitlines()[-1] == "ipoc-cosim plot: internal error: LinAlgError: Singular matrix"


def test_the_exit_codes_are_the_documented_ones():
    assert (_args.EXIT_FAILURE, _args.EXIT_USAGE, _args.EXIT_DIVERGED) == (1, 2, 3)
    assert (_args.EXIT_SIGINT, _args.EXIT_SIGTERM) == (128 + signal.SIGINT, 128 + signal.SIGTERM) == (130, 143)


def test_library_input_errors_reach_the_user_as_exit_2(capsys):
    # the design core raises InputError for a bad plant (params.py), no CLI-side check in between
    assert main(["design", "--g", "-1"]) == 2
    assert "g must be a finite number > 0 m/s^2" in capsys.readouterr().err


# ---- the shared options -----------------------------------------------------------------------------------

@pytest.mark.parametrize("text, value", [("2", 2.0), ("pi/6", math.pi / 6), ("-1e-3", -1e-3), ("true", True),
                                         ("FALSE", False), ("Theorem 2", "Theorem 2"), (" abc ", "abc")])
def test_set_values(text, value):
    assert _args.assignments([f"controller.v={text}"]) == {"controller": {"v": value}}


@pytest.mark.parametrize("item, needle", [("plant.m0", "expects instance.variable=value"),
                                          ("m0=2", "expects instance.variable=value"),
                                          (".m0=2", "expects instance.variable=value"),
                                          ("plant.=2", "expects instance.variable=value")])
def test_set_refuses_malformed_items(item, needle):
    with pytest.raises(_args.UsageError, match=needle):
        _args.assignments([item])


def test_set_refuses_a_variable_given_twice():
    with pytest.raises(_args.UsageError, match="plant.m0 is given twice"):
        _args.assignments(["plant.m0=1", " plant . m0 = 2"])


def test_simulate_and_export_ssp_share_one_set_parser_and_one_resolver():
    assert cmd_simulate.assignments is cmd_export_ssp.assignments is _args.assignments
    assert cmd_simulate.resolve_system is cmd_export_ssp.resolve_system is _args.resolve_system


@pytest.mark.parametrize("argv, dest", [
    (["simulate", "a.fmu", "b.fmu", "--step", "pi/1000"], "step"),
    (["export-ssp", "a.fmu", "b.fmu", "--step", "pi/1000"], "step"),
    (["run", "--step", "pi/1000"], "step"),
    (["design", "--alpha", "pi/1000"], "alpha"),
])
def test_pi_everywhere(argv, dest):
    assert getattr(cli.build_parser().parse_args(argv), dest) == pytest.approx(math.pi / 1000, rel=1e-15)


@pytest.mark.parametrize("command", ["simulate", "export-ssp"])
def test_the_resolver_refuses_three_files_the_same_way(tmp_path, capsys, command):
    files = []
    for n in "abc":
        (tmp_path / f"{n}.fmu").write_bytes(b"")
        files.append(str(tmp_path / f"{n}.fmu"))
    out = ["--csv", str(tmp_path / "o.csv")] if command == "simulate" else ["--out", str(tmp_path / "o.ssp")]
    assert main([command, *files, *out]) == 2
    assert capsys.readouterr().err == (f"ipoc-cosim {command}: error: {command} takes a plant FMU and a controller "
                                       f"FMU, or one system (.json, .ssp, .ssd, or a folder holding "
                                       f"SystemStructure.ssd)\n")


def test_the_console_script_entry_point_is_cli_main():
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["ipoc-cosim"] == "ipoc_cosim.cli:main"
    assert callable(main)


@pytest.mark.slow
@pytest.mark.parametrize("item, message", [
    ("controller.region=true", "controller: 'region' is a local (constant) and cannot be set; settable: K[1,1], "),
    ("plant.phi0=pi/7", None),
])
def test_simulate_and_export_ssp_take_the_same_set_values(built_fmus, tmp_path, capsys, item, message):
    # one parser: both commands refuse the same item with the same message, or both take it
    fmus = [str(built_fmus["plant"]), str(built_fmus["theorem1"])]
    codes, errs = [], []
    for argv in (["simulate", *fmus, "--stop", "0.01", "--csv", str(tmp_path / "s.csv"), "--quiet"],
                 ["export-ssp", *fmus, "--out", str(tmp_path / "s.ssp")]):
        codes.append(main([*argv, "--set", item]))
        errs.append(capsys.readouterr().err.strip().splitlines()[-1:] or [""])
    if message is None:
        assert codes == [0, 0]
    else:
        assert codes == [2, 2]
        assert errs[0][0] == errs[1][0].replace("export-ssp", "simulate")
        assert errs[0][0].startswith("ipoc-cosim simulate: error: " + message), errs
