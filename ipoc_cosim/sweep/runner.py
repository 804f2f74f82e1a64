"""Run a sweep: split the pending points into batches, evaluate them serially or on Dask, store each batch
as it completes, and write the tables and the figure.

Point ids: with n points per controller and the controllers in the given order, controller c's i-th point
(row i of :meth:`SweepSpec.points`) has id ``c * n + i``. Batches hold consecutive pending ids of one
controller; ``limit`` computes only the first ``limit`` pending ids (the rest stay for a later run).

Dask: by default a ``dask.distributed.LocalCluster(n_workers=default_workers(), threads_per_worker=1,
processes=True)`` is started for the sweep (:func:`local_cluster`: dashboard on a random local port, the workers' profiler
off, the worker processes ignore SIGINT) and closed after it; ``scheduler="tcp://host:8786"`` uses an
existing scheduler instead (its workers must be able to import ``ipoc_cosim``). The FMUs are scattered to
every worker once as bytes (``Client.scatter(..., broadcast=True)``); each task is one batch and reuses
the worker's cached Master (see :mod:`ipoc_cosim.sweep.evaluate`); at the end every worker's cache is
closed. The table does not depend on how the points were executed: it is sorted by point id and holds
no timings.

Ctrl-C (KeyboardInterrupt) during a sweep: the batches finished so far are in the journal, the tables
(and the figure) are written from them, a local cluster is closed with the ``distributed`` loggers at
ERROR (its workers ignore SIGINT, see :mod:`ipoc_cosim.sweep.worker_setup`), and :func:`run_sweep`
raises :class:`SweepInterrupted` (a KeyboardInterrupt) carrying the report.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from ..design import Design
from .evaluate import Job, clear_cache, fmu_key, prepare, run_batch
from .spec import AXES, BATCHES_PER_WORKER, MAX_AUTO_BATCH, MAX_POINTS, SweepSettings, SweepSpec
from .store import FIGURE_FILE, COLUMN_NAMES, Store, columns

#: The Dask preload (module name) that makes the local cluster's worker processes ignore SIGINT.
WORKER_SETUP = "ipoc_cosim.sweep.worker_setup"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass
class SweepReport:
    """What a run of :func:`run_sweep` did.

    n_points: all points of the sweep (every controller); skipped: already in the store when the run
    started; computed: evaluated by this run; remaining: still missing; setup_time (s): FMU loading,
    cluster start; compute_time (s): from the first batch submitted to the last stored; rows: every
    finished point by id (also the earlier runs'); files: name → path of what was written.
    """

    out_dir: Path
    n_points: int
    skipped: int
    computed: int
    remaining: int
    executor: str
    workers: int
    batch_size: int
    batches: int
    setup_time: float
    compute_time: float
    rows: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    dropped: int = 0

    @property
    def complete(self) -> bool:
        return self.remaining == 0

    @property
    def points_per_s(self) -> float:
        """Points computed per second of compute_time."""
        return self.computed / self.compute_time if self.compute_time > 0 else math.nan

    def table(self) -> dict[str, np.ndarray]:
        """The rows as columns (see :func:`ipoc_cosim.sweep.store.columns`)."""
        return columns(self.rows)

    def summary(self) -> list[str]:
        """A few lines for humans: counts per controller and status, files."""
        how = f"{self.executor}, {self.workers} worker(s), batches of {self.batch_size}" if self.batches else self.executor
        lines = [f"{self.computed} point(s) computed, {self.skipped} already done, {self.remaining} remaining "
                 f"of {self.n_points} ({how})"]
        if self.computed:
            lines.append(f"compute {self.compute_time:.2f} s ({self.points_per_s:.2f} points/s), "
                         f"setup {self.setup_time:.2f} s")
        if self.dropped:
            lines.append(f"dropped {self.dropped} damaged journal line(s); their points were recomputed")
        by: dict[str, dict[str, int]] = {}
        for r in self.rows:
            d = by.setdefault(r["controller"], {"points": 0, "stabilised": 0, "ok": 0, "diverged": 0,
                                                "fmu_error": 0, "exceeds_track": 0, "left_box": 0})
            d["points"] += 1
            d[r["status"]] += 1
            d["stabilised"] += bool(r["stabilised"])
            d["exceeds_track"] += bool(r["exceeds_track"])
            d["left_box"] += bool(r["left_box"])
        for name, d in by.items():
            lines.append(f"  {name:10s} {d['points']:6d} points: {d['stabilised']} stabilised, {d['ok']} ok, "
                         f"{d['diverged']} diverged, {d['fmu_error']} FMU errors; track limit exceeded "
                         f"{d['exceeds_track']}, left the box {d['left_box']}")
        lines += [f"wrote {p}" for p in self.files.values()]
        return lines


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by Ctrl-C after storing every finished point; ``report`` is what the run did (its
    rows: every point in the journal). ``str()``: one line for the user."""

    def __init__(self, report: SweepReport) -> None:
        saved = len(report.rows)
        if saved >= report.n_points:
            text = f"interrupted: all {report.n_points} point(s) are saved in {report.out_dir}"
        else:
            text = (f"interrupted: {saved} of {report.n_points} point(s) saved ({report.computed} by this run) "
                    f"in {report.out_dir}; rerun the same command to continue")
        super().__init__(text)
        self.report = report


# ---- settings key -----------------------------------------------------------------------------------
def design_fingerprint(design: Design) -> str:
    """sha256 (16 hex) of what determines a design's law and certificate: theorem, variant, plant and box
    parameters, K, bounds, Z (not solve times)."""
    doc = {"theorem": design.theorem, "variant": design.variant, "params": design.params.as_dict(),
           "box": design.box.as_dict(), "K": design.K.tolist(), "bounds": design.bounds.tolist(),
           "Z": design.Z.tolist()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def sweep_key(spec: SweepSpec, settings: SweepSettings, designs: Mapping[str, Design]) -> dict[str, Any]:
    """The settings that determine a sweep's results (saved in ``sweep_settings.json`` and compared on
    resume): the sample, the run settings and the controllers (order, names, design fingerprints)."""
    return {"spec": spec.to_dict(), "settings": settings.to_dict(),
            "controllers": [[name, design_fingerprint(d)] for name, d in designs.items()],
            "columns": list(COLUMN_NAMES)}


# ---- checks -----------------------------------------------------------------------------------------
def _positive_int(value: Any, flag: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value!r}")
    return value


def _check_designs(designs: Mapping[str, Design]) -> dict[str, Design]:
    if not isinstance(designs, Mapping) or not designs:
        raise ValueError("--controllers: at least one controller design is needed")
    for name, d in designs.items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"--controllers: controller names use letters, digits, '_' or '-', got {name!r}")
        if not isinstance(d, Design):
            raise ValueError(f"--controllers: {name!r} is not a Design")
    return dict(designs)


def _fmu_bytes(fmus: Mapping[str, Any], names: Sequence[str]) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for key in ("plant", *names):
        if key not in fmus:
            raise ValueError(f"no FMU given for {key!r}; FMUs: {', '.join(fmus) or 'none'}")
        src = fmus[key]
        if isinstance(src, (bytes, bytearray, memoryview)):
            out[key] = bytes(src)
        else:
            path = Path(src)
            if not path.is_file():
                raise ValueError(f"FMU for {key!r} not found: {path}")
            out[key] = path.read_bytes()
    return out


def auto_batch_size(pending: int, workers: int) -> int:
    """Points per task: about BATCHES_PER_WORKER batches per worker, between 1 and MAX_AUTO_BATCH."""
    return max(1, min(MAX_AUTO_BATCH, math.ceil(pending / (BATCHES_PER_WORKER * max(1, workers)))))


# ---- the run ----------------------------------------------------------------------------------------
def run_sweep(spec: SweepSpec, designs: Mapping[str, Design], out_dir: "str | os.PathLike[str]", *,
              settings: SweepSettings | None = None, fmus: Mapping[str, "bytes | str | os.PathLike[str]"] | None = None,
              serial: bool = False, scheduler: str | None = None, client: Any = None, workers: int | None = None,
              batch_size: int | None = None, limit: int | None = None, fresh: bool = False,
              progress: bool | None = None, figure: bool = True, color: str = "outcome",
              on_batch: Callable[[int, int], None] | None = None) -> SweepReport:
    """Evaluate every point of ``spec`` for every design (controller) and store the results in ``out_dir``.

    Args:
        spec: the points; designs: controller name → Design (the controllers keep their design model,
            the plant gets each point's m0, m1, l).
        settings: engine, horizon, step, thresholds (default :class:`SweepSettings`).
        fmus: "plant" and each controller name → FMU path or bytes (FMU engine); default: built from the
            designs into ``out_dir/fmu``.
        serial: evaluate in this process, no Dask. scheduler: address of an existing Dask scheduler;
            client: an existing ``distributed.Client`` (Python API); otherwise a LocalCluster with
            ``workers`` processes (default :func:`default_workers`), one thread each.
        batch_size: points per task (default :func:`auto_batch_size`); limit: compute at most this many
            pending points (the first ones by id), leaving the rest for a later run.
        fresh: discard a previous sweep in ``out_dir``; otherwise its finished points are kept and skipped
            (same settings required). progress: tqdm bar (None: only when stderr is a terminal).
        figure: write the heat map (``color``: see :func:`ipoc_cosim.sweep.figures.heatmap`).
        on_batch: called as on_batch(points_done, n_points) after each stored batch (an exception there
            stops the sweep; the stored batches stay).

    Raises ValueError (one line) for invalid arguments or a mismatching ``out_dir``; on Ctrl-C,
    :class:`SweepInterrupted` once the finished points are stored and the tables written.
    """
    t_start = time.perf_counter()
    settings = settings if settings is not None else SweepSettings()
    if not isinstance(spec, SweepSpec):
        raise ValueError("spec must be a SweepSpec")
    if not isinstance(settings, SweepSettings):
        raise ValueError("settings must be a SweepSettings")
    designs = _check_designs(designs)
    spec.check(settings.track_limit)
    if serial and (scheduler or client is not None):
        raise ValueError("--serial and --scheduler exclude each other")
    if scheduler is not None and client is not None:
        raise ValueError("give a scheduler address or a client, not both")
    if scheduler is not None and (not isinstance(scheduler, str) or "://" not in scheduler):
        raise ValueError(f"--scheduler must be an address like tcp://host:8786, got {scheduler!r}")
    if workers is not None:
        _positive_int(workers, "--workers")
        if serial or scheduler is not None or client is not None:
            raise ValueError("--workers sets the size of the local cluster; it does not combine with --serial "
                             "or --scheduler")
    if batch_size is not None:
        _positive_int(batch_size, "--batch-size")
    if limit is not None:
        _positive_int(limit, "--limit")
    if color not in ("outcome", "settle_phi", "settle_xd"):
        raise ValueError(f"--color must be outcome, settle_phi or settle_xd, got {color!r}")
    names = list(designs)
    n = spec.size
    n_points = n * len(names)
    if n_points > MAX_POINTS:
        raise ValueError(f"the sweep has {n_points} points ({n} x {len(names)} controllers); at most {MAX_POINTS}")
    points = spec.points()

    info = {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "n_points": n_points, "points_per_controller": n,
            "controllers": {k: {"theorem": d.theorem, "variant": d.variant, "alpha": d.alpha, "lambda": d.lam}
                            for k, d in designs.items()}, "axes": list(AXES)}
    with Store(out_dir, sweep_key(spec, settings, designs), info, fresh=fresh) as store:
        return _run(store, spec, designs, points, names, settings, fmus, serial, scheduler, client, workers,
                    batch_size, limit, progress, figure, color, on_batch, t_start)


def _run(store: Store, spec: SweepSpec, designs: Mapping[str, Design], points: np.ndarray, names: list[str],
         settings: SweepSettings, fmus: Mapping[str, Any] | None, serial: bool, scheduler: str | None, client: Any,
         workers: int | None, batch_size: int | None, limit: int | None, progress: bool | None, figure: bool,
         color: str, on_batch: Callable[[int, int], None] | None, t_start: float) -> SweepReport:
    """The part of :func:`run_sweep` that runs while the output folder is locked."""
    n = spec.size
    n_points = n * len(names)
    _check_journal(store, points, names)
    skipped = len(store.rows)
    pending = [i for i in range(n_points) if i not in store.rows]
    if limit is not None:
        pending = pending[:limit]

    fmu_data: dict[str, bytes] = {}
    if settings.engine == "fmu" and pending:
        if fmus is None:
            from ..fmu.build import build_all

            fmus = build_all(store.out / "fmu", designs, params=next(iter(designs.values())).params)
        fmu_data = _fmu_bytes(fmus, names)
    keys = {k: fmu_key(v) for k, v in fmu_data.items()}
    jobs = {name: Job(name, designs[name], settings, keys.get("plant"), keys.get(name)) for name in names}

    executor = ("serial" if serial else "dask") if pending else "nothing to do"
    report = SweepReport(store.out, n_points, skipped, 0, n_points - skipped, executor, 0, 0, 0, 0.0, 0.0,
                         dropped=store.dropped)
    bar = _progress(progress, n_points, skipped, executor)
    done = skipped

    def record(rows: list[dict[str, Any]]) -> None:
        nonlocal done
        rows = [r for r in rows if int(r["point_id"]) not in store.rows]  # a batch offered twice is stored once
        if not rows:
            return
        store.append(rows)
        done += len(rows)
        report.computed += len(rows)
        if bar is not None:
            bar.update(len(rows))
        if on_batch is not None:
            on_batch(done, n_points)

    interrupted = False
    try:
        if pending:
            if serial:
                _run_serial(report, pending, n, names, points, jobs, fmu_data, batch_size, record, t_start)
            else:
                _run_dask(report, pending, n, names, points, jobs, fmu_data, batch_size, record, t_start,
                          scheduler=scheduler, client=client, workers=workers)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
        report.rows = store.sorted_rows()
        report.remaining = n_points - len(report.rows)
        report.files = {"settings": store.settings_path, "journal": store.journal_path, **store.write_tables()}
        if figure and report.rows:
            from .figures import heatmap

            report.files["figure"] = heatmap(report.table(), designs, store.out / FIGURE_FILE, spec=spec,
                                             settings=settings, color=color, n_points=n_points)
    if interrupted:
        raise SweepInterrupted(report) from None
    return report


def _check_journal(store: Store, points: np.ndarray, names: Sequence[str]) -> None:
    """Every stored row must be the point its id stands for under the current settings."""
    n = len(points)
    for pid, row in store.rows.items():
        c, i = divmod(pid, n)
        ok = 0 <= pid < n * len(names) and row["controller"] == names[c] and all(
            row[a] == float(points[i, k]) for k, a in enumerate(AXES))
        if not ok:
            raise ValueError(f"{store.journal_path} holds point {pid} that does not match these settings; "
                             f"rerun with --fresh to start over")


def _batches(pending: Sequence[int], n: int, size: int) -> list[tuple[int, list[int]]]:
    """(controller index, ids) chunks of at most ``size`` consecutive pending ids of one controller."""
    out: list[tuple[int, list[int]]] = []
    for pid in pending:
        c = pid // n
        if out and out[-1][0] == c and len(out[-1][1]) < size and out[-1][1][-1] == pid - 1:
            out[-1][1].append(pid)
        else:
            out.append((c, [pid]))
    return out


def _progress(progress: bool | None, total: int, initial: int, executor: str) -> Any:
    if progress is None:
        progress = bool(getattr(sys.stderr, "isatty", lambda: False)())
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="point", desc=f"sweep ({executor})", file=sys.stderr,
                smoothing=0.1, mininterval=0.5)


def _run_serial(report: SweepReport, pending: Sequence[int], n: int, names: Sequence[str], points: np.ndarray,
                jobs: Mapping[str, Job], fmu_data: Mapping[str, bytes], batch_size: int | None,
                record: Callable[[list[dict[str, Any]]], None], t_start: float) -> None:
    size = batch_size or auto_batch_size(len(pending), 1)
    batches = _batches(pending, n, size)
    report.batch_size, report.batches, report.workers = size, len(batches), 1
    try:
        prepare([jobs[names[c]] for c in sorted({c for c, _ in batches})], fmu_data)
        t0 = time.perf_counter()
        report.setup_time = t0 - t_start
        try:
            for c, ids in batches:
                name = names[c]
                local = np.asarray(ids) - c * n
                record(run_batch(jobs[name], ids, points[local], fmu_data.get("plant"), fmu_data.get(name)))
        finally:
            report.compute_time = time.perf_counter() - t0
    finally:
        clear_cache()


def default_workers() -> int:
    """Default size of the local cluster: the CPUs this process may run on (``os.sched_getaffinity``, which
    honours taskset / cgroup cpusets), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def local_cluster(workers: int | None = None) -> Any:
    """A ``dask.distributed.LocalCluster`` for sweeps: ``workers`` processes (default :func:`default_workers`),
    one thread each, the scheduler's HTTP server (dashboard) on a random local port (distributed runs it even
    when asked for none, on :8787 by default), the workers' statistical profiler off (it samples the computing thread
    every 10 ms and costs ~10 % of a point's time on a 2-core machine), and the worker processes ignoring
    SIGINT: a Ctrl-C is the main process's to handle.

    The workers ignore SIGINT from their first instruction on: this process ignores it while it spawns them
    (the cluster starts in a helper thread meanwhile; an ignored signal is inherited across exec), and the
    preload :mod:`ipoc_cosim.sweep.worker_setup` keeps it so. A Ctrl-C in that window (until the worker
    processes exist, typically well under a second) is lost; one while the workers start up is raised here
    once the cluster is up, and the cluster closed."""
    import dask
    from distributed import LocalCluster

    if workers is not None:
        _positive_int(workers, "--workers")
    n = workers or default_workers()
    made: dict[str, Any] = {}

    def start() -> None:
        try:
            made["cluster"] = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address="127.0.0.1:0", preload=[WORKER_SETUP])
        except BaseException as exc:  # noqa: BLE001 — handed to the caller below
            made["error"] = exc

    with dask.config.set({"distributed.worker.profile.enabled": False}):
        thread = threading.Thread(target=start, name="ipoc-cosim local cluster start", daemon=True)
        try:
            with _sigint_ignored_while_spawning(n, thread):
                thread.start()
            while thread.is_alive():
                thread.join(0.05)
        except KeyboardInterrupt:
            thread.join()
            if "cluster" in made:
                with _quiet_distributed(True):
                    made["cluster"].close()
            raise
    if "error" in made:
        raise made["error"]
    return made["cluster"]


#: Longest wait (s) for the local cluster's worker processes to be spawned while SIGINT is ignored.
SPAWN_WAIT = 30.0


def _child_pids() -> set[int]:
    """Process ids of this process's live multiprocessing children."""
    import multiprocessing

    for _ in range(10):
        try:
            return {p.pid for p in multiprocessing.active_children() if p.pid is not None}
        except RuntimeError:  # the set of children changed while being read (another thread spawning)
            time.sleep(0.001)
    return set()


@contextlib.contextmanager
def _sigint_ignored_while_spawning(n: int, starter: threading.Thread) -> Iterator[None]:
    """Run the block (which starts ``starter``, the thread that spawns ``n`` processes) with SIGINT ignored,
    and keep it ignored after the block until ``n`` new child processes exist, ``starter`` has ended, or
    :data:`SPAWN_WAIT` s have passed; then restore the handler. A plain block outside the main thread or
    when SIGINT has no Python handler."""
    old = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(old):
        yield
        return
    before = _child_pids()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
        deadline = time.monotonic() + SPAWN_WAIT
        while starter.is_alive() and len(_child_pids() - before) < n and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        signal.signal(signal.SIGINT, old)


def _quiet_logging() -> None:
    """Set every ``distributed`` logger of this process to ERROR (run on the workers after a Ctrl-C)."""
    _set_distributed_levels(logging.ERROR)


def _set_distributed_levels(level: "int | Mapping[str, int]") -> dict[str, int]:
    """Set the level of the ``distributed`` loggers (one level, or name → level); returns the old ones."""
    names = ["distributed", *(n for n in list(logging.root.manager.loggerDict) if n.startswith("distributed."))]
    old = {n: logging.getLogger(n).level for n in names}
    for n in names:
        new = level.get(n, old[n]) if isinstance(level, Mapping) else level
        logging.getLogger(n).setLevel(new)
    return old


@contextlib.contextmanager
def _quiet_distributed(active: bool) -> Iterator[None]:
    """While active, the ``distributed`` loggers of this process are at ERROR; restored afterwards."""
    old = _set_distributed_levels(logging.ERROR) if active else None
    try:
        yield
    finally:
        if old is not None:
            _set_distributed_levels(old)


def _run_dask(report: SweepReport, pending: Sequence[int], n: int, names: Sequence[str], points: np.ndarray,
              jobs: Mapping[str, Job], fmu_data: Mapping[str, bytes], batch_size: int | None,
              record: Callable[[list[dict[str, Any]]], None], t_start: float, *, scheduler: str | None,
              client: Any, workers: int | None) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("Dask is not installed (pip install 'dask[distributed]'); use --serial") from None
    own_cluster = own_client = None
    futures: list[Any] = []
    interrupted = False
    try:
        if client is None:
            if scheduler is not None:
                client = own_client = Client(scheduler, timeout="30s")
            else:
                own_cluster = local_cluster(workers)
                client = own_client = Client(own_cluster)
        addresses = list(client.nthreads())  # every worker's address
        n_workers = len(addresses) or (workers or 1)
        size = batch_size or auto_batch_size(len(pending), n_workers)
        batches = _batches(pending, n, size)
        report.batch_size, report.batches, report.workers = size, len(batches), n_workers
        scattered = client.scatter(dict(fmu_data), broadcast=True) if fmu_data else {}
        used = [jobs[names[c]] for c in sorted({c for c, _ in batches})]
        # each worker loads the FMUs (builds its Masters) once, before the first batch
        for fut in as_completed([client.submit(prepare, used, scattered, workers=[w], allow_other_workers=False,
                                               pure=False) for w in addresses]):
            fut.result()
        t0 = time.perf_counter()
        report.setup_time = t0 - t_start
        for c, ids in batches:
            name = names[c]
            local = np.asarray(ids) - c * n
            futures.append(client.submit(run_batch, jobs[name], ids, points[local], scattered.get("plant"),
                                         scattered.get(name), pure=False))
        stored: set[Any] = set()
        try:
            try:
                for fut in as_completed(futures):
                    record(fut.result())
                    stored.add(fut.key)
            except KeyboardInterrupt:
                interrupted = True
                with _quiet_distributed(True):
                    _store_finished(futures, stored, record)
                raise
        finally:
            report.compute_time = time.perf_counter() - t0
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        # after a Ctrl-C: no warnings about lost or cancelled work while the cluster shuts down
        with _quiet_distributed(interrupted):
            _shutdown(client, futures, own_client, own_cluster, interrupted)


def _store_finished(futures: Sequence[Any], stored: set[Any], record: Callable[[list[dict[str, Any]]], None],
                    timeout: float = 10.0) -> None:
    """After a Ctrl-C: store the batches that had finished but were not stored yet (best effort)."""
    for fut in futures:
        if fut.key in stored or fut.status != "finished":
            continue
        try:
            rows = fut.result(timeout=timeout)
        except Exception:  # noqa: BLE001 — the cluster may be going away; what is stored stays
            return
        record(rows)
        stored.add(fut.key)


def _shutdown(client: Any, futures: Sequence[Any], own_client: Any, own_cluster: Any, interrupted: bool) -> None:
    """Cancel what is left, close the workers' cached Masters, close what this run opened."""
    if client is not None:
        for fut in futures:
            fut.cancel()
        try:
            if interrupted and own_cluster is not None:
                client.run(_quiet_logging)
            client.run(clear_cache)
        except Exception:  # noqa: BLE001 — best effort: the cluster may already be gone
            pass
    if own_client is not None:
        own_client.close()
    if own_cluster is not None:
        own_cluster.close()
