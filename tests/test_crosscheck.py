"""Cross-check artefacts (<Model>_ref.opt, _in.csv, _ref.csv) written by the build, rerun with fmpy.

fmpy's ``simulate_fmu`` is the importer here (not our master), each FMU from its .fmu file as a user's fmpy
script would; the result must pass the FMI cross-check band rule and our own 1e-9.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.util import read_csv as fmpy_read_csv
from fmpy.util import read_ref_opt_file

from ipoc_cosim.fmu.crosscheck import DEFAULT_STEP, DEFAULT_STOP, files_of, force_profile, plant_case, read_crosscheck
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Params
from ipoc_cosim.pdc import pdc

pytestmark = pytest.mark.slow  # builds the paper FMUs

pytest_plugins = ("fmu_fixtures",)  # built_fmus

KEYS = ("plant", "theorem1", "theorem2", "lqr")


def _band_rule(result: np.ndarray, reference: np.ndarray, t0: float, t1: float) -> str | None:
    """The FMI cross-check verdict (fmpy.cross_check.validate_result): None when passed."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # it imports scipy.ndimage.filters
        from fmpy.cross_check import validate_result
        return validate_result(result, reference, t0, t1)


@pytest.fixture(scope="module")
def reruns(built_fmus):
    """key -> (options, inputs, reference, fmpy result) for every built FMU."""
    out = {}
    for key in KEYS:
        fmu = built_fmus[key]
        opts, inputs, ref = read_crosscheck(fmu.parent, fmu.stem)
        res = simulate_fmu(str(fmu), start_time=opts["StartTime"], stop_time=opts["StopTime"],
                           output_interval=opts["StepSize"], relative_tolerance=opts["RelTol"], input=inputs)
        out[key] = (opts, inputs, ref, res)
    return out


@pytest.mark.parametrize("key", KEYS)
def test_artefacts_are_written_by_the_build_in_the_cross_check_format(built_fmus, key):
    fmu = built_fmus[key]
    files = files_of(fmu.parent, fmu.stem)
    opts = read_ref_opt_file(str(files["opt"]))            # fmpy's own reader and checks
    assert (opts["StartTime"], opts["StopTime"], opts["StepSize"]) == (0.0, DEFAULT_STOP, DEFAULT_STEP)
    md = read_model_description(str(fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    ref = fmpy_read_csv(str(files["ref"]), variable_names=outputs)
    inp = fmpy_read_csv(str(files["in"]), variable_names=inputs)
    n = round(DEFAULT_STOP / DEFAULT_STEP) + 1
    assert len(ref) == len(inp) == n
    assert ref.dtype.names == ("time", *outputs) and inp.dtype.names == ("time", *inputs)
    assert np.all(np.diff(ref["time"]) > 0) and ref["time"][-1] == pytest.approx(DEFAULT_STOP)
    for f in files.values():
        assert f.stat().st_size < 1_000_000, f   # the cross-check's limit for files beside the FMU
    assert files["ref"].read_text().splitlines()[0] == ",".join(f'"{c}"' for c in ("time", *outputs))


@pytest.mark.parametrize("key", KEYS)
def test_fmpy_rerun_passes_the_band_rule_and_our_tolerance(reruns, key):
    opts, _, ref, res = reruns[key]
    assert _band_rule(res, ref, opts["StartTime"], opts["StopTime"]) is None
    assert len(res) == len(ref) and np.max(np.abs(res["time"] - ref["time"])) <= 1e-12
    for name in ref.dtype.names[1:]:
        assert np.max(np.abs(res[name].astype(float) - ref[name])) <= 1e-9, name


def test_the_band_rule_catches_a_wrong_result(reruns):
    opts, _, ref, res = reruns["theorem2"]
    wrong = res.copy()
    span = float(np.ptp(ref["u"]))
    wrong["u"][len(wrong) // 2:] += 0.3 * span     # half the signal 30 % of its range off
    assert _band_rule(wrong, ref, opts["StartTime"], opts["StopTime"]) is not None


def test_references_come_from_the_design_core(reruns, designs):
    _, inputs, ref, _ = reruns["theorem2"]
    d = designs["theorem2"]
    x = np.column_stack([inputs[n] for n in ("x_d", "dx_d", "phi", "dphi")])
    u = pdc(d.K, d.bounds, d.params.m0, d.params.m1, x)
    # sample-and-hold: the row at t_{k+1} holds the law at the inputs of t_k; the row at t_0 the law at x(t_0)
    assert np.max(np.abs(ref["u"][1:] - u[:-1])) <= 1e-9 and abs(ref["u"][0] - u[0]) <= 1e-12
    _, p_in, p_ref, _ = reruns["plant"]
    assert np.array_equal(p_in["u"], force_profile(p_in["time"]))
    assert p_ref["phi"][0] == pytest.approx(np.pi / 6) and np.ptp(p_ref["phi"]) > 1.0   # the plant moves


def test_plant_case_follows_its_arguments():
    case = plant_case(PAPER.params, (0.0, 0.0, 0.1, 0.0), stop_time=0.5, step=1e-2)
    assert len(case.reference) == 51 and case.reference["phi"][0] == 0.1
    assert case.options_text().splitlines() == ["StartTime, 0.0", "StopTime, 0.5", "StepSize, 0.01", "RelTol, 1e-06"]
    heavier = plant_case(Params(m0=3.0, m1=0.3, l=0.3, g=9.81), (0.0, 0.0, 0.1, 0.0), stop_time=0.5, step=1e-2)
    assert heavier.reference["x_d"][-1] != case.reference["x_d"][-1]  # the parameters are the ones given
    with pytest.raises(ValueError, match="does not divide"):
        plant_case(PAPER.params, PAPER.x0, stop_time=0.5, step=0.3)


def test_fmpy_scripts_run_the_fmus_one_after_another(built_fmus):
    """fmpy's simulate_fmu deletes its extraction after each run: a plant run followed by a controller run in
    one process must still find the shared kernel package (a fresh process: no FMU imported before)."""
    code = ("import sys\nfrom fmpy import simulate_fmu\n"
            "for fmu in sys.argv[1:]:\n"
            "    r = simulate_fmu(fmu, stop_time=0.01, output_interval=1e-3)\n"
            "    print(fmu, len(r))\n")
    fmus = [str(built_fmus[k]) for k in ("plant", "theorem2", "plant", "lqr")]
    proc = subprocess.run([sys.executable, "-c", code, *fmus], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [line.split()[-1] for line in proc.stdout.splitlines()] == ["11"] * 4
