"""LMI synthesis: feasibility, certificates, the Lyapunov conditions in the Q domain, max-alpha vs an
independent straightforward cvxpy formulation."""
import numpy as np
import pytest

from bench.lmi_peers import straightforward_max_alpha
from ipoc_cosim import lmi
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Params
from ipoc_cosim.ts_model import TSModel


def closed_loop_lyapunov_margin(design, model, alpha):
    """Largest eigenvalue over rules and pairs of the paper's eq. (15) in the Q domain (must be < 0)."""
    Q, K, A, B = design.Q, design.K, model.A, model.B
    worst = -np.inf
    for i in range(16):
        for j in range(i, 16):
            Gij = 0.5 * ((A[i] - B[i] @ K[j][None]) + (A[j] - B[j] @ K[i][None]))
            M = Gij.T @ Q + Q @ Gij + 2 * alpha * Q
            worst = max(worst, np.linalg.eigvalsh(0.5 * (M + M.T))[-1])
    return worst


def test_theorem1_feasible_with_positive_certificate(designs, model):
    d = designs["theorem1"]
    assert d.status == "optimal" and d.certificate.ok and d.certificate.min_margin > 0
    assert len(d.certificate.margins) == 1 + 16 + 120
    assert closed_loop_lyapunov_margin(d, model, 0.0) < 0


def test_theorem2_paper_case_both_variants(designs, paper_variant_designs, model):
    for d, m in ((designs["theorem2"], model), (paper_variant_designs["theorem2"], TSModel(params=PAPER.params, box=PAPER.box, variant="paper"))):
        assert d.certificate.ok and d.certificate.min_margin > 0
        assert d.alpha == 0.9 and d.lam == 7.0
        assert closed_loop_lyapunov_margin(d, m, 0.9) < 0
        x0 = np.array(PAPER.x0)
        assert x0 @ d.Q @ x0 <= 1.0                          # eq. (18)
        C = d.C
        assert np.linalg.eigvalsh(C @ d.Z @ C.T)[-1] <= 49.0  # eq. (17) => ||y|| <= lambda


def test_g_03_alpha_09_is_infeasible():
    with pytest.raises(lmi.DesignError, match="theorem2.*alpha=0.9.*infeasible"):
        lmi.theorem2(TSModel(params=Params(PAPER.params.m0, PAPER.params.m1, PAPER.params.l, g=0.3), box=PAPER.box), alpha=0.9, lam=7.0, x0=PAPER.x0)


@pytest.mark.slow
def test_max_alpha_matches_independent_bisection(model):
    d = lmi.max_alpha(model, lam=7.0, x0=PAPER.x0, tol=1e-3)
    assert d.options["alpha_tol"] <= 1e-3 and d.certificate.ok
    assert d.alpha == pytest.approx(1.13, abs=0.02)
    assert abs(d.alpha - straightforward_max_alpha(model, 7.0, PAPER.x0, tol=2e-3)) < 1e-2


@pytest.mark.slow
def test_max_alpha_without_output_constraint_and_with_region(model):
    assert lmi.max_alpha(model, lam=None, tol=2e-3).alpha == pytest.approx(1.28, abs=0.02)
    d = lmi.max_alpha(model, lam=7.0, x0=PAPER.x0, region=True, tol=2e-3)
    assert d.alpha == pytest.approx(0.5, abs=0.05)
    assert d.Z[2, 2] <= PAPER.box.phi_max**2 and d.Z[3, 3] <= PAPER.box.dphi_max**2


def test_input_constraint_bounds_gains(model):
    mu = 60.0
    d = lmi.theorem2(model, alpha=0.3, lam=7.0, x0=PAPER.x0, mu=mu)
    assert d.certificate.ok and "input 16" in d.certificate.margins
    # Tanaka–Wang: |K_r x| <= mu on the ellipsoid x^T Q x <= 1  <=>  K_r Z K_r^T <= mu^2
    assert max(float(k @ d.Z @ k) for k in d.K) <= mu**2


def test_scs_selectable(model):
    d = lmi.theorem2(model, alpha=0.5, lam=7.0, x0=PAPER.x0, solver="scs")
    assert d.solver == "SCS" and d.certificate.ok


@pytest.mark.parametrize("kw, match", [({"alpha": -0.1}, "alpha"), ({"lam": 0.0}, "lam"), ({"mu": -1.0}, "mu"),
                                       ({"solver": "mosek"}, "solver"), ({"x0": (0, 0, 1.3, 0)}, "modelling box")])
def test_bad_options(model, kw, match):
    args = {"alpha": 0.5, "lam": 7.0, "x0": PAPER.x0, **kw}
    with pytest.raises(ValueError, match=match):
        lmi.theorem2(model, **args)


def test_certificate_rejects_a_broken_point(designs, model):
    d = designs["theorem2"]
    G = d.K @ d.Z
    cert = lmi.certify(model, d.Z, -G, lmi.LmiOptions(alpha=0.9, lam=7.0, x0=PAPER.x0))
    assert not cert.ok and cert.min_margin < 0
