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
    out = capsys.readouterr().out
    assert e.value.code == 0 and "usage: ipoc-cosim" in out and "--debug" in out   # --debug after the command too


def test_console_script_is_installed():
    exe = shutil.which("ipoc-cosim", path=str(Path(sys.executable).parent))
    assert exe, "console script missing"
    assert subprocess.run([exe, "--help"], capture_output=True, text=True).returncode == 0


def test_design_writes_json(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "design", "--theorem", "2", "--alpha", "0.5", "--out", str(tmp_path / "d.json"))
    assert code == 0 and "alpha = 0.5" in out and "certificate" in out
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["theorem"] == "theorem2" and len(d["K"]) == 16


def test_design_prints_all_16_gains_and_takes_a_name(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "design", "--alpha", "0.5", "--name", "fast_decay", "-o", str(tmp_path / "d.json"))
    assert code == 0 and out.startswith("fast_decay: theorem2")
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["options"]["name"] == "fast_decay"
    rules = [line.split() for line in out.splitlines() if line.strip().startswith("rule ")]
    assert [int(r[1]) for r in rules] == list(range(1, 17))
    from ipoc_cosim.memberships import BITS
    for r, row in enumerate(rules):
        assert row[4].rstrip("):") == "".join(map(str, BITS[r]))   # 'rule 3 (b1..b4 = 0010): k k k k'
        assert [float(v) for v in row[5:]] == pytest.approx(d["K"][r], rel=1e-4)
    assert "K (rule 1, rule 16)" not in out


@pytest.mark.slow
def test_build_two_named_theorem2_designs_side_by_side(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run_cli(capsys, "design", "--alpha", "0.5", "-o", str(a))[0] == 0
    code, _, err = run_cli(capsys, "design", "--alpha", "0.3", "--mu", "200", "--region", "--name", "t2_region",
                           "-o", str(b))
    assert code == 0, err
    code, out, err = run_cli(capsys, "build", "--design", str(a), "--design", str(b), "-o", str(tmp_path / "fmu"))
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "fmu").glob("*.fmu")) == ["IpocPlant.fmu", "PdcT2Region.fmu",
                                                                         "PdcTheorem2.fmu"]
    lines = {line.split()[0]: line for line in out.splitlines()}
    assert "alpha=0.5, lambda=7, certificate" in lines["a"] and "mu=" not in lines["a"]
    assert "alpha=0.3, lambda=7, mu=200, region, certificate margin" in lines["b"]


def test_design_infeasible_is_failure_not_usage(capsys):
    code, _, err = run_cli(capsys, "design", "--g", "0.3", "--alpha", "0.9")
    assert code == 1 and err.count("\n") == 1 and "infeasible" in err


@pytest.mark.parametrize("argv, needle", [
    (["design", "--g", "-1"], "g must be a finite number > 0 m/s^2"),
    (["design", "--x0", "0,0,1.4,0"], "modelling box"),
    (["design", "--C", "1,0,0"], "needs 4 comma-separated numbers"),
    (["design", "--alpha", "-1"], "alpha must be"),
])
def test_design_bad_input(argv, needle, capsys):
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and needle in err and err.count("\n") == 1


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_simulate_system_file_takes_x0(tmp_path, capsys, fmus):
    plant, ctrl = fmus
    system = tmp_path / "system.json"
    system.write_text(json.dumps({
        "instances": [{"name": "plant", "fmu": plant, "parameters": {"phi0": 0.1}}, {"name": "controller", "fmu": ctrl}],
        "connections": [f"plant.{n} -> controller.{n}" for n in ("x_d", "dx_d", "phi", "dphi")]
        + ["controller.u -> plant.u"]}))
    csv = tmp_path / "o.csv"
    code, _, err = run_cli(capsys, "simulate", str(system), "--x0", "0.01,0,0.2,0.3", "--stop", "0.01",
                           "--csv", str(csv), "--quiet")
    assert code == 0, err
    from ipoc_cosim.plots import read_csv_columns
    cols = read_csv_columns(csv)
    assert [cols[n][0] for n in ("x_d", "dx_d", "phi", "dphi")] == [0.01, 0.0, 0.2, 0.3]


@pytest.mark.slow
def test_run_end_to_end(real_run):
    # the session's real `ipoc-cosim run --out <folder>` (tests/shared_runs.py): the defaults, 20 s at 1 ms
    out, text = real_run.out, real_run.stdout
    names = ("theorem1", "theorem2", "lqr", "certified", "fuzzy")
    table = [line for line in text.splitlines() if line.startswith("|")]
    assert table[0].startswith("| design | peak abs x_d | paper |") and len(table) == 2 + len(names)
    assert [row.split("|")[1].strip() for row in table[2:]] == list(names)
    figures = [f"fig{i}_{n}.png" for i, n in ((2, "cart_position"), (3, "cart_velocity"), (4, "pendulum_angle"),
                                              (5, "angular_velocity"), (6, "control_signal"))]
    assert text.rstrip().endswith(f"wrote {out}/: " + ", ".join([f"{n}.csv" for n in names] + ["summary.json"]
                                                                 + figures))
    for f in [f"{n}.csv" for n in names] + ["summary.json"] + figures:
        assert (out / f).stat().st_size > 0, f
    assert sorted(p.name for p in (out / "fmu").glob("*.fmu")) == ["IpocPlant.fmu", "PdcCertified.fmu", "PdcFuzzy.fmu",
                                                                   "PdcLqr.fmu", "PdcTheorem1.fmu", "PdcTheorem2.fmu"]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["stop_time"], summary["step"], summary["variant"]) == (20.0, 1e-3, "exact")
    from ipoc_cosim.plots import read_csv_columns
    for n in names:
        d = summary["designs"][n]
        assert d["macro_steps"] == 20_000 and d["max_deviation_from_reference"]["sampled_rk4"]["states"] <= 1e-12
        cols = read_csv_columns(out / f"{n}.csv")
        assert len(cols["time"]) == 20_001 and cols["time"][-1] == pytest.approx(20.0)
        row = next(r for r in table if r.split("|")[1].strip() == n)
        assert f"{d['metrics']['peak_xd']:.3g} m" in row and f"{d['metrics']['peak_u']:.3g} N" in row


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


@pytest.mark.slow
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
    # the same system unpacked: a folder holding SystemStructure.ssd runs the same
    import zipfile
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(tmp_path / "unpacked")
    code, out, err = run_cli(capsys, "simulate", str(tmp_path / "unpacked"), "--csv", str(tmp_path / "dir.csv"),
                             "--quiet")
    assert code == 0, err
    assert (tmp_path / "dir.csv").read_bytes() == csv.read_bytes()
    code, _, err = run_cli(capsys, "simulate", str(tmp_path), "--quiet", "--csv", str(tmp_path / "x.csv"))
    assert code == 2 and "SystemStructure.ssd" in err and len(err.strip().splitlines()) == 1
