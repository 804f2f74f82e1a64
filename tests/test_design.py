import json

import numpy as np
import pytest

from ipoc_cosim.design import Design


def test_json_round_trip_is_exact(designs, tmp_path):
    for d in designs.values():
        p = d.save(tmp_path / f"{d.theorem}.json")
        e = Design.load(p)
        assert np.array_equal(e.K, d.K) and np.array_equal(e.Z, d.Z) and np.array_equal(e.bounds, d.bounds)
        assert (e.theorem, e.variant, e.params, e.box, e.alpha, e.lam, e.mu) == \
               (d.theorem, d.variant, d.params, d.box, d.alpha, d.lam, d.mu)
        # recomputed from the loaded Z and G = K Z, not read from the file: equal up to rounding
        assert e.certificate.margins.keys() == d.certificate.margins.keys()
        assert e.certificate.margins == pytest.approx(d.certificate.margins, rel=1e-9, abs=1e-12)
        assert not list(tmp_path.glob(".*.tmp"))


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        Design.load(tmp_path / "missing.json")
    (tmp_path / "x.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        Design.load(tmp_path / "x.json")


def test_shape_checked(designs):
    d = designs["lqr"].to_dict()
    d["K"] = d["K"][:3]
    with pytest.raises(ValueError, match="K must have shape"):
        Design.from_dict(d)


def test_summary_mentions_key_numbers(designs):
    s = designs["theorem2"].summary()
    assert "alpha = 0.9" in s and "certificate" in s


def test_level_set_extent(designs):
    import math
    from ipoc_cosim.paper import PAPER
    d = designs["theorem2"]
    phi, dphi, inside = d.level_set_extent(PAPER.x0)
    # brute force: the largest |phi| on the ellipsoid x^T Q x = c is sqrt(c Z33)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200_000, 4))
    x0 = np.array(PAPER.x0)
    c = x0 @ d.Q @ x0
    x *= np.sqrt(c / np.einsum("ni,ij,nj->n", x, d.Q, x))[:, None]
    assert np.max(np.abs(x[:, 2])) <= phi * (1 + 1e-12) and np.max(np.abs(x[:, 2])) > 0.95 * phi
    assert phi >= abs(x0[2]) and inside == (phi <= math.pi / 3 and dphi <= 6.0)


def test_certificate_is_strict():
    """The LMIs are strict (Z > 0, the rule LMIs < 0): a zero eigenvalue is not certified; tol widens it."""
    from ipoc_cosim.design import Certificate

    assert Certificate({"a": 1e-6, "b": 3.0}, 0.0).ok
    assert not Certificate({"a": 0.0, "b": 3.0}, 0.0).ok
    assert not Certificate({"a": -1e-12}, 0.0).ok
    assert Certificate({"a": -1e-12}, 1e-9).ok
    assert Certificate({"a": 0.5, "b": -2.0}, 0.0).worst == "b"
