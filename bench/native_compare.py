"""Native vs pythonfmu FMUs: build both, run the 20 s closed loop (Theorem 2, h = 1 ms, Gauss-Seidel) through
ipoc_cosim's master on each, print the largest difference, whether the runs are bit-identical, and the wall time
per run (median of ``--repeats``). Run: ``.venv/bin/python -m bench.native_compare``.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy
import numpy as np
from fmpy import read_model_description

from ipoc_cosim.closed_loop import closed_loop_system, trajectory_columns, x0_parameters
from ipoc_cosim.cosim import Master
from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.native import build_native_fmu
from ipoc_cosim.fmu.build import build_controller_fmu, build_plant_fmu
from ipoc_cosim.paper import paper_designs
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import STATE_NAMES


HOST = Path(__file__).resolve().parents[1] / "tests" / "c_host" / "native_host.c"


def c_host_seconds(plant: Path, ctrl: Path, folder: Path, repeats: int, loops: int = 1,
                   platform: str = "linux64") -> float | None:
    """Median wall time (s) of tests/c_host/native_host.c running the 20 s loop ``loops`` times in one process
    (plain C, through FMI; process start included) on the FMUs' ``platform`` binaries: compiled with that
    platform's compiler and run natively or under its emulator (Wine, qemu; :func:`ipoc_cosim.fmu.platforms.runner`),
    or None when this is not Linux or the compiler or emulator is missing."""
    from ipoc_cosim.fmu.platforms import PLATFORMS, host_platform, runner

    p = next(q for q in PLATFORMS if q.name == platform)
    cc = (shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")) if p == host_platform() \
        else shutil.which(p.compiler)
    how = runner(p, folder / "home")
    if cc is None or sys.platform != "linux" or isinstance(how, str):
        return None
    prefix, env, as_seen = how
    exe = folder / f"native_host-{p.name}{'.exe' if p.extension == '.dll' else ''}"
    subprocess.run([cc, "-std=c99", "-O2", "-o", str(exe), str(HOST), f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    *(() if p.extension == ".dll" else ("-ldl",))], check=True)
    libs = []
    for fmu in (plant, ctrl):
        md = read_model_description(str(fmu))
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder / fmu.stem)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        libs.append((as_seen(folder / fmu.stem / "binaries" / p.name / f"{fmu.stem}{p.extension}"), md.guid, vr))
    (pl, pg, pv), (cl, cg, cv) = libs
    args = [*prefix, str(exe), pl, pg, cl, cg, str(loops), "20000", "0.001", *(repr(float(v)) for v in PAPER.x0),
            *(str(pv[n]) for n in ("u", "x_d", "dx_d", "phi", "dphi", "x_d0", "dx_d0", "phi0", "dphi0")),
            *(str(cv[n]) for n in ("x_d", "dx_d", "phi", "dphi", "u"))]
    if prefix:
        subprocess.run(args, check=True, capture_output=True, env=env)  # the emulator's first start (Wine: slow)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True, env=env)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    design = paper_designs("exact")["theorem2"]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        native = (build_native_fmu(plant_interface(design.params, PAPER.x0, 1e-3), Path(tmp) / "n"),
                  build_native_fmu(controller_interface(design), Path(tmp) / "n"))
        t_build = time.perf_counter() - t0
        python = (build_plant_fmu(Path(tmp) / "p", params=design.params, x0=PAPER.x0),
                  build_controller_fmu(design, Path(tmp) / "p"))
        runs, times = {}, {}
        for name, (plant, ctrl) in (("native", native), ("pythonfmu", python)):
            with Master(closed_loop_system(plant, ctrl, x0_parameters(PAPER.x0)), step=1e-3) as master:
                walls = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    res = master.run(20.0, progress=False)
                    walls.append(time.perf_counter() - t0)
            cols = trajectory_columns(res.data)
            runs[name] = np.column_stack([cols[n] for n in (*STATE_NAMES, "u")])
            times[name] = statistics.median(walls)
        host = c_host_seconds(native[0], native[1], Path(tmp), args.repeats)
    diff = float(np.max(np.abs(runs["native"] - runs["pythonfmu"])))
    print(f"native build (plant + controller): {t_build:.2f} s")
    print(f"20 s closed loop, 20000 steps: max |native - pythonfmu| = {diff:.3g}; "
          f"bit-identical: {runs['native'].tobytes() == runs['pythonfmu'].tobytes()}")
    for name, t in times.items():
        print(f"  {name:9s}: {t:.3f} s per run ({t / 20000 * 1e6:.1f} us per step)")
    print(f"  speed-up native vs pythonfmu: {times['pythonfmu'] / times['native']:.2f}x")
    if host is not None:
        print(f"  the same loop in the plain C host (tests/c_host/native_host.c, process start included): "
              f"{host:.3f} s ({host / 20000 * 1e6:.2f} us per step)")


if __name__ == "__main__":
    main()
