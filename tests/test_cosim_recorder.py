"""Tests of ipoc_cosim.cosim.recorder: row buffers, CosimResult, atomic CSV/npz files."""

from __future__ import annotations

import ctypes
import os

import numpy as np
import pytest

from ipoc_cosim.cosim import (
    CosimResult,
    atomic_write,
    read_csv,
    read_npz,
    write_csv,
    write_npz,
)
from ipoc_cosim.atomic import atomic_write_text
from ipoc_cosim.cosim.recorder import Recorder


def structured(names, rows) -> np.ndarray:
    data = np.empty(len(rows), dtype=[(n, np.float64) for n in names])
    for j, name in enumerate(names):
        data[name] = [row[j] for row in rows]
    return data


def make_result(data, **kw) -> CosimResult:
    fields = {"status": "completed", "message": None, "steps": len(data) - 1, "wall_time": 0.25, "step": 0.1,
              "algorithm": "gauss-seidel", "start_time": 0.0, "stop_time": 0.1 * (len(data) - 1)}
    fields.update(kw)
    return CosimResult(data=data, **fields)


# ----------------------------------------------------------------------------------
# Recorder


def test_recorder_copies_buffers_and_picks_columns():
    real = (ctypes.c_double * 4)()
    ints = (ctypes.c_int * 2)()
    columns = [("a.x", "R", 2), ("a.n", "I", 1), ("b.y", "R", 1), ("b.flag", "I", 0)]
    rec = Recorder(5, real, ints, columns)
    for k in range(3):
        real[0], real[1], real[2], real[3] = 0.5 * k, 10.0 + k, -1.0 * k, 99.0
        ints[0], ints[1] = k % 2, 7 * k
        rec.append()
    assert rec.rows == 3 and rec.last_time() == 1.0
    data = rec.finish()
    assert data.dtype.names == ("time", "a.x", "a.n", "b.y", "b.flag")
    assert all(data.dtype[n] == np.float64 for n in data.dtype.names)
    np.testing.assert_array_equal(data["time"], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(data["a.x"], [0.0, -1.0, -2.0])
    np.testing.assert_array_equal(data["a.n"], [0.0, 7.0, 14.0])
    np.testing.assert_array_equal(data["b.y"], [10.0, 11.0, 12.0])
    np.testing.assert_array_equal(data["b.flag"], [0.0, 1.0, 0.0])


def test_recorder_without_int_values_and_capacity():
    real = (ctypes.c_double * 2)(0.0, 3.0)
    rec = Recorder(1, real, (ctypes.c_int * 1)(), [("a.x", "R", 1)])
    assert np.isnan(rec.last_time())
    rec.append()
    with pytest.raises(IndexError):
        rec.append()
    np.testing.assert_array_equal(rec.finish()["a.x"], [3.0])


def test_recorder_rows_are_snapshots():
    real = (ctypes.c_double * 2)()
    rec = Recorder(3, real, (ctypes.c_int * 1)(), [("a.x", "R", 1)])
    real[1] = 1.0
    rec.append()
    real[1] = 2.0
    assert rec.finish()["a.x"].tolist() == [1.0]


# ----------------------------------------------------------------------------------
# CSV


def test_csv_format_and_exact_round_trip(tmp_path):
    values = [0.1, 1.0 / 3.0, -2.5e-300, 12345678.901234567, np.pi]
    data = structured(["time", "p.x", 'q."odd",name'], [(v, -v, 2 * v) for v in values])
    path = write_csv(tmp_path / "a.csv", data)
    lines = path.read_text().splitlines()
    assert lines[0] == '"time","p.x","q.""odd"",name"'
    assert lines[1] == f"{0.1:.17g},{-0.1:.17g},{0.2:.17g}"
    back = read_csv(path)
    assert back.dtype.names == data.dtype.names
    np.testing.assert_array_equal(back, data)


def test_csv_without_rows_and_with_one_row(tmp_path):
    empty = structured(["time", "a.x"], [])
    write_csv(tmp_path / "e.csv", empty)
    assert (tmp_path / "e.csv").read_text() == '"time","a.x"\n'
    assert len(read_csv(tmp_path / "e.csv")) == 0
    one = structured(["time", "a.x"], [(0.0, 1.5)])
    write_csv(tmp_path / "o.csv", one)
    np.testing.assert_array_equal(read_csv(tmp_path / "o.csv"), one)


def test_csv_non_finite_values(tmp_path):
    data = structured(["time", "a.x"], [(0.0, np.nan), (1.0, np.inf), (2.0, -np.inf)])
    back = read_csv(write_csv(tmp_path / "n.csv", data))
    assert np.isnan(back["a.x"][0]) and back["a.x"][1] == np.inf and back["a.x"][2] == -np.inf


def test_csv_reader_takes_fmpy_booleans_and_quoted_numbers(tmp_path):
    path = tmp_path / "fmpy.csv"
    path.write_text('"time","c.in_box","p.x"\n0,True,"1.5"\n0.5,false,2\n\n1,TRUE,-3e-2\n', encoding="utf-8")
    back = read_csv(path)
    assert back.dtype.names == ("time", "c.in_box", "p.x")
    np.testing.assert_array_equal(back["c.in_box"], [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(back["p.x"], [1.5, 2.0, -0.03])


@pytest.mark.parametrize("text, message", [
    ('"time","a"\n0,1\n1\n', r"bad\.csv line 3: 1 field\(s\), the header has 2"),
    ('"time","a"\n0,1\n1,x\n', r"bad\.csv line 3, column 'a': not a number: 'x'"),
    ('"time","a","b"\n0,1\n1,2\n', r"bad\.csv: 2 field\(s\) per row, the header has 3"),
    ("", r"bad\.csv is not a result CSV \(the file is empty\)"),
])
def test_csv_reader_names_the_file_line_and_column_of_a_damaged_file(tmp_path, text, message):
    from ipoc_cosim.errors import InputError

    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError, match=message):
        read_csv(path)


def test_csv_reader_refuses_a_missing_or_binary_file_in_one_line(tmp_path):
    from ipoc_cosim.errors import InputError

    with pytest.raises(InputError, match="CSV file not found"):
        read_csv(tmp_path / "nope.csv")
    (tmp_path / "b.csv").write_bytes(b"\xff\xfe\x00time\n")
    with pytest.raises(InputError, match="not a readable CSV text file"):
        read_csv(tmp_path / "b.csv")


# ----------------------------------------------------------------------------------
# npz and CosimResult


def test_npz_round_trip_keeps_metadata(tmp_path):
    data = structured(["time", "a.x"], [(0.0, 1.0), (0.1, 2.0)])
    path = write_npz(tmp_path / "r.npz", data, {"status": "stopped", "message": None, "step": 0.1, "algorithm": "jacobi"})
    back, meta = read_npz(path)
    np.testing.assert_array_equal(back, data)
    assert meta == {"status": "stopped", "message": "", "step": 0.1, "algorithm": "jacobi"}


def test_result_columns_indexing_and_files(tmp_path):
    data = structured(["time", "a.x", "b.y"], [(0.0, 1.0, 2.0), (0.1, 3.0, 4.0)])
    result = make_result(data, status="stopped", message="a failed at t=0.1 s: boom")
    assert result.columns == ("time", "a.x", "b.y") and len(result) == 2
    np.testing.assert_array_equal(result["b.y"], [2.0, 4.0])
    np.testing.assert_array_equal(result.time, [0.0, 0.1])
    with pytest.raises(KeyError, match="available: time, a.x, b.y"):
        result["c.z"]
    back = CosimResult.from_npz(result.to_npz(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.data, data)
    assert back.metadata() == result.metadata()
    np.testing.assert_array_equal(read_csv(result.to_csv(tmp_path / "r.csv")), data)
    assert CosimResult.from_npz(make_result(data).to_npz(tmp_path / "ok.npz")).message is None


# ----------------------------------------------------------------------------------
# atomic writes


def test_atomic_write_replaces_and_leaves_no_temp_file(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")
    inode_before = os.stat(target).st_ino
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert os.listdir(tmp_path) == ["f.txt"]
    assert os.stat(target).st_ino != inode_before  # replaced, not rewritten in place


def test_atomic_write_failure_keeps_the_old_file(tmp_path):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")

    def broken(handle):
        handle.write(b"partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["f.bin"]


def test_atomic_write_creates_missing_folders(tmp_path):
    target = tmp_path / "a" / "b" / "c.csv"
    write_csv(target, structured(["time"], [(0.0,)]))
    assert target.read_text() == '"time"\n0\n'
