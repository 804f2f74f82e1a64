"""One sweep point: simulate it (through the FMUs, or the sampled-data reference) and classify it.

Definitions (each point is one controller from one initial state x0 = (x_d0, dx_d0, phi0, dphi0) on a
plant with masses m0, m1 and length l; the controller keeps its design model):

* **diverged**: at some communication point t_k the logged state is non-finite or |phi(t_k)| > pi/2
  (the pendulum left the upper half-plane). ``t_diverged`` is the first such t_k (s). A run that an FMU
  stops (e.g. the plant FMU refusing a non-finite state) counts as diverged when its log up to the
  failure meets this criterion.
* **fmu_error**: an FMU stopped the co-simulation (CosimError) and the log up to the failure does not
  meet the divergence criterion; ``message`` holds the error.
* **ok**: the run reached ``stop`` without diverging.
* A Ctrl-C is never a result: :func:`run_batch` raises KeyboardInterrupt, also when the interrupt landed
  in an FMU's Python code (pythonfmu catches it and fails the step with fmi2Fatal; :meth:`Master.run`
  still reports it as CosimInterrupted, see :mod:`ipoc_cosim.cosim.interrupts`).
* **stabilised**: ok and ``final_norm`` = max_i |x_i(stop)| <= ``tol`` (SI units).
* peaks (peak_xd m, peak_u N, peak_phi rad, peak_dphi rad/s) are max |.| over the finite logged samples,
  for a diverged run only up to and including its first diverged sample (what follows depends on where
  each engine stops); ``exceeds_track``: peak_xd > track_limit.
* settle_xd, settle_phi (s): :func:`ipoc_cosim.metrics.settling_time` (inf: not settled at stop) for ok
  points; inf for diverged ones; NaN after an FMU error.
* **left_box**: some finite logged state (up to the divergence) is outside the design's modelling box, or (FMU engine) the
  controller FMU's ``in_box`` output was false at some communication point.
* V0 = x0^T Q x0 with the design's Lyapunov matrix Q (for a T–S design, V0 <= c* of
  :func:`ipoc_cosim.sweep.region.certified_region` puts x0 in the certified region; not for LQR).

Worker-side cache (FMU engine): a **module-level dict in the worker process** maps (sha256 of the plant
FMU bytes, sha256 of the controller FMU bytes, step, algorithm, thread id) to a :class:`~ipoc_cosim.cosim.Master`
built once from the bytes and reused for every later point (``Master.run`` resets the instances). It holds
at most :data:`CACHE_SIZE` Masters (least recently used closed first); :func:`clear_cache` closes them all
(the runner calls it on every worker at the end of a sweep, and atexit does in any process). A Master that
a batch is still running on (:func:`leased_master`; e.g. a batch cancelled after Ctrl-C, which its worker
thread finishes anyway) leaves the cache at once but is closed only when that batch releases it: closing
it under a running FMU step would crash the worker.
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..closed_loop import CONTROLLER, PLANT, closed_loop_system
from ..cosim import CosimError, CosimInterrupted, Master
from ..design import Design
from ..params import STATE_NAMES, Params
from .spec import AXES, SweepSettings

STATUSES: tuple[str, ...] = ("ok", "diverged", "fmu_error")
#: |phi| above this (rad) at any communication point: diverged.
PHI_DIVERGED = math.pi / 2
#: Masters kept per worker process.
CACHE_SIZE = 8
#: Longest message stored per point (characters).
MESSAGE_MAX = 400


@dataclass(frozen=True)
class Job:
    """What a worker needs to evaluate one controller's points (pickled with every task; FMU bytes travel
    separately). plant_key / controller_key: sha256 hex digests of the FMU bytes (FMU engine) or None."""

    controller: str
    design: Design
    settings: SweepSettings
    plant_key: str | None = None
    controller_key: str | None = None


def fmu_key(data: bytes) -> str:
    """sha256 hex digest of an FMU's bytes (the cache key)."""
    return hashlib.sha256(data).hexdigest()


# ---- classification ---------------------------------------------------------------------------------
def _one_line(text: str) -> str:
    line = " | ".join(part.strip() for part in str(text).splitlines() if part.strip())
    return line if len(line) <= MESSAGE_MAX else line[: MESSAGE_MAX - 1] + "…"


def classify(t: np.ndarray, x: np.ndarray, u: np.ndarray, design: Design, settings: SweepSettings,
             in_box: np.ndarray | None = None, error: str | None = None) -> dict[str, Any]:
    """The outcome columns of one run (see the module docstring).

    t (N,) s; x (N, 4) states; u (N,) N; in_box (N,) the controller's flag (or None); error: the message
    of the CosimError that stopped the run early (None: it completed). N may be 0 after an early error.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float).reshape(-1, 4)
    u = np.asarray(u, dtype=float)
    finite = np.all(np.isfinite(x), axis=1)
    with np.errstate(invalid="ignore"):
        bad = ~finite | (np.abs(x[:, 2]) > PHI_DIVERGED)
    k = int(np.argmax(bad)) if bad.any() else len(t) - 1
    upto = slice(0, k + 1)  # a diverged run is judged up to its first diverged sample
    xf = x[upto][finite[upto]]
    uf = u[upto][np.isfinite(u[upto])]

    def peak(a: np.ndarray) -> float:
        return float(np.max(np.abs(a))) if a.size else math.nan

    row: dict[str, Any] = {
        "peak_xd": peak(xf[:, 0]), "peak_u": peak(uf), "peak_phi": peak(xf[:, 2]), "peak_dphi": peak(xf[:, 3]),
    }
    row["exceeds_track"] = bool(row["peak_xd"] > settings.track_limit)
    left = bool(np.any(~design.box.contains(xf))) if xf.size else False
    if in_box is not None and len(in_box):
        left = left or bool(np.any(np.asarray(in_box, dtype=float)[upto] < 0.5))
    row["left_box"] = left
    if bad.any():
        status = "diverged"
        why = "non-finite state" if not finite[k] else f"|phi| = {abs(x[k, 2]):.6g} rad > pi/2"
        message = f"{why} at t = {t[k]:.6g} s" + (f"; {error}" if error else "")
        row.update(t_diverged=float(t[k]), final_norm=math.inf, settle_xd=math.inf, settle_phi=math.inf)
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
    row["message"] = _one_line(message)
    return row


def lyapunov_v0(design: Design, point: Sequence[float]) -> float:
    """V0 = x0^T Q x0 for a point (AXES order) with x0 = (x_d0, dx_d0, phi0, dphi0)."""
    p = dict(zip(AXES, (float(v) for v in point)))
    x0 = np.array([p["x_d0"], p["dx_d0"], p["phi0"], p["dphi0"]])
    return float(x0 @ design.Q @ x0)


# ---- the Master cache -------------------------------------------------------------------------------
class _Entry:
    """A cached Master, how many batches are running on it, and whether it left the cache."""

    __slots__ = ("master", "users", "retired")

    def __init__(self, master: Any) -> None:
        self.master = master
        self.users = 0
        self.retired = False


_MASTERS: "OrderedDict[tuple, _Entry]" = OrderedDict()
_LOCK = threading.Lock()


def _entry(job: Job, plant_fmu: bytes, controller_fmu: bytes, lease: bool) -> _Entry:
    """The cache entry for this (plant, controller, step, algorithm, thread), built on first use; ``lease``
    counts the caller as a user (release with :func:`_release`)."""
    s = job.settings
    key = (job.plant_key or fmu_key(plant_fmu), job.controller_key or fmu_key(controller_fmu), s.step,
           s.algorithm, threading.get_ident())
    with _LOCK:
        entry = _MASTERS.get(key)
        if entry is not None:
            _MASTERS.move_to_end(key)
            entry.users += int(lease)
            return entry
    entry = _Entry(Master(closed_loop_system(plant_fmu, controller_fmu), step=s.step, algorithm=s.algorithm))
    entry.users = int(lease)
    with _LOCK:
        _MASTERS[key] = entry
        evicted = []
        while len(_MASTERS) > CACHE_SIZE:
            evicted.append(_MASTERS.popitem(last=False)[1])
    for old in evicted:
        _retire(old)
    return entry


def _retire(entry: _Entry) -> bool:
    """Close a Master that left the cache now, or (True) when its last running batch releases it."""
    with _LOCK:
        entry.retired = True
        busy = entry.users > 0
    if not busy:
        entry.master.close()
    return busy


def _release(entry: _Entry) -> None:
    with _LOCK:
        entry.users -= 1
        close = entry.retired and entry.users == 0
    if close:
        entry.master.close()


def cached_master(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> Master:
    """The process's Master for this (plant, controller, step, algorithm, thread), built on first use."""
    return _entry(job, plant_fmu, controller_fmu, lease=False).master


@contextlib.contextmanager
def leased_master(job: Job, plant_fmu: bytes, controller_fmu: bytes) -> Iterator[Master]:
    """:func:`cached_master`, kept open until the block ends even if the cache drops it meanwhile
    (:func:`clear_cache` from another thread, LRU eviction)."""
    entry = _entry(job, plant_fmu, controller_fmu, lease=True)
    try:
        yield entry.master
    finally:
        _release(entry)


def cache_size() -> int:
    """Masters currently cached in this process."""
    return len(_MASTERS)


def clear_cache() -> int:
    """Empty this process's cache: close every Master, those a batch is running on once it ends (see
    :func:`leased_master`). Returns how many left the cache."""
    with _LOCK:
        entries = list(_MASTERS.values())
        _MASTERS.clear()
    for entry in entries:
        _retire(entry)
    return len(entries)


atexit.register(clear_cache)


def prepare(jobs: Sequence[Job], fmus: Mapping[str, bytes | None]) -> int:
    """Load what evaluating ``jobs`` needs in this process before the first point: the cached Masters
    (FMU engine; ``fmus`` maps "plant" and each job's controller to its bytes) or the reference module.
    Returns the number of Masters cached."""
    for job in jobs[:CACHE_SIZE]:
        if job.settings.engine == "fmu":
            plant, ctrl = fmus.get("plant"), fmus.get(job.controller)
            if plant is None or ctrl is None:
                raise ValueError(f"the fmu engine needs the plant and {job.controller!r} FMU bytes")
            cached_master(job, plant, ctrl)
        else:
            from .. import reference  # noqa: F401  (scipy.integrate: the first import costs ~0.3 s)
    return cache_size()


# ---- evaluation -------------------------------------------------------------------------------------
def _plant_parameters(p: dict[str, float], s: SweepSettings) -> dict[str, float]:
    return {"x_d0": p["x_d0"], "dx_d0": p["dx_d0"], "phi0": p["phi0"], "dphi0": p["dphi0"],
            "m0": p["m0"], "m1": p["m1"], "l": p["l"], "g": s.g, "h_max": s.h_max}


def evaluate_fmu(master: Master, job: Job, point: Sequence[float]) -> dict[str, Any]:
    """Outcome columns of one point co-simulated by ``master`` (plant instance "plant", controller
    "controller"). A CosimError is recorded (diverged or fmu_error); Ctrl-C propagates."""
    p = dict(zip(AXES, (float(v) for v in point)))
    error = None
    try:
        result = master.run(job.settings.stop, parameters={"plant": _plant_parameters(p, job.settings)},
                            progress=False)
        data = result.data
    except CosimInterrupted:
        raise
    except CosimError as exc:
        error = str(exc)
        data = exc.result.data if exc.result is not None else None
    if data is None or len(data) == 0:
        return classify(np.empty(0), np.empty((0, 4)), np.empty(0), job.design, job.settings, None,
                        error or "no data")
    x = np.column_stack([np.asarray(data[f"{PLANT}.{n}"], dtype=float) for n in STATE_NAMES])
    return classify(data["time"], x, data[f"{CONTROLLER}.u"], job.design, job.settings,
                    data[f"{CONTROLLER}.in_box"], error)


def evaluate_reference(job: Job, point: Sequence[float]) -> dict[str, Any]:
    """Outcome columns of one point on the sampled-data reference (:func:`ipoc_cosim.reference.sampled`,
    RK4 sub-steps <= h_max, the semantics of ``settings.algorithm``)."""
    from ..reference import sampled

    s = job.settings
    p = dict(zip(AXES, (float(v) for v in point)))
    plant = Params(m0=p["m0"], m1=p["m1"], l=p["l"], g=s.g)
    x0 = (p["x_d0"], p["dx_d0"], p["phi0"], p["dphi0"])
    traj = sampled(plant, job.design, x0, s.stop, s.step, semantics=s.algorithm, h_max=s.h_max)
    return classify(traj.t, traj.x, traj.u, job.design, s)


def run_batch(job: Job, ids: Sequence[int], points: np.ndarray, plant_fmu: bytes | None = None,
              controller_fmu: bytes | None = None) -> list[dict[str, Any]]:
    """Evaluate a batch of one controller's points (the Dask task). ids (k,) point ids; points (k, 7)
    in AXES order. Returns one complete result row per point (see :mod:`ipoc_cosim.sweep.store`)."""
    points = np.asarray(points, dtype=float).reshape(-1, len(AXES))
    with contextlib.ExitStack() as stack:
        if job.settings.engine == "fmu":
            if plant_fmu is None or controller_fmu is None:
                raise ValueError("the fmu engine needs the plant and controller FMU bytes")
            master = stack.enter_context(leased_master(job, plant_fmu, controller_fmu))
            evaluate = lambda pt: evaluate_fmu(master, job, pt)  # noqa: E731
        else:
            evaluate = lambda pt: evaluate_reference(job, pt)  # noqa: E731
        rows = []
        for pid, pt in zip(ids, points):
            row: dict[str, Any] = {"point_id": int(pid), "controller": job.controller}
            row.update({a: float(v) for a, v in zip(AXES, pt)})
            row.update(evaluate(pt))  # a Ctrl-C raises (Master.run: CosimInterrupted even inside an FMU)
            row["V0"] = lyapunov_v0(job.design, pt)
            rows.append(row)
    return rows

