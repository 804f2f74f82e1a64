"""Sweep throughput: points/s serial (one process) vs a Dask LocalCluster of 2 worker processes (one thread
each) on the same sweep — a 6×6 (phi0, dphi0) grid for Theorem 1, Theorem 2 and LQR (108 points), 5 s
co-simulations of the plant and controller FMUs at 1 ms.

points/s counts the compute phase (first batch submitted to last batch stored); the set-up (FMU loading
into each process, for the cluster also scattering the FMU bytes) is reported apart, and the cluster's
start-up once. The modes alternate ``repeats`` times on one cluster (started once, idle during the serial
runs); reported are the medians of each mode's points/s and of the per-pair ratios, and the 1-minute load
average before and after (other work on the machine distorts the ratio). The issue expects a ratio >= 1.7
on 2 cores.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ipoc_cosim.fmu.build import build_all
from ipoc_cosim.paper import paper_designs
from ipoc_cosim.sweep import NUMERIC_COLUMNS, SweepSettings, SweepSpec, local_cluster, run_sweep

GRID = {"phi0": "-1:1:6", "dphi0": "-6:6:6", "x_d0": 0, "dx_d0": 0}
STOP, STEP, WORKERS = 5.0, 1e-3, 2


def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[c], b[c], equal_nan=a[c].dtype.kind == "f") for c in NUMERIC_COLUMNS)


def run(repeats: int = 3) -> dict:
    from distributed import Client

    designs = paper_designs("exact")
    p = next(iter(designs.values())).params
    spec = SweepSpec.from_text({**GRID, "m0": p.m0, "m1": p.m1, "l": p.l})
    settings = SweepSettings(stop=STOP, step=STEP, g=p.g)
    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp:
        fmus = {k: v.read_bytes() for k, v in build_all(Path(tmp) / "fmu", designs).items()}
        serial, cluster = [], []
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        with local_cluster(WORKERS) as lc, Client(lc) as client:
            start = time.perf_counter() - t0
            for r in range(repeats):  # interleaved, so that a change in the machine's load hits both modes
                serial.append(run_sweep(spec, designs, Path(tmp) / f"serial{r}", settings=settings, fmus=fmus,
                                        serial=True, progress=False, figure=False))
                cluster.append(run_sweep(spec, designs, Path(tmp) / f"cluster{r}", settings=settings, fmus=fmus,
                                         client=client, progress=False, figure=False))
        load_after = os.getloadavg()[0]
    s_pps = statistics.median(rep.points_per_s for rep in serial)
    c_pps = statistics.median(rep.points_per_s for rep in cluster)
    s_wall = statistics.median(rep.setup_time + rep.compute_time for rep in serial)
    c_wall = statistics.median(rep.setup_time + rep.compute_time for rep in cluster)
    return {
        "points": serial[0].n_points, "grid": "6x6", "controllers": list(designs), "stop_s": STOP, "step_s": STEP,
        "workers": WORKERS, "repeats": repeats, "batch_size_serial": serial[0].batch_size,
        "batch_size_cluster": cluster[0].batch_size,
        "serial_points_per_s": s_pps, "cluster_points_per_s": c_pps,
        "ratio": statistics.median(c.points_per_s / s.points_per_s for s, c in zip(serial, cluster)),
        "serial_points_per_s_all": [rep.points_per_s for rep in serial],
        "cluster_points_per_s_all": [rep.points_per_s for rep in cluster],
        "serial_setup_s": statistics.median(rep.setup_time for rep in serial),
        "cluster_setup_s": statistics.median(rep.setup_time for rep in cluster),
        "cluster_start_s": start,
        "serial_wall_s": s_wall, "cluster_wall_s": c_wall, "wall_ratio": s_wall / c_wall,
        "wall_ratio_with_start": s_wall / (c_wall + start),
        "load_average_1min": [load_before, load_after],
        "tables_equal": all(_same(serial[0].table(), rep.table()) for rep in serial[1:] + cluster),
    }


def table(r: dict) -> list[str]:
    return [
        f"| Sweep ({r['grid']} grid x {len(r['controllers'])} controllers = {r['points']} points, "
        f"{r['stop_s']:g} s at {r['step_s'] * 1e3:g} ms, FMUs) | serial | local cluster ({r['workers']} workers) "
        "| ratio | target |",
        "|---|---|---|---|---|",
        f"| points/s (compute phase, median of {r['repeats']}; load avg {r['load_average_1min'][0]:.2f} → "
        f"{r['load_average_1min'][1]:.2f}) | {r['serial_points_per_s']:.2f} | "
        f"{r['cluster_points_per_s']:.2f} | {r['ratio']:.2f}× | ≥ 1.7× |",
        f"| wall incl. set-up (FMU loading) | {r['serial_wall_s']:.2f} s | {r['cluster_wall_s']:.2f} s | "
        f"{r['wall_ratio']:.2f}× | |",
        f"| cluster start-up (once) | | {r['cluster_start_s']:.2f} s | {r['wall_ratio_with_start']:.2f}× incl. | |",
        f"| tables identical (numeric columns) | | {'yes' if r['tables_equal'] else 'NO'} | | |",
    ]


if __name__ == "__main__":
    res = run()
    print("\n".join(table(res)))
