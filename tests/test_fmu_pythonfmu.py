"""What the interface table added to the pythonfmu FMUs: the plant's der() variables (eq. (4)'s right-hand side
at the current state and held input, the design core's rhs_scalar as the reference), and the controllers'
informational metadata as constants that no call can change."""
from __future__ import annotations

import math

import pytest

from fmu_helpers import STATES, expect_error
from ipoc_cosim.params import PAPER
from ipoc_cosim.plant import rhs_scalar

pytest_plugins = ("fmu_fixtures",)  # built_fmus, unzipped, open_fmu

DERS = tuple(f"der({n})" for n in STATES)


def test_plant_derivatives_are_eq4_at_the_current_state(open_fmu):
    p = open_fmu("plant")
    P = PAPER.params
    # before initialization: the start state, u = 0
    assert p.get(*DERS) == list(rhs_scalar(P.m0, P.m1, P.l, P.g, *PAPER.x0, 0.0))
    p.init(m1=0.5, l=0.4, phi0=-0.3, dphi0=1.2)
    p.set(u=2.5)
    x = p.get(*STATES)
    assert p.get(*DERS) == list(rhs_scalar(P.m0, 0.5, 0.4, P.g, *x, 2.5))  # same arithmetic: bit-identical
    for k in range(20):
        p.slave.doStep(k * 1e-3, 1e-3)
    x = p.get(*STATES)
    both = p.get(*(DERS + STATES))  # one call reading derivatives and states together
    assert both[:4] == list(rhs_scalar(P.m0, 0.5, 0.4, P.g, *x, 2.5)) and both[4:] == x
    assert both[0] == x[1] and both[2] == x[3]


def test_plant_derivatives_cannot_be_set(open_fmu):
    p = open_fmu("plant").init()
    expect_error(p.slave.setReal, p.vr(["der(phi)"]), [1.0])
    assert "der(phi) is a derivative (computed from the state) and cannot be set" in p.log_text()


@pytest.mark.parametrize("during_init", [True, False])
def test_controller_metadata_are_constants(open_fmu, designs, during_init):
    c = open_fmu("theorem2", f"c{during_init}")
    d = designs["theorem2"]
    if during_init:
        c.slave.setupExperiment(startTime=0.0)
        c.slave.enterInitializationMode()
    else:
        c.init()
    expect_error(c.slave.setReal, c.vr(["alpha"]), [0.5])
    assert "alpha is a constant (informational metadata of the design) and cannot be set (got 0.5)" in c.log_text()
    expect_error(c.slave.setBoolean, c.vr(["region"]), [not d.region])
    assert "region is a constant" in c.log_text()
    expect_error(c.slave.setString, c.vr(["variant"]), ["paper"])
    assert "variant is a constant" in c.log_text() and "(got 'paper')" in c.log_text()
    # the values are still the design's
    assert c.get("alpha") == [d.alpha] and c.get("lambda") == [d.lam]
    assert c.slave.getString(c.vr(["theorem", "variant"])) == [b"theorem2", d.variant.encode()]
    assert c.slave.getBoolean(c.vr(["region"])) == [d.region]
    assert math.isfinite(c.get("certificate_margin")[0])
