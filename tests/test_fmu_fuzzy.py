"""The fuzzy-Lyapunov controller FMU (u = -sum_j h_j G_j Z(phi)^-1 x, V = x^T Z(phi)^-1 x), both backends, against
the design core (ipoc_cosim/fuzzy_lyapunov.py): u, V and in_region at random states in and around the box to
<= 1e-12 relative of the scalar kernel (itself within 1e-10 of the numpy law), the
native du/dx and dV/dx against a fourth-order central difference of the Python law (<= 1e-7 relative), the
validator (its behaviour check runs the fuzzy law of the declared G, Z_a, Z_b), and a co-simulation from the
paper's x0 that stays in the certified set and agrees with the reference ODE (ipoc_cosim/reference.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmu_helpers import STATES, Fmu
from ipoc_cosim import fuzzy_lyapunov as fl
from ipoc_cosim import reference as R
from ipoc_cosim.closed_loop import closed_loop_system, trajectory_columns, x0_parameters
from ipoc_cosim.cosim import simulate
from ipoc_cosim.fmu.build import NATIVE_SUBDIR, native_unavailable
from ipoc_cosim.fmu.interface import controller_interface
from ipoc_cosim.fmu.behaviour import behaviour_problems
from ipoc_cosim.fmu.validate import validate_fmu
from ipoc_cosim.paper import PAPER

pytestmark = pytest.mark.slow  # solves a design and builds FMUs
pytest_plugins = ("fmu_fixtures",)  # certified_fmus


@pytest.fixture(scope="module")
def fuzzy(tmp_path_factory, run_designs, certified_fmus):
    # run's fuzzy design (fuzzy Lyapunov function, objective alpha, x0 inside, tol 1e-2) and its plant + controller
    # FMUs on both backends, with cross-check files (tests/fmu_fixtures.py)
    d = run_designs["fuzzy"]
    built = {k: p for k, p in certified_fmus.items() if k.removeprefix(f"{NATIVE_SUBDIR}/") in ("plant", "fuzzy")}
    root = tmp_path_factory.mktemp("fuzzy_unzipped")
    return d, {k: (p, Path(extract(str(p), unzipdir=str(root / k.replace("/", "_"))))) for k, p in built.items()}


def _states(d, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    b = d.box
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-b.phi_max, b.phi_max, n),
                            rng.uniform(-b.dphi_max, b.dphi_max, n)])


def test_the_interface_carries_g_za_zb_and_the_certified_level(fuzzy):
    d, _ = fuzzy
    iface = controller_interface(d)
    assert iface.kind == "fuzzy" and "K[1,1]" not in iface and "Q[1,1]" not in iface
    starts = {v.name: v.start for v in iface.variables}
    assert [[starts[f"G[{r},{c}]"] for c in range(1, 5)] for r in range(1, 17)] == d.G.tolist()
    assert [[starts[f"Z_a[{i},{j}]"] for j in range(1, 5)] for i in range(1, 5)] == d.Z.tolist()
    assert [[starts[f"Z_b[{i},{j}]"] for j in range(1, 5)] for i in range(1, 5)] == d.Zb.tolist()
    assert starts["c_star"] == d.certified_set().c > 0 and starts["alpha"] == d.alpha



def test_baked_fuzzy_gains_are_checked_against_the_design(fuzzy):
    from ipoc_cosim.certify import check_baked_fuzzy

    d, _ = fuzzy
    assert check_baked_fuzzy(d.G, d.Z, d.Zb, d.bounds, d, {"c_star": d.certified_set().c, "alpha": d.alpha}) == []
    G = d.G.copy()
    G[5, 2] *= 1.01
    assert any("baked G differs" in p for p in check_baked_fuzzy(G, d.Z, d.Zb, d.bounds, d))
    Zb = d.Zb.copy()
    Zb[0, 3] += 1e-3 * abs(Zb).max()
    assert any("Z_b" in p for p in check_baked_fuzzy(d.G, d.Z, Zb, d.bounds, d))
    assert any("c_star" in p for p in check_baked_fuzzy(d.G, d.Z, d.Zb, d.bounds, d, {"c_star": 1.0}))


def test_u_v_and_in_region_are_the_python_law_on_both_backends(fuzzy):
    d, built = fuzzy
    assert f"{NATIVE_SUBDIR}/fuzzy" in built or native_unavailable() is not None
    X = _states(d, 200, 20)
    X = np.vstack([X, X[:20] * 1.4])                    # some outside the box: premises clipped, in_region false
    u_np = fl.law(d.G, d.Z, d.Zb, d.bounds, d.params.m0, d.params.m1, X)      # numpy's LU solve
    v_np = fl.lyapunov(X, d.Z, d.Zb, d.bounds)
    scalar = [fl.fuzzy_law_scalar(d.G.tolist(), d.Z.tolist(), d.Zb.tolist(), d.bounds.tolist(), d.params.m0,
                                  d.params.m1, *x) for x in X]                 # the kernel's Cholesky
    u_ref, v_ref = np.array([s[0] for s in scalar]), np.array([s[1] for s in scalar])
    # Z(phi) is ill-conditioned (cond ~ 1e5): two solvers agree to ~1e-12 relative, not to the bit
    assert np.allclose(u_ref, u_np, rtol=1e-10, atol=1e-10) and np.allclose(v_ref, v_np, rtol=1e-10, atol=1e-12)
    c = d.certified_set().c
    region_ref = (v_ref <= c) & d.box.contains(X)
    assert region_ref.any() and not region_ref.all()
    for key in ("fuzzy", f"{NATIVE_SUBDIR}/fuzzy"):
        if key not in built:
            continue
        f = Fmu(*built[key], key.replace("/", "_")).init()
        try:
            got = []
            for x in X:
                f.slave.setReal(f.vr(STATES), [float(v) for v in x])
                (inside,) = f.slave.getBoolean(f.vr(["in_region"]))
                got.append((*f.slave.getReal(f.vr(["u", "V"])), bool(inside)))
            u, v, inside = (np.array(col) for col in zip(*got))
            assert np.all(np.abs(u - u_ref) <= 1e-12 * np.maximum(1.0, np.abs(u_ref))), key
            assert np.all(np.abs(v - v_ref) <= 1e-12 * np.maximum(1.0, v_ref)), key
            assert np.array_equal(inside, region_ref), key
        finally:
            f.free()


def test_native_directional_derivatives_are_central_differences_of_the_law(fuzzy):
    d, built = fuzzy
    key = f"{NATIVE_SUBDIR}/fuzzy"
    if key not in built:
        pytest.skip(f"native backend unavailable: {native_unavailable()}")
    X = _states(d, 40, 21) * 0.9          # away from the premise bounds, where u and V have kinks

    def u(x):
        return float(fl.law(d.G, d.Z, d.Zb, d.bounds, d.params.m0, d.params.m1, x))

    def v(x):
        return float(fl.lyapunov(x, d.Z, d.Zb, d.bounds))

    f = Fmu(*built[key], "fuzzy_jac").init()
    try:
        for x in X:
            f.slave.setReal(f.vr(STATES), [float(a) for a in x])
            for j in range(4):
                seed = [1.0 if k == j else 0.0 for k in range(4)]
                got_u, got_v = f.slave.getDirectionalDerivative(f.vr(["u", "V"]), f.vr(STATES), seed)
                h = 1e-4 * max(1.0, abs(x[j]))   # the memberships curve fast in phi: 1e-3 truncates at 3e-7
                e = np.zeros(4)
                e[j] = h
                for got, fun in ((got_u, u), (got_v, v)):
                    ref = (-fun(x + 2 * e) + 8 * fun(x + e) - 8 * fun(x - e) + fun(x - 2 * e)) / (12 * h)
                    assert abs(got - ref) <= 1e-7 * max(1.0, abs(ref)), (x, j, got, ref)
    finally:
        f.free()


def test_validate_runs_the_fuzzy_law_on_both_backends(fuzzy):
    d, built = fuzzy
    for key, (path, _) in built.items():
        if key.removeprefix(f"{NATIVE_SUBDIR}/") == "fuzzy":
            assert validate_fmu(path) == [], key
    # a binary whose declared Z_b (or G) is not the one it runs: the behaviour check says so, on both backends
    for key, (path, _) in built.items():
        if key.removeprefix(f"{NATIVE_SUBDIR}/") != "fuzzy":
            continue
        for name, factor in (("Z_b[4,4]", 1.5), ("G[7,3]", 0.5)):
            md = read_model_description(str(path))
            var = next(v for v in md.modelVariables if v.name == name)
            var.start = repr(float(var.start) * factor)
            problems = behaviour_problems(path, md)
            assert len(problems) == 1 and ("fuzzy law" in problems[0] or "Z(phi)" in problems[0]), (key, problems)
        assert behaviour_problems(path, read_model_description(str(path))) == []


@pytest.mark.parametrize("backend", ["pythonfmu", "native"])
def test_cosimulation_from_x0_stays_in_the_certified_set_and_matches_the_reference(fuzzy, backend):
    d, built = fuzzy
    prefix = "" if backend == "pythonfmu" else f"{NATIVE_SUBDIR}/"
    if f"{prefix}fuzzy" not in built:
        pytest.skip(f"native backend unavailable: {native_unavailable()}")
    res = simulate(closed_loop_system(built[f"{prefix}plant"][0], built[f"{prefix}fuzzy"][0],
                                      x0_parameters(PAPER.x0)), stop_time=5.0, step=1e-3, progress=False)
    assert res.status == "completed" and res.steps == 5000
    cols = trajectory_columns(res.data)
    x = np.column_stack([cols[n] for n in STATES])
    ref = R.sampled(PAPER.params, d, PAPER.x0, 5.0, 1e-3)
    assert np.max(np.abs(x - ref.x)) <= 1e-9
    V = fl.lyapunov(x, d.Z, d.Zb, d.bounds)
    assert np.all(V <= d.certified_set().c) and np.all(d.box.contains(x))   # in_region all along
    names = [n for n in res.data.dtype.names if n.endswith("in_region")]
    assert names and all(np.all(res.data[n]) for n in names)


def test_the_cross_check_reference_is_the_fuzzy_law_and_fmpy_reruns_it(fuzzy):
    from fmpy import simulate_fmu

    from ipoc_cosim.fmu.crosscheck import read_crosscheck

    d, built = fuzzy
    fmu = built["fuzzy"][0]
    opts, inputs, ref = read_crosscheck(fmu.parent, fmu.stem)
    x = np.column_stack([inputs[n] for n in STATES])
    # sample-and-hold: the row at t_{k+1} holds the law at the inputs of t_k
    u = fl.law(d.G, d.Z, d.Zb, d.bounds, d.params.m0, d.params.m1, x)
    assert np.max(np.abs(ref["u"][1:] - u[:-1])) <= 1e-9 * max(1.0, float(np.max(np.abs(u))))
    assert np.max(np.abs(ref["V"][1:] - fl.lyapunov(x, d.Z, d.Zb, d.bounds)[:-1])) <= 1e-9
    res = simulate_fmu(str(fmu), start_time=opts["StartTime"], stop_time=1.0, output_interval=opts["StepSize"],
                       input=inputs)
    n = len(res)
    for name in ("u", "V"):
        assert np.max(np.abs(res[name] - ref[name][:n])) <= 1e-9 * max(1.0, float(np.max(np.abs(ref[name])))), name


def test_documentation_figure_runs_the_fuzzy_law(fuzzy):
    """The response figure of a fuzzy-Lyapunov controller FMU draws the reference run of its own law
    (ipoc_cosim/fmu/response.py rebuilds G, Z_a, Z_b from the interface), bit for bit."""
    from ipoc_cosim.fmu.response import FigureCase, response

    d, _ = fuzzy
    traj = response(controller_interface(d), FigureCase(d.params, PAPER.x0))
    ref = R.sampled(d.params, d, PAPER.x0, 10.0, h=1e-3)
    assert traj is not None and np.array_equal(traj.x, ref.x) and np.array_equal(traj.u, ref.u)
