"""What a sweep runs on a Dask worker before it trusts it: sent **by value** (cloudpickle), so that it runs
even on a worker that cannot import ``ipoc_cosim`` and can say so.

* :func:`environment`: the versions of Python and of the packages a point needs (:data:`PACKAGES`) in this
  process, each imported (a package that cannot be imported says why).
* :func:`check_worker` (on every worker when the sweep starts, and on every worker that joins later): ``None``
  when the worker can run the client's sweep: the same Python and package versions as the client (the
  per-worker form of ``Client.get_versions(check=True)``, which only raises for the whole cluster), and the
  same ``ipoc_cosim`` code (version and code hash, :mod:`.fingerprint`); else one line saying what is wrong
  ("fmpy: cannot import (ModuleNotFoundError: ...)", "runs ipoc_cosim code ...").
* :func:`run_task` (every task): the same check (cheap after the first: the imports and the fingerprint
  are done once per process), then the batch. A refused worker returns ``("refused", address, reason)`` without evaluating
  anything, and so does a worker whose batch fails on an import (its environment, not the point, is at
  fault: the points are not stored, the client runs them elsewhere); otherwise ``("rows", address,
  rows)``. The job travels pickled inside the task (``payload``), so that a worker without the package
  fails here, with a message, and not while Dask unpickles the arguments.
* :func:`grant` / :func:`revoke`: the sweep's Dask resource on a worker; :func:`stranded_keys` and
  :func:`importable` run on the scheduler (see :mod:`.vetting`, :func:`.cluster.dashboard_line`); all by
  value, so neither the workers nor the scheduler need ipoc_cosim for them.

This module imports only the standard library at the top.
"""
from __future__ import annotations

import sys
from typing import Any

__all__ = ["PACKAGES", "check_worker", "environment", "environment_problem", "importable", "run_task",
           "stranded_keys"]

#: Packages a point needs on a worker (what :mod:`ipoc_cosim.sweep.evaluate` imports, directly or through
#: the co-simulation master, and what a pythonfmu FMU imports when it loads), by import name.
PACKAGES: tuple[str, ...] = ("numpy", "scipy", "fmpy", "pythonfmu", "cloudpickle")


def _one_line(exc: BaseException) -> str:
    """``ipoc_cosim.errors.one_line(exc, typed=True)``, written here because this module runs where ipoc_cosim
    cannot be imported (tests/test_sweep_trust.py checks that the two agree)."""
    line = " | ".join(part.strip() for part in str(exc).splitlines() if part.strip())
    return f"{type(exc).__name__}: {line}" if line else type(exc).__name__


def _version(name: str) -> str:
    """The version of package ``name``, imported here; "cannot import (...)" when that fails."""
    import importlib

    try:
        module = importlib.import_module(name)
    except Exception as exc:  # noqa: BLE001 — ImportError, or whatever a broken package raises
        return f"cannot import ({_one_line(exc)})"
    version = getattr(module, "__version__", None)
    if isinstance(version, str) and version:
        return version
    try:
        from importlib.metadata import version as installed

        return installed(name)
    except Exception:  # noqa: BLE001
        return "unknown"


def environment() -> dict[str, str]:
    """``{"python": "3.11", "numpy": "2.2.1", ...}`` for this process: Python's major.minor (what the code
    sent by value needs: the same bytecode) and the version of each of :data:`PACKAGES`. Not cached in this
    module: it travels by value, and a cache would carry the client's answer to the worker."""
    return {"python": "{}.{}".format(*sys.version_info[:2]), **{p: _version(p) for p in PACKAGES}}


def environment_problem(expected: "dict[str, str] | None") -> "str | None":
    """None when this process's :func:`environment` equals ``expected`` (the client's) on every package
    named there, else the first difference, one line."""
    if not expected:
        return None
    have = environment()
    for name, want in expected.items():
        got = have.get(name) or _version(name)
        if got.startswith("cannot import"):
            return f"{name}: {got}"
        if got != want:
            return f"{name} {got}, this sweep needs {name} {want}"
    return None


def check_worker(expected: str, version: str, packages: "dict[str, str] | None" = None) -> "str | None":
    """None if this process can run the sweep whose client has code fingerprint ``expected``, package
    ``version`` and package versions ``packages`` (:func:`environment`); otherwise the reason, one line."""
    problem = environment_problem(packages)
    if problem is not None:
        return problem
    try:
        from ipoc_cosim.sweep.fingerprint import code_fingerprint
        got = code_fingerprint()
    except Exception as exc:  # noqa: BLE001 — ImportError, SyntaxError in a broken install, ...
        return f"cannot import ipoc_cosim {version} ({_one_line(exc)})"
    if got != expected:
        return f"runs ipoc_cosim code {got}, this sweep needs {expected} (another version or edited files)"
    return None


def _address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:  # noqa: BLE001 — not in a worker (serial tests)
        return "this process"


def run_task(expected: str, version: str, packages: "dict[str, str] | None", payload: bytes, plant_fmu: Any,
             controller_fmu: Any) -> tuple:
    """One batch on a worker: ("refused", address, reason) or ("rows", address, rows); a failing point
    raises :class:`ipoc_cosim.sweep.evaluate.PointError` naming the worker (Dask retries the task)."""
    address = _address()
    reason = check_worker(expected, version, packages)
    if reason is not None:
        return ("refused", address, reason)
    try:
        from ipoc_cosim.sweep.evaluate import run_payload

        return ("rows", address, run_payload(payload, plant_fmu, controller_fmu, address))
    except ImportError as exc:  # the worker's environment, not the point: the points run elsewhere
        return ("refused", address, f"cannot import what the sweep needs ({_one_line(exc)})")


def stranded_keys(worker: "str | None" = None, dask_scheduler: Any = None) -> list:
    """On the scheduler: the keys of the tasks waiting for a worker that may run them ("no-worker"), and
    with ``worker``, of the tasks queued or running there (see :mod:`ipoc_cosim.sweep.vetting`)."""
    keys = [ts.key for ts in getattr(dask_scheduler, "unrunnable", ())]
    ws = dask_scheduler.workers.get(worker) if worker else None
    return keys + [ts.key for ts in (ws.processing if ws is not None else ())]


def importable(name: str) -> bool:
    """Whether module ``name`` can be found here (run on the scheduler for the dashboard's bokeh)."""
    import importlib.util

    return importlib.util.find_spec(name) is not None


async def grant(tag: str, dask_worker: Any = None) -> None:
    """Give this worker the sweep's resource ``tag`` (one unit per thread): its tasks may run here."""
    await dask_worker.set_resources(**{tag: float(dask_worker.state.nthreads)})


async def revoke(tag: str, dask_worker: Any = None) -> None:
    """Take the sweep's resource ``tag`` away (quantity 0: none of its tasks is scheduled here any more)."""
    await dask_worker.set_resources(**{tag: 0.0})
