"""`python -m bench` (or `make bench`): every benchmark in one run → markdown on stdout + bench/results.json."""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from ipoc_cosim.atomic import atomic_write_text
from ipoc_cosim.fmu.build import build_all
from ipoc_cosim.paper import paper_designs

from . import accuracy_bench, cosim_bench, lmi_bench, memory_bench
from .common import machine

SECTIONS = ("lmi", "cosim", "accuracy", "memory", "sweep")


TABLES = (("lmi", lmi_bench.table), ("cosim", cosim_bench.table), ("accuracy", accuracy_bench.table),
          ("memory", memory_bench.table))


def render(results: dict) -> list[str]:
    """Markdown tables for every section present in results."""
    m = results["machine"]
    lines = [f"Machine: {m['platform']}, {m['cpus']} CPUs, Python {m['python']} — {m['date']}", ""]
    for key, table in TABLES:
        if key in results:
            lines += table(results[key]) + [""]
    if "sweep" in results:
        from . import sweep_bench
        lines += sweep_bench.table(results["sweep"]) + [""]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("--only", choices=SECTIONS, action="append", help="run only these sections")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    ap.add_argument("--report", action="store_true", help="print the tables of the existing results.json, run nothing")
    args = ap.parse_args(argv)
    if args.report:
        print("\n".join(render(json.loads(Path(args.out).read_text()))))
        return 0
    sections = args.only or list(SECTIONS)
    out_path = Path(args.out)
    results: dict = json.loads(out_path.read_text()) if args.only and out_path.is_file() else {}
    results["machine"] = machine()
    designs = paper_designs("exact")
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_all(Path(tmp) / "fmu", designs)
        if "lmi" in sections:
            results["lmi"] = lmi_bench.run(args.repeats)
        if "cosim" in sections:
            results["cosim"] = cosim_bench.run(fmus, designs, args.repeats)
        if "accuracy" in sections:
            results["accuracy"] = accuracy_bench.run(fmus, designs)
        if "memory" in sections:
            results["memory"] = memory_bench.run(fmus)
        if "sweep" in sections:
            from . import sweep_bench
            results["sweep"] = sweep_bench.run()
    atomic_write_text(args.out, json.dumps(results, indent=1, default=float))
    print("\n".join(render(results)))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
