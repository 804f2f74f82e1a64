"""``ipoc-cosim run --fmi 3`` (issue 18), one short run through ``main()`` (0.2 s at 1 ms) shared by the tests
here. To keep it cheap the run's designs are the session's Theorem 2 design (tests/conftest.py's ``designs``, what
``run_designs`` solves for it) instead of all five: designing is tested elsewhere; the FMUs are built, run and
compared by ``run`` itself. Checked: summary.json says FMI 3; the native FMUs it built are FMI 3.0; the native −
pythonfmu difference is 0.0. The logs are checked against runs made here, not the summary's own comparison: the
master on the run's FMI 3.0 FMUs gives ``theorem2.csv`` (the pythonfmu FMI 2.0 log) bit for bit, and so does the
master on the FMI 2.0 native FMUs of the shared fixture (tests/fmu_fixtures.py's ``native_fmus``), same
settings."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from ipoc_cosim.cli import main
from ipoc_cosim.closed_loop import PLANT, closed_loop_system, x0_parameters
from ipoc_cosim.cosim import simulate
from ipoc_cosim.fmu.build import native_unavailable
from ipoc_cosim.paper import PAPER

pytest_plugins = ("fmu_fixtures",)  # native_fmus
pytestmark = pytest.mark.slow  # designs, builds and runs every FMU of `run`

STOP, STEP = 0.2, 1e-3
DESIGN = "theorem2"


@pytest.fixture(scope="module")
def fmi3_run(tmp_path_factory, designs) -> tuple[Path, dict]:
    from ipoc_cosim import experiment

    why = native_unavailable()
    if why is not None:
        pytest.skip(f"native FMUs cannot be built here: {why}")
    out = tmp_path_factory.mktemp("run_fmi3") / "results"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(experiment, "run_designs", lambda variant, params=None: {DESIGN: designs[DESIGN]})
        code = main(["run", "--fmi", "3", "--stop", str(STOP), "--step", str(STEP), "--out", str(out), "--quiet"])
    assert code == 0
    return out, json.loads((out / "summary.json").read_text())


def _csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    values = np.array([[float(v) for v in row] for row in rows[1:]])  # written with %.17g: exact
    return {name: values[:, k] for k, name in enumerate(rows[0])}


def _master(plant: Path, controller: Path) -> np.ndarray:
    res = simulate(closed_loop_system(plant, controller, x0_parameters(PAPER.x0)), stop_time=STOP, step=STEP,
                   log_inputs=(f"{PLANT}.u",), progress=False)
    assert res.status == "completed" and res.steps == round(STOP / STEP)
    return res.data


def _same(log: np.ndarray, cols: dict[str, np.ndarray]) -> list[str]:
    """The columns where ``log`` and ``cols`` differ (or that one of them lacks)."""
    names = set(log.dtype.names)
    bad = sorted(names ^ set(cols))
    return bad + [n for n in sorted(names & set(cols)) if not np.array_equal(log[n].astype(float), cols[n])]


def test_summary_says_fmi3_and_native_equals_pythonfmu(fmi3_run):
    _, summary = fmi3_run
    native = summary["native"]
    assert native["status"] == "completed" and native["fmi_version"] == 3
    assert native["plant_fmu"] == "fmu/native/fmi3/IpocPlant.fmu"
    assert list(summary["designs"]) == [DESIGN] and summary["stop_time"] == STOP and summary["step"] == STEP
    for name, d in summary["designs"].items():
        assert d["native"]["fmu"].startswith("fmu/native/fmi3/"), name
        assert d["native"]["bit_identical"] and d["native"]["max_difference_vs_pythonfmu"] == 0.0, name
    assert native["max_difference_vs_pythonfmu"] == 0.0


def test_the_native_fmus_of_the_run_are_fmi3(fmi3_run):
    out, summary = fmi3_run
    fmus = sorted((out / "fmu" / "native" / "fmi3").glob("*.fmu"))
    assert {p.relative_to(out).as_posix() for p in fmus} == {native["fmu"] for native in (
        d["native"] for d in summary["designs"].values())} | {summary["native"]["plant_fmu"]}
    assert {read_model_description(str(p)).fmiVersion for p in fmus} == {"3.0"}
    assert {read_model_description(str(p)).fmiVersion for p in (out / "fmu").glob("*.fmu")} == {"2.0"}  # pythonfmu


def test_fmi3_fmus_of_the_run_give_the_logged_trajectories(fmi3_run):
    out, summary = fmi3_run
    plant = out / summary["native"]["plant_fmu"]
    for name, d in summary["designs"].items():
        cols = _csv(out / d["csv"])
        assert len(cols["time"]) == round(STOP / STEP) + 1 and np.ptp(cols["plant.phi"]) > 0, name
        assert _same(_master(plant, out / d["native"]["fmu"]), cols) == [], name


def test_the_logs_are_the_fmi2_native_fmus_runs(fmi3_run, native_fmus):
    out, summary = fmi3_run
    fmi2 = _master(native_fmus["plant"], native_fmus[DESIGN])
    assert read_model_description(str(native_fmus[DESIGN])).fmiVersion == "2.0"
    assert _same(fmi2, _csv(out / summary["designs"][DESIGN]["csv"])) == []
