"""Dask clusters for sweeps: start-up, connection, worker checks, shutdown.

* :func:`local_cluster`: the default LocalCluster (one thread per worker process, SIGINT ignored, profiler
  off, dashboard on a random local port).
* :func:`scheduler_target`: what ``--scheduler`` means: ``tcp://host:port`` (any scheme), ``host:port``
  (tcp), or a scheduler file (JSON written by ``dask scheduler --scheduler-file``); without it, dask's
  config ``scheduler-address`` (also set by the environment variable ``DASK_SCHEDULER_ADDRESS``).
* :func:`connect`: a Client to an existing scheduler (its workers are checked and waited for by
  :mod:`.vetting`); :func:`dashboard_line`.
* :func:`quiet_distributed` (from :mod:`ipoc_cosim._compat.distributed`): the ``distributed`` loggers of
  this process at ERROR (or CRITICAL) meanwhile.
"""
from __future__ import annotations

import contextlib
import logging
import os
import re
import threading
import time
from pathlib import Path
from typing import Any, Iterator, Mapping

from .._compat.distributed import quiet_distributed
from ..checks import positive_int
from ..errors import InputError, RunError
from ..signals import sigint_ignored

__all__ = ["DEFAULT_TIMEOUT", "SPAWN_WAIT", "WORKER_SETUP", "connect", "dashboard_line", "default_workers",
           "describe_target", "local_cluster", "scheduler_target"]

#: The Dask preload (module name) that makes the local cluster's worker processes ignore SIGINT.
WORKER_SETUP = "ipoc_cosim.sweep.worker_setup"
#: Default longest wait (s) for the workers of an existing scheduler (the connection: dask's
#: ``distributed.comm.timeouts.connect``, 30 s by default, unless ``timeout`` is given).
DEFAULT_TIMEOUT = 300.0
_HOST_PORT = re.compile(r"^[A-Za-z0-9_.\-]+:\d{1,5}$|^\[[0-9A-Fa-f:]+\]:\d{1,5}$")
_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")


def default_workers() -> int:
    """Default size of the local cluster: the CPUs this process may run on (``os.sched_getaffinity``, which
    honours taskset / cgroup cpusets), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


_START_LOCK = threading.Lock()  # local_cluster: one start-up at a time in this process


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
        positive_int(workers, "--workers")
    n = workers or default_workers()
    made: dict[str, Any] = {}

    def start() -> None:
        try:
            made["cluster"] = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address="127.0.0.1:0", preload=[WORKER_SETUP])
        except BaseException as exc:  # noqa: BLE001 — handed to the caller below
            made["error"] = exc

    # one start-up at a time in this process: the config override, the ignored SIGINT and the set of child
    # processes counted while spawning are process-wide state (two threads starting clusters at once also
    # met distributed half-importing its dashboard: "module 'distributed.dashboard' has no attribute 'scheduler'")
    with _START_LOCK, dask.config.set({"distributed.worker.profile.enabled": False}):
        thread = threading.Thread(target=start, name="ipoc-cosim local cluster start", daemon=True)
        try:
            with _sigint_ignored_while_spawning(n, thread):
                thread.start()
            while thread.is_alive():
                thread.join(0.05)
        except KeyboardInterrupt:
            thread.join()
            if "cluster" in made:
                with quiet_distributed(True):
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
    before = _child_pids()
    with sigint_ignored() as ignoring:
        yield
        deadline = time.monotonic() + SPAWN_WAIT
        while ignoring and starter.is_alive() and len(_child_pids() - before) < n and time.monotonic() < deadline:
            time.sleep(0.005)


def scheduler_target(text: "str | os.PathLike[str] | None") -> dict[str, str] | None:
    """``{"address": ...}`` or ``{"scheduler_file": ...}`` for ``--scheduler`` (see the module docstring);
    None when neither it nor dask's config names a scheduler (then a local cluster is used)."""
    if text is None:
        import dask

        configured = dask.config.get("scheduler-address", None) or os.environ.get("DASK_SCHEDULER_ADDRESS")
        if not configured:
            return None
        text = str(configured)
    text = os.fspath(text)
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"--scheduler: expected tcp://host:port, host:port or a scheduler file, got {text!r}")
    text = text.strip()
    if "://" in text:
        scheme = text.split("://", 1)[0]
        if scheme not in _SCHEMES or not text.split("://", 1)[1]:
            raise InputError(f"--scheduler: unknown address {text!r}; expected {', '.join(s + '://' for s in _SCHEMES)}"
                             f"host:port, host:port or a scheduler file")
        return {"address": text}
    path = Path(text)
    if path.is_file():
        return {"scheduler_file": str(path)}
    if _HOST_PORT.match(text):
        return {"address": f"tcp://{text}"}
    if path.suffix == ".json" or os.sep in text:
        raise InputError(f"--scheduler: scheduler file not found: {path}")
    raise InputError(f"--scheduler: expected tcp://host:port, host:port or a scheduler file, got {text!r}")


def describe_target(target: Mapping[str, str]) -> str:
    """The scheduler of ``target`` for messages: its address, or "the scheduler in FILE"."""
    return target.get("address") or f"the scheduler in {target['scheduler_file']}"


def _the_scheduler(target: Mapping[str, str]) -> str:
    """"the Dask scheduler tcp://..." or "the Dask scheduler in FILE"."""
    return f"the Dask scheduler {target['address']}" if "address" in target else \
        f"the Dask scheduler in {target['scheduler_file']}"


def connect(target: Mapping[str, str], *, timeout: float | None = None) -> Any:
    """A ``distributed.Client`` to an existing scheduler, waiting at most ``timeout`` s for the connection
    (default: dask's connect timeout). Raises RunError (one line) when it does not happen in time; the
    workers are waited for by :meth:`ipoc_cosim.sweep.vetting.Vetting.wait_good` (good ones only)."""
    import dask
    from dask.utils import parse_timedelta
    from distributed import Client

    connect_s = float(timeout) if timeout is not None else float(
        parse_timedelta(dask.config.get("distributed.comm.timeouts.connect", "30s"), default="s"))
    try:
        with quiet_distributed(True, logging.CRITICAL):
            if "scheduler_file" in target:
                return Client(scheduler_file=target["scheduler_file"], timeout=connect_s)
            return Client(target["address"], timeout=connect_s)
    except (OSError, TimeoutError) as exc:
        raise RunError(f"cannot connect to {_the_scheduler(target)} within {connect_s:g} s "
                       f"({type(exc).__name__})") from None
    except ValueError as exc:  # an unreadable scheduler file, a malformed address
        raise InputError(f"--scheduler: {exc}") from None


def dashboard_line(client: Any) -> str | None:
    """"dashboard: <url>" when the scheduler serves one, i.e. bokeh is importable **on the scheduler** (the
    client's bokeh does not matter); else None."""
    import cloudpickle

    from . import probe

    cloudpickle.register_pickle_by_value(probe)  # the scheduler need not import ipoc_cosim
    try:
        link = client.dashboard_link
        if not link or not client.run_on_scheduler(probe.importable, "bokeh"):
            return None
    except Exception:  # noqa: BLE001 — no dashboard line is no error
        return None
    return f"dashboard: {link}"
