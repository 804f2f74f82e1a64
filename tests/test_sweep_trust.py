"""Issue 16, the sweep's part that needs no Dask cluster: ``--fresh`` keeps the previous sweep until the
new one completes (byte for byte), SIGTERM ends a sweep with 143, a failed scheduler connection writes no
table and names a scheduler file once, points an earlier run stored as failed because of their worker
are computed again, the worker check names missing or different packages, a task failing on an import
hands its worker back without a row, and the client keeps its rows as columns (bounded memory)."""
from __future__ import annotations

import csv
import io
import json
import os
import pickle
import signal
import socket
import threading
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.cli import main
from ipoc_cosim.sweep import probe
from ipoc_cosim.sweep.fingerprint import code_fingerprint
from ipoc_cosim.version import package_version
from ipoc_cosim.sweep.store import (COLUMN_NAMES, JOURNAL_FILE, PREVIOUS, RESULTS_CSV, RESULTS_PARQUET, SETTINGS_FILE,
                                    Store, format_row)

BASE = ["sweep", "--engine", "reference", "--controllers", "lqr", "--dphi0", "0", "--stop", "0.1", "--serial",
        "--quiet", "--no-figure"]


def _main(argv, capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")}


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed once the block ends: nothing listens there


# ---- --fresh ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_fresh_keeps_the_previous_sweep_until_the_new_one_completes(tmp_path, capsys):
    out = tmp_path / "sw"
    old_args = BASE + ["--phi0", "0.1,0.2,0.3", "--out", str(out)]
    assert _main(old_args, capsys)[0] == 0
    old = _files(out)
    assert {SETTINGS_FILE, JOURNAL_FILE, RESULTS_CSV} <= set(old)
    new_args = BASE + ["--phi0=-0.4:0.4:5", "--fresh", "--out", str(out)]
    # 1. the new sweep fails before storing a point (no scheduler there): the old one is back, byte for byte
    code, _, err = _main([a for a in new_args if a != "--serial"] + ["--scheduler", f"127.0.0.1:{_closed_port()}",
                                                                     "--timeout", "1"], capsys)
    assert code == 1 and err.count("\n") == 1 and "cannot connect to the Dask scheduler tcp://127.0.0.1:" in err
    assert _files(out) == old
    # 2. the new sweep stops after 2 of its 5 points: the old files wait beside it as *.previous
    code, out_text, _ = _main(new_args + ["--limit", "2"], capsys)
    assert code == 0 and "2 point(s) computed, 0 already done, 3 remaining of 5" in out_text
    assert f"kept as *{PREVIOUS} until this one completes" in out_text
    now = _files(out)
    assert {name[:-len(PREVIOUS)]: data for name, data in now.items() if name.endswith(PREVIOUS)} == old
    assert len(now[JOURNAL_FILE].decode().splitlines()) == 1 + 2
    # 3. --fresh again while the set-aside sweep waits: the unfinished one goes, the previous one stays
    code, out_text, _ = _main(new_args + ["--limit", "1"], capsys)
    assert code == 0 and "1 point(s) computed, 0 already done" in out_text
    assert {n[:-len(PREVIOUS)]: d for n, d in _files(out).items() if n.endswith(PREVIOUS)} == old
    # 4. the new sweep completes (resumed without --fresh): the previous files are gone
    code, out_text, _ = _main([a for a in new_args if a != "--fresh"], capsys)
    assert code == 0 and "4 point(s) computed, 1 already done, 0 remaining of 5" in out_text
    assert not [n for n in _files(out) if n.endswith(PREVIOUS)]


def test_a_failed_connection_leaves_no_table_and_names_a_scheduler_file_once(tmp_path, capsys):
    stale = tmp_path / "stale.json"
    stale.write_text(json.dumps({"address": f"tcp://127.0.0.1:{_closed_port()}"}))
    out = tmp_path / "sw"
    argv = [a for a in BASE if a != "--serial"] + ["--phi0", "0.1", "--out", str(out), "--timeout", "1"]
    code, _, err = _main(argv + ["--scheduler", str(stale)], capsys)
    assert code == 1, err
    assert err == f"ipoc-cosim sweep: error: cannot connect to the Dask scheduler in {stale} within 1 s (OSError)\n"
    assert not (out / RESULTS_CSV).exists() and not (out / RESULTS_PARQUET).exists()


# ---- SIGTERM ------------------------------------------------------------------------------------------
def test_sigterm_ends_a_sweep_with_143_and_keeps_its_points(tmp_path, capsys):
    """SIGTERM (a job scheduler, ``timeout``) to a serial sweep run through main(): exit 143 as
    docs/errors.md says, one line, every finished point stored."""
    out = tmp_path / "sw"
    journal = out / JOURNAL_FILE

    done = threading.Event()

    def term_once_journaled() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not done.is_set():
            if journal.is_file() and len(journal.read_text().splitlines()) >= 3:
                os.kill(os.getpid(), signal.SIGTERM)  # main() is still running: its handler takes it
                return
            time.sleep(0.01)

    killer = threading.Thread(target=term_once_journaled)
    killer.start()
    try:
        code, _, err = _main(BASE + ["--phi0=-1:1:400", "--stop", "1", "--batch-size", "1", "--out", str(out)],
                             capsys)
    finally:
        done.set()
        killer.join()
    assert code == 143, err
    line, = err.strip().splitlines()
    saved = len(journal.read_text().splitlines()) - 1
    assert line == (f"ipoc-cosim sweep: terminated (SIGTERM): {saved} of 400 point(s) saved ({saved} by this run) "
                    f"in {out}; rerun the same command to continue")
    assert 2 <= saved < 400


# ---- worker faults are no results ---------------------------------------------------------------------
def _checked_line(fields: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow(fields)
    body = buf.getvalue()
    return f"{body},{zlib.crc32(body.encode()):08x}\n"


def test_points_failed_by_their_worker_are_computed_again(tmp_path, capsys):
    """A journal of an earlier version holds points stored as fmu_error because the worker could not
    import fmpy (issue 16: a rerun said "already done"): they are computed again, the others kept."""
    out = tmp_path / "sw"
    argv = BASE + ["--phi0=-0.3:0.3:4", "--out", str(out)]
    assert _main(argv, capsys)[0] == 0
    journal = out / JOURNAL_FILE
    lines = journal.read_text().splitlines(keepends=True)
    good = {int(line.split(",", 1)[0]): line for line in lines[1:]}
    rewritten = [lines[0]]
    for pid, line in sorted(good.items()):
        if pid in (1, 2):
            row = dict(zip(COLUMN_NAMES, next(csv.reader([line.rsplit(",", 1)[0]]))))
            row.update(status="fmu_error", stabilised="False", message="batch: ModuleNotFoundError: No module "
                       "named 'fmpy' (failed 3 time(s))")
            line = _checked_line([row[c] for c in COLUMN_NAMES])
        rewritten.append(line)
    journal.write_text("".join(rewritten))
    code, out_text, _ = _main(argv, capsys)
    assert code == 0
    assert "2 point(s) computed, 2 already done, 0 remaining of 4" in out_text
    assert "2 point(s) stored as failed because of their worker" in out_text
    after = journal.read_text().splitlines(keepends=True)
    assert sorted(after[1:]) == sorted(good.values())  # the same rows as the first run, each once


def test_the_worker_check_names_missing_and_different_packages():
    fp, version = code_fingerprint(), package_version()
    here = probe.environment()
    assert set(here) == {"python", *probe.PACKAGES} and not any(v.startswith("cannot") for v in here.values())
    assert probe.check_worker(fp, version, here) is None
    assert probe.check_worker(fp, version, {**here, "numpy": "0.0.1"}) == (
        f"numpy {here['numpy']}, this sweep needs numpy 0.0.1")
    why = probe.check_worker(fp, version, {"no_such_package_xyz": "1.0"})
    assert why.startswith("no_such_package_xyz: cannot import (ModuleNotFoundError: No module named")
    assert probe.check_worker("0+0", version, here).startswith(f"runs ipoc_cosim code {fp}, this sweep needs 0+0")


class _Unloadable:
    """Pickles as a call to a module that does not exist: what a worker without a package meets."""

    def __reduce__(self):
        return (__import__, ("no_such_module_on_this_worker",))


def test_a_batch_failing_on_an_import_hands_its_worker_back():
    payload = pickle.dumps(_Unloadable())
    kind, where, why = probe.run_task(code_fingerprint(), package_version(), None, payload, None, None)
    assert (kind, where) == ("refused", "this process")
    assert why == ("cannot import what the sweep needs (ModuleNotFoundError: No module named "
                   "'no_such_module_on_this_worker')")



@pytest.mark.parametrize("exc", [ModuleNotFoundError("No module named 'x'"), RuntimeError("a\n\n b "), KeyError(),
                                 ValueError("")])
def test_the_probe_writes_an_error_as_errors_one_line_does(exc):
    # probe.py runs where ipoc_cosim cannot be imported, so it keeps its own copy of one_line(typed=True)
    from ipoc_cosim.errors import one_line

    assert probe._one_line(exc) == one_line(exc, typed=True)
    assert one_line(RuntimeError("a\n\n b "), typed=True) == "RuntimeError: a | b"
    assert one_line(ValueError(""), typed=True) == "ValueError"

# ---- client memory ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_store_keeps_rows_as_columns(tmp_path):
    """6,000 rows appended in batches cost the client < 400 bytes a row (a dict per row: ~2 kB); the
    table written from them is the rows in point-id order."""
    template = {c: 0.0 for c in COLUMN_NAMES}
    template.update(controller="theorem2", status="ok", stabilised=True, exceeds_track=False, left_box=False,
                    message="", code=code_fingerprint())
    n = 6_000
    with Store(tmp_path, {"k": 1}) as store:
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for start in range(0, n, 500):
            batch = [{**template, "point_id": n - 1 - i, "phi0": float(i) / n, "V0": float(i)}
                     for i in range(start, start + 500)]
            store.append(batch)
        del batch
        per_row = (tracemalloc.get_traced_memory()[0] - before) / n
        tracemalloc.stop()
        assert per_row < 400, per_row
        rows = store.sorted_rows()
        assert len(rows) == n and rows[0]["point_id"] == 0 and rows[-1]["point_id"] == n - 1
        assert rows[5] == {**template, "point_id": 5, "phi0": float(n - 6) / n, "V0": float(n - 6)}
        table = rows.columns()
        assert np.array_equal(table["point_id"], np.arange(n)) and table["V0"][0] == n - 1
        files = store.write_tables()
    with (tmp_path / RESULTS_CSV).open(newline="") as f:
        lines = list(csv.reader(f))
    assert tuple(lines[0]) == COLUMN_NAMES and len(lines) == n + 1
    assert lines[1 + 7] == format_row(rows[7])
    with Store(tmp_path, {"k": 1}) as again:  # the journal reads back to the same rows
        assert len(again.rows) == n and again.rows[123] == rows[123]
    assert set(files) >= {"csv"}


# ---- the docs say what the code does ------------------------------------------------------------------
def test_the_docs_name_the_checked_packages_and_the_constants():
    from ipoc_cosim._compat import pythonfmu as pythonfmu_leak
    from ipoc_cosim.sweep import runner, vetting

    root = Path(__file__).resolve().parent.parent
    sweeps = (root / "docs" / "sweeps.md").read_text(encoding="utf-8")
    security = (root / "docs" / "security.md").read_text(encoding="utf-8")
    listed = "numpy, scipy, fmpy, pythonfmu and cloudpickle"
    assert ", ".join(probe.PACKAGES[:-1]) + " and " + probe.PACKAGES[-1] == listed
    assert listed in sweeps and listed in security
    assert f"at most {runner.MAX_LOSSES} times" in sweeps and f"at most {runner.MAX_LOSSES} times" in security
    assert f"at most {pythonfmu_leak.POOL_SIZE} per worker" in sweeps
    assert f"polled every {vetting.POLL:g} s" in sweeps
    headings = [line for line in security.splitlines() if line.startswith("## ")]
    assert headings[-1] == "## Dask workers"  # the last section of docs/security.md


# ---- a failed task: the worker's fault or the point's ---------------------------------------------------
class _Future:
    status, key = "error", "call-1"

    def __init__(self, exc: BaseException) -> None:
        self._exc = exc

    def exception(self, timeout=None):
        return self._exc


class _Client:
    status = "running"

    def __init__(self, erred_on: list[str]) -> None:
        self.erred_on = erred_on

    def run_on_scheduler(self, fn, *args):
        return self.erred_on


def _collect_one(designs, exc: BaseException, losses: int = 0):
    """dask_run._collect on one failed 3-point batch: (rows stored, resubmissions, notices, raised)."""
    from types import SimpleNamespace

    from ipoc_cosim.sweep import dask_run
    from ipoc_cosim.sweep.evaluate import Job
    from ipoc_cosim.sweep.spec import SweepSettings

    stored, again, lines = [], [], []
    job = Job("lqr", designs["lqr"], SweepSettings(engine="reference", stop=0.1))
    run = SimpleNamespace(ex=SimpleNamespace(say=lines.append, retries=2), report=SimpleNamespace(failed=0),
                          record=stored.extend, job_of=lambda pid: job,
                          point=lambda pid: np.array([0.1 * pid, 0, 0, 0, 1.5, 0.3, 0.3]))
    try:
        dask_run._collect(run, _Future(exc), 0, [3, 4, 5], losses, _Client(["tcp://10.0.0.7:4000"]),
                        SimpleNamespace(stuck=None), set(), lambda c, ids, n=0: again.append((ids, n)))
    except Exception as raised:  # noqa: BLE001
        return stored, again, lines, raised
    return stored, again, lines, None


def test_a_lost_worker_is_never_a_points_result(designs):
    """A batch whose workers died (KilledWorker) is submitted again, then the sweep stops with its points
    pending; nothing is stored either way."""
    from distributed.scheduler import KilledWorker

    from ipoc_cosim.errors import RunError
    from ipoc_cosim.sweep.runner import MAX_LOSSES

    from types import SimpleNamespace

    exc = KilledWorker("call-1", SimpleNamespace(address="tcp://10.0.0.7:4000"), 3)
    stored, again, lines, raised = _collect_one(designs, exc)
    assert (stored, again, raised) == ([], [([3, 4, 5], 1)], None)
    assert lines == ["point(s) 3, 4, 5 lost their worker (KilledWorker: 4 workers died running them, the last "
                     "tcp://10.0.0.7:4000); submitted again"]
    stored, again, lines, raised = _collect_one(designs, exc, losses=MAX_LOSSES - 1)
    assert stored == [] and again == [] and isinstance(raised, RunError)
    assert str(raised).startswith(f"point(s) 3, 4, 5 lost their Dask worker {MAX_LOSSES} time(s) (KilledWorker")
    assert str(raised).endswith("they are not stored: rerun the same command to try again")


def test_a_task_failing_outside_the_evaluation_names_its_worker(designs):
    stored, again, lines, raised = _collect_one(designs, ValueError("cannot unpickle the task"))
    assert raised is None and again == [] and [r["point_id"] for r in stored] == [3, 4, 5]
    assert {r["status"] for r in stored} == {"fmu_error"}
    assert stored[0]["message"] == ("worker tcp://10.0.0.7:4000, batch: ValueError: cannot unpickle the task "
                                    "(failed 3 time(s))")
