import numpy as np
import pytest
from scipy.signal import place_poles  # noqa: F401  (scipy present)

from ipoc_cosim.lqr import lqr_design
from ipoc_cosim.ts_model import linearisation
from ipoc_cosim.plant import rhs


def test_linearisation_matches_finite_differences(model):
    A, B = linearisation(model.params)
    eps = 1e-6
    J = np.column_stack([(rhs(model.params, eps * e, 0.0) - rhs(model.params, -eps * e, 0.0)) / (2 * eps)
                         for e in np.eye(4)])
    np.testing.assert_allclose(A, J, atol=1e-8)
    np.testing.assert_allclose(B[:, 0], (rhs(model.params, np.zeros(4), eps) - rhs(model.params, np.zeros(4), -eps)) / (2 * eps), atol=1e-8)


def test_lqr_is_stabilising_and_same_in_all_rules(model):
    d = lqr_design(model)
    A, B = linearisation(model.params)
    assert np.all(np.linalg.eigvals(A - B @ d.K[:1]).real < 0)
    assert np.all(d.K == d.K[0]) and d.certificate.ok


def test_bad_weights(model):
    with pytest.raises(ValueError, match="q must"):
        lqr_design(model, q=(1, 1, 0, 1))
    with pytest.raises(ValueError, match="r must"):
        lqr_design(model, r=-1)
