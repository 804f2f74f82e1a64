"""The two FMU backends from the user's side: ``ipoc-cosim build --backend``, and ``ipoc-cosim run`` building and
co-simulating the native FMUs beside the pythonfmu ones, reporting the difference, and skipping the native part
with one line when there is no C compiler (CC pointing to a missing program, or no cc/gcc/clang on PATH)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ipoc_cosim.cli import main
from ipoc_cosim.experiment import backend_difference, format_table
from ipoc_cosim.fmu.build import BACKENDS, DEFAULT_BACKEND, native_unavailable

HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None
DESIGNS = ("theorem1", "theorem2", "lqr")
FMUS = ["IpocPlant.fmu", "PdcLqr.fmu", "PdcTheorem1.fmu", "PdcTheorem2.fmu"]
#: What `run` compares (`build` without a design builds the paper's three): the certified designs beside them.
RUN_DESIGNS = (*DESIGNS, "certified", "fuzzy")
RUN_FMUS = sorted([*FMUS, "PdcCertified.fmu", "PdcFuzzy.fmu"])


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own errors
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


# ---- fast: the pieces ---------------------------------------------------------------------------------------

def test_backend_choices_and_default(capsys):
    assert BACKENDS == ("pythonfmu", "native", "both") and DEFAULT_BACKEND == "pythonfmu"
    code, _, err = run_cli(capsys, "build", "--backend", "c")
    assert code == 2 and err.count("\n") == 1
    assert "argument --backend: invalid choice: 'c' (choose from" in err and "'native'" in err


def test_build_fmu_py_takes_the_same_backend_option():
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, "build_fmu.py", "--help"], cwd=repo, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and "--backend {pythonfmu,native,both}" in proc.stdout
    bad = subprocess.run([sys.executable, "build_fmu.py", "--backend", "cc"], cwd=repo, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "invalid choice: 'cc'" in bad.stderr


def test_no_compiler_is_named_missing_cc(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert native_unavailable() == "native FMU build needs a C compiler: CC='/nonexistent/cc' is not an executable"


def test_no_compiler_on_path(monkeypatch, tmp_path):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, gcc, clang (cmake then comes from the pip package)
    why = native_unavailable()
    assert why is not None and "C compiler" in why and "none of cc, gcc, clang is on PATH" in why


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_compiler_present_means_available():
    assert native_unavailable() is None


def _log(n: int = 5) -> np.ndarray:
    dt = np.dtype([("time", float), ("plant.phi", float), ("controller.u", float), ("controller.in_box", bool)])
    log = np.zeros(n, dtype=dt)
    log["time"] = np.arange(n) * 1e-3
    log["plant.phi"] = np.linspace(0.5, 0.1, n)
    log["controller.u"] = np.linspace(-3.0, 1.0, n)
    log["controller.in_box"] = True
    return log


def test_backend_difference():
    a = _log()
    same = backend_difference(a, a.copy())
    assert same == {"max": 0.0, "columns": {"plant.phi": 0.0, "controller.u": 0.0, "controller.in_box": 0.0},
                    "bit_identical": True}
    b = a.copy()
    b["controller.u"][3] += 2.5e-13
    b["plant.phi"][1] = np.nextafter(b["plant.phi"][1], 1.0)  # one ulp
    d = backend_difference(b, a)
    assert not d["bit_identical"]
    assert d["columns"]["controller.u"] == pytest.approx(2.5e-13, rel=1e-3) and d["max"] == d["columns"]["controller.u"]
    assert 0.0 < d["columns"]["plant.phi"] < 1e-16
    b["controller.in_box"][4] = False
    assert backend_difference(b, a)["max"] == 1.0
    with pytest.raises(ValueError, match="different columns or lengths"):
        backend_difference(a[:4], a)


def _summary(native: dict | None, info: dict) -> dict:
    metrics = {"peak_xd": 0.4, "settle_xd": None, "settle_phi": 1.5, "peak_u": 20.0}
    dev = {k: {"states": 0.0, "x_d": 0.0, "phi": 0.0} for k in ("sampled_rk4", "sampled_solve_ivp", "continuous")}
    return {"designs": {"lqr": {"metrics": metrics, "paper_reported": None, "max_deviation_from_reference": dev,
                                "native": native}}, "native": info}


def test_table_shows_the_backend_difference_or_why_it_is_missing():
    ok = format_table(_summary({"max_difference_vs_pythonfmu": 0.0, "bit_identical": True}, {"status": "completed"}))
    assert ok.splitlines()[0].endswith("| native − pythonfmu FMUs, max abs |") and "| 0 (bit-identical) |" in ok
    off = format_table(_summary({"max_difference_vs_pythonfmu": 3.1e-15, "bit_identical": False},
                                {"status": "completed"}))
    assert "| 3.1e-15 |" in off and "skipped" not in off
    skipped = format_table(_summary(None, {"status": "skipped", "reason": "native FMU build needs a C compiler: x"}))
    rows = skipped.splitlines()
    assert rows[2].endswith("| skipped |")
    assert [r for r in rows if "native FMUs skipped" in r] == ["native FMUs skipped: native FMU build needs a C "
                                                               "compiler: x"]


# ---- slow: the commands ---------------------------------------------------------------------------------------

@pytest.mark.slow
def test_build_native_without_a_compiler_is_one_line_and_builds_nothing(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    out = tmp_path / "fmus"
    code, text, err = run_cli(capsys, "build", "--backend", "both", "-o", out)
    assert code == 1 and err.count("\n") == 1
    assert err == "ipoc-cosim build: error: native FMU build needs a C compiler: CC='/nonexistent/cc' is not an executable\n"
    assert not out.exists() or not list(out.rglob("*"))


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_build_both_layout(capsys, tmp_path, monkeypatch, designs):
    from ipoc_cosim import paper

    # the backends' files are under test, not the LMIs: `build` gets the session's three designs (conftest.py)
    monkeypatch.setattr(paper, "paper_designs", lambda variant="exact", params=None, **kw: dict(designs))
    out = tmp_path / "fmus"
    code, text, err = run_cli(capsys, "build", "--backend", "both", "-o", out)
    assert code == 0, err
    assert sorted(p.name for p in out.glob("*.fmu")) == FMUS
    assert sorted(p.name for p in (out / "native").glob("*.fmu")) == FMUS
    lines = text.splitlines()
    assert [ln.split()[0] for ln in lines] == ["plant", *DESIGNS, "native/plant", *(f"native/{d}" for d in DESIGNS)]
    assert all("certificate margin" in ln for ln in lines if not ln.split()[0].endswith("plant"))
    for name in FMUS[1:]:  # each design JSON beside its controller, in both folders
        assert (out / name).with_suffix(".json").read_bytes() == (out / "native" / name).with_suffix(".json").read_bytes()
    # and --backend native alone builds what "both" put in native/, byte for byte
    code, _, err = run_cli(capsys, "build", "--backend", "native", "-o", tmp_path / "n")
    assert code == 0, err
    for name in FMUS:
        assert (tmp_path / "n" / "native" / name).read_bytes() == (out / "native" / name).read_bytes(), name


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_run_cosimulates_both_backends(real_run):
    # the session's real `ipoc-cosim run` (tests/shared_runs.py); `run --algorithm jacobi`: the no-compiler test
    out, text = real_run.out, real_run.stdout
    assert "Traceback" not in real_run.stderr and "native FMUs skipped" not in real_run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["native"]["status"] == "completed" and summary["native"]["reason"] is None
    assert summary["native"]["plant_fmu"] == "fmu/native/IpocPlant.fmu"
    assert sorted(p.name for p in (out / "fmu" / "native").glob("*.fmu")) == RUN_FMUS
    for name in RUN_DESIGNS:
        n = summary["designs"][name]["native"]
        assert n["status"] == summary["designs"][name]["status"]
        # the same arithmetic in C and in Python: round-off at most (here: bit-identical)
        assert n["max_difference_vs_pythonfmu"] <= 1e-12, (name, n)
        assert set(n["max_difference_by_column"]) >= {"plant.x_d", "plant.phi", "controller.u", "controller.V"}
    assert summary["native"]["max_difference_vs_pythonfmu"] == max(
        summary["designs"][n]["native"]["max_difference_vs_pythonfmu"] for n in RUN_DESIGNS)
    assert summary["times"]["build_native"] > 0
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and ln.split("|")[1].strip() in RUN_DESIGNS]
    assert len(rows) == 5 and all(r.endswith(" |") and "skipped" not in r for r in rows)
    assert "native FMUs skipped" not in text


@pytest.mark.slow
@pytest.mark.parametrize("how", ["CC", "PATH"])
def test_run_without_a_compiler_skips_the_native_part(capsys, tmp_path, monkeypatch, run_designs, how):
    from ipoc_cosim import experiment

    # the run's files and its native part are under test here, not the LMIs: the session's designs (conftest.py)
    monkeypatch.setattr(experiment, "run_designs", lambda variant, params=None: dict(run_designs))
    algorithm = "jacobi" if how == "CC" else "gauss-seidel"  # `run --algorithm` reaches the master and references
    if how == "CC":
        monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    else:
        monkeypatch.delenv("CC", raising=False)
        bare = tmp_path / "bin"
        bare.mkdir()
        monkeypatch.setenv("PATH", str(bare))
    out = tmp_path / "results"
    code, text, err = run_cli(capsys, "run", "--out", out, "--stop", "0.5", "--algorithm", algorithm, "--quiet")
    assert code == 0 and err == "", err
    skipped = [ln for ln in text.splitlines() if "native" in ln and not ln.startswith("|")]
    assert len(skipped) == 1 and skipped[0].startswith("native FMUs skipped: native FMU build needs a C compiler: ")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["native"]["status"] == "skipped" and "C compiler" in summary["native"]["reason"]
    assert all(summary["designs"][n]["native"] is None for n in RUN_DESIGNS)
    assert summary["designs"]["theorem2"]["status"] == "completed" and summary["algorithm"] == algorithm
    assert list(summary["designs"]) == list(RUN_DESIGNS)
    for name in RUN_DESIGNS:  # the references of the same hold semantics: rounding only
        assert summary["designs"][name]["max_deviation_from_reference"]["sampled_rk4"]["states"] <= 1e-12, name
    assert not (out / "fmu" / "native").exists()
    assert sorted(p.name for p in (out / "fmu").glob("*.fmu")) == RUN_FMUS
