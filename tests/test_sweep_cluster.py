"""Sweeps on a real Dask scheduler spawned by the tests on 127.0.0.1 (``dask scheduler`` + ``dask worker``
processes without nanny, so that a killed worker stays dead): two concurrent sweeps with different FMUs
give their serial tables; a worker running other code, one without fmpy, or one that cannot import
ipoc_cosim, is refused with one line naming it and gets no task; one whose batches fail on an import is
refused mid-run and its points run elsewhere; a worker joining after the only one died takes over; workers killed during their set-up and mid-run leave every point stored exactly
once; a failing task is retried, then its point stored as fmu_error naming the worker and the point; a lost
scheduler stops the CLI with one line and exit 1, and the sweep resumes exactly. Small grids, short
horizons."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.fmu import build_all
from ipoc_cosim.paper import PAPER, paper_designs
from ipoc_cosim.sweep import NUMERIC_COLUMNS, SweepSettings, SweepSpec, read_results, run_sweep
from ipoc_cosim.sweep.store import JOURNAL_FILE

pytestmark = pytest.mark.slow
pytest_plugins = ("fmu_fixtures",)  # built_fmus

ROOT = Path(__file__).resolve().parent.parent
DASK = str(Path(sys.executable).with_name("dask"))
GRID = {"phi0": "-1:1:4", "dphi0": "-6:6:4", "x_d0": 0, "dx_d0": 0, "m0": 1.5, "m1": 0.3, "l": 0.3}
STOP = 1.0


# ---- processes ----------------------------------------------------------------------------------------
class Cluster:
    """A scheduler process and worker processes (no nanny) on 127.0.0.1."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.workers: dict[str, subprocess.Popen] = {}
        file = tmp / "scheduler.json"
        self.scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                           "--scheduler-file", str(file)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while not (file.is_file() and file.stat().st_size) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)
        self.file = file
        self.address = json.loads(file.read_text())["address"]

    def add_worker(self, name: str, env: dict | None = None) -> None:
        self.workers[name] = subprocess.Popen(
            [DASK, "worker", self.address, "--name", name, "--nthreads", "1", "--no-nanny", "--no-dashboard",
             "--death-timeout", "30"], cwd=ROOT, env={**os.environ, **(env or {})},
            stdout=subprocess.DEVNULL, stderr=(self.tmp / f"worker-{name}.log").open("ab"))

    def address_of(self, client, name: str) -> str:
        for addr, info in client.scheduler_info(n_workers=-1)["workers"].items():
            if info.get("name") == name:
                return addr
        raise KeyError(name)

    def kill_worker(self, name: str) -> None:
        proc = self.workers.pop(name)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)

    def close(self) -> None:
        for proc in [*self.workers.values(), self.scheduler]:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def wait_for(client, n: int) -> None:
    client.wait_for_workers(n, timeout=60)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dask"))
    c.add_worker("w1")
    c.add_worker("w2")
    yield c
    c.close()


@pytest.fixture
def admin(cluster):
    from distributed import Client

    with Client(cluster.address, timeout=30) as client:
        wait_for(client, 2)
        yield client


@pytest.fixture(scope="module")
def fmus_exact(built_fmus):
    """The plant and Theorem 2 FMUs of the session (tests/fmu_fixtures.py): key -> FMU bytes."""
    return {k: Path(built_fmus[k]).read_bytes() for k in ("plant", "theorem2")}


@pytest.fixture(scope="module")
def serial_exact(tmp_path_factory, designs, fmus_exact):
    return run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, tmp_path_factory.mktemp("se"),
                     settings=SweepSettings(stop=STOP), fmus=fmus_exact, serial=True, progress=False,
                     figure=False).table()


def assert_same(a: dict, b: dict) -> None:
    for c in NUMERIC_COLUMNS:
        assert np.array_equal(a[c], b[c], equal_nan=a[c].dtype.kind == "f"), c
    assert list(a["status"]) == list(b["status"])


def journal_ids(out: Path) -> list[int]:
    lines = (out / JOURNAL_FILE).read_text().splitlines()[1:]
    return [int(line.split(",", 1)[0]) for line in lines]


# ---- concurrent sweeps --------------------------------------------------------------------------------
def test_two_concurrent_sweeps_keep_their_fmus(cluster, admin, designs, fmus_exact, serial_exact, tmp_path):
    """Same controller name, different designs (exact vs paper model): each sweep gets its own FMUs and
    its own worker cache; neither clears the other's."""
    paper = {"theorem2": paper_designs("paper")["theorem2"]}
    fmus_paper = {k: p.read_bytes() for k, p in build_all(tmp_path / "fp", paper, x0=PAPER.x0).items()}
    serial_paper = run_sweep(SweepSpec.from_text(GRID), paper, tmp_path / "sp", settings=SweepSettings(stop=STOP),
                             fmus=fmus_paper, serial=True, progress=False, figure=False).table()
    assert not np.array_equal(serial_paper["peak_u"], serial_exact["peak_u"])  # the two sweeps differ
    # sweep B in its own process (the CLI, as a second user would run it), sweep A here, at the same time
    b_out = tmp_path / "b"
    proc = subprocess.Popen([sys.executable, "-m", "ipoc_cosim.cli", "sweep", "--model", "paper", "--controllers",
                             "theorem2", "--phi0=-1:1:4", "--dphi0=-6:6:4", "--stop", str(STOP), "--batch-size", "1",
                             "--scheduler", cluster.address, "--quiet", "--no-figure", "--out", str(b_out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    a = run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, tmp_path / "a",
                  settings=SweepSettings(stop=STOP), fmus=fmus_exact, scheduler=cluster.address, batch_size=1,
                  progress=False, figure=False)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert_same(a.table(), serial_exact)
    assert_same(read_results(b_out / "sweep_results.csv"), serial_paper)
    assert 1 <= a.workers <= 2 and a.refused == {}
    # nothing of either sweep is left in the workers' caches
    from ipoc_cosim.sweep.evaluate import cache_size

    assert set(admin.run(cache_size).values()) == {0}


# ---- refused workers ----------------------------------------------------------------------------------
def _package_copy(dest: Path, edit: str | None, file: str = "metrics.py") -> Path:
    """A copy of ipoc_cosim (+ fmu_src) under dest; edit: text appended to ``file``, None: a package whose
    import fails."""
    if edit is None:
        (dest / "ipoc_cosim").mkdir(parents=True)
        (dest / "ipoc_cosim" / "__init__.py").write_text("raise ImportError('this ipoc_cosim is broken')\n")
        return dest
    shutil.copytree(ROOT / "ipoc_cosim", dest / "ipoc_cosim", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "fmu_src", dest / "fmu_src", ignore=shutil.ignore_patterns("__pycache__"))
    with (dest / "ipoc_cosim" / file).open("a") as f:
        f.write(edit)
    return dest


def _without_fmpy(dest: Path) -> Path:
    """A folder that, first on PYTHONPATH, makes ``import fmpy`` fail (the package itself is the real one)."""
    (dest / "fmpy").mkdir(parents=True)
    (dest / "fmpy" / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'fmpy'\")\n")
    return dest


def test_workers_with_other_code_or_packages_get_no_work(cluster, admin, designs, fmus_exact, serial_exact, tmp_path):
    """Issue 16: beside the two good workers, one running an edited metrics.py (another code fingerprint),
    one without fmpy, one that cannot import ipoc_cosim: each refused with one line naming it, none gets
    a task (the sweep's resource), the sweep completes on the good ones with their code only; waiting for
    more good workers than there are counts only the good ones."""
    edited = _package_copy(tmp_path / "edited", "\n# an edit that changes the code hash\n")
    broken = _package_copy(tmp_path / "broken", None)
    cluster.add_worker("edited", {"PYTHONPATH": str(edited)})
    cluster.add_worker("nofmpy", {"PYTHONPATH": str(_without_fmpy(tmp_path / "nofmpy"))})
    cluster.add_worker("broken", {"PYTHONPATH": str(broken)})
    try:
        wait_for(admin, 5)
        addr = {n: cluster.address_of(admin, n) for n in ("edited", "nofmpy", "broken", "w1", "w2")}
        lines: list[str] = []
        rep = run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, tmp_path / "out",
                        settings=SweepSettings(stop=STOP), fmus=fmus_exact, client=admin, batch_size=1,
                        progress=False, figure=False, notify=lines.append)
        assert set(rep.refused) == {addr["edited"], addr["nofmpy"], addr["broken"]}
        refused = [line for line in lines if "refused" in line]
        assert len(refused) == 3 and all("\n" not in line for line in refused)
        assert f"worker {addr['edited']} refused: runs ipoc_cosim code " in refused[0] + refused[1] + refused[2]
        assert f"worker {addr['nofmpy']} refused: fmpy: cannot import (ModuleNotFoundError: No module named " \
               f"'fmpy')" in refused
        assert any(line.startswith(f"worker {addr['broken']} refused: cannot import ipoc_cosim ") and
                   "this ipoc_cosim is broken" in line for line in refused)
        assert_same(rep.table(), serial_exact)
        assert 1 <= rep.workers <= 2 and rep.failed == 0 and "fmu_error" not in set(rep.table()["status"])
        assert set(rep.table()["code"]) == {rep.code}  # every row computed by this code
        # --wait-workers 3: five workers connected, two of them good
        with pytest.raises(RuntimeError) as err:
            run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, tmp_path / "wait",
                      settings=SweepSettings(stop=STOP), fmus=fmus_exact, scheduler=cluster.address, wait_workers=3,
                      timeout=2, progress=False, figure=False, notify=lines.append)
        assert str(err.value).startswith(f"only 2 of 3 worker(s) at {cluster.address} can run this sweep within "
                                         f"2 s (5 connected; refused: worker ")
        assert not (tmp_path / "wait" / "sweep_results.csv").exists()
    finally:
        for name in ("edited", "nofmpy", "broken"):
            cluster.kill_worker(name)


def _imports_fail() -> None:
    """On a worker: every batch fails as if a module the sweep needs were missing there."""
    from ipoc_cosim.sweep import evaluate

    evaluate._original_run_payload = getattr(evaluate, "_original_run_payload", evaluate.run_payload)

    def failing(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'fmpy'")

    evaluate.run_payload = failing


def _imports_work() -> None:
    from ipoc_cosim.sweep import evaluate

    if hasattr(evaluate, "_original_run_payload"):
        evaluate.run_payload = evaluate._original_run_payload


def test_a_worker_failing_on_imports_mid_run_is_refused_and_its_points_run_elsewhere(
        cluster, admin, designs, fmus_exact, serial_exact, tmp_path):
    """A worker that passed the check but whose batches fail on an import: its points are no result (issue
    16: stored for good as fmu_error); it is refused and they run on the good worker."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    bad = cluster.address_of(admin, "w2")
    admin.run(_imports_fail, workers=[bad])
    try:
        lines: list[str] = []
        rep = run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, tmp_path / "out",
                        settings=SweepSettings(stop=STOP), fmus=fmus_exact, client=admin, batch_size=1,
                        progress=False, figure=False, notify=lines.append)
    finally:
        admin.run(_imports_work)
    assert rep.refused == {bad: "cannot import what the sweep needs (ModuleNotFoundError: No module named 'fmpy')"}
    assert lines.count(f"worker {bad} refused: {rep.refused[bad]}") == 1
    assert rep.complete and rep.failed == 0 and rep.workers == 1
    assert sorted(journal_ids(tmp_path / "out")) == list(range(16))
    assert_same(rep.table(), serial_exact)


# ---- killed workers -----------------------------------------------------------------------------------
def _slow_first_master(marker: str) -> None:
    """On a worker: building the first Master announces itself in ``marker`` and then hangs."""
    import pathlib
    import time as _time

    from ipoc_cosim.sweep import evaluate

    original = evaluate._checkout

    def slow(*args, **kwargs):
        pathlib.Path(marker).write_text("setting up")
        _time.sleep(120)
        return original(*args, **kwargs)

    evaluate._checkout = slow


def test_workers_killed_during_setup_and_mid_run(cluster, admin, designs, fmus_exact, serial_exact, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    cluster.add_worker("setup")
    cluster.add_worker("midrun")
    wait_for(admin, 4)
    marker = tmp_path / "marker"
    admin.run(_slow_first_master, str(marker), workers=[cluster.address_of(admin, "setup")])

    def kill_in_setup():
        deadline = time.monotonic() + 120
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        cluster.kill_worker("setup")

    killer = threading.Thread(target=kill_in_setup)
    killer.start()
    killed: list[int] = []

    def on_batch(done, total):
        if done >= 4 and not killed:
            killed.append(done)
            cluster.kill_worker("midrun")

    out = tmp_path / "out"
    rep = run_sweep(SweepSpec.from_text(GRID), {"theorem2": designs["theorem2"]}, out,
                    settings=SweepSettings(stop=STOP), fmus=fmus_exact, client=admin, batch_size=1,
                    progress=False, figure=False, on_batch=on_batch)
    killer.join(10)
    assert marker.exists() and killed  # both kills happened during the sweep
    assert rep.complete and rep.computed == 16
    ids = journal_ids(out)
    assert sorted(ids) == list(range(16))  # every point exactly once
    assert_same(rep.table(), serial_exact)
    assert_same(read_results(out / "sweep_results.csv"), serial_exact)


# ---- task errors --------------------------------------------------------------------------------------
def _failing_point(phi0: float, dphi0: float, log: str) -> None:
    """On a worker: evaluating the point (phi0, dphi0) raises; every attempt appends a line to ``log``."""
    from ipoc_cosim.sweep import evaluate

    original = getattr(evaluate, "_original_evaluate_fmu", evaluate.evaluate_fmu)
    evaluate._original_evaluate_fmu = original

    def failing(master, job, point):
        if float(point[0]) == phi0 and float(point[1]) == dphi0:
            with open(log, "a") as f:
                f.write("attempt\n")
            raise RuntimeError("injected failure")
        return original(master, job, point)

    evaluate.evaluate_fmu = failing


def _restore() -> None:
    from ipoc_cosim.sweep import evaluate

    if hasattr(evaluate, "_original_evaluate_fmu"):
        evaluate.evaluate_fmu = evaluate._original_evaluate_fmu


def test_a_task_error_is_retried_then_recorded(admin, designs, fmus_exact, serial_exact, tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    spec = SweepSpec.from_text(GRID)
    pid = 5
    phi0, dphi0 = spec.points()[pid][:2]
    log = tmp_path / "attempts"
    admin.run(_failing_point, float(phi0), float(dphi0), str(log))
    try:
        lines: list[str] = []
        rep = run_sweep(spec, {"theorem2": designs["theorem2"]}, tmp_path / "out", settings=SweepSettings(stop=STOP),
                        fmus=fmus_exact, client=admin, batch_size=4, retries=2, progress=False, figure=False,
                        notify=lines.append)
    finally:
        admin.run(_restore)
    assert log.read_text().count("attempt") == 3  # the first try and 2 retries
    t = rep.table()
    assert rep.complete and rep.failed == 1
    assert t["status"][pid] == "fmu_error"
    msg = t["message"][pid]
    assert f"point {pid}" in msg and "worker tcp://127.0.0.1:" in msg and "RuntimeError: injected failure" in msg
    assert any(f"{pid}" in line and "fmu_error" in line for line in lines)
    others = np.arange(16) != pid
    for c in NUMERIC_COLUMNS:
        a, b = t[c][others], serial_exact[c][others]
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), c


# ---- scheduler loss -----------------------------------------------------------------------------------
def test_scheduler_loss_is_one_line_exit_1_and_resume_is_exact(tmp_path):
    own = Cluster(tmp_path)
    own.add_worker("a")
    own.add_worker("b")
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "ipoc_cosim.cli", "sweep", "--engine", "reference", "--controllers", "lqr",
            "--phi0=-1:1:6", "--dphi0=-4:4:4", "--stop", "1", "--batch-size", "1", "--no-figure", "--quiet",
            "--out", str(out)]
    try:
        proc = subprocess.Popen(argv + ["--scheduler", own.address, "--wait-workers", "2"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        journal = out / JOURNAL_FILE
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.is_file() and len(journal.read_text().splitlines()) > 3:
                break
            time.sleep(0.05)
        own.scheduler.send_signal(signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        own.close()
    assert proc.returncode == 1, stderr
    err = [line for line in stderr.splitlines() if line.strip()]
    assert len(err) == 1, stderr
    assert err[0].startswith(f"ipoc-cosim sweep: error: lost the Dask scheduler {own.address}: ")
    assert "rerun the same command to continue" in err[0]
    saved = len(journal_ids(out))
    assert 0 < saved < 24
    resumed = subprocess.run(argv + ["--serial"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{24 - saved} point(s) computed, {saved} already done" in resumed.stdout
    reference = subprocess.run(argv[:-1] + [str(tmp_path / "ref"), "--serial"], cwd=ROOT, capture_output=True,
                               text=True, timeout=300)
    assert reference.returncode == 0, reference.stderr
    assert sorted(journal_ids(out)) == list(range(24))
    assert_same(read_results(out / "sweep_results.csv"), read_results(tmp_path / "ref" / "sweep_results.csv"))


def test_a_worker_joining_after_the_only_good_one_died_takes_over(tmp_path):
    """The only vetted worker is killed mid-run: its tasks wait for a worker holding the sweep's resource
    (none is left); a worker joining then is vetted, granted, and runs them: every point stored once,
    the table equal to the serial one."""
    from ipoc_cosim.paper import paper_designs as designs_of

    own = Cluster(tmp_path)
    own.add_worker("first")
    spec = SweepSpec.from_text({**GRID, "phi0": "-1:1:6"})
    d = {"lqr": designs_of("exact")["lqr"]}
    settings = SweepSettings(engine="reference", stop=STOP)
    killed: list[int] = []

    def on_batch(done, total):
        if done >= 3 and not killed:
            killed.append(done)
            own.kill_worker("first")
            own.add_worker("second")

    try:
        lines: list[str] = []
        rep = run_sweep(spec, d, tmp_path / "out", settings=settings, scheduler=own.address, batch_size=1,
                        progress=False, figure=False, on_batch=on_batch, notify=lines.append, timeout=120)
    finally:
        own.close()
    serial = run_sweep(spec, d, tmp_path / "serial", settings=settings, serial=True, progress=False, figure=False)
    assert killed and rep.complete and rep.refused == {}
    assert rep.workers == 2  # the first worker, then the second
    assert sorted(journal_ids(tmp_path / "out")) == list(range(24))
    assert_same(rep.table(), serial.table())
