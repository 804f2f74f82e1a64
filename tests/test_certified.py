"""The certified designs (fuzzy Lyapunov, robust, containment with an objective): their maths against independent
references — the plant eq. (4) itself, finite differences, closed forms, the Theorem 2 build of lmi.py — and
their certificates re-checked by plain numpy loops and by sampling dV/dt + 2 alpha V <= 0 along eq. (4)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from ipoc_cosim import certified_lmi, fuzzy_lyapunov as fl, lmi
from ipoc_cosim.certified_blocks import CertifiedOptions
from ipoc_cosim.cli import main
from ipoc_cosim.containment import ellipse_area, slice_area
from ipoc_cosim.design import Design
from ipoc_cosim.memberships import BITS, memberships, premises
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Params
from ipoc_cosim.pdc import pdc
from ipoc_cosim.plant import rhs
from ipoc_cosim.robust import scalar_bounds, scalars_of, vertex_models
from ipoc_cosim.ts_model import TSModel

X0 = PAPER.x0


def _random_box_states(rng, n, box, cart=2.0):
    return np.column_stack([rng.uniform(-cart, cart, n), rng.uniform(-cart, cart, n),
                            rng.uniform(-box.phi_max, box.phi_max, n), rng.uniform(-box.dphi_max, box.dphi_max, n)])


# ---- the maths, fast ----------------------------------------------------------------------------------------

def test_robust_writing_reproduces_the_perturbed_plant(model):
    """sum_i h_i(nominal memberships) (A_i(delta) x + B_i(delta) u) with delta of the true plant equals eq. (4)
    of the true plant (to 1e-12), and each delta lies inside the independent bounds."""
    rng = np.random.default_rng(1)
    unc = scalar_bounds(model.params, model.box, 0.1)
    for _ in range(20):
        f = rng.uniform(0.9, 1.1, 3)
        true = Params(m0=1.5 * f[0], m1=0.3 * f[1], l=0.3 * f[2])
        x = _random_box_states(rng, 200, model.box)
        u = rng.uniform(-50, 50, 200)
        delta = scalars_of(model.params, true, np.sin(x[:, 2]) ** 2)                 # (200, 5)
        assert np.all(delta >= unc.bounds[:, 0] - 1e-12) and np.all(delta <= unc.bounds[:, 1] + 1e-12)
        h, _ = memberships(premises(1.5, 0.3, x[:, 2], x[:, 3]), model.bounds)
        # the vertex models are affine in delta: interpolate them multi-linearly at each state's delta
        A, B = vertex_models(model, 0.1)
        lo, hi = unc.bounds[:, 0], unc.bounds[:, 1]
        t = (delta - lo) / (hi - lo)                                                  # (200, 5) in [0, 1]
        corners = unc.vertices()
        wv = np.prod(np.where(corners[None] == hi, t[:, None], 1 - t[:, None]), axis=-1)  # (200, 32)
        Ax = np.einsum("nv,nr,vrij,nj->ni", wv, h, A, x)
        Bu = np.einsum("nv,nr,vri,n->ni", wv, h, B[..., 0], u)
        assert np.max(np.abs(Ax + Bu - rhs(true, x, u))) < 1e-9


def test_nominal_vertex_model_is_the_model(model):
    A, B = vertex_models(model, None)
    assert A.shape == (1, 16, 4, 4) and np.array_equal(A[0], model.A) and np.array_equal(B[0], model.B)
    with pytest.raises(ValueError, match="exact"):
        vertex_models(TSModel(params=PAPER.params, box=PAPER.box, variant="paper"), 0.1)


def test_fuzzy_gradient_matches_finite_differences(model):
    rng = np.random.default_rng(2)
    Za = np.diag([3.0, 2.0, 0.5, 9.0]) + 0.1
    Zb = np.diag([2.0, 4.0, 0.3, 7.0]) + 0.05
    x = _random_box_states(rng, 50, model.box)
    g = fl.lyapunov_gradient(x, Za, Zb, model.bounds)
    h = 1e-6
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        fd = (fl.lyapunov(x + e, Za, Zb, model.bounds) - fl.lyapunov(x - e, Za, Zb, model.bounds)) / (2 * h)
        assert np.max(np.abs(fd - g[:, i])) < 1e-6 * max(1.0, np.max(np.abs(g)))
    # the weights: w0 = 1 at |phi| = phi_max, 0 at phi = 0; dw0/dt = beta * s4
    assert fl.z_weight(model.box.phi_max, model.bounds) == pytest.approx(1.0)
    assert fl.z_weight(0.0, model.bounds) == 0.0


def test_slice_area_integral_matches_the_ellipse(model):
    Z = np.array([[4.0, 0.3, -0.2, 0.1], [0.3, 2.0, 0.1, -0.4], [-0.2, 0.1, 0.8, -1.2], [0.1, -0.4, -1.2, 20.0]])
    assert slice_area(Z, Z, model.bounds, 0.7, 3.0) == pytest.approx(ellipse_area(Z, 0.7), rel=1e-5)
    # a fuzzy V: the integral against counting grid cells of {V <= c} on the slice
    Zb = Z * np.array([1.0, 1.0, 0.6, 1.3])[:, None] * np.array([1.0, 1.0, 0.6, 1.3])[None, :]
    c, n = 0.5, 500
    phi, dphi = np.meshgrid(np.linspace(-1.05, 1.05, n), np.linspace(-6, 6, n), indexing="ij")
    x = np.stack([np.zeros_like(phi), np.zeros_like(phi), phi, dphi], axis=-1)
    counted = np.sum(fl.lyapunov(x, Z, Zb, model.bounds) <= c) * (2.1 / (n - 1)) * (12 / (n - 1))
    assert slice_area(Z, Zb, model.bounds, c, model.box.phi_max) == pytest.approx(counted, rel=0.02)


@pytest.mark.parametrize("argv, needle", [
    (["--objective", "alpha", "--alpha", "0.3"], "--objective alpha finds the largest alpha"),
    (["--objective", "area", "--max-alpha"], "does not combine with --max-alpha"),
    (["--robust", "0.1", "--model", "paper"], "--robust writes the exact"),
    (["--robust", "1.5"], "robust radius must be in (0, 1)"),
    (["--box", "2,6"], "--box 2,6: phi_max must be in (0, pi/2)"),
    (["--box", "1,6,3"], "--box"),
    (["--theorem", "1", "--lyapunov", "fuzzy"], "--lyapunov belongs to Theorem 2"),
    (["--lyapunov", "fuzzy", "--solver", "SCS"], "Clarabel"),
    (["--tol", "1e-2", "--objective", "area"], "--tol is the bisection tolerance"),
])
def test_design_cli_refuses_what_the_maths_does_not_allow(capsys, argv, needle):
    code = main(["design", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("ipoc-cosim design: error: "), err
    assert needle in err, err


# ---- designs (solved once) ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def certified_designs(model):
    """Quadratic and fuzzy designs with x0 certified (largest alpha), a fuzzy area design, a robust one."""
    return {
        "quadratic": certified_lmi.design(model, CertifiedOptions(objective="alpha", x0=X0), tol=1e-2),
        "fuzzy": certified_lmi.design(model, CertifiedOptions(lyapunov="fuzzy", objective="alpha", x0=X0), tol=1e-2),
        "fuzzy_area": certified_lmi.design(model, CertifiedOptions(lyapunov="fuzzy", objective="area", alpha=0.5,
                                                                   x0=X0)),
        "robust": certified_lmi.design(model, CertifiedOptions(robust=0.1, region=True, alpha=0.1, x0=X0)),
    }


def _decay_matrices(d: Design, A: np.ndarray, B: np.ndarray) -> list[np.ndarray]:
    """Plain loops, written apart from certified_blocks: every -M_ii and -(M_ij + M_ji) of one vertex model."""
    Za, Zb = d.lyapunov_vertices
    G = d.G if d.G is not None else d.K @ d.Z
    beta = 1.0 / (d.bounds[1, 1] - d.bounds[1, 0])
    fuzzy = d.lyapunov == "fuzzy"

    def M(i, j):
        Zj = Za if BITS[j, 1] == 0 else Zb
        X = A[i] @ Zj - B[i] @ G[j][None, :]
        out = X + X.T + 2 * d.alpha * Zj
        if fuzzy:
            out = out - beta * d.bounds[3, BITS[j, 3]] * (Za - Zb)
        return out

    mats = [-M(i, i) for i in range(16)]
    mats += [-(M(i, j) + M(j, i)) for i in range(16) for j in range(i + 1, 16)]
    return mats


@pytest.mark.slow
def test_every_returned_point_re_checks_in_numpy(certified_designs, model):
    for name, d in certified_designs.items():
        assert d.certificate.ok and d.certificate.min_margin > 0, name
        A, B = vertex_models(model, d.robust)
        worst = min(np.linalg.eigvalsh(0.5 * (m + m.T))[0] for k in range(len(A)) for m in _decay_matrices(d, A[k], B[k]))
        assert worst > 0, (name, worst)
        for Z in d.lyapunov_vertices:
            assert np.linalg.eigvalsh(Z)[0] > 0
        cs = d.certified_set()
        assert cs.c >= 1.0 - 1e-9 and cs.x0_certified, (name, cs)        # {V <= 1} in the box holds x0
    assert len(certified_designs["robust"].certificate.margins) == 32 * 136 + 1 + 1 + 2


@pytest.mark.slow
def test_the_sweeps_design_ellipsoid_line_says_inside_the_box_for_a_containment_design(certified_designs):
    # c* is the largest level inside the box: {x'Qx <= 1} is inside exactly when c* >= 1 (containment designs)
    from ipoc_cosim.cli.cmd_sweep import certified_lines
    from ipoc_cosim.sweep.region import certified_region

    d = certified_designs["quadratic"]
    c, p = certified_region(d).c, d.params
    rows = [{"controller": "certified", "m0": p.m0, "m1": p.m1, "l": p.l, "V0": v, "stabilised": True}
            for v in (0.5, 1.0, 0.5 * (1.0 + c) if c > 1.0 else 1.0)]
    lines = certified_lines({"certified": d}, rows)
    assert c >= 1.0 - 1e-9 and len(lines) == 2
    assert "inside the box, so within the certified region" in lines[1] and "not inside" not in lines[1]
    assert lines[1].endswith("2 start(s) inside, 2 stabilised")


def _sample_certified(d: Design, rng, n: int) -> np.ndarray:
    cs = d.certified_set()
    ext = [math.sqrt(cs.c * max(Z[i, i] for Z in d.lyapunov_vertices)) for i in range(4)]
    x = rng.uniform(-1, 1, (n, 4)) * np.array(ext)
    return x[fl.lyapunov(x, *d.lyapunov_vertices, d.bounds) <= cs.c]


def _law(d: Design):
    if d.law == "fuzzy-lyapunov":
        return lambda x: fl.law(d.G, d.Z, d.Zb, d.bounds, d.params.m0, d.params.m1, x)
    return lambda x: pdc(d.K, d.bounds, d.params.m0, d.params.m1, x)


@pytest.mark.slow
def test_decay_holds_along_eq4_in_the_certified_set(certified_designs):
    """dV/dt + 2 alpha V <= 0 at >= 20,000 states per design inside {V <= c*}, dV/dt by central differences of V
    along eq. (4) (the plant, not the T–S model); the robust design on random plants of its +-10 % box."""
    rng = np.random.default_rng(3)
    for name, d in certified_designs.items():
        x = np.concatenate([_sample_certified(d, rng, 200_000) for _ in range(2)])
        assert len(x) >= 20_000, (name, len(x))
        n = len(x)
        if d.robust:
            f = rng.uniform(1 - d.robust, 1 + d.robust, (3, n))
            plant = SimpleNamespace(m0=d.params.m0 * f[0], m1=d.params.m1 * f[1], l=d.params.l * f[2], g=d.params.g)
        else:
            plant = d.params
        V = lambda y: fl.lyapunov(y, *d.lyapunov_vertices, d.bounds)  # noqa: E731
        xdot = rhs(plant, x, _law(d)(x))
        h = 1e-7
        vdot = (V(x + h * xdot) - V(x - h * xdot)) / (2 * h)
        worst = np.max((vdot + 2 * d.alpha * V(x)) / np.maximum(V(x), 1e-12))
        assert worst <= 1e-6, (name, worst)


@pytest.mark.slow
def test_quadratic_objective_alpha_equals_lmi_py_theorem2_with_region(certified_designs, model):
    """Two separate builds (certified_blocks → Clarabel native; lmi.py's coefficients → cvxpy) of the same
    LMIs: the same largest alpha within the bisection tolerances."""
    ours = certified_designs["quadratic"]
    theirs = lmi.max_alpha(model, lam=None, x0=X0, region=True, tol=1e-2)
    assert abs(ours.alpha - theirs.alpha) <= 1.5e-2
    assert ours.alpha >= 0.49


@pytest.mark.slow
def test_round_trip_recomputes_and_refuses_tampering(certified_designs, tmp_path):
    for name, d in certified_designs.items():
        e = Design.load(d.save(tmp_path / f"{name}.json"))
        assert (e.lyapunov, e.robust, e.objective, e.law) == (d.lyapunov, d.robust, d.objective, d.law)
        assert e.certificate.margins == pytest.approx(d.certificate.margins, rel=1e-7, abs=1e-9)
    doc = certified_designs["fuzzy"].to_dict()
    doc["Zb"][3][3] *= 3.0                                        # a different fuzzy V: its LMIs fail
    with pytest.raises(ValueError, match="contradicts its gains"):
        Design.from_dict(doc)
    from dataclasses import replace

    from ipoc_cosim.certify import recompute

    nominal = certified_designs["quadratic"]                      # the nominal design: no certificate over the box
    assert not recompute(replace(nominal, robust=0.1)).ok and recompute(nominal).ok
    doc = certified_designs["robust"].to_dict()
    doc["robust"] = 0.5                                           # a wider box than the design holds for
    with pytest.raises(ValueError, match="certificate does not hold"):
        Design.from_dict(doc)


@pytest.mark.slow
def test_robust_design_every_certified_start_converges_under_mismatch(certified_designs, tmp_path):
    """The robust design's second check: a batch-engine sweep over the corners of its +-10 % box in m0, m1, l
    (and the nominal plant) and a (phi0, dphi0) grid: every start inside the certified set {V <= c*} is
    stabilised on every plant (40 s: the design's alpha = 0.1 is a feasibility point, slow by the sweep's
    final-state test at 20 s; u held over 4 ms, the plant's RK4 sub-steps 1 ms)."""
    from ipoc_cosim.sweep import SweepSettings, SweepSpec, run_sweep

    d = certified_designs["robust"]
    spec = SweepSpec.from_text({"phi0": "-0.8:0.8:9", "dphi0": "-4:4:9", "x_d0": 0, "dx_d0": 0,
                                "m0": "1.35,1.5,1.65", "m1": "0.27,0.33", "l": "0.27,0.33"})
    report = run_sweep(spec, {"robust": d}, tmp_path / "sweep", settings=SweepSettings(engine="batch", stop=40.0, step=4e-3),
                       serial=True, figure=False, progress=False)
    c = d.certified_set().c
    inside = [r for r in report.rows if r["V0"] <= c]
    assert len(inside) >= 100 and len({(r["m0"], r["m1"], r["l"]) for r in inside}) == 12
    assert all(r["stabilised"] for r in inside), [r for r in inside if not r["stabilised"]][:3]


# ---- the conservatism measure ---------------------------------------------------------------------------------

@pytest.mark.slow
def test_entering_the_certified_set_matches_the_scalar_reference(certified_designs):
    """entered() (vectorised numpy RK4) against reference.sampled (the FMUs' scalar kernels) followed by V:
    the same verdict for starts inside, entering later, and diverging."""
    from ipoc_cosim.reference import sampled
    from ipoc_cosim.sweep.conservatism import entered

    for name in ("quadratic", "fuzzy"):
        d = certified_designs[name]
        c = d.certified_set().c
        starts = np.array([[0, 0, 0.2, 0.0], [0, 0, 0.0, 9.0], [0, 0, 1.2, 5.0], [0, 0, -1.0, 12.0]])
        got = entered(d, starts, c, stop=3.0)
        for x0, verdict in zip(starts, got):
            tr = sampled(d.params, d, x0, 3.0, 1e-3)
            ok = np.all(np.isfinite(tr.x), axis=1)
            alive = np.cumprod(ok & (np.abs(np.nan_to_num(tr.x[:, 2], nan=9.0)) < math.pi / 2)).astype(bool)
            V = fl.lyapunov(np.nan_to_num(tr.x[alive]), *d.lyapunov_vertices, d.bounds)
            assert bool(np.any(V <= c)) == bool(verdict), (name, x0)
        assert got[0] and not got.all()                       # one start inside, at least one never enters


@pytest.mark.slow
def test_the_measure_widens_until_its_border_is_empty(certified_designs):
    from ipoc_cosim.sweep.conservatism import _grid, conservatism, entered

    d = certified_designs["quadratic"]
    m = conservatism("q", d, n=21, stop=3.0)
    cs = d.certified_set()
    assert m.fill == pytest.approx(cs.area / (4 * d.box.phi_max * d.box.dphi_max))
    starts, border, cell = _grid(m.window_phi, m.window_dphi, 21)
    conv = entered(d, starts, cs.c, stop=3.0)
    assert int(np.sum(conv & border)) == m.border_converged
    assert m.converged_area == pytest.approx(np.sum(conv) * cell)
    assert m.closed or (m.window_phi == 1.5 and m.window_dphi == 8 * d.box.dphi_max)
    assert 0 < m.coverage <= 1.15                             # every certified start counts: coverage <= ~1


@pytest.mark.slow
def test_the_batch_engine_refuses_the_fuzzy_law_and_the_reference_runs_it(certified_designs):
    from ipoc_cosim.reference import sampled
    from ipoc_cosim.sweep.batch import _Law

    d = certified_designs["fuzzy"]
    with pytest.raises(ValueError, match="fuzzy-lyapunov design"):
        _Law(d)
    tr = sampled(d.params, d, X0, 0.05, 1e-3)                      # u_0 is the fuzzy law at x0
    assert tr.u[0] == pytest.approx(float(fl.law(d.G, d.Z, d.Zb, d.bounds, 1.5, 0.3, np.array(X0))), rel=1e-12)
    assert tr.u[0] != pytest.approx(float(pdc(d.K, d.bounds, 1.5, 0.3, np.array(X0))), rel=1e-3)


def test_the_scalar_fuzzy_kernel_equals_the_vectorised_law(model):
    rng = np.random.default_rng(5)
    Za = np.array([[4.0, 0.3, -0.2, 0.1], [0.3, 2.0, 0.1, -0.4], [-0.2, 0.1, 0.8, -1.2], [0.1, -0.4, -1.2, 20.0]])
    Zb = Za + np.diag([0.5, 0.2, 0.1, 3.0])
    G = rng.normal(size=(16, 4))
    x = _random_box_states(rng, 200, model.box) * 1.3                 # some outside the box: clipped
    u = fl.law(G, Za, Zb, model.bounds, 1.5, 0.3, x)
    V = fl.lyapunov(x, Za, Zb, model.bounds)
    for k in range(len(x)):
        us, vs, _ = fl.fuzzy_law_scalar(G.tolist(), Za.tolist(), Zb.tolist(), model.bounds.tolist(), 1.5, 0.3, *x[k])
        assert us == pytest.approx(u[k], rel=1e-11, abs=1e-11) and vs == pytest.approx(V[k], rel=1e-11)


@pytest.mark.slow
def test_from_x0_the_sampled_loop_stays_in_the_certified_set(certified_designs):
    """The paper's x0 under each certified design (sampled-data reference, 1 ms hold, 5 s): V(x(t)) never
    exceeds c* and decays at least at the certified rate, up to the sampling's first-order effect."""
    from ipoc_cosim.reference import sampled

    for name, d in certified_designs.items():
        tr = sampled(d.params, d, X0, 5.0, 1e-3)
        V = fl.lyapunov(tr.x, *d.lyapunov_vertices, d.bounds)
        cs = d.certified_set()
        assert V[0] == pytest.approx(cs.x0_level) and np.max(V) <= cs.c * (1 + 1e-6), name
        assert V[-1] <= V[0] * math.exp(-2 * d.alpha * 5.0) * 1.05, name
