"""Sweep pieces without FMUs: axis parsing and validation, the sample, classification of synthetic runs,
the store's files (exact round trip, torn lines, settings mismatch, a Ctrl-C during an append), Parquet and
its settings metadata, CLI pieces (help, --random defaults, worker count), the certified region (its maths,
and convergence of the continuous reference loop from its boundary)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ipoc_cosim.sweep import AXES, COLUMN_NAMES, Store, SweepSettings, SweepSpec, classify, parse_axis
from ipoc_cosim.sweep.spec import parse_number
from ipoc_cosim.sweep.store import JOURNAL_FILE, format_row, parse_row, read_results, write_parquet

FIXED = {"x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3}


# ---- axes and the sample ------------------------------------------------------------------------------
@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("-pi/3", -math.pi / 3), ("2*pi/3", 2 * math.pi / 3),
                                         ("1e-3", 1e-3), ("+4", 4.0)])
def test_parse_number(text, value):
    assert parse_number(text, "--x") == value


@pytest.mark.parametrize("text", ["pi**2", "__import__('os')", "inf", "1/0", "", "x", "nan", "4 - 1"])
def test_parse_number_rejects(text):
    # the shared number syntax of every command (ipoc_cosim.numbers): a sign, numbers and pi with * and /
    with pytest.raises(ValueError, match=r"^--x: .* is not a number \(a number such as 0.5, -1e-3, pi, pi/6 or 2\*pi\)$"):
        parse_number(text, "--x")


def test_axes_grid_and_lists():
    assert parse_axis("phi0", "-pi/3:pi/3:3").values == (-math.pi / 3, 0.0, math.pi / 3)
    assert parse_axis("m0", "1,2.5").values == (1.0, 2.5)
    assert parse_axis("l", 0.4).values == (0.4,)
    assert parse_axis("dphi0", "2:3:1").values == (2.0,)
    a = parse_axis("dphi0", "-1:2", random=True)
    assert a.uniform and (a.low, a.high) == (-1.0, 2.0)


@pytest.mark.parametrize("name, text, random, match", [
    ("phi0", "0:1", False, r"^--phi0: a grid range is 'LO:HI:N'"),
    ("phi0", "0:1:0", False, r"^--phi0: N in 'LO:HI:N' must be an integer >= 1"),
    ("phi0", "0:1:x", False, r"^--phi0: N in 'LO:HI:N' must be an integer >= 1"),
    ("phi0", "1:0:3", False, r"^--phi0: the range 'LO:HI:N' needs LO < HI"),
    ("phi0", "0,0", False, r"^--phi0: the list '0,0' repeats a value"),
    ("phi0", "0:1:3", True, r"^--phi0: a random sample takes a range 'LO:HI' \(uniform\)"),
    ("phi0", "1:1", True, r"^--phi0: the range 'LO:HI' needs LO < HI"),
    ("x_d0", "  ", False, r"^--x-d0: expected a value"),
    ("theta", "1", False, r"^unknown sweep axis 'theta'; axes: phi0, dphi0"),
])
def test_axis_errors(name, text, random, match):
    with pytest.raises(ValueError, match=match) as err:
        parse_axis(name, text, random)
    assert "\n" not in str(err.value)


def test_grid_points_order_and_size():
    spec = SweepSpec.from_text({"phi0": "0,1", "dphi0": "0,2,4", **FIXED, "m0": "1,2"})
    pts = spec.points()
    assert spec.size == 12 and pts.shape == (12, len(AXES))
    assert list(pts[:6, 0]) == [0.0] * 6 and list(pts[:2, 4]) == [1.0, 2.0] and list(pts[:6:2, 1]) == [0, 2, 4]
    assert len({tuple(p) for p in pts}) == 12


def test_random_points_reproducible_and_in_range():
    texts = {"phi0": "-0.5:0.5", "dphi0": "-2:2", **FIXED, "m1": "0.1:0.6"}
    a = SweepSpec.from_text(texts, samples=50, seed=7).points()
    b = SweepSpec.from_text(texts, samples=50, seed=7).points()
    c = SweepSpec.from_text(texts, samples=50, seed=8).points()
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(np.abs(a[:, 0]) <= 0.5) and np.all((a[:, 5] >= 0.1) & (a[:, 5] <= 0.6))
    assert np.all(a[:, 4] == 1.5)


@pytest.mark.parametrize("texts, samples, match", [
    ({"phi0": "0:1"}, None, r"--phi0: a grid range"),
    ({"phi0": "0:1:3"}, 5, r"--phi0: a random sample takes a range 'LO:HI'"),
    ({}, 0, r"--random: the number of samples must be an integer in \[1, 1000000\]"),
])
def test_spec_errors(texts, samples, match):
    with pytest.raises(ValueError, match=match):
        SweepSpec.from_text({"phi0": 0.1, "dphi0": 0, **FIXED, **texts}, samples=samples)


def test_grid_size_cap():
    with pytest.raises(ValueError, match=r"^the grid has 1001000 points; at most 1000000 are allowed$"):
        SweepSpec.from_text({"phi0": "0:1:1000", "dphi0": "0:1:1001", **FIXED})


def test_spec_missing_axis_and_bad_seed():
    with pytest.raises(ValueError, match="sweep axes missing: l"):
        SweepSpec.from_text({"phi0": 0, "dphi0": 0, "x_d0": 0, "dx_d0": 0, "m0": 1, "m1": 1})
    with pytest.raises(ValueError, match=r"--seed must be an integer >= 0"):
        SweepSpec.from_text({"phi0": 0, "dphi0": 0, **FIXED}, samples=3, seed=-1)


@pytest.mark.parametrize("axis, value, match", [
    ("phi0", "1.6", r"--phi0: 1.6 is outside the allowed range -pi/2 < phi0 < pi/2 rad"),
    ("dphi0", "101", r"--dphi0: 101 is outside the allowed range \|dphi0\| <= 100 rad/s"),
    ("x_d0", "-2", r"--x-d0: -2 is outside the allowed range \|x_d0\| < track limit 1 m"),
    ("dx_d0", "150", r"--dx-d0: 150 is outside the allowed range \|dx_d0\| <= 100 m/s"),
    ("m1", "-0.3", r"--m1: -0.3 is outside the allowed range 0 < m1 <= 1000 kg"),
    ("l", "0.5,2000", r"--l: 2000 is outside the allowed range 0 < l <= 1000 m"),
])
def test_axis_ranges(axis, value, match):
    spec = SweepSpec.from_text({"phi0": 0.1, "dphi0": 0, **FIXED, axis: value})
    with pytest.raises(ValueError, match=match):
        spec.check(track_limit=1.0)


@pytest.mark.parametrize("kw, match", [
    ({"engine": "gpu"}, r"--engine must be one of fmu, reference"),
    ({"algorithm": "euler"}, r"--algorithm: unknown algorithm 'euler'; allowed: gauss-seidel, jacobi"),
    ({"stop": 0}, r"--stop must be a finite number > 0"),
    ({"step": float("nan")}, r"--step must be a finite number > 0"),
    ({"step": 2.0, "stop": 1.0}, r"--step \(2 s\) must not exceed --stop \(1 s\)"),
    ({"stop": 1.0, "step": 0.003}, r"--step 0.003 s does not divide --stop 1 s"),
    ({"track_limit": -1}, r"--track-limit must be a finite number > 0"),
    ({"band": 1.0}, r"--band must be in \(0, 1\)"),
    ({"tol": True}, r"--tol must be a finite number > 0"),
])
def test_settings_errors(kw, match):
    with pytest.raises(ValueError, match=match) as err:
        SweepSettings(**kw)
    assert "\n" not in str(err.value)


# ---- classification -----------------------------------------------------------------------------------
def _run(x_last, n=101, phi_spike=None, nan_at=None):
    t = np.linspace(0.0, 1.0, n)
    decay = np.exp(-5 * t)[:, None]
    x = decay * np.array([0.5, -0.2, 0.3, 0.1]) + (1 - decay) * np.asarray(x_last)
    if phi_spike is not None:
        x[phi_spike, 2] = 1.7
    if nan_at is not None:
        x[nan_at:] = np.nan
    u = -x @ np.array([1.0, 2.0, 30.0, 5.0])
    return t, x, u


def test_classify_ok_and_stabilised(designs):
    s = SweepSettings(stop=1.0, step=0.01, tol=0.05, track_limit=0.4)
    t, x, u = _run([0.01, 0, 0, 0])
    row = classify(t, x, u, designs["lqr"], s)
    assert row["status"] == "ok" and row["stabilised"] and row["message"] == ""
    assert row["peak_xd"] == 0.5 and row["exceeds_track"] and not row["left_box"]
    assert row["final_norm"] == pytest.approx(np.max(np.abs(x[-1])))
    assert math.isnan(row["t_diverged"]) and 0 < row["settle_phi"] <= 1.0
    t, x, u = _run([0.2, 0, 0, 0])
    row = classify(t, x, u, designs["lqr"], s)
    assert row["status"] == "ok" and not row["stabilised"] and math.isinf(row["settle_xd"])


def test_classify_fell_over_nonfinite_and_fmu_error(designs):
    s = SweepSettings(stop=1.0, step=0.01)
    t, x, u = _run([0, 0, 0, 0], phi_spike=40)
    x[41:, 0] = 50.0  # after the divergence: not counted in the peaks
    row = classify(t, x, u, designs["lqr"], s)
    assert row["status"] == "diverged" and row["t_diverged"] == t[40] and not row["stabilised"]
    assert row["message"] == "|phi| = 1.7 rad > pi/2 at t = 0.4 s" and row["left_box"]
    assert row["peak_phi"] == 1.7 and row["peak_xd"] < 1.0 and math.isinf(row["final_norm"])
    t, x, u = _run([0, 0, 0, 0], nan_at=60)
    row = classify(t, x, u, designs["lqr"], s, error="plant failed at t=0.59 s: fmi2DoStep returned fmi2Fatal")
    assert row["status"] == "diverged" and row["t_diverged"] == t[60]
    assert row["message"] == "non-finite state at t = 0.6 s; plant failed at t=0.59 s: fmi2DoStep returned fmi2Fatal"
    assert np.isfinite(row["peak_u"])
    t, x, u = _run([0, 0, 0, 0], n=30)
    row = classify(t, x, u, designs["lqr"], s, error="controller failed at t=0.29 s:\nline two")
    assert row["status"] == "fmu_error" and row["message"] == "controller failed at t=0.29 s: | line two"
    assert math.isnan(row["final_norm"]) and math.isnan(row["settle_phi"]) and not row["stabilised"]
    row = classify(np.empty(0), np.empty((0, 4)), np.empty(0), designs["lqr"], s, error="no data")
    assert row["status"] == "fmu_error" and math.isnan(row["peak_xd"])


def test_classify_in_box_flag(designs):
    s = SweepSettings(stop=1.0, step=0.01)
    t, x, u = _run([0, 0, 0, 0])
    flag = np.ones(len(t))
    assert not classify(t, x, u, designs["lqr"], s, in_box=flag)["left_box"]
    flag[10] = 0
    assert classify(t, x, u, designs["lqr"], s, in_box=flag)["left_box"]


# ---- the store ----------------------------------------------------------------------------------------
def _row(pid: int, **kw) -> dict:
    row = {n: 0.0 for n in COLUMN_NAMES}
    row.update(point_id=pid, controller="lqr", status="ok", stabilised=True, exceeds_track=False, left_box=False,
               message='he said "a, b"', phi0=0.1 + pid / 3, final_norm=math.inf, t_diverged=math.nan, V0=1e-300,
               code="0.1.0+0123456789abcdef")
    row.update(kw)
    return row


def test_row_round_trip_is_exact():
    row = _row(3, peak_u=-0.0, settle_xd=1 / 3)
    back = parse_row(format_row(row))
    assert back.keys() == row.keys()
    for k in row:
        v, w = row[k], back[k]
        assert (isinstance(v, float) and math.isnan(v) and math.isnan(w)) or (v == w and type(v) is type(w)), k
    assert math.copysign(1, back["peak_u"]) == -1
    with pytest.raises(ValueError, match="lacks the column"):
        format_row({"point_id": 1})


def test_store_append_reload_and_torn_lines(tmp_path):
    key = {"a": 1, "b": [1.5, None]}
    with Store(tmp_path, key, {"note": "x"}) as st:
        st.append([_row(0), _row(1)])
        st.append([_row(2, status="diverged")])
        with pytest.raises(ValueError, match=r"^another sweep is running in .* \(it holds \.sweep\.lock\)$"):
            Store(tmp_path, key)
    with Store(tmp_path, key) as again:
        assert sorted(again.rows) == [0, 1, 2] and again.rows[2]["status"] == "diverged" and again.dropped == 0
    journal = tmp_path / JOURNAL_FILE
    text = journal.read_text()
    lines = text.splitlines(keepends=True)
    bad = lines[2].replace(",ok,", ",no,", 1)  # a damaged middle line: its checksum fails
    assert bad != lines[2]
    journal.write_text(lines[0] + lines[1] + bad + lines[3] + lines[3][:20])  # plus a duplicate, torn
    with Store(tmp_path, key) as loaded:
        assert sorted(loaded.rows) == [0, 2] and loaded.dropped == 2
        assert journal.read_text() == lines[0] + lines[1] + lines[3]  # rewritten without the bad lines
        loaded.append([_row(1)])
        files = loaded.write_tables()
    t = read_results(files["csv"])
    assert list(t["point_id"]) == [0, 1, 2] and t["message"][0] == 'he said "a, b"'


def test_unknown_status_with_a_valid_checksum_is_recomputed(tmp_path):
    """A journal line whose checksum holds but whose status is not one of STATUSES is dropped like a torn
    line (its point is computed again), instead of crashing after the tables are written."""
    from ipoc_cosim.sweep.store import _checked, _csv_line, format_row

    key = {"a": 1}
    with Store(tmp_path, key) as st:
        st.append([_row(0), _row(1)])
    journal = tmp_path / JOURNAL_FILE
    with journal.open("a") as f:
        f.write(_checked(_csv_line(format_row(_row(2, status="bogus_status")))))
    with Store(tmp_path, key) as loaded:
        assert sorted(loaded.rows) == [0, 1] and loaded.dropped == 1
        assert "bogus_status" not in journal.read_text()


def test_store_settings_mismatch_and_foreign_files(tmp_path):
    Store(tmp_path, {"settings": {"stop": 1.0, "tol": 0.1}, "spec": {"n": 3}}).close()
    with pytest.raises(ValueError, match=r"different settings \(settings\.stop, spec\.n\); rerun with --fresh"):
        Store(tmp_path, {"settings": {"stop": 2.0, "tol": 0.1}, "spec": {"n": 4}})
    with Store(tmp_path, {"settings": {"stop": 2.0}}, fresh=True) as fresh:
        assert fresh.rows == {}
    (tmp_path / JOURNAL_FILE).write_text("not,a,journal\n")
    with pytest.raises(ValueError, match="does not hold this program's result columns"):
        Store(tmp_path, {"settings": {"stop": 2.0}})
    other = tmp_path / "other"
    other.mkdir()
    (other / JOURNAL_FILE).write_text("x\n")
    with pytest.raises(ValueError, match="exists without sweep_settings.json"):
        Store(other, {})


def test_parquet_matches_csv(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    st = Store(tmp_path, {"k": 1})
    st.append([_row(i, peak_xd=i * 0.1, stabilised=bool(i % 2)) for i in range(4)])
    files = st.write_tables()
    table = pq.read_table(files["parquet"]).to_pydict()
    csv_cols = read_results(files["csv"])
    assert list(table) == list(COLUMN_NAMES)
    assert table["peak_xd"] == list(csv_cols["peak_xd"]) and table["stabilised"] == [False, True, False, True]
    assert table["controller"] == ["lqr"] * 4


def test_parquet_holds_the_settings(tmp_path):
    """The Parquet table carries sweep_settings.json in its schema metadata, also after a resume."""
    pytest.importorskip("pyarrow.parquet")
    from ipoc_cosim.sweep.store import RESULTS_PARQUET, SETTINGS_FILE, read_parquet_settings

    key = {"spec": {"mode": "grid", "n": 3}, "settings": {"stop": 1.5, "tol": 0.05}}
    with Store(tmp_path, key, {"note": "first run"}) as st:
        st.append([_row(0)])
        files = st.write_tables()
    saved = json.loads((tmp_path / SETTINGS_FILE).read_text())
    assert files["parquet"] == tmp_path / RESULTS_PARQUET
    back = read_parquet_settings(files["parquet"])
    assert back == saved and back["key"] == key and back["info"] == {"note": "first run"}
    with Store(tmp_path, key, {"note": "second run"}) as st:  # resumed: the saved settings stay
        st.append([_row(1)])
        assert read_parquet_settings(st.write_tables()["parquet"]) == saved
    bare = tmp_path / "bare.parquet"
    write_parquet(bare, [_row(0)])
    with pytest.raises(ValueError, match="holds no sweep settings"):
        read_parquet_settings(bare)


def test_append_completes_before_a_ctrl_c(tmp_path, monkeypatch):
    """A Ctrl-C during a journal append is raised after it: the journal and the rows in memory agree."""
    import os
    import signal

    from ipoc_cosim.sweep import store as store_mod

    real_fsync = os.fsync

    def fsync_then_ctrl_c(fd):
        os.kill(os.getpid(), signal.SIGINT)  # arrives in the middle of the append
        real_fsync(fd)

    with Store(tmp_path, {"k": 1}) as st:
        st.append([_row(0)])
        monkeypatch.setattr(store_mod.os, "fsync", fsync_then_ctrl_c)
        with pytest.raises(KeyboardInterrupt):
            st.append([_row(1), _row(2)])
        monkeypatch.setattr(store_mod.os, "fsync", real_fsync)
        assert sorted(st.rows) == [0, 1, 2]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with Store(tmp_path, {"k": 1}) as again:
        assert sorted(again.rows) == [0, 1, 2] and again.dropped == 0


# ---- CLI pieces ---------------------------------------------------------------------------------------
def _sweep_parser():
    import argparse

    from ipoc_cosim.cli.cmd_sweep import add_parser

    sub = argparse.ArgumentParser(prog="ipoc-cosim").add_subparsers(dest="command")
    return add_parser(sub)


def test_batch_size_help_comes_from_the_constants(monkeypatch):
    from ipoc_cosim.cli import cmd_sweep as command
    from ipoc_cosim.sweep import runner
    from ipoc_cosim.sweep.spec import BATCHES_PER_WORKER, MAX_AUTO_BATCH

    assert runner.BATCHES_PER_WORKER == BATCHES_PER_WORKER == 16 and runner.MAX_AUTO_BATCH == MAX_AUTO_BATCH
    text = " ".join(_sweep_parser().format_help().split())
    assert f"about {BATCHES_PER_WORKER} batches per worker, <= {MAX_AUTO_BATCH}" in text
    monkeypatch.setattr(command, "BATCHES_PER_WORKER", 5)
    monkeypatch.setattr(command, "MAX_AUTO_BATCH", 9)
    assert "about 5 batches per worker, <= 9" in " ".join(_sweep_parser().format_help().split())
    # and the automatic size follows the same constant
    assert runner.auto_batch_size(BATCHES_PER_WORKER * 2 * 3, 2) == 3


def test_random_sample_takes_the_default_ranges():
    """--random without explicit axes: the default grid's ranges without their N; given axes are kept."""
    from ipoc_cosim.cli.cmd_sweep import DEFAULT_AXES, _axis_text

    p = _sweep_parser()
    args = p.parse_args(["--random", "5"])
    assert {a: _axis_text(args, a) for a in DEFAULT_AXES} == {"phi0": "-pi/3:pi/3", "dphi0": "-6:6", "x_d0": "0",
                                                             "dx_d0": "0"}
    spec = SweepSpec.from_text({**{a: _axis_text(args, a) for a in DEFAULT_AXES}, "m0": 1.5, "m1": 0.3, "l": 0.3},
                               samples=5)
    assert spec.axes["phi0"].uniform and (spec.axes["phi0"].low, spec.axes["phi0"].high) == (-math.pi / 3, math.pi / 3)
    args = p.parse_args(["--random", "5", "--dphi0=-1:1"])
    assert _axis_text(args, "dphi0") == "-1:1" and _axis_text(args, "phi0") == "-pi/3:pi/3"
    args = p.parse_args([])
    assert {a: _axis_text(args, a) for a in DEFAULT_AXES} == DEFAULT_AXES
    args = p.parse_args(["--random", "5", "--phi0", "0:1:3"])  # given explicitly: not rewritten (an error later)
    assert _axis_text(args, "phi0") == "0:1:3"


def test_default_workers_uses_the_affinity_mask(monkeypatch):
    import os

    from ipoc_cosim.sweep.runner import default_workers

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert default_workers() == 3
    monkeypatch.delattr(os, "sched_getaffinity")
    assert default_workers() == 64
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert default_workers() == 1


# ---- the certified region -----------------------------------------------------------------------------
def _boundary_points(Q: np.ndarray, c: float, n: int, seed: int = 0) -> np.ndarray:
    """n points on {x^T Q x = c} (x = sqrt(c) L^-T u with Q = L L^T, u uniform on the unit sphere)."""
    u = np.random.default_rng(seed).normal(size=(n, 4))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    L = np.linalg.cholesky(Q)
    return math.sqrt(c) * np.linalg.solve(L.T, u.T).T


@pytest.mark.parametrize("name", ["theorem1", "theorem2"])
def test_certified_region_is_the_largest_level_inside_the_box(designs, name):
    from ipoc_cosim.sweep.region import certified_region, ellipse_slice

    d = designs[name]
    Q, box = d.Q, d.box
    r = certified_region(d)
    assert r is not None and r.certified and r.c > 0
    bound = {"phi": box.phi_max, "dphi": box.dphi_max}
    index = {"phi": 2, "dphi": 3}
    # the maximiser of x_i over the set, built independently: x* = sqrt(c) Q^-1 e_i / sqrt(e_i^T Q^-1 e_i)
    for axis, i in index.items():
        z = np.linalg.solve(Q, np.eye(4)[i])
        x_star = math.sqrt(r.c) * z / math.sqrt(z[i])
        assert x_star @ Q @ x_star == pytest.approx(r.c, rel=1e-12)  # on the boundary
        peak = abs(x_star[i])
        assert peak == pytest.approx(getattr(r, f"{axis}_max"), rel=1e-12)
        if axis == r.binding:
            assert abs(peak - bound[axis]) <= 1e-9  # touches the box
        else:
            assert peak < bound[axis] - 1e-6
    # inside the box: random points of the boundary, and a slightly larger level is not
    pts = _boundary_points(Q, r.c, 20_000)
    assert np.max(np.abs(pts[:, 2])) <= box.phi_max + 1e-12 and np.max(np.abs(pts[:, 3])) <= box.dphi_max + 1e-12
    i = index[r.binding]
    z = np.linalg.solve(Q, np.eye(4)[i])
    bigger = math.sqrt(1.001 * r.c) * z / math.sqrt(z[i])
    assert not box.contains(bigger)
    # the drawn slice: on the level, inside the box, extents as reported
    e = ellipse_slice(Q, n=4001, level=r.c)
    assert np.allclose(np.einsum("ni,ij,nj->n", e, Q[2:4, 2:4], e), r.c, rtol=1e-12)
    assert np.all(box.contains(np.column_stack([np.zeros((len(e), 2)), e])))
    assert np.max(np.abs(e[:, 0])) == pytest.approx(r.slice_phi, rel=1e-5)
    assert np.max(np.abs(e[:, 1])) == pytest.approx(r.slice_dphi, rel=1e-5)
    assert r.slice_phi <= r.phi_max and r.slice_dphi <= r.dphi_max


def test_certified_region_lqr_paper_variant_and_errors(designs):
    import dataclasses

    from ipoc_cosim.params import Box
    from ipoc_cosim.sweep.region import certified_region, ellipse_slice, largest_level_in_box

    assert certified_region(designs["lqr"]) is None
    printed = dataclasses.replace(designs["theorem2"], variant="paper")
    r = certified_region(printed)
    assert r is not None and not r.certified
    # a diagonal Q by hand: {x_d^2 + dx_d^2 + 4 phi^2 + dphi^2 <= c} in |phi| <= 0.5, |dphi| <= 3 -> c* = 1 (phi binds)
    Q = np.diag([1.0, 1.0, 4.0, 1.0])
    assert largest_level_in_box(Q, Box(phi_max=0.5, dphi_max=3.0)) == (pytest.approx(1.0), "phi")
    assert largest_level_in_box(Q, Box(phi_max=1.0, dphi_max=0.5)) == (pytest.approx(0.25), "dphi")
    with pytest.raises(ValueError, match="not positive definite"):
        largest_level_in_box(np.diag([1.0, 1.0, -1.0, 1.0]), Box(phi_max=1.0, dphi_max=1.0))
    with pytest.raises(ValueError, match="not positive definite"):
        ellipse_slice(np.diag([1.0, 1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="level must be"):
        ellipse_slice(Q, level=0.0)


@pytest.mark.parametrize("name", ["theorem1", "theorem2"])
def test_starts_on_the_certified_slice_converge(designs, name):
    """The continuous reference loop (plant = design model) from points of the drawn slice's boundary
    (scaled by 0.99): stays in the box, V never increases, and converges."""
    from ipoc_cosim.reference import continuous
    from ipoc_cosim.sweep.region import certified_region, ellipse_slice

    d = designs[name]
    r = certified_region(d)
    starts = ellipse_slice(d.Q, n=9, level=r.c)[:4] * 0.99  # half the ellipse (the loop is odd-symmetric)
    for phi0, dphi0 in starts:
        x0 = np.array([0.0, 0.0, phi0, dphi0])
        traj = continuous(d.params, d, x0, 20.0, dt_out=0.01)
        V = np.einsum("ni,ij,nj->n", traj.x, d.Q, traj.x)
        assert V[0] == pytest.approx(0.99 ** 2 * r.c, rel=1e-9)
        assert np.all(d.box.contains(traj.x)), (phi0, dphi0)
        assert np.max(np.diff(V)) <= 1e-9 * V[0], (phi0, dphi0)
        assert np.max(np.abs(traj.x[-1])) < 1e-3 and V[-1] < 1e-6 * V[0], (phi0, dphi0)


def test_certified_lines_count_only_nominal_starts_inside(designs):
    from ipoc_cosim.cli.cmd_sweep import certified_lines
    from ipoc_cosim.sweep.region import certified_region

    d = designs["theorem2"]
    c = certified_region(d).c
    p = d.params
    rows = [
        {"controller": "theorem2", "m0": p.m0, "m1": p.m1, "l": p.l, "V0": 0.5 * c, "stabilised": True},
        {"controller": "theorem2", "m0": p.m0, "m1": p.m1, "l": p.l, "V0": 0.9 * c, "stabilised": False},
        {"controller": "theorem2", "m0": p.m0, "m1": p.m1, "l": p.l, "V0": 2.0 * c, "stabilised": True},  # outside
        {"controller": "theorem2", "m0": 2.0, "m1": p.m1, "l": p.l, "V0": 0.1 * c, "stabilised": True},   # mismatch
        {"controller": "lqr", "m0": p.m0, "m1": p.m1, "l": p.l, "V0": 0.0, "stabilised": True},
    ]
    lines = certified_lines({"theorem2": d, "lqr": designs["lqr"]}, rows)
    assert len(lines) == 2 and "theorem2" in lines[0]          # LQR has no certified region
    assert lines[0].endswith("2 start(s) inside, 1 stabilised")
    assert c < 1.0 and lines[1].endswith("3 start(s) inside, 2 stabilised")   # the design ellipsoid x'Qx <= 1
    assert f"c* = {c:.4g}" in lines[0]


# ---- quiet distributed loggers, from several threads ------------------------------------------------------
def test_quiet_distributed_blocks_in_threads_restore_the_levels_from_before_the_first():
    """Two sweeps' quiet blocks overlap and end in the other order: while either is active the loggers are
    at the highest level asked for; afterwards at their levels from before (a logger made meanwhile at
    NOTSET)."""
    import logging
    import threading

    from ipoc_cosim._compat.distributed import quiet_distributed

    client, core = logging.getLogger("distributed.client"), logging.getLogger("distributed.core")
    client.setLevel(logging.INFO)
    core.setLevel(logging.NOTSET)
    a_in, b_in, a_may_leave, b_left = (threading.Event() for _ in range(4))

    def a() -> None:
        with quiet_distributed(True, logging.ERROR):
            a_in.set()
            a_may_leave.wait(10)

    def b() -> None:
        a_in.wait(10)
        with quiet_distributed(True, logging.CRITICAL):
            b_in.set()
            assert client.level == logging.CRITICAL
        b_left.set()

    ta, tb = threading.Thread(target=a), threading.Thread(target=b)
    ta.start(), tb.start()
    assert b_in.wait(10) and b_left.wait(10)
    assert client.level == logging.ERROR == core.level  # A still active
    late = logging.getLogger("distributed.made_meanwhile_by_a_test")
    late.setLevel(logging.ERROR)
    a_may_leave.set()
    ta.join(10), tb.join(10)
    assert (client.level, core.level, late.level) == (logging.INFO, logging.NOTSET, logging.NOTSET)
    with quiet_distributed(False):
        assert client.level == logging.INFO


def test_a_ctrl_c_raised_as_a_batch_is_stored_counts_that_batch_as_saved_by_this_run(designs, tmp_path, monkeypatch):
    """store.append defers a Ctrl-C until the journal and its rows agree, then raises it: the batch it just
    stored is saved, and the report (and the interrupted line) must count it as computed by this run."""
    from ipoc_cosim.sweep import SweepInterrupted, run_sweep
    from ipoc_cosim.sweep.store import Store

    original, calls = Store.append, []

    def append_then_interrupt(self, rows):
        original(self, rows)
        calls.append(len(rows))
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(Store, "append", append_then_interrupt)
    spec = SweepSpec.from_text({"phi0": "-0.5:0.5:3", "dphi0": 0, "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3})
    with pytest.raises(SweepInterrupted) as info:
        run_sweep(spec, {"lqr": designs["lqr"]}, tmp_path, settings=SweepSettings(engine="reference", stop=0.1),
                  serial=True, batch_size=1, progress=False, figure=False)
    report = info.value.report
    journal = (tmp_path / JOURNAL_FILE).read_text().splitlines()[1:]
    assert calls == [1, 1] and len(journal) == len(report.rows) == report.computed == 2
    assert "2 of 3 point(s) saved (2 by this run)" in str(info.value)
