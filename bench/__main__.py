"""`python -m bench` (or `make bench`): every benchmark in one run → markdown on stdout + bench/results.json."""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from ipoc_cosim.atomic import atomic_write_text
from ipoc_cosim.fmu_build import build_all
from ipoc_cosim.paper import paper_designs

from . import accuracy_bench, cosim_bench, lmi_bench, memory_bench
from .common import machine

SECTIONS = ("lmi", "cosim", "accuracy", "memory", "sweep")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("--only", choices=SECTIONS, action="append", help="run only these sections")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    args = ap.parse_args(argv)
    sections = args.only or list(SECTIONS)
    out_path = Path(args.out)
    results: dict = json.loads(out_path.read_text()) if args.only and out_path.is_file() else {}
    results["machine"] = machine()
    lines: list[str] = [f"Machine: {results['machine']['platform']}, {results['machine']['cpus']} CPUs, "
                        f"Python {results['machine']['python']} — {results['machine']['date']}", ""]
    designs = paper_designs("exact")
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_all(Path(tmp) / "fmu", designs)
        if "lmi" in sections:
            results["lmi"] = lmi_bench.run(args.repeats)
            lines += lmi_bench.table(results["lmi"]) + [""]
        if "cosim" in sections:
            results["cosim"] = cosim_bench.run(fmus, designs, args.repeats)
            lines += cosim_bench.table(results["cosim"]) + [""]
        if "accuracy" in sections:
            results["accuracy"] = accuracy_bench.run(fmus, designs)
            lines += accuracy_bench.table(results["accuracy"]) + [""]
        if "memory" in sections:
            results["memory"] = memory_bench.run(fmus)
            lines += memory_bench.table(results["memory"]) + [""]
        if "sweep" in sections:
            try:
                from . import sweep_bench
            except ImportError as exc:
                lines += [f"sweep benchmark not run: {exc}", ""]
            else:
                results["sweep"] = sweep_bench.run()
                lines += sweep_bench.table(results["sweep"]) + [""]
    atomic_write_text(args.out, json.dumps(results, indent=1, default=float))
    print("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
