"""Shared fixtures: the paper's designs are solved once per test session."""
from __future__ import annotations

import pytest

from ipoc_cosim.paper import paper_designs, paper_model


@pytest.fixture(scope="session")
def model():
    return paper_model("exact")


@pytest.fixture(scope="session")
def designs():
    """Theorem 1, Theorem 2 (alpha 0.9, lambda 7) and LQR on the exact model, g = 9.81."""
    return paper_designs("exact")


@pytest.fixture(scope="session")
def paper_variant_designs():
    return paper_designs("paper")
