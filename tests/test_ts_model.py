"""T–S model: Table I, exactness of the sector embedding, memberships (property tests)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ipoc_cosim.memberships import (BITS, memberships, memberships_scalar, premise_bounds, premises,
                                    premises_scalar, sinc)
from ipoc_cosim.paper import PAPER
from ipoc_cosim.plant import rhs
from ipoc_cosim.ts_model import TSModel, mismatch

PHI_MAX, DPHI_MAX = PAPER.box.phi_max, PAPER.box.dphi_max


def test_table_I_to_4_decimals(model):
    table = np.array([[0.5797, 0.6667], [0.5, 1.0], [0.827, 1.0], [-5.1962, 5.1962]])  # [min, max]
    np.testing.assert_allclose(np.round(model.bounds, 4), table, atol=0, rtol=0)


def test_sinc_exact_at_zero_and_continuous():
    assert sinc(0.0) == 1.0
    for phi in (1e-5, 9.99e-5, 1e-4, 1.01e-4, 0.3):
        assert abs(sinc(phi) - math.sin(phi) / phi) < 1e-15
    assert premises(1.5, 0.3, np.array([0.0]), np.array([0.0]))[0, 2] == 1.0


def test_rule_numbering_vertices(model):
    # rule r = 1 + 8 b1 + 4 b2 + 2 b3 + b4; b_k = 0 puts s_k at its lower bound
    for r in range(16):
        assert r == 8 * BITS[r, 0] + 4 * BITS[r, 1] + 2 * BITS[r, 2] + BITS[r, 3]
    s_vertex = model.bounds[np.arange(4), BITS[5]]       # rule 6: b = (0, 1, 0, 1)
    h, clipped = memberships(s_vertex, model.bounds)
    assert not clipped and h[5] == pytest.approx(1.0, abs=1e-15) and h.sum() == pytest.approx(1.0)
    assert s_vertex[0] == model.bounds[0, 0] and s_vertex[1] == model.bounds[1, 1]


def test_exact_model_reproduces_eq4(model):
    assert mismatch(model) < 1e-12


def test_paper_model_has_wrong_entries():
    err = mismatch(TSModel(params=PAPER.params, box=PAPER.box, variant="paper"))
    assert 1.0 < err < 100.0           # ≈ 10: eq. (9) as printed is not eq. (4)


@settings(max_examples=300, deadline=None)
@given(st.floats(-PHI_MAX, PHI_MAX), st.floats(-DPHI_MAX, DPHI_MAX), st.floats(-2, 2), st.floats(-3, 3),
       st.floats(-60, 60))
def test_exact_on_random_states(phi, dphi, xd, dxd, u):
    m = TSModel(PAPER.params, PAPER.box)
    x = np.array([xd, dxd, phi, dphi])
    np.testing.assert_allclose(m.rhs(x, u), rhs(m.params, x, u), rtol=0, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(st.floats(-3, 3), st.floats(-20, 20))
def test_memberships_convex_and_scalar_equals_vectorised(phi, dphi):
    b = premise_bounds(1.5, 0.3, PHI_MAX, DPHI_MAX)
    s = premises_scalar(1.5, 0.3, phi, dphi)
    np.testing.assert_allclose(premises(1.5, 0.3, phi, dphi), s, rtol=1e-15, atol=1e-15)
    hs, cs = memberships_scalar(s, b.tolist())
    hv, cv = memberships(np.array(s), b)
    assert min(hs) >= 0.0 and abs(sum(hs) - 1.0) < 1e-14
    np.testing.assert_allclose(hv, hs, rtol=0, atol=1e-15)
    inside = abs(phi) <= PHI_MAX and abs(dphi * math.sin(phi)) <= DPHI_MAX * math.sin(PHI_MAX)
    assert cs == bool(cv) == (not inside)


def test_outside_box_clips_and_reports():
    b = premise_bounds(1.5, 0.3, PHI_MAX, DPHI_MAX)
    h, clipped = memberships(premises(1.5, 0.3, np.array([1.4, 0.1]), np.array([0.0, 0.0])), b)
    assert list(clipped) == [True, False]
    np.testing.assert_allclose(h.sum(axis=-1), 1.0)
    assert np.all(h >= 0)


def test_bad_variant_and_C():
    with pytest.raises(ValueError, match="variant"):
        TSModel(params=PAPER.params, box=PAPER.box, variant="printed")
    with pytest.raises(ValueError, match="C must have shape"):
        TSModel(params=PAPER.params, box=PAPER.box, C=np.ones((2, 3)))
