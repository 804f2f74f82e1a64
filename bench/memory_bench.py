"""Peak resident memory of a 20 s, 1 ms co-simulation with full logging, in a fresh process each."""
from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = r"""
import json, sys

def hwm_kib():  # VmHWM: this process image's peak RSS (ru_maxrss would include the parent's before exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters
from ipoc_cosim.paper import PAPER
base = hwm_kib()
if sys.argv[3] == "run":
    from ipoc_cosim.cosim import simulate
    r = simulate(closed_loop_system(sys.argv[1], sys.argv[2], x0_parameters(PAPER.x0)), stop_time=20.0,
                 step=1e-3, log_inputs=("plant.u",), progress=False)
    rows, cols = len(r.data), len(r.data.dtype.names)
else:
    rows = cols = 0
print(json.dumps({"peak_kib": hwm_kib(), "imports_kib": base,
                  "rows": rows, "columns": cols}))
"""


def _measure(plant: str, ctrl: str, mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", SCRIPT, plant, ctrl, mode], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(fmus) -> dict:
    plant, ctrl = str(fmus["plant"]), str(fmus["theorem2"])
    full = _measure(plant, ctrl, "run")
    idle = _measure(plant, ctrl, "imports")
    return {"peak_rss_mib": full["peak_kib"] / 1024, "imports_only_mib": idle["peak_kib"] / 1024,
            "rows": full["rows"], "columns": full["columns"],
            "log_mib": full["rows"] * full["columns"] * 8 / 2**20}


def table(r: dict) -> list[str]:
    return ["| memory, 20 s at 1 ms, full logging | MiB |", "|---|---|",
            f"| peak RSS of the run ({r['rows']:,} rows × {r['columns']} columns) | {r['peak_rss_mib']:.0f} |",
            f"| peak RSS after the imports only | {r['imports_only_mib']:.0f} |",
            f"| the log itself (float64) | {r['log_mib']:.1f} |"]
