"""Eq. (4): scalar and vectorised paths agree; the equations satisfy the Lagrange form eq. (3)."""
import numpy as np
from hypothesis import given, settings, strategies as st

from ipoc_cosim.paper import PAPER
from ipoc_cosim.plant import rhs, rhs_scalar, rk4_step, rk4_step_scalar, substeps

P = PAPER.params
finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(-1.5, 1.5), finite, st.floats(-100, 100))
def test_scalar_equals_vectorised(xd, dxd, phi, dphi, u):
    v = rhs(P, np.array([xd, dxd, phi, dphi]), u)
    s = rhs_scalar(P.m0, P.m1, P.l, P.g, xd, dxd, phi, dphi, u)
    np.testing.assert_allclose(v, s, rtol=1e-14, atol=1e-13)


def test_satisfies_euler_lagrange_eq3():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (500, 4))
    u = rng.uniform(-50, 50, 500)
    f = rhs(P, x, u)
    phi, dphi, ddx, ddphi = x[:, 2], x[:, 3], f[:, 1], f[:, 3]
    r1 = (P.m0 + P.m1) * ddx + P.m1 * P.l * ddphi * np.cos(phi) - P.m1 * P.l * dphi**2 * np.sin(phi) - u
    r2 = P.l * ddphi + ddx * np.cos(phi) - P.g * np.sin(phi)
    assert np.max(np.abs(r1)) < 1e-12 and np.max(np.abs(r2)) < 1e-12


def test_rk4_scalar_equals_vectorised_and_converges():
    x0 = (0.1, -0.2, 0.4, 0.5)
    s = rk4_step_scalar(P.m0, P.m1, P.l, P.g, x0, 3.0, 0.01, 10)
    v = rk4_step(P, np.array(x0), 3.0, 0.01, 10)
    np.testing.assert_allclose(s, v, rtol=0, atol=1e-15)
    # fourth order: halving the sub-step divides the error by ~16
    fine = rk4_step(P, np.array(x0), 3.0, 0.2, 2000)
    e1 = np.max(np.abs(rk4_step(P, np.array(x0), 3.0, 0.2, 20) - fine))
    e2 = np.max(np.abs(rk4_step(P, np.array(x0), 3.0, 0.2, 40) - fine))
    assert 12 < e1 / e2 < 20


def test_substeps():
    assert substeps(1e-3, 1e-3) == 1
    assert substeps(5e-3, 1e-3) == 5
    assert substeps(2.5e-3, 1e-3) == 3
    assert substeps(1e-4, 1e-3) == 1
