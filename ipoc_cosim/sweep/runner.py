"""Run a sweep: split the pending points into batches, evaluate them serially or on Dask, store each batch
as it completes, and write the tables and the figure.

Point ids: with n points per controller and the controllers in the given order, controller c's i-th point
(row i of :meth:`SweepSpec.points`) has id ``c * n + i``. Batches hold consecutive pending ids of one
controller; ``limit`` computes only the first ``limit`` pending ids (the rest stay for a later run).

How a sweep runs is an :class:`Execution` (serial, a local cluster, an existing scheduler; batch size,
retries, waiting for workers, progress). Dask (start-up and connection in :mod:`.cluster`):

* every worker is vetted before it gets a task (:mod:`.vetting`, :mod:`.probe`): the same Python and package
  versions as this process (numpy, scipy, fmpy, pythonfmu, cloudpickle, each imported there) and the same
  ipoc_cosim version and code fingerprint (every module of the package and every FMU source,
  :mod:`.fingerprint`). A worker that fails is refused with one line naming it and why; it gets no task at
  all: only vetted workers hold the sweep's Dask resource, which every task requires. Workers joining
  later are vetted as they come; ``wait_workers`` counts vetted workers only;
* the FMU bytes are uploaded once under names made from their SHA-256 and the sweep's token
  (``ipoc-fmu-<sha256>-<token>``), so sweeps sharing a scheduler never get each other's FMUs (nor release
  each other's uploads); each worker builds its Masters lazily on first use, in
  a cache of this sweep only (:mod:`.evaluate`), cleared on every worker when the sweep ends;
* a point that fails because of its worker is never a result: a batch failing on an import hands the
  worker back (refused, its tasks moved, the batch submitted again); a batch whose workers died
  (KilledWorker) is submitted again, at most :data:`.dask_run.MAX_LOSSES` times, then the sweep stops with its points
  pending;
* a task that raises otherwise is retried ``retries`` times by Dask; then the failing point is stored as
  ``fmu_error`` with the message naming the worker and the point, and the rest of its batch is resubmitted;
* rows go to the journal as they arrive; the client keeps them as columns (:class:`.store.RowTable`), so
  its memory grows by about 0.2 kB a point;
* losing the scheduler stops the sweep with :class:`SchedulerLost` (one line) after storing what finished.

The table does not depend on how the points were executed: it is sorted by point id and holds no timings.

``fresh``: the previous sweep's files stay as ``*.previous`` until the new sweep completes (and come back
if it stores no point, e.g. the scheduler cannot be reached); a run that fails before storing a point
writes no table.

Ctrl-C (KeyboardInterrupt) or SIGTERM during a sweep: the batches finished so far are in the journal, the
tables (and the figure) are written from them, a local cluster is closed with the ``distributed`` loggers at
ERROR (its workers ignore SIGINT, see :mod:`ipoc_cosim.sweep.worker_setup`), and :func:`run_sweep`
raises :class:`SweepInterrupted` (a KeyboardInterrupt, ``signum`` SIGINT or SIGTERM) carrying the report.

Modules: :mod:`.execution` (the options), :mod:`.report` (what a run did), :mod:`.keys` (the settings key),
:mod:`.work` (what the executors share), :mod:`.serial` and :mod:`.dask_run` (the executors); this module
checks the arguments, prepares the run and writes the tables.
"""
from __future__ import annotations

import dataclasses
import os
import re
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..design import Design
from ..errors import InputError
from ..progress import Progress
from ..signals import signal_of
from .cluster import default_workers, local_cluster
from .dask_run import MAX_LOSSES, run_dask
from .evaluate import Job, fmu_key
from .execution import FMU_BACKENDS, MAX_BATCH_CHUNK, Execution, auto_batch_size
from .fingerprint import code_fingerprint
from .keys import design_fingerprint, sweep_key
from .report import SchedulerLost, SweepInterrupted, SweepReport
from .serial import run_serial
from .spec import AXES, BATCHES_PER_WORKER, MAX_AUTO_BATCH, MAX_POINTS, SweepSettings, SweepSpec
from .store import FIGURE_FILE, Store
from .work import SweepRun

__all__ = ["Execution", "SchedulerLost", "SweepInterrupted", "SweepReport", "auto_batch_size", "default_workers",
           "design_fingerprint", "local_cluster", "run_sweep", "sweep_key"]

#: Re-exported for the CLI's help and the tests (their homes: :mod:`.spec`, :mod:`.execution`, :mod:`.dask_run`).
_REEXPORTED = (BATCHES_PER_WORKER, MAX_AUTO_BATCH, MAX_BATCH_CHUNK, MAX_LOSSES)
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def _check_designs(designs: Mapping[str, Design]) -> dict[str, Design]:
    if not isinstance(designs, Mapping) or not designs:
        raise InputError("--controllers: at least one controller design is needed")
    for name, d in designs.items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise InputError(f"--controllers: controller names use letters, digits, '_' or '-', got {name!r}")
        if not isinstance(d, Design):
            raise InputError(f"--controllers: {name!r} is not a Design")
    return dict(designs)


def _fmu_bytes(fmus: Mapping[str, Any], names: Sequence[str]) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for key in ("plant", *names):
        if key not in fmus:
            raise InputError(f"no FMU given for {key!r}; FMUs: {', '.join(fmus) or 'none'}")
        src = fmus[key]
        if isinstance(src, (bytes, bytearray, memoryview)):
            out[key] = bytes(src)
        else:
            path = Path(src)
            if not path.is_file():
                raise InputError(f"FMU for {key!r} not found: {path}")
            out[key] = path.read_bytes()
    return out


# ---- the run ----------------------------------------------------------------------------------------
_EXECUTION_FIELDS = {f.name for f in dataclasses.fields(Execution)}


def run_sweep(spec: SweepSpec, designs: Mapping[str, Design], out_dir: "str | os.PathLike[str]", *,
              settings: SweepSettings | None = None, fmus: Mapping[str, "bytes | str | os.PathLike[str]"] | None = None,
              execution: Execution | None = None, fresh: bool = False, figure: bool = True, color: str = "outcome",
              on_batch: Callable[[int, int], None] | None = None, backend: str = "pythonfmu",
              **options: Any) -> SweepReport:
    """Evaluate every point of ``spec`` for every design (controller) and store the results in ``out_dir``.

    Args:
        spec: the points; designs: controller name → Design (the controllers keep their design model,
            the plant gets each point's m0, m1, l).
        settings: engine, horizon, step, thresholds (default :class:`SweepSettings`).
        fmus: "plant" and each controller name → FMU path or bytes (FMU engine); default: built from the
            designs into ``out_dir/fmu`` with ``backend``.
        backend: the FMU engine's FMUs, "pythonfmu" or "native" (those built, or what ``fmus`` are); stored
            in ``sweep_settings.json`` (``info.fmu_backend``) and the report; a sweep is continued only with
            the backend it was started with.
        execution: how to run (:class:`Execution`); its fields may also be given as keywords
            (``serial=True``, ``scheduler=...``, ``client=...``, ``workers=2``, ``batch_size``, ``limit``,
            ``retries``, ``wait_workers``, ``timeout``, ``progress``, ``notify``), which override it.
        fresh: start a new sweep in ``out_dir``: the previous sweep's files are kept as ``*.previous``
            until the new one completes (put back if it stores no point); otherwise its finished points are
            kept and skipped (same settings required).
        figure: write the heat map (``color``: see :func:`ipoc_cosim.sweep.figures.heatmap`).
        on_batch: called as on_batch(points_done, n_points) after each stored batch (an exception there
            stops the sweep; the stored batches stay).

    Raises ValueError (one line) for invalid arguments or a mismatching ``out_dir``; RuntimeError (one
    line) when the cluster cannot be reached, no worker can run the sweep, or (:class:`SchedulerLost`) the
    scheduler goes away; on Ctrl-C, :class:`SweepInterrupted` once the finished points are stored and the
    tables written.
    """
    t_start = time.perf_counter()
    unknown = sorted(set(options) - _EXECUTION_FIELDS)
    if unknown:
        raise TypeError(f"run_sweep() got unexpected keyword argument(s) {', '.join(unknown)}")
    ex = dataclasses.replace(execution or Execution(), **options)
    settings = settings if settings is not None else SweepSettings()
    if not isinstance(spec, SweepSpec):
        raise InputError("spec must be a SweepSpec")
    if not isinstance(settings, SweepSettings):
        raise InputError("settings must be a SweepSettings")
    designs = _check_designs(designs)
    spec.check(settings.track_limit)
    ex.check()
    if backend not in FMU_BACKENDS:
        raise InputError(f"--backend must be one of {', '.join(FMU_BACKENDS)}, got {backend!r}")
    fmu_backend = backend if settings.engine == "fmu" else None
    if color not in ("outcome", "settle_phi", "settle_xd"):
        raise InputError(f"--color must be outcome, settle_phi or settle_xd, got {color!r}")
    names = list(designs)
    n = spec.size
    n_points = n * len(names)
    if n_points > MAX_POINTS:
        raise InputError(f"the sweep has {n_points} points ({n} x {len(names)} controllers); at most {MAX_POINTS}")
    points = spec.points()

    info = {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "n_points": n_points, "points_per_controller": n,
            "controllers": {k: {"theorem": d.theorem, "variant": d.variant, "alpha": d.alpha, "lambda": d.lam}
                            for k, d in designs.items()}, "axes": list(AXES), "code": code_fingerprint(),
            "fmu_backend": fmu_backend}
    with Store(out_dir, sweep_key(spec, settings, designs), info, fresh=fresh) as store:
        started = store.settings.get("info", {}).get("fmu_backend", fmu_backend)
        if started != fmu_backend and store.rows:
            raise InputError(f"{store.out} holds a sweep started on the {started} FMUs: continue it with --backend "
                             f"{started}, or rerun with --fresh")
        run = _prepare(store, spec, designs, points, names, settings, fmus, ex, on_batch, t_start, backend)
        run.report.fmu_backend = fmu_backend
        return _execute(run, store, spec, designs, settings, figure, color)


def _prepare(store: Store, spec: SweepSpec, designs: Mapping[str, Design], points: np.ndarray, names: list[str],
             settings: SweepSettings, fmus: Mapping[str, Any] | None, ex: Execution,
             on_batch: Callable[[int, int], None] | None, t_start: float, backend: str = "pythonfmu") -> SweepRun:
    n = spec.size
    n_points = n * len(names)
    _check_journal(store, points, names)
    skipped = len(store.rows)
    pending = [i for i in range(n_points) if i not in store.rows]
    if ex.limit is not None:
        pending = pending[:ex.limit]
    fmu_data: dict[str, bytes] = {}
    if settings.engine == "fmu" and pending:
        if fmus is None:
            from ..fmu.build import build_all

            from ..fmu.build import FMI3_SUBDIR

            fmi3 = backend == "native-fmi3"
            fmus = {k.removeprefix(f"{FMI3_SUBDIR}/"): p for k, p in build_all(
                store.out / "fmu", designs, params=next(iter(designs.values())).params,
                x0=(0.0, 0.0, 0.0, 0.0),  # a start value only: every point sets its own x0
                backend="native" if fmi3 else backend, fmi="3" if fmi3 else "2").items()}
        fmu_data = _fmu_bytes(fmus, names)
    keys = {k: fmu_key(v) for k, v in fmu_data.items()}
    token = uuid.uuid4().hex
    jobs = {name: Job(name, designs[name], settings, keys.get("plant"), keys.get(name), token) for name in names}
    executor = ("serial" if ex.serial else "dask") if pending else "nothing to do"
    report = SweepReport(store.out, n_points, skipped, 0, n_points - skipped, executor, 0, 0, 0, 0.0, 0.0,
                         dropped=store.dropped, code=code_fingerprint(), recomputed=store.recomputed)
    progress = Progress.choose(ex.progress if pending else False, n_points, skipped, f"sweep ({executor})")

    def record(rows: list[dict[str, Any]]) -> None:
        rows = [r for r in rows if int(r["point_id"]) not in store.rows]  # a batch offered twice is stored once
        if not rows:
            return
        store.append(rows)
        progress.update(len(rows))
        if on_batch is not None:
            on_batch(len(store.rows), n_points)

    return SweepRun(report, pending, n, names, points, jobs, fmu_data, record, ex, t_start, progress)


def _execute(run: SweepRun, store: Store, spec: SweepSpec, designs: Mapping[str, Design], settings: SweepSettings,
             figure: bool, color: str) -> SweepReport:
    report = run.report
    signum = 0
    lost: SchedulerLost | None = None
    failed = False
    try:
        if run.pending:
            if run.ex.serial:
                run_serial(run)
            else:
                run_dask(run)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (ipoc_cosim.signals.Terminated)
        signum = signal_of(exc)
    except SchedulerLost as exc:
        lost = exc
    except BaseException:
        failed = True
        raise
    finally:
        run.progress.close()
        report.rows = store.sorted_rows()
        # derived from the store, the one count (a Ctrl-C deferred by store.append is raised as it returns)
        report.computed = len(report.rows) - report.skipped
        report.remaining = report.n_points - len(report.rows)
        report.files = {"settings": store.settings_path, "journal": store.journal_path}
        if store.restore_previous():  # a --fresh sweep that stored nothing: the previous one is back
            report.previous = "restored"
        elif not failed or report.computed:  # a run that failed before any point writes no (empty) table
            report.files.update(store.write_tables())
            if figure and report.rows:
                from .figures import heatmap

                report.files["figure"] = heatmap(report.table(), designs, store.out / FIGURE_FILE, spec=spec,
                                                 settings=settings, color=color, n_points=report.n_points)
            if report.complete:
                store.drop_previous()
            elif store.previous_files():
                report.previous = "kept"
    if signum:
        raise SweepInterrupted(report, signum) from None
    if lost is not None:
        raise SchedulerLost(lost.where, report) from None
    return report


def _check_journal(store: Store, points: np.ndarray, names: Sequence[str]) -> None:
    """Every stored row must be the point its id stands for under the current settings."""
    n = len(points)
    for pid, row in store.rows.items():
        c, i = divmod(pid, n)
        ok = 0 <= pid < n * len(names) and row["controller"] == names[c] and all(
            row[a] == float(points[i, k]) for k, a in enumerate(AXES))
        if not ok:
            raise InputError(f"{store.journal_path} holds point {pid} that does not match these settings; "
                             f"rerun with --fresh to start over")
