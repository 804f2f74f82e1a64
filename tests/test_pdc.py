import numpy as np
from hypothesis import given, settings, strategies as st

from ipoc_cosim.pdc import lyapunov_scalar, pdc, pdc_scalar


@settings(max_examples=200, deadline=None)
@given(st.floats(-2, 2), st.floats(-3, 3), st.floats(-1.2, 1.2), st.floats(-8, 8))
def test_scalar_equals_vectorised(designs, xd, dxd, phi, dphi):
    d = designs["theorem2"]
    us, h, _ = pdc_scalar(d.K.tolist(), d.bounds.tolist(), d.params.m0, d.params.m1, xd, dxd, phi, dphi)
    uv = pdc(d.K, d.bounds, d.params.m0, d.params.m1, np.array([xd, dxd, phi, dphi]))
    assert abs(us - uv) <= 1e-12 * max(1.0, abs(us))
    assert abs(sum(h) - 1) < 1e-14


def test_pdc_is_convex_combination_of_rule_laws(designs):
    d = designs["theorem1"]
    rng = np.random.default_rng(3)
    x = rng.uniform([-1, -1, -1, -5], [1, 1, 1, 5], (100, 4))
    u = pdc(d.K, d.bounds, d.params.m0, d.params.m1, x)
    rule_u = -(x @ d.K.T)                         # (100, 16)
    assert np.all(u <= rule_u.max(axis=1) + 1e-12) and np.all(u >= rule_u.min(axis=1) - 1e-12)


def test_lqr_pdc_is_linear(designs):
    d = designs["lqr"]
    x = np.array([0.1, -0.2, 0.3, 0.4])
    assert abs(pdc(d.K, d.bounds, d.params.m0, d.params.m1, x) + d.K[0] @ x) < 1e-13


def test_lyapunov_scalar(designs):
    Q = designs["theorem2"].Q
    x = (0.1, 0.2, -0.3, 0.4)
    assert abs(lyapunov_scalar(Q.tolist(), x) - np.array(x) @ Q @ np.array(x)) < 1e-12
