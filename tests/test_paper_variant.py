"""The printed T–S model (eq. 9 with its three wrong entries) against the exact one, in closed loop with eq. (4):
the paper's ≈0.6 m cart peak comes from gains designed on the printed matrices (README, "--model paper")."""
import numpy as np

from ipoc_cosim import reference as R
from ipoc_cosim.metrics import metrics
from ipoc_cosim.paper import PAPER


def _metrics(design):
    tr = R.sampled(PAPER.params, design, PAPER.x0, 20.0, 1e-3)
    return metrics(tr.t, tr.x, tr.u)


def test_theorem2_on_the_printed_model_gives_the_papers_cart_peak(designs, paper_variant_designs):
    exact, printed = _metrics(designs["theorem2"]), _metrics(paper_variant_designs["theorem2"])
    assert abs(printed.peak_xd - 0.6) <= 0.05                    # the paper's Fig. 2: ≈ 0.6 m
    assert abs(exact.peak_xd - 0.40) <= 0.02 < printed.peak_xd - exact.peak_xd
    # both stabilise eq. (4): the states end at the origin
    for d in (designs["theorem2"], paper_variant_designs["theorem2"]):
        tr = R.sampled(PAPER.params, d, PAPER.x0, 20.0, 1e-3)
        assert np.max(np.abs(tr.x[-1])) < 1e-3
    assert 2.5 < printed.settle_xd < 3.5 and 2.5 < exact.settle_xd < 3.5
