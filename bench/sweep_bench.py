"""Sweep benchmarks (``python -m bench --only sweep``):

1. **cluster**: points/s serial (one process) vs a Dask LocalCluster of 2 worker processes (one thread
   each) on the same FMU-engine sweep: a 6×6 (phi0, dphi0) grid for Theorem 1, Theorem 2 and LQR (108
   points), 5 s co-simulations at 1 ms. The modes alternate ``repeats`` times on one cluster (started once,
   idle during the serial runs); reported are the medians of each mode's points/s (compute phase: first
   batch submitted to last stored; the workers build their Masters lazily inside it) and of the per-pair
   ratios. Target >= 1.8x on 2 cores.
2. **batch**: a 10,000-point region-of-attraction map (100×100 over phi0 in [-1.5, 1.5] rad, dphi0 in
   [-12, 12] rad/s, Theorem 2, 10 s at 1 ms) with the batch engine, chunks over a 2-worker local cluster;
   wall time of :func:`run_sweep` without and with the cluster's start-up. Target <= 20 s (>= 500
   points/s).
3. **fmu_engine**: the FMU engine's points/s (serial, one process) on an evenly spaced subset of the same
   grid (every 250th point: 40 points), from any folder of FMUs (:func:`fmu_engine_rate`; the pythonfmu
   FMUs here, other backends by passing their folder), next to the batch engine's.
4. **rss**: worker memory on a 2-worker local cluster, FMU engine, Theorem 1, 0.2 s horizons, batches of 50:
   (a) one sweep of 20,000 points, each worker's RSS after 500, 5,000 and 20,000 points (target: within
   20 MB); (b) :data:`SWEEPS` sweeps of 50 points one after another on the same workers (long-lived
   workers; the Masters are reused, :mod:`ipoc_cosim._compat.pythonfmu`), RSS after the
   :data:`WARM`-th and after the last (target: within 5 MB).

The 1-minute load average before and after is recorded: other work on the machine distorts every number.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Mapping

import numpy as np

from ipoc_cosim.fmu import build_all, controller_model_name
from ipoc_cosim.paper import PAPER, paper_designs
from ipoc_cosim.sweep import NUMERIC_COLUMNS, SweepSettings, SweepSpec, local_cluster, run_sweep

GRID = {"phi0": "-1:1:6", "dphi0": "-6:6:6", "x_d0": 0, "dx_d0": 0}
ROA_GRID = {"phi0": "-1.5:1.5:100", "dphi0": "-12:12:100", "x_d0": 0, "dx_d0": 0}
STOP, STEP, WORKERS = 5.0, 1e-3, 2
ROA_STOP, SUBSET_EVERY = 10.0, 250
RSS_GRID = {"phi0": "-0.5:0.5:100", "dphi0": "-2:2:200", "x_d0": 0, "dx_d0": 0}  # 20,000 points
RSS_STOP, RSS_BATCH, RSS_MARKS = 0.2, 50, (500, 5000, 20000)
SWEEP_GRID = {"phi0": "-0.5:0.5:5", "dphi0": "-2:2:10", "x_d0": 0, "dx_d0": 0}  # 50 points a sweep
SWEEPS, WARM = 30, 5


def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[c], b[c], equal_nan=a[c].dtype.kind == "f") for c in NUMERIC_COLUMNS)


def _spec(grid: Mapping[str, object], p) -> SweepSpec:
    return SweepSpec.from_text({**grid, "m0": p.m0, "m1": p.m1, "l": p.l})


def fmu_folder_map(folder: "str | os.PathLike[str]", names) -> dict[str, Path]:
    """"plant" and each controller name -> its FMU in ``folder`` (``IpocPlant.fmu``, ``Pdc<Name>.fmu``)."""
    folder = Path(folder)
    out = {"plant": folder / "IpocPlant.fmu", **{n: folder / f"{controller_model_name(n)}.fmu" for n in names}}
    missing = [str(p) for p in out.values() if not p.is_file()]
    if missing:
        raise ValueError(f"FMU folder {folder} lacks {', '.join(missing)}")
    return out


def fmu_engine_rate(fmu_dir: "str | os.PathLike[str]", designs, spec: SweepSpec, settings: SweepSettings,
                    every: int = SUBSET_EVERY) -> dict:
    """FMU-engine points/s, serial, on every ``every``-th point of ``spec`` (one controller per design), with
    the FMUs of ``fmu_dir``; the same subset with the batch engine for comparison."""
    from ipoc_cosim.sweep.evaluate import Job, fmu_key, run_batch

    pts = spec.points()[::every]  # not a grid: run through the sweep's evaluator directly

    fmus = {k: Path(v).read_bytes() for k, v in fmu_folder_map(fmu_dir, designs).items()}
    out = {}
    for name, d in designs.items():
        job = Job(name, d, settings, fmu_key(fmus["plant"]), fmu_key(fmus[name]), "bench")
        run_batch(job, [0], pts[:1], fmus["plant"], fmus[name])  # load the FMUs outside the timing
        t0 = time.perf_counter()
        rows = run_batch(job, list(range(len(pts))), pts, fmus["plant"], fmus[name])
        fmu_s = time.perf_counter() - t0
        bjob = Job(name, d, SweepSettings(**{**settings.to_dict(), "engine": "batch"}), sweep="bench")
        t0 = time.perf_counter()
        brows = run_batch(bjob, list(range(len(pts))), pts)
        batch_s = time.perf_counter() - t0
        worst = max(abs(a[c] - b[c]) / max(1.0, abs(a[c])) for a, b in zip(rows, brows)
                    for c in ("peak_xd", "peak_u", "peak_phi", "peak_dphi", "final_norm")
                    if np.isfinite(a[c]) and np.isfinite(b[c]))
        out[name] = {"points": len(pts), "fmu_points_per_s": len(pts) / fmu_s,
                     "batch_points_per_s_same_subset": len(pts) / batch_s,
                     "same_status": [a["status"] for a in rows] == [b["status"] for b in brows],
                     "max_rel_difference": float(worst)}
    return out


def run_cluster(designs, fmus: Mapping[str, bytes], tmp: Path, repeats: int = 3) -> dict:
    from distributed import Client

    p = next(iter(designs.values())).params
    spec = _spec(GRID, p)
    settings = SweepSettings(stop=STOP, step=STEP, g=p.g)
    serial, cluster = [], []
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    with local_cluster(WORKERS) as lc, Client(lc) as client:
        start = time.perf_counter() - t0
        for r in range(repeats):  # interleaved, so that a change in the machine's load hits both modes
            serial.append(run_sweep(spec, designs, tmp / f"serial{r}", settings=settings, fmus=fmus,
                                    serial=True, progress=False, figure=False))
            cluster.append(run_sweep(spec, designs, tmp / f"cluster{r}", settings=settings, fmus=fmus,
                                     client=client, progress=False, figure=False))
    load_after = os.getloadavg()[0]
    s_pps = statistics.median(rep.points_per_s for rep in serial)
    c_pps = statistics.median(rep.points_per_s for rep in cluster)
    return {
        "points": serial[0].n_points, "grid": "6x6", "controllers": list(designs), "stop_s": STOP, "step_s": STEP,
        "workers": WORKERS, "repeats": repeats, "serial_points_per_s": s_pps, "cluster_points_per_s": c_pps,
        "ratio": statistics.median(c.points_per_s / s.points_per_s for s, c in zip(serial, cluster)),
        "serial_points_per_s_all": [rep.points_per_s for rep in serial],
        "cluster_points_per_s_all": [rep.points_per_s for rep in cluster],
        "workers_that_ran": [rep.workers for rep in cluster], "cluster_start_s": start,
        "load_average_1min": [load_before, load_after],
        "tables_equal": all(_same(serial[0].table(), rep.table()) for rep in serial[1:] + cluster),
    }


def run_batch_map(designs, tmp: Path) -> dict:
    p = designs["theorem2"].params
    spec = _spec(ROA_GRID, p)
    settings = SweepSettings(engine="batch", stop=ROA_STOP, step=STEP, g=p.g)
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    rep = run_sweep(spec, {"theorem2": designs["theorem2"]}, tmp / "roa", settings=settings, workers=WORKERS,
                    progress=False, figure=False)
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()[0]
    from ipoc_cosim.sweep.roa import roa_areas

    area = roa_areas(spec, {"theorem2": designs["theorem2"]}, rep.rows)[0]
    return {"points": rep.n_points, "stop_s": ROA_STOP, "step_s": STEP, "workers": WORKERS,
            "batch_size": rep.batch_size, "batches": rep.batches, "wall_s": wall,
            "compute_s": rep.compute_time, "setup_s": rep.setup_time, "points_per_s_wall": rep.n_points / wall,
            "points_per_s_compute": rep.points_per_s, "stabilised": area.stabilised,
            "roa_ratio": area.ratio, "load_average_1min": [load_before, load_after]}


def _rss() -> int:
    """This process's resident set size (bytes); run on the workers."""
    import psutil

    return psutil.Process().memory_info().rss


def run_rss(designs, fmus: Mapping[str, bytes], tmp: Path) -> dict:
    from distributed import Client

    d = {"theorem1": designs["theorem1"]}
    p = designs["theorem1"].params
    settings = SweepSettings(stop=RSS_STOP, step=STEP, g=p.g)
    fmu = {"plant": fmus["plant"], "theorem1": fmus["theorem1"]}
    marks: dict[int, dict] = {}
    with local_cluster(WORKERS) as lc, Client(lc) as client:
        def on_batch(done: int, total: int) -> None:
            for m in RSS_MARKS:
                if done >= m and m not in marks:
                    marks[m] = {w: v / 2**20 for w, v in client.run(_rss).items()}

        rep = run_sweep(_spec(RSS_GRID, p), d, tmp / "rss", settings=settings, fmus=fmu, client=client,
                        batch_size=RSS_BATCH, progress=False, figure=False, on_batch=on_batch)
        after: dict[int, dict] = {}
        for k in range(1, SWEEPS + 1):
            run_sweep(_spec(SWEEP_GRID, p), d, tmp / f"rss{k}", settings=settings, fmus=fmu, client=client,
                      batch_size=RSS_BATCH, progress=False, figure=False)
            if k in (WARM, SWEEPS):
                after[k] = {w: v / 2**20 for w, v in client.run(_rss).items()}
    first, last = RSS_MARKS[0], RSS_MARKS[-1]
    growth = {w: marks[last][w] - marks[first].get(w, marks[last][w]) for w in marks[last]}
    across = {w: after[SWEEPS][w] - after[WARM].get(w, after[SWEEPS][w]) for w in after[SWEEPS]}
    return {"points": rep.computed, "stop_s": RSS_STOP, "batch_size": RSS_BATCH, "workers": WORKERS,
            "marks": {str(m): v for m, v in marks.items()}, "growth_mb": growth, "max_growth_mb": max(growth.values()),
            "sweeps": SWEEPS, "warm": WARM, "sweep_points": _spec(SWEEP_GRID, p).size,
            "rss_after_sweeps_mb": {str(k): v for k, v in after.items()}, "across_sweeps_growth_mb": across,
            "max_across_sweeps_growth_mb": max(across.values())}


def run(repeats: int = 3, fmu_dir: "str | os.PathLike[str] | None" = None) -> dict:
    """Every sweep benchmark; ``fmu_dir``: a folder of FMUs for the FMU engine rate (default: the
    pythonfmu FMUs built here)."""
    designs = paper_designs("exact")
    p = designs["theorem2"].params
    with tempfile.TemporaryDirectory(prefix="sweep_bench_") as tmp:
        tmp = Path(tmp)
        paths = build_all(tmp / "fmu", designs, x0=PAPER.x0)
        fmus = {k: v.read_bytes() for k, v in paths.items()}
        out = {"cluster": run_cluster(designs, fmus, tmp, repeats), "batch": run_batch_map(designs, tmp)}
        subset = {"theorem2": designs["theorem2"]}
        spec, settings = _spec(ROA_GRID, p), SweepSettings(stop=ROA_STOP, g=p.g)
        out["fmu_engine"] = {"pythonfmu": fmu_engine_rate(fmu_dir or tmp / "fmu", subset, spec, settings)}
        if fmu_dir is None:  # the same subset through the native (C) FMUs, where a C compiler is present
            from ipoc_cosim.fmu.build import NATIVE_SUBDIR, native_unavailable

            why = native_unavailable()
            if why is None:
                build_all(tmp / "fmu", subset, x0=PAPER.x0, backend="native")
                out["fmu_engine"]["native"] = fmu_engine_rate(tmp / "fmu" / NATIVE_SUBDIR, subset, spec, settings)
            else:
                out["fmu_engine_native_note"] = f"not run: {why}"
        out["rss"] = run_rss(designs, fmus, tmp)
    return out


def table(r: dict) -> list[str]:
    if "cluster" not in r:  # results.json written before these rows existed
        return []
    c, b, f, m = r["cluster"], r["batch"], r["fmu_engine"], r["rss"]
    lines = [
        "| Sweep | measured | target |",
        "|---|---|---|",
        f"| FMU engine, {c['grid']} grid x {len(c['controllers'])} controllers = {c['points']} points, "
        f"{c['stop_s']:g} s at {c['step_s'] * 1e3:g} ms: serial / {c['workers']}-worker cluster points/s (median of "
        f"{c['repeats']}; load {c['load_average_1min'][0]:.2f} → {c['load_average_1min'][1]:.2f}) | "
        f"{c['serial_points_per_s']:.2f} / {c['cluster_points_per_s']:.2f} = {c['ratio']:.2f}× "
        f"(tables identical: {'yes' if c['tables_equal'] else 'NO'}) | ≥ 1.8× |",
        f"| batch engine, {b['points']}-point (phi0, dphi0) map, {b['stop_s']:g} s at {b['step_s'] * 1e3:g} ms, "
        f"{b['workers']} workers, chunks of {b['batch_size']} (load {b['load_average_1min'][0]:.2f} → "
        f"{b['load_average_1min'][1]:.2f}) | {b['wall_s']:.1f} s wall incl. cluster start "
        f"({b['points_per_s_wall']:.0f} points/s; compute {b['compute_s']:.1f} s) | ≤ 20 s, ≥ 500 points/s |",
    ]
    if r.get("fmu_engine_native_note"):
        lines.append(f"| FMU engine (native) | {r['fmu_engine_native_note']} | |")
    for backend, per in f.items():
        for name, v in per.items():
            lines.append(f"| FMU engine ({backend}) vs batch engine on the same {v['points']}-point subset, "
                         f"{name}, serial | {v['fmu_points_per_s']:.2f} vs {v['batch_points_per_s_same_subset']:.1f} "
                         f"points/s (same status: {'yes' if v['same_status'] else 'NO'}, max rel. difference "
                         f"{v['max_rel_difference']:.1e}) | |")
    if "marks" not in m:  # results.json written before the 20,000-point row existed
        return lines
    at = " / ".join(f"{max(v.values()):.1f}" for v in m["marks"].values())
    lines.append(f"| worker RSS, one FMU-engine sweep of {m['points']:,} points ({m['stop_s']:g} s runs, batches of "
                 f"{m['batch_size']}, {m['workers']} workers): after {' / '.join(f'{int(k):,}' for k in m['marks'])} "
                 f"points | {at} MB (largest worker); growth {m['max_growth_mb']:+.1f} MB | ≤ 20 MB |")
    lines.append(f"| worker RSS across {m['sweeps']} sweeps of {m['sweep_points']} points on the same workers "
                 f"(Masters reused: _compat/pythonfmu.py) | growth from sweep {m['warm']} to {m['sweeps']}: "
                 f"{m['max_across_sweeps_growth_mb']:+.1f} MB "
                 f"({m['max_across_sweeps_growth_mb'] / (m['sweeps'] - m['warm']):+.3f} MB a sweep) | ≤ 5 MB |")
    return lines


if __name__ == "__main__":
    res = run()
    print("\n".join(table(res)))
