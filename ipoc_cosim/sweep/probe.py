"""What a sweep runs on a Dask worker before it trusts it: sent **by value** (cloudpickle), so that it runs
even on a worker that cannot import ``ipoc_cosim`` and can say so.

* :func:`check_worker` (``Client.run`` on every worker when the sweep starts): ``None`` when the worker runs
  the client's code, else one line saying what is wrong ("cannot import ipoc_cosim 0.1.0 (...)", "runs
  different ipoc_cosim code ...").
* :func:`run_task` (every task): the same check (cheap after the first: the fingerprint is computed once
  per process), then the batch. A refused worker
  returns ``("refused", address, reason)`` without evaluating anything; otherwise ``("rows", address,
  rows)``. The job travels pickled inside the task (``payload``), so that a worker without the package
  fails here, with a message, and not while Dask unpickles the arguments.

This module imports only the standard library at the top.
"""
from __future__ import annotations

from typing import Any


def _address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:  # noqa: BLE001 — not in a worker (serial tests)
        return "this process"


def check_worker(expected: str, version: str) -> "str | None":
    """None if this process can run the sweep whose client has code fingerprint ``expected`` and package
    ``version``; otherwise the reason, one line."""
    try:
        from ipoc_cosim.sweep.fingerprint import code_fingerprint
        got = code_fingerprint()
    except Exception as exc:  # noqa: BLE001 — ImportError, SyntaxError in a broken install, ...
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        reason = f"cannot import ipoc_cosim {version} ({type(exc).__name__}{': ' + text if text else ''})"
    else:
        reason = None if got == expected else (f"runs ipoc_cosim code {got}, this sweep needs {expected} "
                                               f"(another version or edited files)")
    return reason


def run_task(expected: str, version: str, payload: bytes, plant_fmu: Any, controller_fmu: Any) -> tuple:
    """One batch on a worker: ("refused", address, reason) or ("rows", address, rows); a failing point
    raises :class:`ipoc_cosim.sweep.evaluate.PointError` naming the worker (Dask retries the task)."""
    address = _address()
    reason = check_worker(expected, version)
    if reason is not None:
        return ("refused", address, reason)
    from ipoc_cosim.sweep.evaluate import run_payload

    return ("rows", address, run_payload(payload, plant_fmu, controller_fmu, address))
