"""Every controller FMU carries its certified level c_star and says when the state is in the certified set:
in_region = V <= c_star inside the box, on both backends, against the design's own certified set (numpy)."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract

from fmu_helpers import STATES, Fmu
from ipoc_cosim.fmu.build import NATIVE_SUBDIR, native_unavailable

pytestmark = pytest.mark.slow  # builds FMUs
pytest_plugins = ("fmu_fixtures",)  # built_fmus, native_fmus, certified_fmus

GRID = np.array(list(itertools.product([-0.5, 0.0, 0.3], [-0.4, 0.0, 1.0], np.linspace(-1.2, 1.2, 9),
                                       np.linspace(-7.0, 7.0, 9))))


@pytest.fixture(scope="module")
def fmus(request, tmp_path_factory, designs, run_designs, built_fmus, certified_fmus):
    # the session's FMUs (tests/fmu_fixtures.py): run's "certified" design (quadratic V, objective alpha, x0
    # inside, tol 1e-2) beside Theorem 2 and LQR, on both backends when a C compiler is here
    chosen = {"certified": run_designs["certified"], "theorem2": designs["theorem2"], "lqr": designs["lqr"]}
    built = {**built_fmus, **certified_fmus}
    if native_unavailable() is None:
        built.update({f"{NATIVE_SUBDIR}/{k}": p for k, p in request.getfixturevalue("native_fmus").items()})
    root = tmp_path_factory.mktemp("in_region_unzipped")
    out = {}
    for key, path in built.items():
        if key.removeprefix(f"{NATIVE_SUBDIR}/") in chosen:
            out[key] = (path, Path(extract(str(path), unzipdir=str(root / key.replace("/", "_")))))
    return chosen, out


def test_in_region_and_c_star_on_both_backends(fmus):
    chosen, built = fmus
    assert any(k.startswith(f"{NATIVE_SUBDIR}/") for k in built) or native_unavailable() is not None
    for key, (path, unzipped) in built.items():
        d = chosen[key.removeprefix(f"{NATIVE_SUBDIR}/")]
        cs = d.certified_set()
        c = Fmu(path, unzipped, key.replace("/", "_")).init()
        try:
            (c_star,) = c.slave.getReal(c.vr(["c_star"]))
            assert c_star == (cs.c if cs is not None else 0.0), key
            got = []
            for x in GRID:
                c.slave.setReal(c.vr(STATES), [float(v) for v in x])
                (in_region,) = c.slave.getBoolean(c.vr(["in_region"]))   # before V: computes V itself
                (v,) = c.slave.getReal(c.vr(["V"]))
                got.append((bool(in_region), v))
            in_region = np.array([g[0] for g in got])
            V = np.einsum("ni,ij,nj->n", GRID, d.Q, GRID)
            expected = (V <= c_star) & d.box.contains(GRID)
            assert np.array_equal(in_region, expected), key
            assert cs is None or (in_region.any() and not in_region.all()), key
        finally:
            c.free()
