"""The ipoc-cosim CLI: every command once, and bad input → one line on stderr, exit code 2."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ipoc_cosim.cli import build_parser, main

pytest_plugins = ("fmu_fixtures",)  # built_fmus

COMMANDS = ("design", "build", "simulate", "run", "validate", "plot", "export-ssp", "sweep")


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0 and "usage: ipoc-cosim" in capsys.readouterr().out


def test_console_script_is_installed():
    exe = shutil.which("ipoc-cosim", path=str(Path(sys.executable).parent))
    assert exe, "console script missing"
    assert subprocess.run([exe, "--help"], capture_output=True, text=True).returncode == 0


def test_design_writes_json(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "design", "--theorem", "2", "--alpha", "0.5", "--out", str(tmp_path / "d.json"))
    assert code == 0 and "alpha = 0.5" in out and "certificate" in out
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["theorem"] == "theorem2" and len(d["K"]) == 16


def test_design_infeasible_is_failure_not_usage(capsys):
    code, _, err = run_cli(capsys, "design", "--g", "0.3", "--alpha", "0.9")
    assert code == 1 and err.count("\n") == 1 and "infeasible" in err


@pytest.mark.parametrize("argv, needle", [
    (["design", "--g", "-1"], "g must be > 0"),
    (["design", "--x0", "0,0,1.4,0"], "modelling box"),
    (["design", "--C", "1,0,0"], "C needs 4 numbers"),
    (["design", "--alpha", "-1"], "alpha must be"),
])
def test_design_bad_input(argv, needle, capsys):
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and needle in err and err.count("\n") == 1


def test_build_simulate_validate_plot(tmp_path, capsys, designs):
    dj = designs["theorem2"].save(tmp_path / "theorem2.json")
    code, out, _ = run_cli(capsys, "build", "--design", str(dj), "--out", str(tmp_path / "fmu"))
    assert code == 0 and "PdcTheorem2" in out and "IpocPlant" in out
    plant, ctrl = tmp_path / "fmu" / "IpocPlant.fmu", tmp_path / "fmu" / "PdcTheorem2.fmu"
    csv = tmp_path / "theorem2.csv"
    code, out, err = run_cli(capsys, "simulate", str(plant), str(ctrl), "--stop", "0.5", "--csv", str(csv),
                             "--set", "plant.m0=1.6", "--quiet")
    assert code == 0, err
    assert "completed: 500 macro steps" in out and csv.stat().st_size > 0
    code, out, _ = run_cli(capsys, "validate", str(plant), str(ctrl))
    assert code == 0 and out.count(": ok") == 2
    code, out, _ = run_cli(capsys, "plot", str(csv), "--out", str(tmp_path / "figs"))
    assert code == 0 and len(list((tmp_path / "figs").glob("fig*.png"))) == 5


@pytest.fixture
def fmus(built_fmus):
    return str(built_fmus["plant"]), str(built_fmus["theorem2"])


def test_simulate_bad_input(tmp_path, capsys, fmus):
    plant, ctrl = fmus
    not_fmu = tmp_path / "notes.fmu"
    not_fmu.write_text("hello")
    system = tmp_path / "system.json"
    system.write_text(json.dumps({"instances": [{"name": "plant", "fmu": plant}, {"name": "controller", "fmu": ctrl}],
                                  "connections": ["plant.x_dd -> controller.x_d"]}))
    cases = [
        ((str(tmp_path / "missing.fmu"), ctrl), "not found"),
        ((str(not_fmu), ctrl), "not"),
        ((str(system),), "x_dd"),
        ((plant, ctrl, "--step", "0"), "step"),
        ((plant, ctrl, "--step=-1e-3"), "step"),
        ((plant, ctrl, "--step", "0.3", "--stop", "1"), "divide"),
        ((plant, ctrl, "--set", "plant.nope=1", "--stop", "0.01"), "nope"),
    ]
    for argv, needle in cases:
        code, _, err = run_cli(capsys, "simulate", *argv, "--quiet", "--csv", str(tmp_path / "o.csv"))
        assert code == 2, (argv, err)
        assert err.count("\n") == 1 and needle in err, (argv, err)


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["frobnicate"])
    assert e.value.code == 2


def test_parser_lists_all_commands():
    text = build_parser().format_help()
    assert all(c in text for c in COMMANDS)


def test_export_ssp_then_simulate_it(tmp_path, capsys, fmus):
    plant, ctrl = fmus
    ssp = tmp_path / "system.ssp"
    code, out, err = run_cli(capsys, "export-ssp", plant, ctrl, "--out", str(ssp), "--step", "1e-3", "--stop", "0.5",
                             "--algorithm", "jacobi", "--set", "plant.phi0=0.3")
    assert code == 0, err
    csv = tmp_path / "ssp.csv"
    code, out, err = run_cli(capsys, "simulate", str(ssp), "--csv", str(csv), "--quiet")
    assert code == 0, err
    assert "completed: 500 macro steps" in out and "jacobi" in out
    from ipoc_cosim.plots import read_csv_columns
    assert read_csv_columns(csv)["plant.phi"][0] == 0.3
