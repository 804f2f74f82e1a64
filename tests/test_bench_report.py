"""bench/README.md is generated: it is exactly ``python -m bench --report``'s output for bench/results.json, and
that holds the native FMUs' rows (issue 10) from the same run as the pythonfmu rows, with the targets' verdicts."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "bench" / "results.json"


def test_readme_is_in_sync_with_results():
    proc = subprocess.run([sys.executable, "-m", "bench", "--check"], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "in sync with" in proc.stdout


def test_the_check_notices_a_change(tmp_path):
    results = json.loads(RESULTS.read_text())
    results["cosim"]["native_master_gauss-seidel"] *= 1.01
    changed = tmp_path / "results.json"
    changed.write_text(json.dumps(results))
    proc = subprocess.run([sys.executable, "-m", "bench", "--check", "--out", str(changed)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "OUT OF SYNC" in proc.stdout


def test_native_rows_are_in_the_same_run_with_their_targets():
    r = json.loads(RESULTS.read_text())["cosim"]
    for key in ("native_master_gauss-seidel", "native_master_jacobi", "native_libcosim", "native_c_loop",
                "master_gauss-seidel", "in_process"):
        assert r.get(key), key
    assert r["native_vs_pythonfmu"] == r["native_master_gauss-seidel"] / r["master_gauss-seidel"]
    assert r["native_vs_in_process"] == r["native_master_gauss-seidel"] / r["in_process"]
    text = (REPO / "bench" / "README.md").read_text(encoding="utf-8")
    assert f"vs on the pythonfmu FMUs: {r['native_vs_pythonfmu']:.2f}× (target ≥ 2×: " in text
    assert f"vs the in-process Python loop: {r['native_vs_in_process']:.2f}× (target ≥ 0.7×: " in text
