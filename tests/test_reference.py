"""Closed loop: convergence, Theorem 2 vs Theorem 1, sampled-data vs continuous references."""
import math

import numpy as np
import pytest

from ipoc_cosim import reference as R
from ipoc_cosim.metrics import metrics, settling_time
from ipoc_cosim.paper import PAPER

P, X0 = PAPER.params, PAPER.x0


@pytest.fixture(scope="module")
def continuous_runs(designs):
    return {k: R.continuous(P, designs[k], X0, 20.0) for k in ("theorem1", "theorem2")}


def test_both_theorems_converge_and_theorem2_is_better(continuous_runs):
    m = {k: metrics(tr.t, tr.x, tr.u) for k, tr in continuous_runs.items()}
    for k, tr in continuous_runs.items():
        assert np.max(np.abs(tr.x[-1])) < 1e-3, k
        assert np.all(np.abs(tr.x[:, 2]) <= PAPER.box.phi_max), k
    assert m["theorem2"].peak_xd < m["theorem1"].peak_xd
    assert m["theorem2"].settle_phi < m["theorem1"].settle_phi
    # the numbers for the exact model: peak ≈ 0.40 m, settling ≈ 3 s
    assert m["theorem2"].peak_xd == pytest.approx(0.40, abs=0.02)


def test_sampled_gap_is_first_order(designs, continuous_runs):
    c = continuous_runs["theorem2"]
    gaps = []
    for h in (1e-3, 5e-4):
        s = R.sampled(P, designs["theorem2"], X0, 20.0, h)
        gaps.append(np.max(np.abs(s.x[:: round(1e-3 / h), 2] - c.x[:, 2])))
    assert gaps[0] < 5e-3
    assert 1.7 < gaps[0] / gaps[1] < 2.3


def test_rk4_and_solve_ivp_sampled_agree(designs):
    d = designs["theorem2"]
    for sem in R.SEMANTICS:
        b = R.sampled(P, d, X0, 0.5, 1e-3, semantics=sem, integrator="solve_ivp")
        a = R.sampled(P, d, X0, 0.5, 1e-3, semantics=sem, integrator="rk4")            # 1 sub-step of 1 ms
        assert np.max(np.abs(a.x - b.x)) < 5e-9
        fine = R.sampled(P, d, X0, 0.5, 1e-3, semantics=sem, integrator="rk4", h_max=1e-4)  # 10 sub-steps
        assert np.max(np.abs(fine.x - b.x)) < 1e-12


def test_jacobi_delays_by_one_step(designs):
    d = designs["theorem2"]
    gs = R.sampled(P, d, X0, 0.1, 1e-3, semantics="gauss-seidel")
    ja = R.sampled(P, d, X0, 0.1, 1e-3, semantics="jacobi")
    law = R.law(d)
    assert ja.u[0] == gs.u[0]
    np.testing.assert_allclose(ja.u[1:], law(ja.x[:-1]), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(gs.u, law(gs.x), rtol=1e-13, atol=1e-12)
    assert np.max(np.abs(ja.x - gs.x)) > 1e-6


def test_bad_steps(designs):
    with pytest.raises(ValueError, match="does not divide"):
        R.sampled(P, designs["lqr"], X0, 1.0, 0.3)
    with pytest.raises(ValueError, match="step h must be a finite number > 0 s"):
        R.sampled(P, designs["lqr"], X0, 1.0, 0.0)
    with pytest.raises(ValueError, match="semantics"):
        R.sampled(P, designs["lqr"], X0, 1.0, 0.1, semantics="parallel")


def test_settling_time_definition():
    t = np.linspace(0, 10, 1001)
    s = np.exp(-t)
    assert settling_time(t, s) == pytest.approx(-math.log(0.02), abs=0.011)
    assert settling_time(t, np.zeros_like(t)) == 0.0
    assert settling_time(t, np.ones_like(t)) == math.inf
    assert settling_time(t, t) == math.inf
