"""Which Dask workers may run a sweep's tasks, enforced by the scheduler.

Every worker the scheduler knows is checked once, when the sweep first sees it (:func:`check_workers`:
:func:`ipoc_cosim.sweep.probe.check_worker` — Python and package versions, ipoc_cosim's code fingerprint).
A worker that passes gets the sweep's Dask **resource** (``ipoc-sweep-<token>``, one unit per thread,
:func:`ipoc_cosim.sweep.probe.grant`); every task of the sweep requires one unit, so the scheduler never
places it on a worker without it: a refused worker gets no task at all, not merely fewer (worker
restrictions with ``allow_other_workers=True`` are only a preference). A worker refused later (its task
handed back an import failure) has the resource taken away. A background thread checks the workers that
join during the sweep (every :data:`POLL` s).

Dask places a task waiting for a worker ("no-worker") again only when a worker joins, not when a worker
gains a resource, and a task queued on a worker whose resource is taken away waits there forever; so after
granting a worker the thread cancels this sweep's waiting tasks, and after refusing one the tasks queued on
it; the collecting loop submits them again. When no worker can run
the sweep for ``timeout`` s the thread cancels the sweep's tasks and :attr:`Vetting.stuck` says why.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable, Iterable, Mapping

from ..errors import RunError

__all__ = ["POLL", "Vetting", "check_workers", "probe_by_value"]

#: Seconds between two looks for workers that joined.
POLL = 0.5


def probe_by_value() -> Any:
    """The module :mod:`.probe`, registered with cloudpickle to travel by value."""
    import cloudpickle

    from . import probe

    cloudpickle.register_pickle_by_value(probe)  # runs on a worker that cannot import ipoc_cosim
    return probe


def check_workers(client: Any, expected: str, version: str, packages: Mapping[str, str] | None = None,
                  workers: Iterable[str] | None = None) -> dict[str, str | None]:
    """The check (:func:`ipoc_cosim.sweep.probe.check_worker`) on ``workers`` (default every current
    worker): address -> None (fine) or the reason it cannot run this sweep."""
    probe = probe_by_value()
    try:
        res = client.run(probe.check_worker, expected, version, dict(packages or {}), on_error="return",
                         workers=None if workers is None else list(workers))
    except Exception as exc:  # noqa: BLE001 — e.g. the scheduler went away meanwhile
        raise RunError(f"cannot check the Dask workers ({type(exc).__name__}: {exc})") from None
    out: dict[str, str | None] = {}
    for addr, r in res.items():
        if isinstance(r, BaseException):
            text = str(r).strip().splitlines()[0] if str(r).strip() else ""
            out[addr] = f"cannot run the check ({type(r).__name__}{': ' + text if text else ''})"
        else:
            out[addr] = r
    return out


class Vetting:
    """The good and refused workers of one sweep on ``client`` (see the module docstring).

    expected, version, packages: the client's code fingerprint, package version and package versions;
    tag: the sweep's resource name; where: the scheduler, for messages; notify: one-line notices;
    timeout (s): longest time without a good worker before the sweep gives up.
    """

    def __init__(self, client: Any, expected: str, version: str, packages: Mapping[str, str], tag: str,
                 where: str, notify: Callable[[str], None], timeout: float) -> None:
        self.client, self.expected, self.version, self.packages = client, expected, version, dict(packages)
        self.tag, self.where, self.notify, self.timeout = tag, where, notify, timeout
        self.good: set[str] = set()
        self.refused: dict[str, str] = {}
        self.stuck: str | None = None
        self._seen: set[str] = set()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._futures: Callable[[], Iterable[Any]] = lambda: ()

    # ---- checking ----
    def check_new(self) -> bool:
        """Check the workers not seen yet; forget the ones that left. True when a worker was granted."""
        current = set(self.client.nthreads())
        with self._lock:
            self.good &= current
            new = sorted(current - self._seen)
            self._seen |= set(new)
        if not new:
            return False
        granted = []
        for addr, why in check_workers(self.client, self.expected, self.version, self.packages, new).items():
            if why is None:
                granted.append(addr)
            else:
                self.refuse(addr, why)
        if granted:
            self.client.run(probe_by_value().grant, self.tag, workers=granted, on_error="ignore")
            with self._lock:
                self.good |= set(granted)
        return bool(granted)

    def refuse(self, addr: str, why: str) -> None:
        """Refuse ``addr`` for the rest of the sweep (one line), taking the sweep's resource away."""
        with self._lock:
            if addr in self.refused:
                return
            self.refused[addr] = why
            self._seen.add(addr)
            was_good = addr in self.good
            self.good.discard(addr)
        self.notify(f"worker {addr} refused: {why}")
        if was_good:  # take its resource away, then move the tasks it holds (they would wait there forever)
            try:
                self.client.run(probe_by_value().revoke, self.tag, workers=[addr], on_error="ignore")
                self._replace(addr)
            except Exception:  # noqa: BLE001 — a worker gone meanwhile gets no task anyway
                pass

    def wait_good(self, want: int, timeout: float) -> None:
        """Return once ``want`` good workers are there; RunError (one line) after ``timeout`` s."""
        self.check_new()
        if len(self.good) >= want:
            return
        self.notify(f"waiting for {want} worker(s) that can run this sweep at {self.where} "
                    f"({len(self.client.nthreads())} connected, {len(self.good)} can; at most {timeout:g} s)")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            time.sleep(POLL)
            self.check_new()
            if len(self.good) >= want:
                return
        raise RunError(f"only {len(self.good)} of {want} worker(s) at {self.where} can run this sweep within "
                       f"{timeout:g} s ({len(self.client.nthreads())} connected{self.refused_note()}) "
                       f"(--wait-workers, --timeout)")

    def refused_note(self) -> str:
        first = next(iter(self.refused.items()), None)
        return f"; refused: worker {first[0]} {first[1]}" if first else ""

    # ---- during the sweep ----
    def start(self, futures: Callable[[], Iterable[Any]]) -> None:
        """Watch for joining workers and for a sweep without good workers (``futures``: its live futures)."""
        self._futures = futures
        self._thread = threading.Thread(target=self._watch, name="ipoc-cosim worker vetting", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        alone_since: float | None = None
        while not self._stop.wait(POLL):
            try:
                granted = self.check_new()
                if granted:
                    self._replace()
                if self.good:
                    alone_since = None
                elif alone_since is None:
                    alone_since = time.monotonic()
                    self.notify(f"no worker at {self.where} can run this sweep now; waiting at most "
                                f"{self.timeout:g} s for one")
                if alone_since is None or time.monotonic() - alone_since < self.timeout:
                    continue
                self.stuck = (f"no Dask worker at {self.where} could run this sweep for {self.timeout:g} s"
                              f"{self.refused_note()} (--timeout)")
                self.client.cancel(list(self._futures()))
                return
            except Exception:  # noqa: BLE001 — the scheduler went away (the collecting loop says so), or a race
                if getattr(self.client, "status", "running") != "running":
                    return

    def _replace(self, worker: str | None = None) -> None:
        """Cancel this sweep's tasks that wait for a worker (and those queued on ``worker``); the collecting
        loop submits them again, to the workers holding the resource now."""
        stranded = set(self.client.run_on_scheduler(probe_by_value().stranded_keys, worker))
        mine = [f for f in self._futures() if f.key in stranded]
        if mine:
            self.client.cancel(mine)

    def stop(self) -> None:
        """Stop watching; take the sweep's resource away from its workers (best effort)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        with self._lock:
            good = sorted(self.good)
        if good:
            try:
                self.client.run(probe_by_value().revoke, self.tag, workers=good, on_error="ignore")
            except Exception:  # noqa: BLE001 — the cluster may be gone already
                pass
