"""Fast sweep pieces without FMUs or clusters: the batch engine against the scalar sampled-data reference
(also with RK4 sub-steps and diverging points), ``--scheduler`` parsing, the code fingerprint, progress
lines off a terminal, the region-of-attraction areas and ``sweep --roa``. (The batch engine against the
FMU engine: tests/test_sweep.py.)"""
from __future__ import annotations

import argparse
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.sweep import SweepSettings, SweepSpec, run_sweep
from ipoc_cosim.sweep.batch import simulate_batch
from ipoc_cosim.sweep.cluster import scheduler_target
from ipoc_cosim.sweep.evaluate import Job, evaluate_reference
from ipoc_cosim.sweep.fingerprint import code_hash
from ipoc_cosim.progress import Progress
from ipoc_cosim.sweep.roa import roa_areas, roa_axes
from ipoc_cosim.sweep.region import certified_region

ROOT = Path(__file__).resolve().parent.parent


# ---- the batch engine ---------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("algorithm,h_max", [("gauss-seidel", 1e-3), ("jacobi", 1e-3), ("gauss-seidel", 4e-4)])
def test_batch_engine_equals_the_scalar_reference(designs, algorithm, h_max):
    """Per point, the batch engine's outcome equals the point-by-point reference (scalar math, RK4
    sub-steps <= h_max): flags and status exactly, numbers within 1e-10 (numpy's sin/cos vs libm's, the regrouped PDC sum)."""
    spec = SweepSpec.from_text({"phi0": "-1.4:1.4:4", "dphi0": "-8:8:3", "x_d0": "0,0.3", "dx_d0": 0,
                                "m0": 1.5, "m1": 0.3, "l": "0.3,1.0"})
    pts = spec.points()
    s = SweepSettings(engine="reference", stop=1.0, algorithm=algorithm, h_max=h_max)
    for name, design in designs.items():
        rows = simulate_batch(design, s, pts)
        ref = [evaluate_reference(Job(name, design, s), p) for p in pts]
        assert {r["status"] for r in ref} >= {"ok", "diverged"}
        for a, b in zip(rows, ref):
            assert set(a) == set(b)
            for k, vb in b.items():
                va = a[k]
                if k == "message" or not isinstance(vb, float):
                    assert va == vb, (name, k)
                elif math.isnan(vb) or math.isinf(vb):
                    assert (math.isnan(va) and math.isnan(vb)) or va == vb, (name, k)
                else:
                    assert abs(va - vb) <= 1e-10 * max(1.0, abs(vb)), (name, k, va, vb)


@pytest.mark.slow
def test_batch_engine_through_run_sweep_chunks(designs, tmp_path):
    """Chunks of the batch engine (batch_size) give the same table as one chunk."""
    spec = SweepSpec.from_text({"phi0": "-1:1:5", "dphi0": "-6:6:5", "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3,
                                "l": 0.3})
    s = SweepSettings(engine="batch", stop=1.0)
    one = run_sweep(spec, designs, tmp_path / "one", settings=s, serial=True, progress=False, figure=False)
    many = run_sweep(spec, designs, tmp_path / "many", settings=s, serial=True, batch_size=7, progress=False,
                     figure=False)
    assert one.batches == 3 and many.batches == 12
    a, b = one.table(), many.table()
    for c in a:
        if a[c].dtype.kind == "f":
            assert np.array_equal(a[c], b[c], equal_nan=True), c
        else:
            assert np.array_equal(a[c], b[c]), c


# ---- --scheduler --------------------------------------------------------------------------------------
def test_scheduler_target_forms(tmp_path, monkeypatch):
    import dask

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    with dask.config.set({"scheduler-address": None}):
        assert scheduler_target(None) is None
    assert scheduler_target("tcp://10.0.0.5:8786") == {"address": "tcp://10.0.0.5:8786"}
    assert scheduler_target("node7:8786") == {"address": "tcp://node7:8786"}
    assert scheduler_target("tls://node7:8786") == {"address": "tls://node7:8786"}
    f = tmp_path / "scheduler.json"
    f.write_text("{}")
    assert scheduler_target(str(f)) == {"scheduler_file": str(f)}
    with dask.config.set({"scheduler-address": "tcp://cfg:1"}):
        assert scheduler_target(None) == {"address": "tcp://cfg:1"}
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "envhost:2")
    with dask.config.set({"scheduler-address": None}):
        assert scheduler_target(None) == {"address": "tcp://envhost:2"}
    for bad, match in (("http://x:1", "unknown address"), ("nohost", "expected tcp://host:port"),
                       (str(tmp_path / "missing.json"), "scheduler file not found")):
        with pytest.raises(ValueError, match=match):
            scheduler_target(bad)


# ---- code fingerprint ---------------------------------------------------------------------------------
def test_code_hash_follows_the_files(tmp_path):
    """Every module of the package and every FMU source enters the hash (issue 16: an edited metrics.py
    passed); bytecode caches and files of other kinds do not."""
    pkg = tmp_path / "site" / "ipoc_cosim"
    shutil.copytree(ROOT / "ipoc_cosim", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "fmu_src", tmp_path / "site" / "fmu_src", ignore=shutil.ignore_patterns("__pycache__"))
    same = code_hash(pkg)
    assert same == code_hash(ROOT / "ipoc_cosim")
    (pkg / "__pycache__").mkdir(exist_ok=True)
    (pkg / "__pycache__" / "metrics.cpython-311.pyc").write_bytes(b"not source")
    (pkg / "notes.md").write_text("not source\n")
    assert code_hash(pkg) == same
    for rel in ("metrics.py", "cosim/master.py", "closed_loop.py", "plots.py", "pdc.py", "sweep/batch.py",
                "../fmu_src/python/ipoc_plant_fmu.py", "../fmu_src/c/plant/model.c"):
        path = (pkg / rel).resolve()
        original = path.read_bytes()
        path.write_bytes(original + b"\n# edited\n")
        assert code_hash(pkg) != same, rel
        path.write_bytes(original)
    (pkg / "extra.py").write_text("X = 1\n")  # a module added to the package
    assert code_hash(pkg) != same
    (pkg / "extra.py").unlink()
    assert code_hash(pkg) == same
    # a wheel install keeps the FMU sources inside the package as _fmu_src: the same code, the same hash
    wheel = tmp_path / "wheel" / "ipoc_cosim"
    shutil.copytree(pkg, wheel)
    shutil.copytree(tmp_path / "site" / "fmu_src", wheel / "_fmu_src")
    assert code_hash(wheel) == same


# ---- progress -----------------------------------------------------------------------------------------
def test_progress_lines_off_a_terminal(monkeypatch):
    stream = io.StringIO()
    p = Progress("lines", total=100, initial=0, label="sweep (dask)", stream=stream)
    for _ in range(20):
        p.update(5)
    p.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10  # one per tenth
    assert lines[0].startswith("sweep (dask): 10/100 points (10.0 %), ") and "points/s" in lines[0]
    assert lines[-1].startswith("sweep (dask): 100/100 points (100.0 %)") and "left" not in lines[-1]
    # the minute rule: a line after INTERVAL s even without a new tenth
    from ipoc_cosim import progress as mod

    monkeypatch.setattr(mod, "INTERVAL", 0.0)
    stream = io.StringIO()
    p = Progress("lines", total=1000, initial=0, label="s", stream=stream)
    p.update(1)
    p.update(1)
    assert len(stream.getvalue().splitlines()) == 2
    off = io.StringIO()
    Progress("off", total=10, initial=0, label="s", stream=off).update(10)
    assert off.getvalue() == ""


# ---- region of attraction -----------------------------------------------------------------------------
@pytest.mark.slow
def test_roa_areas_against_counting(designs, tmp_path):
    """The certified area (ellipse formula) against counting grid cells with V0 <= c*; converged area =
    stabilised points x cell area; the ratio their quotient."""
    ds = {"theorem1": designs["theorem1"], "lqr": designs["lqr"]}
    axes = roa_axes(ds, 21)
    spec = SweepSpec.from_text({**axes, "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3})
    rep = run_sweep(spec, ds, tmp_path, settings=SweepSettings(engine="batch", stop=10.0), serial=True,
                    progress=False, figure=False)
    areas = {a.controller: a for a in roa_areas(spec, ds, rep.rows)}
    t1 = areas["theorem1"]
    phi = np.linspace(-1.5, 1.5, 21)
    dphi = np.linspace(-12, 12, 21)
    cell = (phi[1] - phi[0]) * (dphi[1] - dphi[0])
    assert t1.cell_area == pytest.approx(cell, rel=1e-12)
    rows = [r for r in rep.rows if r["controller"] == "theorem1"]
    assert t1.stabilised == sum(r["stabilised"] for r in rows)
    assert t1.converged_area == pytest.approx(t1.stabilised * cell, rel=1e-12)
    # certified area: count a fine grid's points inside the slice ellipse
    c = certified_region(designs["theorem1"]).c
    q = designs["theorem1"].Q[2:4, 2:4]
    g = np.linspace(-1.5, 1.5, 801), np.linspace(-12, 12, 801)
    P, D = np.meshgrid(*g, indexing="ij")
    inside = q[0, 0] * P * P + 2 * q[0, 1] * P * D + q[1, 1] * D * D <= c
    counted = inside.sum() * (g[0][1] - g[0][0]) * (g[1][1] - g[1][0])
    assert t1.certified_area == pytest.approx(counted, rel=0.02)
    assert t1.ratio == pytest.approx(t1.converged_area / t1.certified_area, rel=1e-12)
    assert t1.covers and t1.inside_stabilised == t1.inside > 0
    assert areas["lqr"].certified_area is None and areas["lqr"].ratio is None
    with pytest.raises(ValueError, match="--m0 must be a single value"):
        roa_areas(SweepSpec.from_text({**axes, "x_d0": 0, "dx_d0": 0, "m0": "1,2", "m1": 0.3, "l": 0.3}), ds, [])


@pytest.mark.slow
def test_cli_roa_prints_and_stores_the_areas(tmp_path, capsys):
    from ipoc_cosim.cli.cmd_sweep import add_parser

    parser = argparse.ArgumentParser(prog="ipoc-cosim")
    add_parser(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "roa"
    args = parser.parse_args(["sweep", "--roa", "--roa-size", "12", "--controllers", "theorem2,lqr", "--stop", "2",
                              "--serial", "--quiet", "--no-figure", "--out", str(out)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "theorem2   RoA map:" in text and "certified slice " in text and "lqr        RoA map:" in text
    assert "converged / certified" not in text                        # the old ratio is no longer printed
    assert "theorem2   conservatism: not computed (no objective" in text
    doc = json.loads((out / "sweep_roa.json").read_text())
    t2 = doc["controllers"]["theorem2"]
    assert t2["ratio"] == pytest.approx(t2["converged_area"] / t2["certified_area"])   # kept in the file
    assert f"certified slice {t2['certified_area']:.4g} rad^2/s" in text and doc["conservatism"] == {}
    from ipoc_cosim.sweep.roa import read_roa, roa_lines

    areas = read_roa(out / "sweep_roa.json")
    assert all(line in text.splitlines() for line in roa_lines(areas))  # the file gives back what was printed
    by_name = {a.controller: a for a in areas}
    e = by_name["theorem2"]  # the design ellipsoid's counts agree with the certified-region lines
    assert 0 < e.ellipsoid_inside and f"{e.ellipsoid_inside} start(s) inside, {e.ellipsoid_stabilised} stabilised" in text
    assert by_name["lqr"].ellipsoid_inside is None
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="bad.json is not a RoA file written by sweep --roa"):
        read_roa(tmp_path / "bad.json")
    settings = json.loads((out / "sweep_settings.json").read_text())
    assert settings["key"]["settings"]["engine"] == "batch"
    assert settings["key"]["spec"]["axes"]["phi0"]["values"][0] == -1.5
    with pytest.raises(ValueError, match="--roa maps a grid"):
        a = parser.parse_args(["sweep", "--roa", "--random", "5", "--out", str(tmp_path / "x")])
        a.func(a)


# ---- dashboard ----------------------------------------------------------------------------------------
def test_dashboard_line_asks_the_scheduler_for_bokeh(monkeypatch):
    import importlib.util

    from ipoc_cosim.sweep import cluster

    class FakeClient:
        """A scheduler with or without bokeh; the client's own bokeh is hidden either way."""

        dashboard_link = "http://127.0.0.1:8787/status"

        def __init__(self, scheduler_has_bokeh: bool) -> None:
            self.has = scheduler_has_bokeh

        def run_on_scheduler(self, fn, *args):
            assert fn.__name__ == "importable" and args == ("bokeh",)
            return self.has

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "bokeh" else real(name, *a))
    assert cluster.dashboard_line(FakeClient(False)) is None
    assert cluster.dashboard_line(FakeClient(True)) == "dashboard: http://127.0.0.1:8787/status"
