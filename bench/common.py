"""Timing helpers and the machine/version record."""
from __future__ import annotations

import platform
import statistics
import time
from importlib import metadata
from typing import Callable


def median_time(fn: Callable[[], object], repeats: int = 5, warmup: int = 0) -> tuple[float, list[float]]:
    """Median wall time (s) of fn() over repeats, after warmup calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def machine() -> dict:
    import os
    versions = {}
    for pkg in ("numpy", "scipy", "cvxpy", "clarabel", "fmpy", "pythonfmu", "libcosimpy", "dask", "distributed"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {"python": platform.python_version(), "platform": platform.platform(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "versions": versions, "date": time.strftime("%Y-%m-%d %H:%M:%S")}
