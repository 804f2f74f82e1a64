"""One sweep point: simulate it (through the FMUs, or the sampled-data reference) and classify it.

Definitions (each point is one controller from one initial state x0 = (x_d0, dx_d0, phi0, dphi0) on a
plant with masses m0, m1 and length l; the controller keeps its design model):

* The judge (:mod:`ipoc_cosim.judge`, the rules and limits of ``run`` and ``simulate``) gives each run its
  verdict: **diverged** when at some communication point t_k the logged state is non-finite or |phi(t_k)| >
  pi/2 (the pendulum left the upper half-plane; ``t_diverged`` is the first such t_k, s), when the plant FMU
  stopped the run because its state became non-finite (``t_diverged``: the start of that step), or when the run
  completed with the Lyapunov value V ending above its start value (``t_diverged`` = stop; V is the controller
  FMU's output on the FMU engine, the design's V at the states on the others,
  :func:`ipoc_cosim.judge.design_lyapunov`).
* **fmu_error**: an FMU stopped the co-simulation (CosimError) and the judge does not call the run diverged;
  ``message`` holds the error.
* **ok**: the run reached ``stop`` without diverging (the judge's "completed" or "left the box").
* A Ctrl-C is never a result: :func:`run_batch` raises KeyboardInterrupt, also when the interrupt landed
  in an FMU's Python code (pythonfmu catches it and fails the step with fmi2Fatal; :meth:`Master.run`
  still reports it as CosimInterrupted, see :func:`ipoc_cosim.signals.sigint_watch`).
* **stabilised**: ok and ``final_norm`` = max_i |x_i(stop)| <= ``tol`` (SI units).
* peaks (peak_xd m, peak_u N, peak_phi rad, peak_dphi rad/s) are max |.| over the finite logged samples,
  for a diverged run only up to and including its first diverged sample (what follows depends on where
  each engine stops); ``exceeds_track``: peak_xd > track_limit.
* settle_xd, settle_phi (s): :func:`ipoc_cosim.metrics.settling_time` (inf: not settled at stop) for ok
  points; inf for diverged ones; NaN after an FMU error.
* **left_box**: the judge's box rule: some finite logged state (up to the divergence) is outside the design's
  modelling box, or (FMU engine) the controller FMU's ``in_box`` output was false at some communication point.
* V0 = x0^T Q x0 with the design's Lyapunov matrix Q (for a T–S design, V0 <= c* of
  :func:`ipoc_cosim.sweep.region.certified_region` puts x0 in the certified region; not for LQR).

Worker-side cache (FMU engine): a **plain per-process dict per sweep** (:attr:`Job.sweep`, a token of one
run of :func:`ipoc_cosim.sweep.runner.run_sweep`) maps (sha256 of the plant FMU bytes, sha256 of the
controller FMU bytes, step, algorithm) to the Masters built from those bytes; a batch takes a free one (or
builds one on first use: there is no separate set-up step, any process prepares itself lazily) and puts it
back when it ends (``Master.run`` resets the instances). Threads of one worker never share a Master: each
running batch holds its own. :func:`clear_cache` drops one sweep's Masters (the runner calls it on every
worker when its sweep ends; other sweeps' caches stay) into a small process-wide pool that a later sweep
with the same FMU bytes takes them from (:mod:`ipoc_cosim._compat.pythonfmu`: pythonfmu leaks memory on every
instantiation), or closes all of them (atexit). A Master that a batch is still running on (e.g. a batch
cancelled after Ctrl-C, which its worker thread finishes anyway) leaves the cache at once but goes to the
pool only when that batch releases it: closing it under a running FMU step would crash the worker.

Errors: an exception other than a CosimError while evaluating a point (a bug, a worker problem) raises
:class:`PointError` naming the point (and, on Dask, the worker); the runner retries the task and then
records the point as ``fmu_error`` with that message (:func:`error_row`).
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import math
import threading
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numpy as np

from ..closed_loop import CONTROLLER, PLANT, closed_loop_system, plant_blew_up
from ..cosim import CosimError, CosimInterrupted, Master
from ..design import Design
from ..errors import InputError, RunError, one_line
from ..judge import design_lyapunov, judge
from ..params import STATE_NAMES, Params
from .._compat import pythonfmu as pythonfmu_compat
from .spec import AXES, SweepSettings

__all__ = ["Job", "MESSAGE_MAX", "PointError", "cache_size", "cached_master", "classify",
           "clear_cache", "describe", "error_row", "evaluate_fmu", "evaluate_reference", "fmu_key", "leased_master",
           "lyapunov_v0", "run_batch", "run_payload"]
#: Longest message stored per point (characters).
MESSAGE_MAX = 400


@dataclass(frozen=True)
class Job:
    """What a worker needs to evaluate one controller's points (pickled with every task; FMU bytes travel
    separately). plant_key / controller_key: sha256 hex digests of the FMU bytes (FMU engine) or None; sweep:
    the token of the sweep run whose worker cache it uses."""

    controller: str
    design: Design
    settings: SweepSettings
    plant_key: str | None = None
    controller_key: str | None = None
    sweep: str = ""


def fmu_key(data: bytes) -> str:
    """sha256 hex digest of an FMU's bytes (the cache key)."""
    return hashlib.sha256(data).hexdigest()


# ---- classification ---------------------------------------------------------------------------------
def classify(t: np.ndarray, x: np.ndarray, u: np.ndarray, design: Design, settings: SweepSettings,
             in_box: np.ndarray | None = None, error: str | None = None,
             lyapunov: "tuple[float, float] | None" = None, blew_up_at: float | None = None) -> dict[str, Any]:
    """The outcome columns of one run (see the module docstring), from the judge's verdict
    (:func:`ipoc_cosim.judge.judge`).

    t (N,) s; x (N, 4) states; u (N,) N; in_box (N,) the controller's flag (or None); error: the message
    of the CosimError that stopped the run early (None: it completed); lyapunov: V at the first and the last
    sample (the controller's, or :func:`ipoc_cosim.judge.design_lyapunov`; None: V is not judged); blew_up_at
    (s): the plant stopped the run on a non-finite state in the step from then. N may be 0 after an early
    error.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float).reshape(-1, 4)
    u = np.asarray(u, dtype=float)
    verdict = judge(t, x, lyapunov=lyapunov, in_box=in_box, box=design.box, complete=error is None,
                    blew_up_at=blew_up_at)
    upto = verdict.judged(len(t))  # a diverged run is judged up to its first diverged sample
    xu = x[upto]
    xf = xu[np.all(np.isfinite(xu), axis=1)]
    uf = u[upto][np.isfinite(u[upto])]

    def peak(a: np.ndarray) -> float:
        return float(np.max(np.abs(a))) if a.size else math.nan

    row: dict[str, Any] = {
        "peak_xd": peak(xf[:, 0]), "peak_u": peak(uf), "peak_phi": peak(xf[:, 2]), "peak_dphi": peak(xf[:, 3]),
    }
    row["exceeds_track"] = bool(row["peak_xd"] > settings.track_limit)
    row["left_box"] = verdict.left_box
    if verdict.diverged:
        status = "diverged"
        message = verdict.reason + (f"; {error}" if error else "")
        row.update(t_diverged=verdict.t_diverged, final_norm=math.inf, settle_xd=math.inf, settle_phi=math.inf)
    elif error is not None:
        status, message = "fmu_error", error
        row.update(t_diverged=math.nan, final_norm=math.nan, settle_xd=math.nan, settle_phi=math.nan)
    else:
        from ..metrics import settling_time

        status, message = "ok", ""
        row.update(t_diverged=math.nan, final_norm=float(np.max(np.abs(x[-1]))),
                   settle_xd=settling_time(t, x[:, 0], settings.band),
                   settle_phi=settling_time(t, x[:, 2], settings.band))
    row["status"] = status
    row["stabilised"] = bool(status == "ok" and row["final_norm"] <= settings.tol)
    row["message"] = one_line(message, MESSAGE_MAX)
    return row


def end_lyapunov(design: Design, x: np.ndarray) -> "tuple[float, float] | None":
    """V of the design at the first and the last of the states x (N, 4) (None when N is 0), for the judge's rule
    2 on an engine without a controller FMU."""
    return (design_lyapunov(design, x[0]), design_lyapunov(design, x[-1])) if len(x) else None


def lyapunov_v0(design: Design, point: Sequence[float]) -> float:
    """V0 = x0^T Q x0 for a point (AXES order) with x0 = (x_d0, dx_d0, phi0, dphi0)."""
    p = dict(zip(AXES, (float(v) for v in point)))
    x0 = np.array([p["x_d0"], p["dx_d0"], p["phi0"], p["dphi0"]])
    return float(x0 @ design.Q @ x0)


# ---- the Master cache -------------------------------------------------------------------------------
class _Entry:
    """A cached Master, its cache key, whether a batch runs on it, and whether it left the cache."""

    __slots__ = ("master", "key", "busy", "retired")

    def __init__(self, master: Any, key: tuple) -> None:
        self.master, self.key = master, key
        self.busy = False
        self.retired: str | None = None  # left the cache: "pool" (kept for a later sweep) or "close"


#: sweep token -> (plant sha256, controller sha256, step, algorithm) -> the Masters built for it.
_CACHES: dict[str, dict[tuple, list[_Entry]]] = {}
#: Sweeps whose cache was cleared: a cancelled task of theirs that still starts here builds an uncached
#: Master, closed when it ends (nothing of an ended sweep stays on a shared worker).
_ENDED: set[str] = set()
_LOCK = threading.Lock()


def _key(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> tuple:
    s = job.settings
    return (job.plant_key or fmu_key(plant_fmu), job.controller_key or fmu_key(controller_fmu), s.step, s.algorithm)


def _checkout(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> _Entry:
    """A free Master of this sweep for these FMUs and settings, marked busy; built on first use."""
    key = _key(job, plant_fmu, controller_fmu)
    with _LOCK:
        for entry in _CACHES.get(job.sweep, {}).get(key, ()):
            if not entry.busy:
                entry.busy = True
                return entry
    s = job.settings
    master = pythonfmu_compat.take_master(key)  # an earlier sweep's, for the same bytes and settings
    if master is None:
        master = Master(closed_loop_system(plant_fmu, controller_fmu), step=s.step, algorithm=s.algorithm)
    entry = _Entry(master, key)
    entry.busy = True
    with _LOCK:
        if job.sweep and job.sweep in _ENDED:  # a task that started after its sweep ended: not cached
            entry.retired = "pool"
        else:
            _CACHES.setdefault(job.sweep, {}).setdefault(key, []).append(entry)
    return entry


def _checkin(entry: _Entry) -> None:
    with _LOCK:
        entry.busy = False
        retired = entry.retired
    if retired == "pool":
        pythonfmu_compat.keep_master(entry.key, entry.master)
    elif retired:
        entry.master.close()


def cached_master(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> Master:
    """A Master of the job's sweep for these FMU bytes, step and algorithm (built on first use), left free
    in the cache."""
    entry = _checkout(job, plant_fmu, controller_fmu)
    _checkin(entry)
    return entry.master


@contextlib.contextmanager
def leased_master(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> Iterator[Master]:
    """A Master of the job's sweep held by this block alone; kept open until the block ends even if
    :func:`clear_cache` (from another thread) drops it meanwhile."""
    entry = _checkout(job, plant_fmu, controller_fmu)
    try:
        yield entry.master
    finally:
        _checkin(entry)


def cache_size(sweep: str | None = None) -> int:
    """Masters currently cached in this process (of one sweep, or of all)."""
    with _LOCK:
        caches = [_CACHES.get(sweep, {})] if sweep is not None else list(_CACHES.values())
        return sum(len(v) for c in caches for v in c.values())


def clear_cache(sweep: str | None = None) -> int:
    """Drop one sweep's Masters: the idle ones go to :mod:`ipoc_cosim._compat.pythonfmu`'s pool for a later sweep with
    the same FMUs, those a batch is running on when that batch ends (see :func:`leased_master`). With
    ``sweep`` None, close every Master of this process, the pool's too (atexit). Returns how many left
    the sweep caches."""
    with _LOCK:
        if sweep is None:
            dropped = list(_CACHES.values())
            _CACHES.clear()
        else:
            dropped = [_CACHES.pop(sweep, {})]
            if sweep:
                _ENDED.add(sweep)
        entries = [e for c in dropped for v in c.values() for e in v]
        idle = []
        for e in entries:
            e.retired = "close" if sweep is None else "pool"
            if not e.busy:
                idle.append(e)
    for e in idle:
        if sweep is None:
            e.master.close()
        else:
            pythonfmu_compat.keep_master(e.key, e.master)
    if sweep is None:
        pythonfmu_compat.clear_pool()
    return len(entries)


atexit.register(clear_cache)


class PointError(RunError):
    """Evaluating a point raised something other than a CosimError. point: its id (None: the batch failed
    before any point); worker: the Dask worker's address (None: serial)."""

    def __init__(self, point: int | None, message: str, worker: str | None = None) -> None:
        self.point, self.message, self.worker = point, message, worker
        where = (f"worker {worker}, " if worker else "") + (f"point {point}" if point is not None else "batch")
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple:
        return (PointError, (self.point, self.message, self.worker))


def describe(exc: BaseException) -> str:
    """One line for an exception: its type and message (``SyntaxError: ...``, never ``None``)."""
    text = one_line(exc, MESSAGE_MAX)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# ---- evaluation -------------------------------------------------------------------------------------
def _plant_parameters(p: dict[str, float], s: SweepSettings) -> dict[str, float]:
    return {"x_d0": p["x_d0"], "dx_d0": p["dx_d0"], "phi0": p["phi0"], "dphi0": p["dphi0"],
            "m0": p["m0"], "m1": p["m1"], "l": p["l"], "g": s.g, "h_max": s.h_max}


def evaluate_fmu(master: Master, job: Job, point: Sequence[float]) -> dict[str, Any]:
    """Outcome columns of one point co-simulated by ``master`` (plant instance "plant", controller
    "controller"). A CosimError is recorded (diverged or fmu_error); Ctrl-C propagates."""
    p = dict(zip(AXES, (float(v) for v in point)))
    error, blew_up_at = None, None
    try:
        result = master.run(job.settings.stop, parameters={"plant": _plant_parameters(p, job.settings)},
                            progress=False)
        data = result.data
    except CosimInterrupted:
        raise
    except CosimError as exc:
        error, blew_up_at = str(exc), plant_blew_up(exc)
        data = exc.result.data if exc.result is not None else None
    if data is None or len(data) == 0:
        return classify(np.empty(0), np.empty((0, 4)), np.empty(0), job.design, job.settings, None,
                        error or "no data", blew_up_at=blew_up_at)
    x = np.column_stack([np.asarray(data[f"{PLANT}.{n}"], dtype=float) for n in STATE_NAMES])
    v = data[f"{CONTROLLER}.V"]
    return classify(data["time"], x, data[f"{CONTROLLER}.u"], job.design, job.settings,
                    data[f"{CONTROLLER}.in_box"], error, lyapunov=(v[0], v[-1]), blew_up_at=blew_up_at)


def evaluate_reference(job: Job, point: Sequence[float]) -> dict[str, Any]:
    """Outcome columns of one point on the sampled-data reference (:func:`ipoc_cosim.reference.sampled`,
    RK4 sub-steps <= h_max, the semantics of ``settings.algorithm``)."""
    from ..reference import sampled

    s = job.settings
    p = dict(zip(AXES, (float(v) for v in point)))
    plant = Params(m0=p["m0"], m1=p["m1"], l=p["l"], g=s.g)
    x0 = (p["x_d0"], p["dx_d0"], p["phi0"], p["dphi0"])
    traj = sampled(plant, job.design, x0, s.stop, s.step, semantics=s.algorithm, h_max=s.h_max)
    return classify(traj.t, traj.x, traj.u, job.design, s, lyapunov=end_lyapunov(job.design, traj.x))


def _base_row(job: Job, pid: int, point: Sequence[float]) -> dict[str, Any]:
    row: dict[str, Any] = {"point_id": int(pid), "controller": job.controller}
    row.update({a: float(v) for a, v in zip(AXES, point)})
    return row


def _finish_row(row: dict[str, Any], job: Job, point: Sequence[float]) -> dict[str, Any]:
    from .fingerprint import code_fingerprint

    row["V0"] = lyapunov_v0(job.design, point)
    row["code"] = code_fingerprint()
    return row


def error_row(job: Job, pid: int, point: Sequence[float], message: str) -> dict[str, Any]:
    """The result row of a point that could not be evaluated (status ``fmu_error``, ``message``)."""
    row = _base_row(job, pid, point)
    row.update(classify(np.empty(0), np.empty((0, 4)), np.empty(0), job.design, job.settings, None, message))
    return _finish_row(row, job, point)


def run_batch(job: Job, ids: Sequence[int], points: np.ndarray, plant_fmu: bytes | None = None,
              controller_fmu: bytes | None = None) -> list[dict[str, Any]]:
    """Evaluate a batch of one controller's points (the Dask task). ids (k,) point ids; points (k, 7)
    in AXES order. Returns one complete result row per point (see :mod:`ipoc_cosim.sweep.store`).

    Raises :class:`PointError` when a point (or the set-up before the first one) raises anything but a
    CosimError; KeyboardInterrupt and ImportError (the process's environment, not the point: see
    :func:`ipoc_cosim.sweep.probe.run_task`) propagate."""
    points = np.asarray(points, dtype=float).reshape(-1, len(AXES))
    if job.settings.engine == "batch":
        from .batch import simulate_batch

        try:
            outcomes = simulate_batch(job.design, job.settings, points)
        except ImportError:  # the worker's environment, not the points (see probe.run_task)
            raise
        except Exception as exc:  # noqa: BLE001 — reported with the batch's first point
            raise PointError(int(ids[0]) if len(ids) else None, describe(exc)) from None
        return [_finish_row({**_base_row(job, pid, pt), **out}, job, pt) for pid, pt, out in zip(ids, points, outcomes)]
    with contextlib.ExitStack() as stack:
        if job.settings.engine == "fmu":
            if plant_fmu is None or controller_fmu is None:
                raise InputError("the fmu engine needs the plant and controller FMU bytes")
            try:
                master = stack.enter_context(leased_master(job, plant_fmu, controller_fmu))
            except ImportError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise PointError(None, f"loading the FMUs: {describe(exc)}") from None
            evaluate = lambda pt: evaluate_fmu(master, job, pt)  # noqa: E731
        else:
            evaluate = lambda pt: evaluate_reference(job, pt)  # noqa: E731
        rows = []
        for pid, pt in zip(ids, points):
            row = _base_row(job, pid, pt)
            try:
                row.update(evaluate(pt))  # a Ctrl-C raises (Master.run: CosimInterrupted even inside an FMU)
            except (KeyboardInterrupt, CosimInterrupted, ImportError):
                raise
            except Exception as exc:  # noqa: BLE001 — named and retried by the runner
                raise PointError(int(pid), describe(exc)) from None
            rows.append(_finish_row(row, job, pt))
    return rows


def run_payload(payload: bytes, plant_fmu: bytes | None, controller_fmu: bytes | None,
                worker: str | None) -> list[dict[str, Any]]:
    """:func:`run_batch` on a pickled (job, ids, points) (what :mod:`.probe` hands over on a worker);
    a :class:`PointError` gets the worker's address."""
    import pickle

    job, ids, points = pickle.loads(payload)
    try:
        return run_batch(job, ids, points, plant_fmu, controller_fmu)
    except PointError as exc:
        raise PointError(exc.point, exc.message, worker) from None
