"""Dask worker preload of the sweep's local cluster (:func:`ipoc_cosim.sweep.cluster.local_cluster`): the
worker processes ignore SIGINT.

A Ctrl-C in a terminal sends SIGINT to the whole foreground process group, which includes the local
cluster's worker processes. Left alone, each of them dies with a KeyboardInterrupt traceback while the
scheduler warns about lost results. Only the main process should handle the interrupt: it stores what
has finished, then closes the cluster, which stops the workers (they also exit when the main process
dies). Kept free of heavy imports; Dask imports it by name (``preload=[__name__]``).
"""
from __future__ import annotations

from typing import Any

from ..signals import ignore_sigint

__all__ = ["dask_setup"]


def dask_setup(worker: Any) -> None:
    """Dask preload hook, called in each worker process when its Worker starts."""
    ignore_sigint()
