"""Sweep pieces without FMUs: axis parsing and validation, the sample, classification of synthetic runs,
the store's files (exact round trip, torn lines, settings mismatch), Parquet."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ipoc_cosim.sweep import AXES, COLUMN_NAMES, Store, SweepSettings, SweepSpec, classify, parse_axis
from ipoc_cosim.sweep.spec import parse_number
from ipoc_cosim.sweep.store import JOURNAL_FILE, format_row, parse_row, read_results

FIXED = {"x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3}


# ---- axes and the sample ------------------------------------------------------------------------------
@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("-pi/3", -math.pi / 3), ("2*pi/3", 2 * math.pi / 3),
                                         ("1e-3", 1e-3), ("+4 - 1", 3.0)])
def test_parse_number(text, value):
    assert parse_number(text, "--x") == value


@pytest.mark.parametrize("text", ["pi**2", "__import__('os')", "inf", "1/0", "", "x", "nan"])
def test_parse_number_rejects(text):
    with pytest.raises(ValueError, match=r"^--x: .* is not a number \(numbers, pi, \+ - \* / are allowed\)$"):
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
    ({"algorithm": "euler"}, r"--algorithm must be one of gauss-seidel, jacobi"),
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
               message='he said "a, b"', phi0=0.1 + pid / 3, final_norm=math.inf, t_diverged=math.nan, V0=1e-300)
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
