"""The figures the docs show (docs/figures/) are what ``ipoc-cosim run`` draws now (``make figures``), and the
tables docs/design.md quotes are what it prints (``make docs``)."""
from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

from shared_runs import RUNS

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
RUN_FIGURES = ("fig2_cart_position.png", "fig3_cart_velocity.png", "fig4_pendulum_angle.png",
               "fig5_angular_velocity.png", "fig6_control_signal.png")
# RMS pixel difference allowed (0-255 scale): room for font rasterisation, none for a moved curve
TOL = 1.0


def test_the_docs_link_the_committed_figures():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    pages = "".join(p.read_text(encoding="utf-8") for p in sorted((ROOT / "docs").glob("*.md")))
    for name in (*RUN_FIGURES, "sweep_heatmap.png"):
        assert (FIGURES / name).is_file(), name
        assert f"](docs/figures/{name})" in readme or f"](figures/{name})" in pages, name
    assert "](results/" not in readme + pages  # results/ is git-ignored


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout")
def test_what_run_and_sweep_write_is_git_ignored():
    # what `make run` / `ipoc-cosim run` and `ipoc-cosim sweep` write, so neither dirties `git status`
    written = ["results/summary.json", "results/theorem1.csv", "results/fig2_cart_position.png",
               "results/fmu/IpocPlant.fmu", "results/sweep/sweep_heatmap.png", "results/sweep/sweep_journal.csv"]
    proc = subprocess.run(["git", "check-ignore", "--no-index", *written], cwd=ROOT, capture_output=True, text=True)
    assert sorted(proc.stdout.split()) == sorted(written)
    tracked = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True).stdout
    assert tracked.split() == []


@pytest.fixture(scope="module")
def fresh_run(real_run):
    """``ipoc-cosim run`` into a fresh folder (the session's real run, tests/shared_runs.py): (the folder, its
    stdout)."""
    return real_run.out, real_run.stdout


def _generator():
    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_the_design_page_tables_are_what_run_prints(fresh_run, real_run_paper):
    gen = _generator()
    blocks = gen.blocks((ROOT / "docs" / "design.md").read_text(encoding="utf-8"))
    table = "\n".join(line for line in fresh_run[1].splitlines() if line.startswith("|"))
    assert blocks["ipoc-cosim run"] == table, "docs/design.md is stale: run `make docs`"
    # the session's `run --quiet --model paper`: what gen.run_table runs for this block, filtered the same way
    assert ("--quiet", *gen.RUN_TABLES["ipoc-cosim run --model paper"]) == RUNS["real_run_paper"]
    paper = "\n".join(line for line in real_run_paper.stdout.splitlines() if line.startswith("|"))
    assert blocks["ipoc-cosim run --model paper"] == paper, "docs/design.md is stale: run `make docs`"


@pytest.mark.slow
def test_the_certified_designs_keep_the_paper_x0_in_their_certified_set(fresh_run):
    import json

    summary = json.loads((fresh_run[0] / "summary.json").read_text())
    assert list(summary["designs"]) == ["theorem1", "theorem2", "lqr", "certified", "fuzzy"]
    for name in ("certified", "fuzzy"):                   # in_region true at every macro step of the 20 s run
        assert summary["designs"][name]["in_certified_set_throughout"] is True, name
    assert summary["designs"]["theorem2"]["in_certified_set_throughout"] is False   # x0 lies outside its set


@pytest.mark.slow
def test_committed_figures_are_what_run_draws(fresh_run):
    from matplotlib.testing.compare import compare_images

    tmp_path = fresh_run[0]
    for name in RUN_FIGURES:
        diff = compare_images(str(FIGURES / name), str(tmp_path / name), tol=TOL, in_decorator=True)
        assert diff is None, f"docs/figures/{name} is stale (run `make figures`): RMS {diff['rms']:.2f} > {TOL}"
