"""The controller FMUs through fmpy's FMU2Slave: the PDC law on a grid, V and in_box, gains in the
modelDescription, tunable gains, bad input; plant + two controllers side by side in one process."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_helpers import CONTROLLERS, STATES, expect_error
from ipoc_cosim.fmu.interface import K_NAMES
from ipoc_cosim.params import PAPER
from ipoc_cosim.pdc import pdc, pdc_scalar
from ipoc_cosim.plant import rk4_step_scalar

pytest_plugins = ("fmu_fixtures",)  # built_fmus, unzipped, open_fmu

#: 6^4 = 1296 states, inside the box and beyond it (premises clipped there), phi = 0 included.
GRID = np.array(list(itertools.product([-0.8, -0.1, 0.0, 0.05, 0.3, 2.0],
                                       [-3.0, -0.2, 0.0, 0.4, 1.0, 4.0],
                                       [-1.3, -0.6, -1e-6, 0.0, 0.5, 1.2],
                                       [-7.5, -2.0, 0.0, 1e-3, 3.0, 6.0])))


def read_outputs(c, x) -> tuple[float, float, bool]:
    """Set the four inputs, then read u, V and in_box without a doStep (direct feedthrough)."""
    c.slave.setReal(c.vr(STATES), [float(v) for v in x])
    u, v = c.slave.getReal(c.vr(["u", "V"]))
    (in_box,) = c.slave.getBoolean(c.vr(["in_box"]))
    return u, v, bool(in_box)


@pytest.mark.parametrize("key", CONTROLLERS)
def test_law_on_a_grid_matches_vectorised_pdc(open_fmu, designs, key):
    """u vs pdc.pdc <= 1e-12 N absolute (|u| up to ~2e3 N on this grid), V = x^T Q x to 1e-12 relative,
    in_box = Box.contains."""
    d = designs[key]
    c = open_fmu(key).init()
    got = np.array([read_outputs(c, x) for x in GRID], dtype=object)
    u = got[:, 0].astype(float)
    v = got[:, 1].astype(float)
    box = got[:, 2].astype(bool)
    u_ref = pdc(d.K, d.bounds, d.params.m0, d.params.m1, GRID)
    v_ref = np.einsum("ni,ij,nj->n", GRID, d.Q, GRID)
    assert np.max(np.abs(u - u_ref)) <= 1e-12
    assert np.max(np.abs(v - v_ref) / np.maximum(1.0, np.abs(v_ref))) <= 1e-12
    assert np.array_equal(box, d.box.contains(GRID))
    assert box.any() and not box.all()
    assert np.ptp(u_ref) > 1.0  # a grid on which the law really varies


def test_u_is_fresh_after_setting_inputs_without_a_step(open_fmu, designs):
    d = designs["theorem2"]
    c = open_fmu("theorem2").init()
    x1, x2 = (0.1, 0.0, 0.4, -0.5), (0.0, 0.3, -0.2, 1.0)
    u1 = read_outputs(c, x1)[0]
    u2 = read_outputs(c, x2)[0]
    assert u1 == pytest.approx(pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x1)[0], abs=1e-12)
    assert u2 == pytest.approx(pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x2)[0], abs=1e-12)
    assert u1 != u2
    c.slave.doStep(0.0, 1e-3)
    assert c.get("u") == [u2]  # a step does not change a static law's output


def test_outputs_are_available_during_initialization(open_fmu, designs):
    d = designs["theorem1"]
    c = open_fmu("theorem1")
    c.slave.setupExperiment(startTime=0.0)
    c.slave.enterInitializationMode()
    x = PAPER.x0
    c.set(**dict(zip(STATES, x)))
    assert c.get("u")[0] == pytest.approx(pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x)[0], abs=1e-12)
    assert c.get("V")[0] == pytest.approx(float(np.array(x) @ d.Q @ np.array(x)), rel=1e-12)
    c.slave.exitInitializationMode()


@pytest.mark.parametrize("key", CONTROLLERS)
def test_model_description_start_values_equal_the_design(built_fmus, designs, key):
    d = designs[key]
    md = read_model_description(str(built_fmus[key]))
    start = {v.name: v.start for v in md.modelVariables}
    assert all(n in start for n in K_NAMES)
    K = np.array([[float(start[f"K[{r},{c}]"]) for c in range(1, 5)] for r in range(1, 17)])
    assert np.array_equal(K, d.K)  # exact: start values are written with repr()
    bounds = np.array([[float(start[f"s_min[{k}]"]), float(start[f"s_max[{k}]"])] for k in range(1, 5)])
    assert np.array_equal(bounds, d.bounds)
    Q = np.array([[float(start[f"Q[{i},{j}]"]) for j in range(1, 5)] for i in range(1, 5)])
    assert np.array_equal(Q, d.Q)
    assert float(start["m0"]) == d.params.m0 and float(start["m1"]) == d.params.m1
    assert float(start["phi_max"]) == d.box.phi_max and float(start["dphi_max"]) == d.box.dphi_max
    assert start["theorem"] == d.theorem and start["variant"] == d.variant
    assert (start["region"] in (True, "true")) == d.region
    for name, value in (("alpha", d.alpha), ("lambda", d.lam), ("mu", d.mu)):
        assert (float(start[name]) == value) if value is not None else (name not in start)
    assert float(start["certificate_margin"]) == d.certificate.min_margin
    assert d.name in md.description and d.theorem in start["theorem"]


@pytest.mark.parametrize("stage", ["initialization", "step"])
def test_overriding_a_gain_changes_u_as_the_law_predicts(open_fmu, designs, stage):
    d = designs["theorem2"]
    c = open_fmu("theorem2")
    x = (0.2, -0.1, 0.35, 0.8)
    K = d.K.copy()
    K[0, 0] += 25.0
    K[15, 3] -= 4.0
    if stage == "initialization":
        c.init(**{"K[1,1]": K[0, 0], "K[16,4]": K[15, 3]})
    else:
        c.init()
        before = read_outputs(c, x)[0]
        assert before == pytest.approx(float(pdc(d.K, d.bounds, d.params.m0, d.params.m1, np.array(x))), abs=1e-12)
        c.set(**{"K[1,1]": K[0, 0], "K[16,4]": K[15, 3]})  # tunable: allowed between steps
    u = read_outputs(c, x)[0]
    expected = float(pdc(K, d.bounds, d.params.m0, d.params.m1, np.array(x)))
    assert u == pytest.approx(expected, abs=1e-12)
    assert abs(expected - float(pdc(d.K, d.bounds, d.params.m0, d.params.m1, np.array(x)))) > 1e-3


def test_overriding_bounds_and_Q(open_fmu, designs):
    d = designs["theorem1"]
    c = open_fmu("theorem1").init()
    x = np.array([0.1, 0.2, -0.3, 0.4])
    bounds = d.bounds.copy()
    bounds[3] = [-4.0, 4.0]
    Q = d.Q.copy()
    Q[2, 2] *= 2.0
    c.set(**{"s_min[4]": -4.0, "s_max[4]": 4.0, "Q[3,3]": Q[2, 2]})
    u, v, _ = read_outputs(c, x)
    assert u == pytest.approx(float(pdc(d.K, bounds, d.params.m0, d.params.m1, x)), abs=1e-12)
    assert v == pytest.approx(float(x @ Q @ x), rel=1e-12)


def test_two_instances_of_one_controller_are_independent(open_fmu, designs):
    d = designs["theorem2"]
    a, b = open_fmu("theorem2", "a").init(), open_fmu("theorem2", "b").init(**{"K[1,3]": 0.0})
    x = (0.0, 0.0, 0.5, 0.0)
    ua, ub = read_outputs(a, x)[0], read_outputs(b, x)[0]
    K = d.K.copy()
    K[0, 2] = 0.0
    assert ua == pytest.approx(float(pdc(d.K, d.bounds, d.params.m0, d.params.m1, np.array(x))), abs=1e-12)
    assert ub == pytest.approx(float(pdc(K, d.bounds, d.params.m0, d.params.m1, np.array(x))), abs=1e-12)
    assert ua != ub


def test_plant_and_two_controllers_in_one_process(open_fmu, designs):
    """Two closed loops (Theorem 1 and Theorem 2), stepped interleaved in one process, each equal to the same
    Gauss–Seidel loop computed with the design core's scalar kernels (<= 1e-12 over 0.5 s at 1 ms)."""
    h, n = 1e-3, 500
    p = PAPER.params
    loops = {}
    for key in ("theorem1", "theorem2"):
        plant = open_fmu("plant", f"plant_{key}").init()
        ctrl = open_fmu(key, f"ctrl_{key}").init()
        loops[key] = (plant, ctrl, [])
    for k in range(n):
        for plant, ctrl, log in loops.values():
            x = plant.get(*STATES)
            ctrl.slave.setReal(ctrl.vr(STATES), x)
            u = ctrl.get("u")
            plant.set(u=u[0])
            plant.slave.doStep(k * h, h)
            ctrl.slave.doStep(k * h, h)
            log.append(x + u)
    finals = {}
    for key, (plant, _ctrl, log) in loops.items():
        d = designs[key]
        x = PAPER.x0
        ref = []
        for _ in range(n):
            u = pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x)[0]
            ref.append(list(x) + [u])
            x = rk4_step_scalar(p.m0, p.m1, p.l, p.g, x, u, h, 1)
        assert np.max(np.abs(np.array(log) - np.array(ref))) <= 1e-12
        finals[key] = plant.get(*STATES)
        assert abs(finals[key][2]) < abs(PAPER.x0[2])  # the pendulum is being caught
    assert finals["theorem1"] != finals["theorem2"]


# ---- bad input -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("state", STATES)
def test_non_finite_input_is_an_error_and_steps_are_refused(open_fmu, state):
    c = open_fmu("theorem2").init()
    expect_error(c.slave.setReal, c.vr([state]), [math.nan])
    assert f"input {state} must be finite" in c.log_text()
    expect_error(c.slave.doStep, 0.0, 1e-3)
    assert "doStep refused" in c.log_text()


@pytest.mark.parametrize("name, value, message", [
    ("m0", 0.0, "m0 must be > 0 kg"),
    ("m1", -1.0, "m1 must be > 0 kg"),
    ("phi_max", 1.6, "phi_max must be in (0, pi/2)"),
    ("phi_max", 0.0, "phi_max must be in (0, pi/2)"),
    ("dphi_max", -6.0, "dphi_max must be > 0 rad/s"),
    ("K[3,2]", math.inf, "K[3,2] must be finite"),
    ("Q[1,1]", math.nan, "Q[1,1] must be finite"),
])
def test_parameter_out_of_range_is_an_error(open_fmu, name, value, message):
    c = open_fmu("theorem1")
    c.slave.setupExperiment(startTime=0.0)
    c.slave.enterInitializationMode()
    expect_error(c.slave.setReal, c.vr([name]), [value])
    assert message in c.log_text()
    expect_error(c.slave.exitInitializationMode)
    expect_error(c.slave.doStep, 0.0, 1e-3)


def test_crossed_premise_bounds_are_an_error(open_fmu, designs):
    d = designs["lqr"]
    c = open_fmu("lqr")
    c.slave.setupExperiment(startTime=0.0)
    c.slave.enterInitializationMode()
    c.set(**{"s_min[2]": 1.5})  # transiently above s_max[2] = 1 while initializing: accepted ...
    expect_error(c.slave.exitInitializationMode)  # ... but not on leaving initialization
    assert "s_min[2] < s_max[2]" in c.log_text()
    c2 = open_fmu("lqr").init()
    expect_error(c2.slave.setReal, c2.vr(["s_max[1]"]), [float(d.bounds[0, 0])])  # in step mode: at once
    assert "s_min[1] < s_max[1]" in c2.log_text()


def test_fixed_parameter_cannot_change_after_initialization(open_fmu, designs):
    c = open_fmu("theorem2").init()
    c.set(m0=designs["theorem2"].params.m0)  # the same value is accepted
    expect_error(c.slave.setReal, c.vr(["phi_max"]), [0.5])
    assert "phi_max is a fixed parameter" in c.log_text()


def test_many_errors_do_not_crash_the_host(open_fmu, designs):
    """pythonfmu 0.7 drops a reference to the slave on every Python exception; the slaves give it back, so a
    long run of errors leaves the instance alive, readable and freeable (a crash would kill pytest)."""
    d = designs["theorem2"]
    c = open_fmu("theorem2").init()
    x = (0.1, 0.0, 0.2, 0.0)
    c.slave.setReal(c.vr(STATES), list(x))
    for _ in range(40):
        expect_error(c.slave.setReal, c.vr(["phi"]), [math.inf])
        expect_error(c.slave.doStep, 0.0, 1e-3)
        expect_error(c.slave.getReal, [10_000])
    assert c.get("u")[0] == pytest.approx(pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x)[0], abs=1e-12)
    assert len([m for s, m in c.logs if s == 3]) >= 120
    c.free()
    fresh = open_fmu("theorem2").init()  # the FMU still instantiates and works afterwards
    assert read_outputs(fresh, x)[0] == pytest.approx(pdc_scalar(d.K, d.bounds, d.params.m0, d.params.m1, *x)[0],
                                                      abs=1e-12)


def test_wrong_value_references_are_errors(open_fmu):
    c = open_fmu("theorem1").init()
    expect_error(c.slave.setReal, c.vr(["u"]), [1.0])
    assert "is an output and cannot be set" in c.log_text()
    expect_error(c.slave.setBoolean, c.vr(["in_box"]), [True])
    expect_error(c.slave.getInteger, [0])
    assert "no Integer variables" in c.log_text()


def test_percent_signs_in_messages_are_safe(open_fmu):
    """pythonfmu hands log messages to the FMI logger as printf formats (a raw '%s' crashes the host): the
    slaves escape '%', so the message arrives verbatim."""
    c = open_fmu("theorem1").init()
    expect_error(c.slave.setString, c.vr(["theorem"]), ["50%s %d %n"])
    assert "(got '50%s %d %n')" in c.log_text()
