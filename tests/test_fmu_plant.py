"""The plant FMU IpocPlant alone through fmpy's FMU2Slave: vs the design core's RK4, vs solve_ivp, sub-steps,
initial-state outputs, bad input."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_helpers import STATES, expect_error
from ipoc_cosim.params import PAPER
from ipoc_cosim.plant import rhs_scalar, rk4_step_scalar, substeps

pytest_plugins = ("fmu_fixtures",)  # built_fmus, unzipped, open_fmu

P = PAPER.params
X0 = PAPER.x0


def force(t: float) -> float:
    """A force profile (N): a step, a ramp and a sine, so all states move."""
    return 2.0 * math.sin(7.0 * t) + (1.5 if t >= 0.3 else 0.0) - 0.8 * t


def drive(plant, h: float, n_steps: int, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Apply u_k = force(t_k) held over [t_k, t_k + h); return the inputs and the states after each step."""
    us, xs = [], []
    t = t0
    for k in range(n_steps):
        u = force(t)
        plant.set(u=u)
        plant.slave.doStep(t, h)
        t = t0 + (k + 1) * h
        us.append(u)
        xs.append(plant.get(*STATES))
    return np.array(us), np.array(xs)


def test_outputs_show_initial_state_parameters_during_initialization(open_fmu):
    p = open_fmu("plant")
    assert p.get(*STATES) == list(X0)  # the start values, before anything is set
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    p.set(x_d0=0.25, phi0=-0.4, dphi0=1.5)
    assert p.get(*STATES) == [0.25, 0.0, -0.4, 1.5]
    p.set(dx_d0=-0.1)
    assert p.get("dx_d") == [-0.1]
    p.slave.exitInitializationMode()
    assert p.get(*STATES) == [0.25, -0.1, -0.4, 1.5]


def test_force_profile_matches_design_core_rk4(open_fmu):
    """1 s of a force profile at h = 1 ms: identical arithmetic to plant.rk4_step_scalar (<= 1e-12)."""
    h, n = 1e-3, 1000
    p = open_fmu("plant").init()
    us, xs = drive(p, h, n)
    x = X0
    ref = []
    for u in us:
        x = rk4_step_scalar(P.m0, P.m1, P.l, P.g, x, u, h, substeps(h, 1e-3))
        ref.append(x)
    assert np.max(np.abs(xs - np.array(ref))) <= 1e-12
    assert np.ptp(xs[:, 0]) > 0.05 and np.ptp(xs[:, 2]) > 0.1  # the profile really moves the plant


def test_force_profile_matches_solve_ivp(open_fmu):
    """The same profile vs solve_ivp (rtol 1e-10, atol 1e-12) with the piecewise-constant u: <= 1e-6 over 1 s."""
    h, n = 1e-3, 1000
    p = open_fmu("plant").init()
    us, xs = drive(p, h, n)
    x = np.array(X0)
    worst = 0.0
    for k, u in enumerate(us):
        sol = solve_ivp(lambda t, y, uu: rhs_scalar(P.m0, P.m1, P.l, P.g, *y, uu), (k * h, (k + 1) * h), x, args=(u,),
                        method="DOP853", rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        worst = max(worst, float(np.max(np.abs(xs[k] - x))))
    assert worst <= 1e-6


@pytest.mark.parametrize("h, n_expected", [(5e-3, 5), (2.5e-3, 3), (1e-3, 1), (4e-4, 1)])
def test_substeps_adapt_to_the_communication_step(open_fmu, h, n_expected):
    """h > h_max is split into ceil(h / h_max) equal RK4 sub-steps: identical to rk4_step_scalar(..., n)."""
    assert substeps(h, 1e-3) == n_expected
    p = open_fmu("plant").init()
    p.set(u=0.7)
    p.slave.doStep(0.0, h)
    got = p.get(*STATES)
    assert got == list(rk4_step_scalar(P.m0, P.m1, P.l, P.g, X0, 0.7, h, n_expected))
    assert got != list(rk4_step_scalar(P.m0, P.m1, P.l, P.g, X0, 0.7, h, n_expected + 1))


def test_five_ms_step_equals_five_one_ms_steps(open_fmu):
    p = open_fmu("plant").init()
    p.set(u=-1.2)
    p.slave.doStep(0.0, 5e-3)
    x = X0
    for _ in range(5):
        x = rk4_step_scalar(P.m0, P.m1, P.l, P.g, x, -1.2, 1e-3, 1)
    assert np.max(np.abs(np.array(p.get(*STATES)) - np.array(x))) <= 1e-15


def test_h_max_and_plant_parameters_are_used(open_fmu):
    """h_max = 0.25 ms turns a 1 ms step into 4 sub-steps; m0, m1, l, g and x0 set at initialization are used."""
    p = open_fmu("plant").init(h_max=2.5e-4, m0=2.0, m1=0.5, l=0.6, g=9.7, phi0=0.2, dphi0=-0.3)
    p.set(u=0.3)
    p.slave.doStep(0.0, 1e-3)
    ref = rk4_step_scalar(2.0, 0.5, 0.6, 9.7, (0.0, 0.0, 0.2, -0.3), 0.3, 1e-3, 4)
    assert p.get(*STATES) == list(ref)


def test_variable_communication_steps(open_fmu):
    p = open_fmu("plant").init()
    x, t = X0, 0.0
    for h, u in [(1e-3, 0.5), (3.5e-3, -0.2), (2e-4, 1.0), (1e-2, 0.0)]:
        p.set(u=u)
        p.slave.doStep(t, h)
        t += h
        x = rk4_step_scalar(P.m0, P.m1, P.l, P.g, x, u, h, substeps(h, 1e-3))
        assert p.get(*STATES) == list(x)


# ---- bad input -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_an_error_and_steps_are_refused(open_fmu, value):
    p = open_fmu("plant").init()
    p.slave.doStep(0.0, 1e-3)
    before = p.get(*STATES)
    expect_error(p.slave.setReal, p.vr(["u"]), [value])
    assert "input u must be finite" in p.log_text()
    expect_error(p.slave.doStep, 1e-3, 1e-3)
    assert "doStep refused" in p.log_text()
    assert p.get(*STATES) == before  # state untouched, outputs still readable


@pytest.mark.parametrize("name, value, message", [
    ("m0", 0.0, "m0 must be > 0 kg"),
    ("m1", -0.3, "m1 must be > 0 kg"),
    ("l", -1.0, "l must be > 0 m"),
    ("g", 0.0, "g must be > 0 m/s^2"),
    ("h_max", 0.0, "h_max must be > 0 s"),
    ("phi0", math.nan, "phi0 must be finite"),
])
def test_parameter_out_of_range_is_an_error(open_fmu, name, value, message):
    p = open_fmu("plant")
    p.slave.setupExperiment(startTime=0.0)
    p.slave.enterInitializationMode()
    expect_error(p.slave.setReal, p.vr([name]), [value])
    assert message in p.log_text()
    assert any(status >= 3 for status, _ in p.logs)
    expect_error(p.slave.exitInitializationMode)
    expect_error(p.slave.doStep, 0.0, 1e-3)


def test_fixed_parameter_cannot_change_after_initialization(open_fmu):
    p = open_fmu("plant").init()
    p.set(m0=P.m0)  # re-applying the same value is accepted
    expect_error(p.slave.setReal, p.vr(["m0"]), [2.0])
    assert "m0 is a fixed parameter" in p.log_text()
    expect_error(p.slave.doStep, 0.0, 1e-3)


def test_bad_step_size_is_an_error(open_fmu):
    p = open_fmu("plant").init()
    expect_error(p.slave.doStep, 0.0, 0.0)
    assert "communication step size must be finite and > 0 s" in p.log_text()
    expect_error(p.slave.doStep, 0.0, 1e-3)


def test_outputs_cannot_be_set(open_fmu):
    p = open_fmu("plant").init()
    expect_error(p.slave.setReal, p.vr(["phi"]), [0.1])
    assert "phi is an output and cannot be set" in p.log_text()


def test_two_plant_builds_with_different_defaults_in_one_process(open_fmu, tmp_path):
    """A second IpocPlant.fmu built with other start values gets its own slave module (the name carries a hash
    of its content), so both run side by side with their own defaults."""
    from fmpy import extract

    from fmu_helpers import Fmu
    from ipoc_cosim.fmu.build import build_plant_fmu
    from ipoc_cosim.params import Params

    other = build_plant_fmu(tmp_path, params=Params(m0=P.m0, m1=P.m1, l=P.l, g=3.0), x0=(0.0, 0.0, 0.1, 0.0))
    a = open_fmu("plant").init()
    b = Fmu(other, Path(extract(str(other), unzipdir=str(tmp_path / "x"))), "other").init()
    try:
        for f in (a, b):
            f.set(u=0.0)
            f.slave.doStep(0.0, 1e-3)
        assert a.get(*STATES) == list(rk4_step_scalar(P.m0, P.m1, P.l, P.g, X0, 0.0, 1e-3, 1))
        assert b.get(*STATES) == list(rk4_step_scalar(P.m0, P.m1, P.l, 3.0, (0.0, 0.0, 0.1, 0.0), 0.0, 1e-3, 1))
    finally:
        b.free()


def test_diverging_state_is_an_error_not_a_crash(open_fmu):
    # |dphi| = 1e160: dphi^2 overflows inside the first RK4 sub-step (math.sin(inf) would raise ValueError)
    p = open_fmu("plant").init(dphi0=1e160)
    expect_error(p.slave.doStep, 0.0, 1e-3)
    assert "the state became non-finite in the step from t = 0.0 s" in p.log_text()
    expect_error(p.slave.doStep, 1e-3, 1e-3)
    assert "doStep refused" in p.log_text()
