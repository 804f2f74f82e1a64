"""The judge of a closed-loop run (ipoc_cosim/judge.py): each rule on hand-made trajectories whose verdict is
known by construction; the batch engine's vectorised verdicts against the scalar judge on the reference engine's
trajectories of the same points; the sub-step limit as one number (the kernel, the C plant's config.h, the
pre-run check). Both plant FMUs refusing a step just above the limit: tests/test_fmu_native.py."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.errors import InputError
from ipoc_cosim.judge import LIMITS, check_substeps, design_lyapunov, judge
from ipoc_cosim.params import Box, Params
from ipoc_cosim.plant import MAX_SUBSTEPS, substep_refusal, substeps
from ipoc_cosim.reference import sampled
from ipoc_cosim.sweep.batch import simulate_batch
from ipoc_cosim.sweep.spec import AXES, SweepSettings

ROOT = Path(__file__).resolve().parent.parent
BOX = Box(phi_max=1.0, dphi_max=5.0)


def _run(phis, dphis=None):
    """A 0.1 s-sampled trajectory with the given phi (and dphi) samples, x_d = dx_d = 0."""
    phis = np.asarray(phis, dtype=float)
    x = np.zeros((len(phis), 4))
    x[:, 2] = phis
    x[:, 3] = 0.0 if dphis is None else dphis
    return 0.1 * np.arange(len(phis)), x


def test_a_run_inside_the_box_with_v_falling_is_completed():
    t, x = _run([0.5, 0.4, 0.2, 0.1])
    v = judge(t, x, lyapunov=(2.0, 0.1), in_box=np.ones(4), box=BOX)
    assert (v.status, v.rule, v.reason, v.k, v.left_box, v.k_box) == ("completed", None, "", None, False, None)
    assert math.isnan(v.t_diverged) and v.judged(4) == slice(0, 4)


def test_rule_1_the_first_fallen_or_non_finite_sample():
    t, x = _run([0.5, 1.2, 1.6, 2.0, np.nan])
    v = judge(t, x, box=BOX)
    assert (v.status, v.rule, v.k, v.t_diverged) == ("diverged", "fallen", 2, t[2])
    assert v.reason == "|phi| = 1.6 rad > pi/2 at t = 0.2 s"
    assert v.left_box and v.k_box == 1 and v.judged(5) == slice(0, 3)   # 1.2 > phi_max before the fall
    t, x = _run([0.1, 0.2, np.nan, 0.3])
    v = judge(t, x, box=BOX)
    assert (v.status, v.rule, v.k, v.left_box) == ("diverged", "non-finite", 2, False)
    assert v.reason == "non-finite state at t = 0.2 s"
    t, x = _run([0.1, math.pi / 2])                                       # pi/2 itself has not fallen
    assert judge(t, x).status == "completed"
    t, x = _run([0.1, math.nextafter(math.pi / 2, 4.0)])
    assert judge(t, x).status == "diverged"


def test_rule_1_a_plant_that_stopped_on_a_non_finite_state():
    t, x = _run([0.1, 0.3, 0.6])
    v = judge(t, x, complete=False, blew_up_at=0.2)
    assert (v.status, v.rule, v.t_diverged, v.k) == ("diverged", "blew up", 0.2, 2)
    assert v.reason == "the plant state became non-finite in the step from t = 0.2 s"
    assert judge(t, x, complete=False).status == "completed"              # cut for another reason: not judged


def test_rule_2_v_ending_above_its_start():
    t, x = _run([0.1, 0.2, 0.1])
    g = LIMITS.v_growth
    v = judge(t, x, lyapunov=(1.0, 1.0 + 4 * g))
    assert (v.status, v.rule, v.k, v.t_diverged) == ("diverged", "V grew", 2, t[-1])
    assert v.reason.startswith("the Lyapunov value V grew from 1 at t = 0 s to 1 at t = 0.2 s")
    assert judge(t, x, lyapunov=(1.0, 1.0 + g / 4)).status == "completed"   # within v_growth
    assert judge(t, x, lyapunov=(1.0, 5.0), complete=False).status == "completed"  # a cut run: V not judged
    assert judge(t, x, lyapunov=(math.nan, 5.0)).status == "completed"    # no start value to compare with
    t, x = _run([1.7, 0.1, 0.1])                                          # rule 1 comes first
    assert judge(t, x, lyapunov=(1.0, 5.0)).reason.startswith("|phi| = 1.7 rad")


def test_rule_3_the_box_from_the_states_or_the_controllers_flag():
    t, x = _run([0.1, 0.2, 0.3, 0.2], [0.0, 6.0, 0.0, 0.0])
    v = judge(t, x, box=BOX)
    assert v.status == "left the box" and v.k_box == 1 and v.left_box and v.k is None
    assert v.reason == "left the modelling box at t = 0.1 s (phi = 0.2 rad, dphi = 6 rad/s)"
    t, x = _run([0.1, 0.2, 0.3, 0.2])
    flag = np.array([1.0, 1.0, 0.0, 1.0])
    assert judge(t, x, in_box=flag).k_box == 2 and judge(t, x, box=BOX).status == "completed"
    t, x = _run([0.1, np.nan, 1.2])          # outside the box only after the divergence: judged up to it
    v = judge(t, x, box=BOX, in_box=np.array([1.0, 1.0, 0.0]))
    assert v.status == "diverged" and v.left_box is False
    v = judge(t, x, box=BOX, in_box=np.array([1.0, 0.0, 0.0]))       # the flag at the diverged sample counts
    assert v.status == "diverged" and v.left_box and v.k_box == 1


def test_no_samples():
    v = judge(np.empty(0), np.empty((0, 4)), complete=False, box=BOX)
    assert v.status == "completed" and not v.left_box
    v = judge(np.empty(0), np.empty((0, 4)), complete=False, blew_up_at=1.5)   # the plant's word alone
    assert (v.status, v.rule, v.k, v.t_diverged, v.judged(0)) == ("diverged", "blew up", None, 1.5, slice(0, 0))


def test_batch_verdicts_equal_the_scalar_judge_on_the_reference_trajectories(designs):
    """The batch engine's status, left_box, t_diverged and message per point equal the judge's verdict on the
    reference engine's trajectory of the point (with V by design_lyapunov at its ends, the box the design's),
    over random points that reach every verdict: completed, left the box, fallen, V grown."""
    rng = np.random.default_rng(7)
    n = 24
    pts = np.column_stack([rng.uniform(-1.3, 1.3, n), rng.uniform(-7, 7, n), rng.uniform(-0.5, 0.5, n),
                           rng.uniform(-0.5, 0.5, n), rng.uniform(0.8, 2.0, n), rng.uniform(0.1, 0.5, n),
                           rng.uniform(0.2, 0.8, n)])
    s = SweepSettings(engine="batch", stop=0.2, step=2e-3)
    seen = set()
    for name, design in designs.items():
        rows = simulate_batch(design, s, pts)
        for row, p in zip(rows, pts):
            q = dict(zip(AXES, p))
            traj = sampled(Params(m0=q["m0"], m1=q["m1"], l=q["l"], g=s.g), design,
                           (q["x_d0"], q["dx_d0"], q["phi0"], q["dphi0"]), s.stop, s.step, h_max=s.h_max)
            v = judge(traj.t, traj.x, box=design.box,
                      lyapunov=(design_lyapunov(design, traj.x[0]), design_lyapunov(design, traj.x[-1])))
            assert row["status"] == ("diverged" if v.diverged else "ok"), (name, p, v)
            assert row["left_box"] == v.left_box, (name, p, v)
            assert row["message"] == (v.reason if v.diverged else ""), (name, p)
            assert (math.isnan(row["t_diverged"]) and math.isnan(v.t_diverged)) or row["t_diverged"] == v.t_diverged
            seen.add(v.rule)
    assert seen >= {None, "box", "fallen", "V grew"}, seen


# ---- the sub-step limit: one number, one formula ----------------------------------------------------------
def test_the_sub_step_limit_is_one_number_for_every_plant():
    from ipoc_cosim.fmu.interface import plant_interface
    from ipoc_cosim.fmu.native import config_header
    from ipoc_cosim.paper import PAPER

    header = config_header(plant_interface(PAPER.params, PAPER.x0, 1e-3), "{guid}").decode()
    assert re.findall(r"#define MAX_SUBSTEPS (\d+)", header) == [str(MAX_SUBSTEPS)]
    model_c = (ROOT / "fmu_src" / "c" / "plant" / "model.c").read_text()
    assert "#define MAX_SUBSTEPS" not in model_c and "MAX_SUBSTEPS" in model_c      # config.h's, no literal
    fmu_py = (ROOT / "fmu_src" / "python" / "ipoc_plant_fmu.py").read_text()
    assert "substep_refusal" in fmu_py


@pytest.mark.parametrize("h", [1e-3, 0.02, 1.0, 7.0])
def test_a_step_at_the_limit_passes_and_one_above_is_refused(h):
    at, above = h / MAX_SUBSTEPS, h / (MAX_SUBSTEPS + 1)
    assert substep_refusal(h, at) is None and substeps(h, at) == MAX_SUBSTEPS
    assert check_substeps(h, at, "plant.h_max") == MAX_SUBSTEPS
    why = substep_refusal(h, above)
    assert why == (f"h = {h!r} s with h_max = {above!r} s needs {MAX_SUBSTEPS + 1:,} RK4 sub-steps per step "
                   f"(at most {MAX_SUBSTEPS:,})")
    with pytest.raises(InputError, match=r"^plant\.h_max: h = .* \(at most 100,000\): raise h_max or shorten the step$"):
        check_substeps(h, above, "plant.h_max")
    assert substep_refusal(1e300, 1e-300) is not None                    # h / h_max overflows: refused, no crash


def test_a_sweep_refuses_too_many_sub_steps_before_any_point():
    with pytest.raises(InputError, match=r"^--h-max: h = 0\.001 s with h_max = 1e-09 s needs 1,000,000 RK4"):
        SweepSettings(h_max=1e-9)


def test_run_refuses_too_many_sub_steps_before_any_design(tmp_path, monkeypatch):
    import ipoc_cosim.experiment as experiment
    from ipoc_cosim.plant import DEFAULT_H_MAX

    def no_design(*args, **kwargs):
        raise AssertionError("designed before checking the step")

    monkeypatch.setattr(experiment, "run_designs", no_design)
    step = (MAX_SUBSTEPS + 1) * DEFAULT_H_MAX
    with pytest.raises(InputError, match=r"^step: .*needs 100,001 RK4 sub-steps per step \(at most 100,000\)"):
        experiment.run_paper(tmp_path / "out", stop_time=10 * step, step=step)
    assert not (tmp_path / "out").exists()


def test_the_docs_state_the_limit_the_kernel_has():
    """Every statement of the limit in the docs is MAX_SUBSTEPS, and errors.md quotes the pre-run refusal as
    check_substeps words it."""
    limit = f"{MAX_SUBSTEPS:,}"
    for doc in ("errors.md", "native-fmus.md", "sweeps.md"):
        text = " ".join((ROOT / "docs" / doc).read_text(encoding="utf-8").split())
        stated = re.findall(r"more than (?:the plant's )?([\d,]+) RK4 sub-steps|\(at most ([\d,]+)\)|plant\.py`, ([\d,]+)",
                            text)
        assert stated and {n for group in stated for n in group if n} == {limit}, (doc, stated)
    with pytest.raises(InputError) as refused:
        check_substeps(1e-3, 1e-9, "plant.h_max")
    errors_md = " ".join((ROOT / "docs" / "errors.md").read_text(encoding="utf-8").split())
    assert f"`{refused.value}`" in errors_md


def test_a_sweep_point_whose_plant_blew_up_is_diverged_as_in_run(designs):
    """The FMU engine's classify gets the plant's word (closed_loop.plant_blew_up) as run's diverged_stop does:
    a plant that stopped on a non-finite state is diverged at the start of that step, not an fmu_error; another
    instance's failure, or another message, stays an fmu_error."""
    from ipoc_cosim.closed_loop import plant_blew_up
    from ipoc_cosim.cosim import CosimError
    from ipoc_cosim.sweep.evaluate import classify

    says = "plant failed at t=0.2 s: the state became non-finite in the step from t = 0.2 s"
    blown = CosimError(says, instance="plant", time=0.2, status="fmi2DoStep returned fmi2Error")
    other = CosimError("controller failed at t=0.2 s: V is not finite", instance="controller", time=0.2, status="x")
    assert plant_blew_up(blown) == 0.2 and plant_blew_up(other) is None
    assert plant_blew_up(CosimError("plant failed: m0 must be > 0", instance="plant", time=0.0, status="x")) is None
    t, x = _run([0.1, 0.2, 0.3])
    s = SweepSettings(engine="fmu", stop=0.2, step=0.1)
    row = classify(t, x, np.zeros(3), designs["lqr"], s, error=str(blown), blew_up_at=plant_blew_up(blown))
    assert (row["status"], row["t_diverged"], row["stabilised"]) == ("diverged", 0.2, False)
    assert row["message"] == f"the plant state became non-finite in the step from t = 0.2 s; {says}"
    row = classify(t, x, np.zeros(3), designs["lqr"], s, error=str(other), blew_up_at=plant_blew_up(other))
    assert row["status"] == "fmu_error" and math.isnan(row["t_diverged"])
