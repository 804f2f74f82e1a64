"""Sampled-data stability bound at the origin vs simulation of the nonlinear sampled loop."""
import numpy as np

from ipoc_cosim import reference as R
from ipoc_cosim.paper import PAPER
from ipoc_cosim.sampling import discretise, largest_stable_step, origin_gain, spectral_radius
from ipoc_cosim.pdc import pdc


def test_origin_gain_is_pdc_jacobian(designs):
    d = designs["theorem2"]
    eps = 1e-7
    J = np.array([(pdc(d.K, d.bounds, 1.5, 0.3, eps * e) - pdc(d.K, d.bounds, 1.5, 0.3, -eps * e)) / (2 * eps)
                  for e in np.eye(4)])
    np.testing.assert_allclose(-J, origin_gain(d), rtol=1e-6)


def test_discretisation_converges_to_continuous():
    Phi, Gam = discretise(PAPER.params, 1e-6)
    assert np.allclose(Phi, np.eye(4), atol=1e-4) and np.allclose(Gam, 0, atol=1e-5)


def test_largest_stable_step_predicts_the_nonlinear_loop(designs):
    d = designs["theorem2"]
    h_max = largest_stable_step(PAPER.params, d)
    assert 0.02 < h_max < 0.05                                 # the issue: between 20 and 50 ms
    x0 = (0.0, 0.0, 0.05, 0.0)                                  # small: the linearisation governs
    for h, stable in ((0.8 * h_max, True), (1.2 * h_max, False)):
        t_end = round(6.0 / h) * h
        tr = R.sampled(PAPER.params, d, x0, t_end, h, h_max=1e-3)
        grew = not np.all(np.isfinite(tr.x)) or np.max(np.abs(tr.x[-1])) > np.max(np.abs(tr.x[0]))
        assert grew != stable, (h, h_max)


def test_jacobi_is_less_stable(designs):
    d = designs["theorem2"]
    assert largest_stable_step(PAPER.params, d, "jacobi") < largest_stable_step(PAPER.params, d)
    assert spectral_radius(PAPER.params, d, 1e-3) < 1
