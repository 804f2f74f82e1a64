"""The figures the README shows (docs/figures/) are what ``ipoc-cosim run`` draws now (``make figures``)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
RUN_FIGURES = ("fig2_cart_position.png", "fig3_cart_velocity.png", "fig4_pendulum_angle.png",
               "fig5_angular_velocity.png", "fig6_control_signal.png")
# RMS pixel difference allowed (0-255 scale): room for font rasterisation, none for a moved curve
TOL = 1.0


def test_the_readme_links_the_committed_figures():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in (*RUN_FIGURES, "sweep_heatmap.png"):
        assert (FIGURES / name).is_file(), name
        assert f"](docs/figures/{name})" in readme, name
    assert "](results/" not in readme  # results/ is git-ignored


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout")
def test_what_run_and_sweep_write_is_git_ignored():
    # what `make run` / `ipoc-cosim run` and `ipoc-cosim sweep` write, so neither dirties `git status`
    written = ["results/summary.json", "results/theorem1.csv", "results/fig2_cart_position.png",
               "results/fmu/IpocPlant.fmu", "results/sweep/sweep_heatmap.png", "results/sweep/sweep_journal.csv"]
    proc = subprocess.run(["git", "check-ignore", "--no-index", *written], cwd=ROOT, capture_output=True, text=True)
    assert sorted(proc.stdout.split()) == sorted(written)
    tracked = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True).stdout
    assert tracked.split() == []


@pytest.mark.slow
def test_committed_figures_are_what_run_draws(tmp_path):
    from matplotlib.testing.compare import compare_images

    proc = subprocess.run([sys.executable, "-m", "ipoc_cosim.cli", "run", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in RUN_FIGURES:
        diff = compare_images(str(FIGURES / name), str(tmp_path / name), tol=TOL, in_decorator=True)
        assert diff is None, f"docs/figures/{name} is stale (run `make figures`): RMS {diff['rms']:.2f} > {TOL}"
