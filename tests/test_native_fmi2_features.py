"""The native FMUs' FMU state, directional derivatives and logging (FMI 2.0), against independent references: a
closed loop saved at t = 5 s, run on, restored and rerun gives the same bits as the uninterrupted run, and a
serialized state restores in a second instance; the plant's analytic Jacobian of eq. (4) equals the complex-step
derivative of the Python kernel's expressions, the controller's du/dx (memberships included) and dV/dx a
fourth-order central difference of the Python PDC law, to <= 1e-8 relative over random states in the box (and, for du/dx, outside it, where premises are clipped); debug
logging follows fmi2SetDebugLogging's categories (unknown ones refused, nothing when off, a message per step at
logAll); fmi2GetBooleanStatus(fmi2Terminated) and fmi2GetRealStatus(fmi2LastSuccessfulTime) answer."""
from __future__ import annotations

import cmath
import contextlib
import ctypes
import random
import shutil
import types
import zipfile
from pathlib import Path
from typing import Iterator

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

from fmu_helpers import Fmu, expect_error
from ipoc_cosim.fmu import native
from ipoc_cosim.fmu.interface import controller_model_name
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import STATE_NAMES
from ipoc_cosim.pdc import lyapunov_scalar, pdc_scalar
from ipoc_cosim.plant import rhs_scalar

pytestmark = [pytest.mark.slow,  # builds the native plant and Theorem 2 controller
              pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")]
pytest_plugins = ("fmu_fixtures",)  # native_fmus
H = 1e-3
#: (instance name, status, category, message) of every message: fmpy's logger proxy hands each message to the
#: callback of the instance created last, so messages are told apart by the instance name they carry
LOG: list[tuple[str, int, str, str]] = []


class _Fmu(Fmu):
    def _log(self, env, instance, status, category, message) -> None:
        LOG.append(((instance or b"").decode(), int(status), (category or b"").decode(),
                    message.decode("utf-8", "replace") if message else ""))


def _logs(f: Fmu, status: int | None = None) -> list[str]:
    """The messages of ``f``'s instance (with ``status`` only, when given)."""
    return [m for name, s, _, m in LOG if name == f.instance_name and (status is None or s == status)]


def _messages(f: Fmu) -> list[str]:
    return _logs(f, 0)                                                  # fmi2OK: the debug messages


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, native_fmus) -> dict[str, tuple[Path, Path]]:
    """key -> (.fmu, extracted folder) of the native plant (paper x0) and Theorem 2 controller (the session's,
    tests/fmu_fixtures.py)."""
    dest = tmp_path_factory.mktemp("state_logging")
    built = {"plant": native_fmus["plant"], "controller": native_fmus["theorem2"]}
    out = {}
    for key, path in built.items():
        with zipfile.ZipFile(path) as zf:
            zf.extractall(dest / key)
        out[key] = (path, dest / key)
    return out


@contextlib.contextmanager
def _pair(fmus, tag: str) -> Iterator[tuple[Fmu, Fmu]]:
    """The plant and the controller, initialized (the plant at the paper's x0); freed at the end."""
    plant, ctrl = _Fmu(*fmus["plant"], f"plant-{tag}").init(), _Fmu(*fmus["controller"], f"controller-{tag}").init()
    try:
        yield plant, ctrl
    finally:
        plant.free()
        ctrl.free()


def _loop(plant: Fmu, ctrl: Fmu, k0: int, k1: int) -> list[list[float]]:
    """Gauss–Seidel steps k0..k1-1 at h = 1 ms (t = k h); the rows [x_d, dx_d, phi, dphi, u] before each step."""
    rows = []
    for k in range(k0, k1):
        x = plant.get(*STATE_NAMES)
        ctrl.set(**dict(zip(STATE_NAMES, x)))
        u = ctrl.get("u")[0]
        plant.set(u=u)
        plant.slave.doStep(k * H, H)
        ctrl.slave.doStep(k * H, H)
        rows.append([*x, u])
    return rows


def test_model_description_declares_state_and_categories(fmus):
    for path, _ in fmus.values():
        md = read_model_description(str(path))
        for kind in (md.coSimulation, md.modelExchange):
            assert kind.canGetAndSetFMUstate and kind.canSerializeFMUstate and kind.providesDirectionalDerivative
        with zipfile.ZipFile(path) as zf:
            text = zf.read("modelDescription.xml").decode()
        assert [name for name, _ in native.LOG_CATEGORIES] == [
            seg.split('"')[0] for seg in text.split('<Category name="')[1:]]


def test_state_saved_at_5s_restores_bit_for_bit(fmus):
    """Run 0-10 s; at 5 s take both FMUs' states; after 10 s restore them and rerun 5-10 s: the same bits. Then
    serialize the 5 s states, restore them in two fresh instances (a second instantiation) and rerun: again."""
    with _pair(fmus, "a") as (plant, ctrl):
        _loop(plant, ctrl, 0, 5000)
        saved = (plant.slave.getFMUstate(), ctrl.slave.getFMUstate())
        first = _loop(plant, ctrl, 5000, 10000)
        end = plant.get(*STATE_NAMES)
        plant.slave.setFMUstate(saved[0])
        ctrl.slave.setFMUstate(saved[1])
        assert _loop(plant, ctrl, 5000, 10000) == first and plant.get(*STATE_NAMES) == end
        blobs = (plant.slave.serializeFMUstate(saved[0]), ctrl.slave.serializeFMUstate(saved[1]))
        assert all(isinstance(b, (bytes, bytearray)) and len(b) > 0 for b in blobs)
        plant.slave.freeFMUstate(saved[0])
        ctrl.slave.freeFMUstate(saved[1])
    with _pair(fmus, "b") as (plant2, ctrl2):      # fresh instances, started at t = 0 from the start values
        assert plant2.get(*STATE_NAMES) == list(PAPER.x0)
        for f, blob in ((plant2, blobs[0]), (ctrl2, blobs[1])):
            state = f.slave.deSerializeFMUstate(blob)
            f.slave.setFMUstate(state)
            f.slave.freeFMUstate(state)
        assert _loop(plant2, ctrl2, 5000, 10000) == first
        assert plant2.slave.getRealStatus(fmi2LastSuccessfulTime) == 9999 * H + H   # where the last step ended


def test_foreign_or_damaged_state_bytes_are_refused(fmus):
    with _pair(fmus, "c") as (plant, ctrl):
        blob = bytes(plant.slave.serializeFMUstate(plant.slave.getFMUstate()))
        expect_error(ctrl.slave.deSerializeFMUstate, blob)                 # the plant's state in the controller
        assert "not an FMU state of this FMU" in _logs(ctrl, 3)[-1]
        expect_error(plant.slave.deSerializeFMUstate, blob[:-3])           # cut short
        assert "bytes are too few for this FMU's state" in _logs(plant, 3)[-1]
        plant.slave.reset()
        expect_error(plant.slave.deSerializeFMUstate, blob + b"x")         # too long
        assert "not an FMU state of this FMU (wrong length)" in _logs(plant, 3)[-1]


def test_debug_logging_follows_the_categories(fmus, designs):
    with _pair(fmus, "d") as (plant, ctrl):        # instantiated with loggingOn: events on, logAll off
        assert any("initialization mode at t = 0 s" in m for m in _messages(plant))
        n = len(_messages(plant))
        _loop(plant, ctrl, 0, 3)
        assert len(_messages(plant)) == n                                 # no per-step message without logAll
        expect_error(plant.slave.setDebugLogging, True, ["logNothing"])
        err = _logs(plant, 3)[-1]
        assert 'unknown log category "logNothing"' in err and "logEvents, logStatusWarning" in err
        for f in (plant, ctrl):
            f.slave.reset()
            f.init()
        plant.slave.setDebugLogging(True, ["logAll"])
        ctrl.slave.setDebugLogging(True, [])                              # every category
        plant.set(u=0.0)
        ctrl.set(x_d=0.0, dx_d=0.0, phi=1.4, dphi=0.0)                    # outside the box: premises clipped
        ctrl.get("u")
        plant.slave.doStep(0.0, H)
        ctrl.slave.doStep(0.0, H)
        steps = [m for m in _messages(plant) if m.startswith("step from t = 0 s, h = 0.001 s (1 RK4 sub-steps)")]
        assert len(steps) == 1 and "u = 0 N: x = (" in steps[0]
        assert any(m.startswith("fmi2DoStep: from t = 0 s over h = 0.001 s") for m in _messages(plant))
        assert any(m.startswith("premise 3 (sin(phi)/phi) = ") and "clipped to [" in m for m in _messages(ctrl))
        assert any(m.startswith("u = ") and "N at x = (0, 0, 1.3999999999999999, 0)" in m for m in _messages(ctrl))
        for f in (plant, ctrl):
            f.slave.setDebugLogging(False, [])                            # all off: nothing at all
        n_p, n_c = len(_logs(plant)), len(_logs(ctrl))
        _loop(plant, ctrl, 1, 4)
        assert (len(_logs(plant)), len(_logs(ctrl))) == (n_p, n_c)


def test_status_queries_answer(fmus):
    with _pair(fmus, "e") as (plant, ctrl):
        _loop(plant, ctrl, 0, 2)
        assert plant.slave.getBooleanStatus(fmi2Terminated) is False    # fmi2OK (fmpy raises on fmi2Discard)
        assert plant.slave.getRealStatus(fmi2LastSuccessfulTime) == H + H
        value = ctypes.c_int(7)
        status = plant.slave.fmi2GetBooleanStatus(plant.slave.component, fmi2Terminated, ctypes.byref(value))
        assert status in (None, 0) and value.value == 0                  # written (fmi2False), not left as 7


# ---- directional derivatives --------------------------------------------------------------------------------
#: rhs_scalar's own expressions evaluated on complex numbers (cmath for math): the complex-step derivative
_RHS_COMPLEX = types.FunctionType(rhs_scalar.__code__, {"math": cmath})
REL = 1e-8


def _close(got: float, ref: float) -> bool:
    return abs(got - ref) <= REL * max(1.0, abs(ref))


def _column(f: Fmu, unknowns: list[str], knowns: list[str], j: int) -> list[float]:
    seed = [1.0 if k == j else 0.0 for k in range(len(knowns))]
    return list(f.slave.getDirectionalDerivative(f.vr(unknowns), f.vr(knowns), seed))


def test_plant_jacobian_is_the_complex_step_derivative_of_eq4(fmus, designs):
    p = designs["theorem2"].params
    rng = random.Random(18)
    ders, knowns = ["der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)"], [*STATE_NAMES, "u"]
    f = _Fmu(*fmus["plant"], "plant-jac")
    worst = 0.0
    try:
        for _ in range(40):
            x = [rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-1.0, 1.0), rng.uniform(-5, 5)]
            u = rng.uniform(-40, 40)
            f.slave.reset()
            f.init(**{f"{n}0": v for n, v in zip(STATE_NAMES, x)})
            f.set(u=u)
            point = [*x, u]
            for j in range(5):
                got = _column(f, ders, knowns, j)
                z = [complex(v, 1e-30 if k == j else 0.0) for k, v in enumerate(point)]
                ref = [(v.imag / 1e-30) if isinstance(v, complex) else (1.0 if (i == 0 and j == 1) or
                                                                         (i == 2 and j == 3) else 0.0)
                       for i, v in enumerate(_RHS_COMPLEX(p.m0, p.m1, p.l, p.g, *z))]
                worst = max(worst, max(abs(a - b) / max(1.0, abs(b)) for a, b in zip(got, ref)))
                assert all(_close(a, b) for a, b in zip(got, ref)), (x, u, j, got, ref)
                outs = _column(f, list(STATE_NAMES), knowns, j)              # outputs = states, no feedthrough
                assert outs == [1.0 if i == j else 0.0 for i in range(4)]
        expect_error(f.slave.getDirectionalDerivative, f.vr(ders), f.vr(["m0"]), [1.0])
        assert "is not a state or the input u" in _logs(f, 3)[-1]
    finally:
        f.free()
    print(f"\nplant Jacobian vs complex step: max relative difference {worst:.2g}")


def _richardson(fun, x: list[float], j: int, h: float = 1e-4) -> float:
    """d fun / d x_j, fourth-order central difference."""
    def at(d):
        y = list(x)
        y[j] += d
        return fun(y)
    return (8.0 * (at(h) - at(-h)) - (at(2 * h) - at(-2 * h))) / (12.0 * h)


@pytest.mark.parametrize("key", ["controller"])
def test_controller_gradient_is_the_derivative_of_the_pdc_law(fmus, designs, key):
    d = designs["theorem2"]
    K, bounds, Q = d.K.tolist(), d.bounds.tolist(), d.Q.tolist()
    rng = random.Random(1818)
    f = _Fmu(*fmus[key], "controller-jac").init()
    worst = 0.0
    try:
        for k in range(80):
            # 60 states in the box, 20 outside it (|phi| > phi_max: cos phi clipped, its slope 0)
            phi = rng.uniform(-1.0, 1.0) if k < 60 else rng.choice((-1, 1)) * rng.uniform(1.15, 1.4)
            x = [rng.uniform(-2, 2), rng.uniform(-3, 3), phi, rng.uniform(-5, 5)]
            f.set(**dict(zip(STATE_NAMES, x)))
            for j in range(4):
                got_u, got_v = _column(f, ["u", "V"], list(STATE_NAMES), j)
                ref_u = _richardson(lambda y: pdc_scalar(K, bounds, d.params.m0, d.params.m1, *y)[0], x, j)
                ref_v = _richardson(lambda y: lyapunov_scalar(Q, tuple(y)), x, j)
                worst = max(worst, abs(got_u - ref_u) / max(1.0, abs(ref_u)))
                assert _close(got_u, ref_u), (x, j, got_u, ref_u)
                assert _close(got_v, ref_v), (x, j, got_v, ref_v)
        expect_error(f.slave.getDirectionalDerivative, f.vr(["u"]), f.vr(["K[1,1]"]), [1.0])
        assert "is not an input (x_d, dx_d, phi, dphi)" in _logs(f, 3)[-1]
    finally:
        f.free()
    print(f"\ncontroller du/dx vs 4th-order central difference: max relative difference {worst:.2g}")


def test_state_code_under_address_and_undefined_behaviour_sanitizers(fmus, tmp_path):
    """tests/c_host/state_host.c with the plant's sources compiled in under -fsanitize=address,undefined: state
    get (and reuse), serialize (a wrong size refused), restore in the same and in a second instance (same bits
    at 1 s), damaged bytes refused (too short, too long, another GUID), a Jacobian entry, logAll on/off and an
    unknown category: no sanitizer report."""
    import subprocess

    from c_hosts import compile_host

    path, folder = fmus["plant"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    sources = [str(folder / "sources" / f) for f in native.SOURCE_FILES]
    exe = compile_host(Path(__file__).resolve().parent / "c_host" / "state_host.c", tmp_path / "state_host",
                       "-g", "-O1", "-Wall", "-Wextra", "-Werror", "-fsanitize=address,undefined",
                       "-fno-sanitize-recover=all", "-DFMI2_FUNCTION_PREFIX=IpocPlant_",
                       f"-I{folder / 'sources'}", libs=("-lm",), extra=sources)
    proc = subprocess.run([str(exe), md.guid, *(str(vr[n]) for n in ("u", *STATE_NAMES, "der(x_d)"))],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr


def test_documentation_inside_the_fmu_is_the_interface(fmus, designs):
    """documentation/index.html lists every variable of the modelDescription with its value reference, unit and
    start, the design's metadata and the paper's citation."""
    import html as _html
    import re

    from ipoc_cosim.fmu.documentation import CITATION

    for key, (path, _) in fmus.items():
        md = read_model_description(str(path))
        with zipfile.ZipFile(path) as zf:
            page = zf.read("documentation/index.html").decode()
        rows = {}
        for row in re.findall(r"<tr>(.*?)</tr>", page):
            cells = [_html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", row)]
            if len(cells) == 7:
                rows[cells[0]] = cells
        assert set(rows) == {v.name for v in md.modelVariables}, key
        for v in md.modelVariables:
            cells = rows[v.name]
            assert int(cells[1]) == v.valueReference and cells[2] == v.causality and cells[4] == (v.unit or "")
            if v.start is not None and v.type == "Real":
                assert float(cells[5]) == float(v.start), v.name
        assert _html.escape(CITATION) in page
    check_controller_documentation(fmus["controller"][0], designs["theorem2"])
    with zipfile.ZipFile(fmus["plant"][0]) as zf:
        assert "documentation/response.svg" not in zf.namelist()


def check_controller_documentation(fmu: Path, d) -> None:
    """The controller FMU's page gives the design's theorem, alpha, lambda, certificate margin, certified level and
    box, and links documentation/response.svg, which is the figure of the reference closed loop (paper's plant,
    the design itself, the paper's x0, 10 s at 1 ms)."""
    from ipoc_cosim.fmu.response import response_svg
    from ipoc_cosim.reference import sampled

    with zipfile.ZipFile(fmu) as zf:
        page = zf.read("documentation/index.html").decode()
        svg = zf.read("documentation/response.svg")
    cs = d.certified_set()
    assert cs is not None and cs.c > 0
    for name, value in (("theorem", d.theorem), ("alpha", repr(d.alpha)), ("lambda", repr(d.lam)),
                        ("certificate_margin", repr(d.certificate.min_margin)), ("c_star", repr(cs.c)),
                        ("phi_max", repr(d.box.phi_max)), ("dphi_max", repr(d.box.dphi_max))):
        assert f"<tr><td>{name}</td><td>{value}</td></tr>" in page, name
    assert '<img src="response.svg"' in page
    ref = sampled(d.params, d, PAPER.x0, 10.0, h=1e-3)
    assert svg == response_svg(ref, f"{controller_model_name(d)}: closed-loop response (reference ODE)")
