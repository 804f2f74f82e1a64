"""Issue 11: nothing a user ran is lost, no design carries a claim its gains do not have, no run lies about
how it ended. Each case runs through ``main()`` or the API: the exit code, the error line, and for the data
cases the file that must still be there, byte for byte."""
from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim import lmi
from ipoc_cosim.certify import check_baked_gains, recompute
from ipoc_cosim.cli import main
from ipoc_cosim.closed_loop import x0_parameters
from ipoc_cosim.design import Design
from ipoc_cosim.numbers import parse_number, parse_numbers
from ipoc_cosim.pipes import ReaderGone

pytest_plugins = ("fmu_fixtures",)  # built_fmus


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


# ---- 15: one number syntax ---------------------------------------------------------------------------

@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("-1e-3", -1e-3), ("pi", math.pi), ("pi/6", math.pi / 6),
                                         ("-pi/3", -math.pi / 3), ("2*pi", 2 * math.pi), (" 3.5*pi/4 ", 3.5 * math.pi / 4),
                                         (".5", 0.5)])
def test_number_syntax(text, value):
    assert parse_number(text) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text", ["", "pie", "1/0", "nan", "inf", "1e999", "2**3", "__import__('os')", "1,2"])
def test_number_syntax_refuses(text):
    with pytest.raises(ValueError):
        parse_number(text, "x")


def test_number_lists():
    assert parse_numbers("0,0,pi/6,0", 4, "--x0")[2] == pytest.approx(math.pi / 6)
    for text in ("", "0,0,0", "0,,0,0,0"):
        with pytest.raises(ValueError, match="--x0"):
            parse_numbers(text, 4, "--x0")


def test_design_accepts_pi_and_says_how_to_give_negatives(capsys, tmp_path):
    code, out, err = run_cli(capsys, "design", "--x0", "0,0,pi/6,0", "-o", tmp_path / "d.json")
    assert code == 0, err
    assert Design.load(tmp_path / "d.json").x0[2] == pytest.approx(math.pi / 6)
    code, _, err = run_cli(capsys, "design", "--x0", "-0.1,0,0.2,0")
    assert code == 2 and "a value starting with '-' needs '=', e.g. --x0=-0.1,0,0.2,0" in one_line(err)
    code, _, err = run_cli(capsys, "design", "--alpha", "pi/4", "--mu", "2*pi")  # parsed, then infeasible or not
    assert "invalid" not in err


# ---- 10: silent ignores --------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, needle", [
    (["design", "--x0", ""], "--x0 needs 4 comma-separated numbers, got 0"),
    (["design", "--x0", "0,0,0.5"], "--x0 needs 4 comma-separated numbers, got 3"),
    (["design", "--C", "0,0,0,0"], "--C row 1 is all zeros"),
    (["design", "--C", "1,0,0,0;0,0,0,0"], "--C row 2 is all zeros"),
    (["design", "--max-alpha", "--tol", "nan"], "must be a number"),
])
def test_design_refuses_silently_ignored_input(argv, needle, capsys):
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and needle in one_line(err), err


def test_x0_parameters_needs_four_values():
    assert x0_parameters((0, 0, 0.5, 0)) == {"x_d0": 0.0, "dx_d0": 0.0, "phi0": 0.5, "dphi0": 0.0}
    for bad in ((0, 0, 0.5), (0, 0, 0.5, 0, 1), (0, 0, float("nan"), 0)):
        with pytest.raises(ValueError, match="x0"):
            x0_parameters(bad)


# ---- 9: bisection with a coarse tolerance ---------------------------------------------------------------

@pytest.fixture(scope="module")
def alpha_star(model):
    return lmi.max_alpha(model, lam=7.0, x0=(0, 0, math.pi / 6, 0), tol=1e-3).alpha


@pytest.mark.parametrize("tol", [2.0, 10.0, 0.5])
def test_max_alpha_coarse_tol_is_a_feasible_lower_bound_within_tol(model, alpha_star, tol):
    d = lmi.max_alpha(model, lam=7.0, x0=(0, 0, math.pi / 6, 0), tol=tol)
    assert d.certificate.ok and d.alpha > 0
    assert d.alpha <= alpha_star + 1e-3 and alpha_star - d.alpha <= tol
    assert d.options["alpha_upper"] - d.alpha <= tol
    # the reported upper end of the bracket is infeasible
    with pytest.raises(lmi.DesignError):
        lmi.theorem2(model, alpha=d.options["alpha_upper"], lam=7.0, x0=(0, 0, math.pi / 6, 0))


def test_design_max_alpha_coarse_tol_through_main(capsys):
    code, out, _ = run_cli(capsys, "design", "--max-alpha", "--tol", "2")
    assert code == 0 and "alpha = 1," in out and "infeasible at 2" in out


# ---- 7: a design's certificate is recomputed, never read ---------------------------------------------

def _tampered(designs, tmp_path, how: str) -> Path:
    d = designs["theorem2"].to_dict()
    if how == "sign-flipped K":
        d["K"] = (-np.array(d["K"])).tolist()
    elif how == "negative margins":
        d["certificate"]["margins"] = {k: -abs(v) for k, v in d["certificate"]["margins"].items()}
    elif how == "non-symmetric Q":
        d["Q"][0][1] += 0.5
    elif how == "Q not Z^-1":
        d["Q"] = (2 * np.array(d["Q"])).tolist()
    elif how == "list":
        d = [d]
    elif how == "bounds":
        d["bounds"][0][0] *= 0.5
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


CASES = {"sign-flipped K": "the certificate does not hold for these gains",
         "negative margins": "the stated margin of",
         "non-symmetric Q": "Q is not symmetric",
         "Q not Z^-1": "Q is not Z^-1",
         "list": "a design is a JSON object, got a JSON array",
         "bounds": "bounds are not the premise bounds"}


@pytest.mark.parametrize("how", CASES)
def test_contradicting_design_is_refused_by_load_and_build(how, designs, tmp_path, capsys):
    p = _tampered(designs, tmp_path, how)
    with pytest.raises(ValueError, match=re.escape(CASES[how])):
        Design.load(p)
    code, _, err = run_cli(capsys, "build", "--design", p, "-o", tmp_path / "fmu")
    assert code == 2 and CASES[how] in one_line(err)
    assert not (tmp_path / "fmu").exists()


def test_loaded_certificate_is_recomputed(designs, tmp_path):
    for d in designs.values():
        e = Design.load(d.save(tmp_path / f"{d.theorem}.json"))
        assert e.certificate.ok
        assert e.certificate.margins == pytest.approx(recompute(d).margins, rel=1e-9, abs=1e-12)


def test_check_baked_gains(designs):
    d = designs["theorem2"]
    assert check_baked_gains(d.K, d.Q, d.bounds, d) == []
    flipped = check_baked_gains(-d.K, d.Q, d.bounds, d)
    assert any("baked K differs" in p for p in flipped) and any("does not hold" in p for p in flipped)
    assert any("baked Q differs" in p for p in check_baked_gains(d.K, 2 * d.Q, d.bounds, d))
    q = d.Q.copy()
    q[0, 1] += 1
    assert "baked Q is not symmetric" in check_baked_gains(d.K, q, d.bounds, d)
    assert any("bounds" in p for p in check_baked_gains(d.K, d.Q, d.bounds * 2, d))
    assert "must be a finite 16x4" in check_baked_gains(d.K[:3], d.Q, d.bounds, d)[0]
    claims = {"alpha": 0.9, "lambda": 7.0, "theorem": "theorem2", "variant": "exact", "region": False,
              "certificate_margin": d.certificate.min_margin, "m0": d.params.m0, "phi_max": d.box.phi_max}
    assert check_baked_gains(d.K, d.Q, d.bounds, d, claims) == []
    lies = check_baked_gains(d.K, d.Q, d.bounds, d, {**claims, "alpha": 5.0, "certificate_margin": 1.0})
    assert lies == ["the FMU states alpha = 5, the design has 0.9",
                    f"the FMU states certificate_margin = 1, the baked gains give {d.certificate.min_margin:.6g}"]
    assert check_baked_gains(-d.K, d.Q, d.bounds, d, claims)[-1].startswith(
        "the FMU states certificate_margin = 0.0278668, the baked gains give -")
    lqr = designs["lqr"]
    assert check_baked_gains(lqr.K, lqr.Q, lqr.bounds, lqr) == []
    assert check_baked_gains(-lqr.K, lqr.Q, lqr.bounds, lqr)


# ---- 1: a closed stdout is the reader's business ---------------------------------------------------------

class _ClosedPipe(io.StringIO):
    def write(self, s):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_closed_stdout_keeps_the_file_and_exit_code(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    code = main(["design", "--theorem", "1", "-o", str(tmp_path / "d.json")])
    assert code == 0
    assert Design.load(tmp_path / "d.json").theorem == "theorem1"
    assert "Broken pipe" not in capsys.readouterr().err


def test_reader_gone_drops_output_after_epipe():
    w = ReaderGone(_ClosedPipe())
    assert w.write("x") == 1 and w.gone
    w.write("more")
    w.flush()


@pytest.mark.slow
def test_design_into_head_writes_the_file(tmp_path):
    exe = Path(sys.executable).with_name("ipoc-cosim")
    r = subprocess.run(f"'{exe}' design --theorem 1 -o d.json | head -1", shell=True, cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.count("\n") == 1 and r.stderr == ""
    assert Design.load(tmp_path / "d.json").theorem == "theorem1"


@pytest.mark.slow
def test_validate_into_head_exits_0(built_fmus, tmp_path):
    exe = Path(sys.executable).with_name("ipoc-cosim")
    r = subprocess.run(f"set -o pipefail; '{exe}' validate --no-fmutool '{built_fmus['plant']}' "
                       f"'{built_fmus['theorem2']}' | head -c 1", shell=True, executable="/bin/bash",
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr


# ---- 2, 3, 6: output files -------------------------------------------------------------------------------

@pytest.mark.slow
def test_failed_simulate_leaves_the_good_csv_and_names_the_partial_file(built_fmus, tmp_path, capsys):
    P, C = built_fmus["plant"], built_fmus["theorem2"]
    good = tmp_path / "good.csv"
    code, out, err = run_cli(capsys, "simulate", P, C, "--stop", "0.1", "--csv", good, "--quiet")
    assert code == 0, err
    before = good.read_bytes()
    code, _, err = run_cli(capsys, "simulate", P, C, "--stop", "0.1", "--csv", good, "--set", "plant.m0=-1")
    line = one_line(err)
    assert code == 1 and "m0 must be > 0" in line
    assert f"0 rows so far in {tmp_path / 'good.partial.csv'} ({good} left as it was)" in line
    assert good.read_bytes() == before
    assert (tmp_path / "good.partial.csv").read_text().startswith('"time"')


@pytest.mark.slow
def test_output_that_is_an_input_is_refused_before_any_work(built_fmus, tmp_path, capsys):
    P, C = tmp_path / "P.fmu", tmp_path / "C.fmu"
    shutil.copy(built_fmus["plant"], P)
    shutil.copy(built_fmus["theorem2"], C)
    before = P.read_bytes()
    for flag in ("--csv", "--npz"):
        code, _, err = run_cli(capsys, "simulate", P, C, flag, P)
        assert code == 2 and f"{flag} {P}: is an input file ({P}), which this command reads" in one_line(err)
        assert P.read_bytes() == before
    code, _, err = run_cli(capsys, "simulate", P, C, "--csv", tmp_path / "a.csv", "--npz", tmp_path / "a.csv")
    assert code == 2 and "give two different files" in one_line(err)


@pytest.mark.slow
def test_api_checks_the_output_path_before_running(built_fmus, tmp_path):
    from ipoc_cosim.closed_loop import closed_loop_system
    from ipoc_cosim.cosim import SystemSpecError, simulate

    system = closed_loop_system(built_fmus["plant"], built_fmus["theorem2"])
    with pytest.raises(SystemSpecError, match="is a folder, expected a file name"):
        simulate(system, stop_time=1.0, step=1e-3, csv=tmp_path)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if not os.access(ro, os.W_OK):
            with pytest.raises(SystemSpecError, match="is not writable"):
                simulate(system, stop_time=1.0, step=1e-3, csv=ro / "x.csv")
    finally:
        ro.chmod(0o700)
    assert not list(Path(os.environ.get("TMPDIR", "/tmp")).glob("ipoc_cosim_fmu_*/never"))


# ---- 8: divergence and leaving the box ----------------------------------------------------------------

@pytest.mark.slow
def test_diverged_run_says_so_and_exits_3(built_fmus, tmp_path, capsys):
    code, out, err = run_cli(capsys, "simulate", built_fmus["plant"], built_fmus["theorem2"], "--step", "20",
                             "--csv", tmp_path / "s.csv")
    assert code == 3
    assert out.startswith("diverged: 1 macro steps")
    assert one_line(err).startswith("ipoc-cosim simulate: diverged: ")


@pytest.mark.slow
def test_assess_status_on_the_api(built_fmus):
    from ipoc_cosim.closed_loop import assess, closed_loop_system
    from ipoc_cosim.cosim import simulate

    ok = assess(simulate(closed_loop_system(built_fmus["plant"], built_fmus["theorem2"]), stop_time=1.0, step=1e-3))
    assert ok.status == "completed"
    fell = assess(simulate(closed_loop_system(built_fmus["plant"], built_fmus["theorem2"],
                                              x0_parameters((0, 0, 1.0, 0))), stop_time=0.1, step=0.05))
    assert fell.status in ("left the box", "diverged") and fell.message


# ---- 10 (master side), 14: what can be set, memory, sub-steps ------------------------------------------

def test_wiring_refuses_a_constant_with_causality_and_settable():
    from ipoc_cosim.cosim.binding import FmuDescription, ModelVariable
    from ipoc_cosim.errors import SystemSpecError
    from ipoc_cosim.cosim.wiring import Wiring

    iface = FmuDescription("Pdc", "Pdc", "{g}", "t", {
        "x": ModelVariable("x", 0, "R", "input", "continuous", None),
        "u": ModelVariable("u", 1, "R", "output", "continuous", None),
        "m0": ModelVariable("m0", 2, "R", "parameter", "fixed", "exact"),
        "alpha": ModelVariable("alpha", 3, "R", "local", "constant", "exact"),
        "region": ModelVariable("region", 4, "B", "output", "constant", "exact"),
    }, ["u", "region"], ["x"])
    w = Wiring(["controller"], [iface], [])
    assert set(w.resolve_parameters(0, {"m0": 2.0})) == {"m0"}
    for name, causality in (("alpha", "a local (constant)"), ("region", "an output (constant)")):
        with pytest.raises(SystemSpecError) as e:
            w.resolve_parameters(0, {name: 5.0})
        assert str(e.value) == f"controller: {name!r} is {causality} and cannot be set; settable: x, m0"


def test_memory_estimate_refuses_with_the_number():
    from ipoc_cosim.errors import SystemSpecError
    from ipoc_cosim.cosim.master import check_memory

    assert check_memory(1000, 80, "run", limit=10**9) == 80_000
    with pytest.raises(SystemSpecError, match=r"1,000,000,000,003 logged rows need about 72\.8 TiB of memory"):
        check_memory(10**12 + 3, 80, "run", limit=8 * 2**30)


def test_substep_bound():
    from ipoc_cosim.judge import MAX_SUBSTEPS, check_substeps

    assert check_substeps(1e-3, 1e-3) == 1
    assert check_substeps(1e-3, 1e-3 / MAX_SUBSTEPS) == MAX_SUBSTEPS
    with pytest.raises(ValueError, match="1,000,000 RK4 sub-steps per step"):
        check_substeps(1e-3, 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("argv, code, needle", [
    (["--stop", "1e9"], 2, "logged rows need about"),
    (["--set", "plant.h_max=1e-9"], 2, "1,000,000 RK4 sub-steps per step"),
    (["--x0", "0,0,0.1,0", "--set", "plant.phi0=0.2"], 2, "--x0 and --set plant.phi0 both set the initial state"),
    (["--x0", ""], 2, "--x0 needs 4 comma-separated numbers, got 0"),
    (["--set", "plant.m0=pi"], 0, ""),
    (["--outputs", "plant.nope"], 2, "'plant.nope' is not a logged output"),
    (["--log-inputs", "plant.x_d"], 2, "plant.x_d is an output, not an input"),
])
def test_simulate_inputs(built_fmus, tmp_path, capsys, argv, code, needle):
    got, out, err = run_cli(capsys, "simulate", built_fmus["plant"], built_fmus["theorem2"], "--stop", "0.01",
                            "--csv", tmp_path / "x.csv", "--quiet", *argv)
    assert got == code, err
    if needle:
        assert needle in one_line(err)


@pytest.mark.slow
def test_simulate_options_start_outputs_log_inputs_debug_logging(built_fmus, tmp_path, capsys):
    from ipoc_cosim.cosim import read_csv

    code, out, err = run_cli(capsys, "simulate", built_fmus["plant"], built_fmus["theorem2"], "--start", "1",
                             "--stop", "2", "--outputs", "plant.phi,controller.u", "--log-inputs", "plant.u",
                             "--csv", tmp_path / "x.csv", "--quiet", "--debug-logging")
    assert code == 0, err
    data = read_csv(tmp_path / "x.csv")
    assert data.dtype.names == ("time", "plant.phi", "controller.u", "plant.u")
    assert data["time"][0] == 1.0 and data["time"][-1] == pytest.approx(2.0)
    assert "metrics:" not in out  # not every state logged
    code, out, err = run_cli(capsys, "simulate", built_fmus["plant"], built_fmus["theorem2"], "--stop", "0.01",
                             "--set", "plant.m0=-1", "--csv", tmp_path / "z.csv", "--debug-logging")
    assert code == 1
    assert "fmu log: [ERROR] plant: logStatusError: IpocPlant: parameter m0 must be > 0 kg" in err.splitlines()[0]
    code, out, _ = run_cli(capsys, "simulate", built_fmus["plant"], built_fmus["theorem2"], "--stop", "5",
                           "--csv", tmp_path / "y.csv", "--quiet")
    assert code == 0 and "metrics: peak |x_d| " in out and "phi settles" in out


@pytest.mark.slow
def test_unconnected_input_is_reported(built_fmus, tmp_path, capsys):
    system = {"instances": [{"name": "plant", "fmu": str(built_fmus["plant"])}], "connections": [],
              "step": 1e-3, "stop_time": 0.01}
    p = tmp_path / "sys.json"
    p.write_text(json.dumps(system))
    code, out, err = run_cli(capsys, "simulate", p, "--csv", tmp_path / "x.csv", "--quiet")
    assert code == 0
    assert "note: input plant.u is connected to nothing and not set" in one_line(err)


# ---- 12: a corrupted FMU; export-ssp and an algebraic loop ------------------------------------------------

@pytest.mark.slow
def test_corrupted_fmu_names_the_fmu_and_the_instance(built_fmus, tmp_path, capsys):
    bad = tmp_path / "Bad.fmu"
    raw = bytearray(built_fmus["plant"].read_bytes())
    with zipfile.ZipFile(built_fmus["plant"]) as z:
        info = max((i for i in z.infolist() if i.filename.startswith("resources/")), key=lambda i: i.compress_size)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    raw[start + info.compress_size // 2] ^= 0xFF
    bad.write_bytes(bytes(raw))
    code, _, err = run_cli(capsys, "simulate", bad, built_fmus["theorem2"], "--csv", tmp_path / "x.csv")
    line = one_line(err)
    assert code == 2 and "instance 'plant'" in line and str(bad) in line and "damaged FMU" in line


@pytest.mark.slow
def test_export_ssp_refuses_an_algebraic_loop_before_writing(built_fmus, tmp_path, capsys):
    system = {"instances": [{"name": "a", "fmu": str(built_fmus["theorem2"])},
                            {"name": "b", "fmu": str(built_fmus["theorem2"])}],
              "connections": ["a.u -> b.x_d", "b.u -> a.x_d"], "step": 1e-3, "stop_time": 1.0}
    p = tmp_path / "loop.json"
    p.write_text(json.dumps(system))
    code, _, err = run_cli(capsys, "export-ssp", p, "-o", tmp_path / "loop.ssp")
    assert code == 2 and "algebraic loop" in one_line(err)
    assert not (tmp_path / "loop.ssp").exists()


# ---- 16: infeasible designs hint; 14: no library warnings ------------------------------------------------

def test_infeasible_design_hints_what_to_relax(capsys):
    code, _, err = run_cli(capsys, "design", "--g", "0.3")
    line = one_line(err)
    assert code == 1 and "infeasible" in line and "--max-alpha" in line and "--no-lambda" in line


def test_huge_mass_gives_one_line_no_warning(capsys):
    code, _, err = run_cli(capsys, "design", "--m0", "1e12")
    assert code in (0, 1)
    assert "Warning" not in err and err.count("\n") <= 1


# ---- 11, 17: plot ----------------------------------------------------------------------------------------

def _columns(n=50):
    t = np.linspace(0, 1, n)
    return t, {"x_d": np.cos(t), "dx_d": -np.sin(t), "phi": 0.5 * np.exp(-t), "dphi": -0.5 * np.exp(-t), "u": t}


def test_plot_refuses_missing_columns(tmp_path, capsys):
    t, cols = _columns()
    p = tmp_path / "run.csv"
    p.write_text("time,x_d,phi\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(t, cols["x_d"], cols["phi"])))
    code, _, err = run_cli(capsys, "plot", p, "-o", tmp_path / "figs")
    line = one_line(err)
    assert code == 2 and "lacks the columns dx_d, dphi, u" in line and "would be blank" in line
    assert not (tmp_path / "figs").exists()


def test_plot_reads_fmpys_csv_with_booleans_and_simulates_npz(tmp_path, capsys):
    from fmpy.util import write_csv as fmpy_write_csv

    from ipoc_cosim.cosim import write_npz

    t, cols = _columns()
    dtype = [("time", float)] + [(k, float) for k in cols] + [("in_box", bool)]
    data = np.zeros(len(t), dtype=dtype)
    data["time"] = t
    for k, v in cols.items():
        data[k] = v
    data["in_box"] = t < 0.5
    fmpy_write_csv(str(tmp_path / "fmpy_run.csv"), data)
    assert "True" in (tmp_path / "fmpy_run.csv").read_text()
    sim = np.zeros(len(t), dtype=[("time", float)] + [(f"plant.{k}", float) for k in cols if k != "u"]
                   + [("controller.u", float)])
    sim["time"] = t
    for k, v in cols.items():
        sim["controller.u" if k == "u" else f"plant.{k}"] = v
    write_npz(tmp_path / "npz_run.npz", sim, {"status": "completed"})
    code, out, err = run_cli(capsys, "plot", tmp_path / "fmpy_run.csv", tmp_path / "npz_run.npz",
                             "-o", tmp_path / "figs")
    assert code == 0, err
    assert len(list((tmp_path / "figs").glob("fig*.png"))) == 5
    from ipoc_cosim.plots import read_csv_columns

    back = read_csv_columns(tmp_path / "fmpy_run.csv")
    np.testing.assert_array_equal(back["in_box"], (t < 0.5).astype(float))
    np.testing.assert_allclose(read_csv_columns(tmp_path / "npz_run.npz")["u"], t, rtol=0, atol=0)


# ---- 18: --version -----------------------------------------------------------------------------------------

def test_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"ipoc-cosim {version('ipoc-cosim')}"


# ---- 5: SIGTERM like Ctrl-C --------------------------------------------------------------------------------

def test_sigterm_outside_a_run_exits_143_with_one_line(monkeypatch, capsys):
    import ipoc_cosim.cli as cli

    def slow(args):
        os.kill(os.getpid(), signal.SIGTERM)
        threading.Event().wait(5)
        return 0

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), "plot", slow))
    code = cli.main(["plot", "x.csv"])
    assert code == 143
    assert capsys.readouterr().err == "ipoc-cosim plot: terminated (SIGTERM)\n"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def _with_func(parser, command, func):
    for action in parser._actions:
        if hasattr(action, "choices") and isinstance(action.choices, dict) and command in action.choices:
            action.choices[command].set_defaults(func=func)
    return parser


@pytest.mark.slow
def test_sigterm_during_simulate_keeps_rows_and_removes_temp_folders(built_fmus, tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    exe = Path(sys.executable).with_name("ipoc-cosim")
    proc = subprocess.Popen([str(exe), "simulate", str(built_fmus["plant"]), str(built_fmus["theorem2"]),
                             "--stop", "2000", "--csv", str(tmp_path / "long.csv"), "--quiet"],
                            env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(200):  # wait until the FMUs are extracted and the run is under way
        if len(list(tmp.glob("ipoc_cosim_fmu_*"))) >= 2:
            break
        threading.Event().wait(0.05)
    threading.Event().wait(1.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ipoc-cosim simulate: terminated (SIGTERM) at t="), err
    partial = tmp_path / "long.partial.csv"
    rows = len(partial.read_text().splitlines()) - 1
    assert rows > 0 and f"{rows} rows so far in {partial}" in lines[0]
    assert not (tmp_path / "long.csv").exists()
    assert not list(tmp.glob("ipoc_cosim_fmu_*"))


# ---- 4, 13, 19: run's results folder ---------------------------------------------------------------------

@pytest.mark.slow
def test_failed_run_leaves_the_old_results_folder(tmp_path, capsys, monkeypatch, real_run, run_designs):
    from ipoc_cosim import experiment

    # the old results folder: a copy of the session's real run (tests/shared_runs.py), made with its progress lines
    out = tmp_path / "old"
    shutil.copytree(real_run.out, out, symlinks=True)
    err = real_run.stderr
    assert "run: designing" in err and "run: co-simulating theorem1 (1/5" in err and "run: figures" in err
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    (out / "mine.txt").write_text("the user's own file")
    # the next runs test the folder's handling, not the LMIs or the C build: the session's designs (theorem1,
    # which diverges first, alone for the failing run) and no C compiler (the native part skipped, one line)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(experiment, "run_designs", lambda variant, params=None: {"theorem1": run_designs["theorem1"]})
    code, _, err = run_cli(capsys, "run", "-o", out, "--step", "0.05", "--stop", "10", "--quiet")
    line = one_line(err)
    # the closed loop diverged until the plant FMU stopped it: exit 3, as for a completed run that diverged
    assert code == 3 and line.startswith("ipoc-cosim run: design theorem1: diverged: "), line
    assert "the run then stopped: plant failed at t=1.35 s" in line
    assert f"{out}/ left as it was, this run's files are in {tmp_path / 'old.partial'}/" in line
    assert "28 rows so far in" in line and str(tmp_path / "old.partial" / "theorem1.partial.csv") in line
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == {**before, Path("mine.txt"): b"the user's own file"}
    assert not list(tmp_path.glob(".old.run-*"))
    # a finished run replaces the previous one's files and only those
    monkeypatch.setattr(experiment, "run_designs", lambda variant, params=None: dict(run_designs))
    code, _, err = run_cli(capsys, "run", "-o", out, "--stop", "0.5", "--quiet")
    assert code == 0 and err == ""
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_time"] == 0.5 and (out / "mine.txt").exists()
    assert len((out / "theorem1.csv").read_text().splitlines()) == 502
    assert list(summary["designs"]) == list(experiment.PAPER_DESIGN_NAMES) and summary["native"]["status"] == "skipped"
    assert not (out / "fmu" / "native").exists()  # the old run's native FMUs went with its fmu/


def _with_constants(src: Path, dest: Path, names: tuple[str, ...]) -> Path:
    """A copy of a controller FMU whose informational ``names`` are constants (causality local), as
    fmu-core's FMUs declare them."""
    import re as _re

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml":
                text = data.decode("utf-8")
                for name in names:
                    text = _re.sub(rf'(<ScalarVariable name="{name}"[^>]*?)causality="parameter" '
                                   rf'variability="fixed" initial="exact"',
                                   r'\1causality="local" variability="constant" initial="exact"', text)
                data = text.encode("utf-8")
            zout.writestr(info, data)
    return dest


@pytest.mark.slow
@pytest.mark.parametrize("assignment, name, causality", [("controller.alpha=5", "alpha", "a local (constant)"),
                                                          ("controller.region=1", "region", "a local (constant)")])
def test_informational_constants_cannot_be_set(built_fmus, tmp_path, capsys, assignment, name, causality):
    C = _with_constants(built_fmus["theorem2"], tmp_path / "PdcTheorem2.fmu", ("alpha", "lambda", "region"))
    code, _, err = run_cli(capsys, "simulate", built_fmus["plant"], C, "--set", assignment, "--stop", "0.01",
                           "--csv", tmp_path / "x.csv", "--quiet")
    line = one_line(err)
    assert code == 2
    assert line.startswith(f"ipoc-cosim simulate: error: controller: {name!r} is {causality} and cannot be set; "
                           f"settable: ")
    assert "settable: K[1,1], K[1,2]" in line and "alpha" not in line.split("settable: ")[1]
    assert not (tmp_path / "x.csv").exists()


def test_messages_have_no_numpy_reprs():
    from ipoc_cosim.numbers import show
    from ipoc_cosim.params import Params

    assert show(np.float64("nan")) == "nan" and show(np.int64(3)) == "3" and show("a") == "'a'"
    with pytest.raises(ValueError) as e:
        Params(m0=np.float64("nan"), m1=0.3, l=0.3)
    assert str(e.value) == "m0 must be a finite number > 0 kg, got nan"
    with pytest.raises(ValueError) as e:
        lmi.LmiOptions(alpha=np.float64(-1.0))
    assert "np." not in str(e.value) and "got -1.0" in str(e.value)
