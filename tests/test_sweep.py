"""Sweeps through the FMUs: a 4x4 grid on a 2-worker local cluster equals the serial run, interrupted
sweeps (also by Ctrl-C, serially and on a cluster) resume, diverging points are recorded as such, the
reference engine agrees with the FMU engine, the workers ignore SIGINT, a busy Master outlives
clear_cache until its batch ends, the `sweep` subcommand. The FMUs are built once per session; horizons
are short (1-2 s) to keep this fast."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.sweep import (COLUMN_NAMES, NUMERIC_COLUMNS, SweepSettings, SweepSpec, local_cluster,
                              read_results, run_sweep)
from ipoc_cosim.cli.cmd_sweep import add_parser
from ipoc_cosim.sweep.evaluate import Job, cache_size, cached_master, fmu_key, run_batch
from ipoc_cosim.sweep.store import JOURNAL_FILE, SETTINGS_FILE

pytestmark = pytest.mark.slow  # builds the sweep FMUs, starts Dask clusters
pytest_plugins = ("fmu_fixtures",)  # built_fmus

GRID_4X4 = {"phi0": "-1:1:4", "dphi0": "-6:6:4", "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3}
STOP = 2.0


@pytest.fixture(scope="session")
def sweep_fmus(built_fmus) -> dict[str, bytes]:
    """Plant + the three paper controllers (the session's, tests/fmu_fixtures.py): key -> FMU bytes."""
    return {k: Path(p).read_bytes() for k, p in built_fmus.items()}


@pytest.fixture(scope="module")
def serial_4x4(tmp_path_factory, designs, sweep_fmus):
    """The 4x4 grid, three controllers, 2 s through the FMUs, serially."""
    spec = SweepSpec.from_text(GRID_4X4)
    return run_sweep(spec, designs, tmp_path_factory.mktemp("serial_4x4"), settings=SweepSettings(stop=STOP),
                     fmus=sweep_fmus, serial=True, progress=False)


@pytest.fixture(scope="module")
def client():
    """A 2-worker local cluster shared by the tests that pass ``client=``."""
    from distributed import Client

    with local_cluster(2) as cluster, Client(cluster) as c:
        yield c


def assert_tables_equal(a: dict, b: dict, cols=NUMERIC_COLUMNS) -> None:
    for c in cols:
        if a[c].dtype.kind == "f":
            assert np.array_equal(a[c], b[c], equal_nan=True), c
        else:
            assert np.array_equal(a[c], b[c]), c


# ---- serial vs cluster --------------------------------------------------------------------------------
def test_cluster_equals_serial(serial_4x4, designs, sweep_fmus, tmp_path):
    spec = SweepSpec.from_text(GRID_4X4)
    dask_run = run_sweep(spec, designs, tmp_path, settings=SweepSettings(stop=STOP), fmus=sweep_fmus, workers=2,
                         progress=False, figure=False)
    assert dask_run.executor == "dask" and dask_run.workers == 2 and dask_run.batches > 2
    assert dask_run.complete and dask_run.computed == 48 == serial_4x4.computed
    a, b = serial_4x4.table(), dask_run.table()
    assert list(a["point_id"]) == list(range(48))
    assert_tables_equal(a, b)
    assert list(a["status"]) == list(b["status"])
    # the grid holds every kind of outcome the comparison should cover
    assert {"ok", "diverged"} <= set(a["status"]) and a["stabilised"].any() and (~a["stabilised"]).any()
    # what was written is what was returned, exactly
    assert_tables_equal(read_results(tmp_path / "sweep_results.csv"), b, COLUMN_NAMES)


def test_sweeps_in_threads_of_one_process_give_their_serial_tables(serial_4x4, designs, sweep_fmus, client, tmp_path):
    """Three sweeps at once from three threads: two start their own local clusters (start-ups are taken one
    at a time), one uses the shared client; each table is its serial table, and the distributed loggers'
    levels are what they were before (the sweeps silence them while they run)."""
    import logging
    import threading

    serial = serial_4x4.table()
    logger = logging.getLogger("distributed.client")
    logger.setLevel(logging.INFO)
    names = {"theorem1": "local_a", "theorem2": "local_b", "lqr": "shared"}
    tables, errors = {}, {}

    def sweep(controller: str, label: str) -> None:
        how = {"client": client} if label == "shared" else {"workers": 1}
        try:
            tables[controller] = run_sweep(SweepSpec.from_text(GRID_4X4), {controller: designs[controller]},
                                           tmp_path / label, settings=SweepSettings(stop=STOP),
                                           fmus={"plant": sweep_fmus["plant"], controller: sweep_fmus[controller]},
                                           batch_size=2, progress=False, figure=False, **how).table()
        except BaseException as exc:  # noqa: BLE001 — reported by the assertion below
            errors[label] = exc

    threads = [threading.Thread(target=sweep, args=item) for item in names.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240)
    assert not any(t.is_alive() for t in threads), "a sweep thread hung"
    assert errors == {}
    for k, controller in enumerate(names):
        rows = slice(16 * k, 16 * (k + 1))  # the serial table holds the three controllers one after the other
        assert list(serial["controller"][rows]) == [controller] * 16
        got = tables[controller]
        for c in NUMERIC_COLUMNS:
            if c == "point_id":
                continue
            assert np.array_equal(got[c], serial[c][rows], equal_nan=got[c].dtype.kind == "f"), (controller, c)
        assert list(got["status"]) == list(serial["status"][rows])
    assert logger.level == logging.INFO


def test_serial_outputs(serial_4x4):
    files = serial_4x4.files
    assert {"settings", "journal", "csv", "figure"} <= set(files)
    assert files["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    t = serial_4x4.table()
    # point ids: controller-major, grid in AXES order (phi0 slowest)
    assert list(t["controller"][:16]) == ["theorem1"] * 16 and list(t["controller"][32:]) == ["lqr"] * 16
    assert list(t["phi0"][:4]) == [-1.0] * 4 and list(t["dphi0"][:4]) == list(np.linspace(-6, 6, 4))
    ok = t["status"] == "ok"
    assert np.all(np.isfinite(t["final_norm"][ok])) and np.all(np.isnan(t["t_diverged"][ok]))
    assert np.array_equal(t["stabilised"], ok & (t["final_norm"] <= 0.05))
    assert np.array_equal(t["exceeds_track"], t["peak_xd"] > 1.0)
    assert np.all(t["V0"] >= 0)


# ---- engines ------------------------------------------------------------------------------------------
def test_reference_engine_agrees_with_fmus(serial_4x4, designs, tmp_path):
    """Gauss–Seidel reference vs the FMUs: same status, stabilised and flags; peaks, final state and t_diverged
    within 1e-8 (absolute, relative for values above 1)."""
    spec = SweepSpec.from_text(GRID_4X4)
    ref = run_sweep(spec, designs, tmp_path, settings=SweepSettings(stop=STOP, engine="reference"), serial=True,
                    progress=False, figure=False)
    a, b = serial_4x4.table(), ref.table()
    assert list(a["status"]) == list(b["status"])
    for c in ("stabilised", "exceeds_track", "left_box"):
        assert np.array_equal(a[c], b[c]), c
    for c in ("peak_xd", "peak_u", "peak_phi", "peak_dphi", "final_norm", "t_diverged"):
        fa, fb = a[c], b[c]
        assert np.array_equal(np.isfinite(fa), np.isfinite(fb)), c
        fin = np.isfinite(fa)
        assert np.max(np.abs(fa[fin] - fb[fin]) / np.maximum(1.0, np.abs(fa[fin]))) <= 1e-8, c


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_batch_engine_agrees_with_the_fmu_engine(designs, sweep_fmus, algorithm, tmp_path):
    """The batch engine (all points of a chunk at once, numpy) against the FMU co-simulation on a random
    subset with plant mismatch: same status and flags, every number within 1e-9 (absolute, relative above
    1) per point, for all three controllers."""
    spec = SweepSpec.from_text({"phi0": "-1.4:1.4", "dphi0": "-8:8", "x_d0": "-0.2:0.2", "dx_d0": "-0.5:0.5",
                                "m0": "1.0:2.0", "m1": "0.2:0.5", "l": "0.2:0.6"}, samples=10, seed=7)
    kw = dict(fmus=sweep_fmus, serial=True, progress=False, figure=False)
    fmu = run_sweep(spec, designs, tmp_path / "fmu", settings=SweepSettings(stop=STOP, algorithm=algorithm), **kw)
    batch = run_sweep(spec, designs, tmp_path / "batch", settings=SweepSettings(stop=STOP, algorithm=algorithm,
                                                                               engine="batch"), **kw)
    a, b = fmu.table(), batch.table()
    assert batch.batches == 3  # one chunk per controller
    assert list(a["status"]) == list(b["status"]) and {"ok", "diverged"} <= set(a["status"])
    for c in ("stabilised", "exceeds_track", "left_box", "point_id"):
        assert np.array_equal(a[c], b[c]), c
    for c in ("peak_xd", "peak_u", "peak_phi", "peak_dphi", "final_norm", "t_diverged", "settle_xd", "settle_phi",
              "V0"):
        fa, fb = a[c], b[c]
        assert np.array_equal(np.isfinite(fa), np.isfinite(fb)), c
        fin = np.isfinite(fa)
        assert np.all(np.abs(fa[fin] - fb[fin]) <= 1e-9 * np.maximum(1.0, np.abs(fa[fin]))), c


def test_diverging_points_are_recorded(designs, sweep_fmus, tmp_path):
    """A mismatched plant (l = 1 m instead of 0.3) makes Theorem 2 blow up (an FMU stops the run on a
    non-finite value) and a heavy cart (m0 = 6 kg) makes LQR fall over (finite state, |phi| > pi/2):
    both are 'diverged', every other point still runs and is ok."""
    spec = SweepSpec.from_text({"phi0": "0.2,0.5", "dphi0": 0, "x_d0": 0, "dx_d0": 0, "m0": "1.5,6",
                                "m1": 0.3, "l": "0.3,1.0"})
    r = run_sweep(spec, {k: designs[k] for k in ("theorem2", "lqr")}, tmp_path, settings=SweepSettings(stop=STOP),
                  fmus=sweep_fmus, serial=True, progress=False, figure=False, batch_size=3)
    t = r.table()
    assert r.complete and len(t["status"]) == 16

    def row(ctrl, phi0, m0, l):
        k = np.nonzero((t["controller"] == ctrl) & (t["phi0"] == phi0) & (t["m0"] == m0) & (t["l"] == l))[0]
        assert len(k) == 1
        return {c: t[c][k[0]] for c in t}

    blown = row("theorem2", 0.5, 1.5, 1.0)
    assert blown["status"] == "diverged" and not blown["stabilised"] and blown["left_box"]
    assert 0 < blown["t_diverged"] < STOP and math.isinf(blown["final_norm"]) and math.isinf(blown["settle_phi"])
    assert " failed at t=" in blown["message"] and np.isfinite(blown["peak_u"])  # an FMU stopped the run
    fell = row("lqr", 0.5, 6.0, 0.3)
    assert fell["status"] == "diverged" and fell["message"].startswith("|phi| = ") and "failed" not in fell["message"]
    assert fell["peak_phi"] > math.pi / 2
    for ctrl in ("theorem2", "lqr"):
        for phi0 in (0.2, 0.5):
            assert row(ctrl, phi0, 1.5, 0.3)["status"] == "ok"
    assert set(t["status"]) <= {"ok", "diverged"}


# ---- resume -------------------------------------------------------------------------------------------
RESUME_GRID = {"phi0": "-0.6:0.6:3", "dphi0": "-2:2:3", "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, designs, sweep_fmus):
    spec = SweepSpec.from_text(RESUME_GRID)
    return run_sweep(spec, {"theorem2": designs["theorem2"]}, tmp_path_factory.mktemp("uninterrupted"),
                     settings=SweepSettings(stop=1.0), fmus=sweep_fmus, serial=True, progress=False, figure=False)


def _resume_args(designs, sweep_fmus):
    return dict(spec=SweepSpec.from_text(RESUME_GRID), designs={"theorem2": designs["theorem2"]},
                settings=SweepSettings(stop=1.0), fmus=sweep_fmus, progress=False, figure=False)


def test_resume_after_limit(uninterrupted, designs, sweep_fmus, tmp_path):
    kw = _resume_args(designs, sweep_fmus)
    first = run_sweep(out_dir=tmp_path, serial=True, limit=4, batch_size=2, **kw)
    assert (first.computed, first.skipped, first.remaining, first.complete) == (4, 0, 5, False)
    assert sorted(r["point_id"] for r in first.rows) == [0, 1, 2, 3]
    second = run_sweep(out_dir=tmp_path, serial=True, batch_size=2, **kw)
    assert (second.computed, second.skipped, second.remaining) == (5, 4, 0)
    assert_tables_equal(second.table(), uninterrupted.table(), COLUMN_NAMES)
    third = run_sweep(out_dir=tmp_path, serial=True, **kw)
    assert (third.computed, third.skipped) == (0, 9)
    assert_tables_equal(read_results(tmp_path / "sweep_results.csv"), uninterrupted.table(), COLUMN_NAMES)


def test_resume_after_exception_and_torn_journal(uninterrupted, designs, sweep_fmus, tmp_path):
    """Raising after two stored batches keeps them; a half-written last journal line (a crash during the
    write) is dropped on load and its point computed again."""
    kw = _resume_args(designs, sweep_fmus)

    class Stop(Exception):
        pass

    def stop_after_two(done, total):
        if done >= 4:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(out_dir=tmp_path, serial=True, batch_size=2, on_batch=stop_after_two, **kw)
    journal = tmp_path / JOURNAL_FILE
    lines = journal.read_text().splitlines(keepends=True)
    assert len(lines) == 1 + 4
    journal.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # torn last line
    again = run_sweep(out_dir=tmp_path, serial=True, batch_size=2, **kw)
    assert (again.skipped, again.computed, again.dropped) == (3, 6, 1)
    assert_tables_equal(again.table(), uninterrupted.table(), COLUMN_NAMES)
    assert len(journal.read_text().splitlines()) == 1 + 9


def test_resume_on_cluster_reuses_worker_masters(uninterrupted, designs, sweep_fmus, client, tmp_path):
    kw = _resume_args(designs, sweep_fmus)
    seen: list[dict] = []
    first = run_sweep(out_dir=tmp_path, client=client, limit=5, batch_size=1, **kw,
                      on_batch=lambda done, total: seen.append(client.run(cache_size)))
    assert (first.computed, first.remaining) == (5, 4)
    # a worker builds its one Master (plant + theorem2) lazily on its first batch and keeps reusing it
    assert len(seen) == 5 and all(set(s.values()) <= {0, 1} and len(s) == 2 for s in seen)
    assert sum(seen[-1].values()) >= 1
    assert set(client.run(cache_size).values()) == {0}  # closed at the end of the sweep
    # the rest through the scheduler's address, as `--scheduler tcp://host:8786` does
    second = run_sweep(out_dir=tmp_path, scheduler=client.scheduler.address, batch_size=1, **kw)
    assert (second.skipped, second.computed, second.executor, second.workers) == (5, 4, "dask", 2)
    assert_tables_equal(second.table(), uninterrupted.table(), COLUMN_NAMES)


def test_different_settings_refused_then_fresh(uninterrupted, designs, sweep_fmus, tmp_path):
    kw = _resume_args(designs, sweep_fmus)
    run_sweep(out_dir=tmp_path, serial=True, limit=2, **kw)
    kw["settings"] = SweepSettings(stop=1.0, tol=0.01)
    with pytest.raises(ValueError, match=r"different settings \(settings\.tol\).*--fresh") as err:
        run_sweep(out_dir=tmp_path, serial=True, **kw)
    assert "\n" not in str(err.value)
    kw["designs"] = {"lqr": designs["lqr"]}
    with pytest.raises(ValueError, match="controllers"):
        run_sweep(out_dir=tmp_path, serial=True, **kw)
    fresh = run_sweep(out_dir=tmp_path, serial=True, fresh=True, **kw)
    assert (fresh.skipped, fresh.computed) == (0, 9)
    assert set(fresh.table()["controller"]) == {"lqr"}


def test_ctrl_c_stores_what_finished_then_resumes(uninterrupted, designs, sweep_fmus, tmp_path):
    """A KeyboardInterrupt after two batches: SweepInterrupted (a KeyboardInterrupt) with the report, the
    tables written from the journal; the rerun completes to the uninterrupted table."""
    from ipoc_cosim.sweep import SweepInterrupted

    kw = _resume_args(designs, sweep_fmus)

    def ctrl_c(done, total):
        if done == 4:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as err:
        run_sweep(out_dir=tmp_path, serial=True, batch_size=2, on_batch=ctrl_c, **kw)
    assert isinstance(err.value, KeyboardInterrupt)
    report = err.value.report
    assert (report.computed, len(report.rows), report.remaining) == (4, 4, 5)
    assert str(err.value) == (f"interrupted: 4 of 9 point(s) saved (4 by this run) in {tmp_path}; "
                              "rerun the same command to continue")
    assert len(read_results(tmp_path / "sweep_results.csv")["point_id"]) == 4
    assert len((tmp_path / JOURNAL_FILE).read_text().splitlines()) == 1 + 4
    again = run_sweep(out_dir=tmp_path, serial=True, **kw)
    assert (again.skipped, again.computed) == (4, 5)
    assert_tables_equal(again.table(), uninterrupted.table(), COLUMN_NAMES)


def test_ctrl_c_on_a_cluster(uninterrupted, designs, sweep_fmus, client, tmp_path):
    """The same through Dask: the batches stored (also those finished but not yet collected) are in the
    journal, the cluster stays usable, the rerun completes."""
    from ipoc_cosim.sweep import SweepInterrupted

    kw = _resume_args(designs, sweep_fmus)
    fired = []

    def ctrl_c(done, total):
        if not fired:
            fired.append(done)
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as err:
        run_sweep(out_dir=tmp_path, client=client, batch_size=1, on_batch=ctrl_c, **kw)
    rows = err.value.report.rows
    assert 1 <= len(rows) <= 9 and fired == [1]   # 9: every point finished before the press was handled
    journal = tmp_path / JOURNAL_FILE
    assert len(journal.read_text().splitlines()) == 1 + len(rows)
    assert set(client.run(cache_size).values()) == {0}
    again = run_sweep(out_dir=tmp_path, client=client, batch_size=1, **kw)
    assert (again.skipped, again.computed) == (len(rows), 9 - len(rows))
    assert_tables_equal(again.table(), uninterrupted.table(), COLUMN_NAMES)


def test_interrupted_after_the_last_point_says_so(designs, tmp_path):
    from ipoc_cosim.sweep import SweepInterrupted

    spec = SweepSpec.from_text({**RESUME_GRID, "phi0": "0.1,0.2", "dphi0": 0})

    def ctrl_c(done, total):
        if done == total:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted, match=rf"^interrupted: all 2 point\(s\) are saved in {tmp_path}$"):
        run_sweep(spec, {"lqr": designs["lqr"]}, tmp_path, settings=SweepSettings(engine="reference", stop=0.1),
                  serial=True, progress=False, figure=False, on_batch=ctrl_c, batch_size=1)


def test_local_cluster_workers_ignore_sigint():
    """The workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group); this process's
    handler is back once the cluster is up."""
    import os
    import signal

    from distributed import Client

    before = signal.getsignal(signal.SIGINT)
    with local_cluster(1) as cluster, Client(cluster) as c:
        assert signal.getsignal(signal.SIGINT) is before
        (pid, handler), = c.run(lambda: (os.getpid(), signal.getsignal(signal.SIGINT))).values()
        assert handler == signal.SIG_IGN and pid != os.getpid()
        os.kill(pid, signal.SIGINT)
        assert c.submit(os.getpid, pure=False).result(timeout=60) == pid  # the same process still works


# ---- worker pieces ------------------------------------------------------------------------------------
def test_master_cache(designs, sweep_fmus):
    plant, ctrl = sweep_fmus["plant"], sweep_fmus["theorem1"]
    job = Job("theorem1", designs["theorem1"], SweepSettings(stop=0.5), fmu_key(plant), fmu_key(ctrl))
    m1 = cached_master(job, plant, ctrl)
    pts = np.array([[0.3, 0.0, 0.0, 0.0, 1.5, 0.3, 0.3], [-0.3, 1.0, 0.1, 0.0, 2.0, 0.3, 0.3]])
    rows = run_batch(job, [7, 8], pts, plant, ctrl)
    assert cached_master(job, plant, ctrl) is m1
    again = run_batch(job, [7, 8], pts[::-1], plant, ctrl)[::-1]  # reused instances are reset between points
    assert [r["point_id"] for r in rows] == [7, 8] and [r["status"] for r in rows] == ["ok", "ok"]
    for a, b in zip(rows, again):
        assert {k: v for k, v in a.items() if k != "point_id"} == {k: v for k, v in b.items() if k != "point_id"}
    with pytest.raises(ValueError, match="FMU bytes"):
        run_batch(job, [0], pts[:1])


@pytest.mark.parametrize("delay", [0.05, 0.12, 0.2])
def test_ctrl_c_inside_an_fmu_is_not_a_result(designs, sweep_fmus, delay):
    """Serially a Ctrl-C raises KeyboardInterrupt in whatever Python code runs, often the controller FMU's,
    which catches it and fails the step (fmi2Fatal): the batch must stop, not record an fmu_error point."""
    import os
    import signal
    import threading

    plant, ctrl = sweep_fmus["plant"], sweep_fmus["theorem2"]
    job = Job("theorem2", designs["theorem2"], SweepSettings(stop=100.0), fmu_key(plant), fmu_key(ctrl))
    pts = np.array([[0.3, 0.0, 0.0, 0.0, 1.5, 0.3, 0.3]])
    cached_master(job, plant, ctrl)  # built beforehand: the timer falls inside the 100 s run
    timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_batch(job, [0], pts, plant, ctrl)
    finally:
        timer.join()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # the same cached Master (reset) runs the next point normally
    short = Job("theorem2", designs["theorem2"], SweepSettings(stop=0.5), fmu_key(plant), fmu_key(ctrl))
    assert run_batch(short, [0], pts, plant, ctrl)[0]["status"] == "ok"


def test_a_busy_master_is_closed_only_when_its_batch_ends(designs, sweep_fmus):
    """clear_cache from another thread (the runner's client.run after Ctrl-C) while a batch runs on a
    Master: it leaves the cache at once but stays usable until the batch releases it."""
    from ipoc_cosim.cosim import SystemSpecError
    from ipoc_cosim.sweep.evaluate import clear_cache, leased_master

    plant, ctrl = sweep_fmus["plant"], sweep_fmus["lqr"]
    job = Job("lqr", designs["lqr"], SweepSettings(stop=0.2), fmu_key(plant), fmu_key(ctrl))
    clear_cache()
    with leased_master(job, plant, ctrl) as master:
        assert cache_size() == 1
        assert clear_cache() == 1 and cache_size() == 0
        assert master.run(0.2, progress=False).status == "completed"  # not closed under the batch
    with pytest.raises(SystemSpecError, match="closed"):
        master.run(0.2, progress=False)
    idle = cached_master(job, plant, ctrl)
    assert clear_cache() == 1
    with pytest.raises(SystemSpecError, match="closed"):
        idle.run(0.2, progress=False)


# ---- the subcommand -----------------------------------------------------------------------------------
def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ipoc-cosim")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_sweep_resumes_and_refuses_changes(tmp_path, capsys):
    out = tmp_path / "sw"
    base = ["sweep", "--engine", "reference", "--controllers", "theorem2", "--phi0=-0.5:0.5:3", "--dphi0", "0,3",
            "--stop", "1", "--serial", "--quiet", "--out", str(out)]
    assert _cli(base + ["--limit", "4"]) == 0
    text = capsys.readouterr().out
    assert "4 point(s) computed" in text and "2 point(s) pending" in text
    assert _cli(base) == 0
    assert "2 point(s) computed, 4 already done, 0 remaining of 6" in capsys.readouterr().out
    for name in (SETTINGS_FILE, JOURNAL_FILE, "sweep_results.csv", "sweep_heatmap.png"):
        assert (out / name).is_file(), name
    with pytest.raises(ValueError, match="--fresh"):
        _cli(base[:-2] + ["--stop", "2", "--out", str(out)])
    assert _cli(base + ["--random", "5", "--phi0=-0.5:0.5", "--dphi0=-1:1", "--fresh", "--no-figure"]) == 0
    assert "5 point(s) computed, 0 already done" in capsys.readouterr().out
    t = read_results(out / "sweep_results.csv")
    assert len(t["phi0"]) == 5 and len(set(t["phi0"])) == 5
    assert np.all(np.abs(t["phi0"]) <= 0.5) and np.all(np.abs(t["dphi0"]) <= 1.0)
    assert not (out / "sweep_heatmap.png").exists()


def test_sweep_out_is_a_file(tmp_path, designs):
    f = tmp_path / "file"
    f.write_text("x")
    spec = SweepSpec.from_text({**RESUME_GRID, "phi0": 0.1, "dphi0": 0})
    with pytest.raises(ValueError, match="exists and is not a folder"):
        run_sweep(spec, {"lqr": designs["lqr"]}, f, settings=SweepSettings(engine="reference", stop=0.1), serial=True)


def test_figure_settling_colour_and_random(designs, tmp_path):
    from ipoc_cosim.sweep.figures import ellipse_slice

    spec = SweepSpec.from_text({**RESUME_GRID, "phi0": "-0.4:0.4", "dphi0": "-1:1"}, samples=12, seed=3)
    r = run_sweep(spec, {k: designs[k] for k in ("theorem1", "theorem2")}, Path(tmp_path),
                  settings=SweepSettings(engine="reference", stop=1.0), serial=True, progress=False,
                  color="settle_phi")
    assert r.files["figure"].stat().st_size > 10_000
    for name in ("theorem1", "theorem2", "lqr"):
        e = ellipse_slice(designs[name].Q)
        q = designs[name].Q[2:4, 2:4]
        assert np.allclose(np.einsum("ni,ij,nj->n", e, q, e), 1.0)


def test_a_later_sweep_reuses_an_ended_sweeps_masters_for_the_same_fmus(designs, sweep_fmus, monkeypatch):
    """pythonfmu leaks on every instantiation (ipoc_cosim._compat.pythonfmu): an ended sweep's idle
    Master serves the next sweep with the same FMU bytes and settings, not one with other settings; the
    pool is bounded, the oldest closed first; clear_cache() closes it."""
    from ipoc_cosim.cosim import SystemSpecError
    from ipoc_cosim._compat import pythonfmu as pythonfmu_leak
    from ipoc_cosim.sweep.evaluate import clear_cache

    monkeypatch.setattr(pythonfmu_leak, "POOL_SIZE", 2)
    plant, ctrl = sweep_fmus["plant"], sweep_fmus["lqr"]
    clear_cache()

    def job(sweep: str, step: float = 1e-3) -> Job:
        return Job("lqr", designs["lqr"], SweepSettings(stop=0.2, step=step), fmu_key(plant), fmu_key(ctrl), sweep)

    first = cached_master(job("A"), plant, ctrl)
    assert clear_cache("A") == 1 and cache_size() == 0 and pythonfmu_leak.pool_size() == 1
    assert cached_master(job("B"), plant, ctrl) is first and pythonfmu_leak.pool_size() == 0  # reused, not rebuilt
    other = cached_master(job("C", step=2e-3), plant, ctrl)
    assert other is not first  # other settings: its own Master
    clear_cache("B"), clear_cache("C")
    third = cached_master(job("D", step=5e-4), plant, ctrl)
    clear_cache("D")
    assert pythonfmu_leak.pool_size() == 2  # bounded: the oldest (first) was closed
    with pytest.raises(SystemSpecError, match="closed"):
        first.run(0.2, progress=False)
    assert other.run(0.2, progress=False).status == "completed"
    assert clear_cache() == 0 and pythonfmu_leak.pool_size() == 0
    with pytest.raises(SystemSpecError, match="closed"):
        third.run(0.2, progress=False)
