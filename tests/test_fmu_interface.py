"""The declared FMU interfaces (ipoc_cosim.fmu.interface), the modelDescription writer and the reproducible
zip: value references as the pythonfmu FMUs have always had them, fmpy's validator on every CS/ME variant,
a read-back of every attribute, determinism. Fast: a synthetic design, no LMI solve, no FMU build."""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy.model_description import read_model_description
from fmpy.validation import validate_fmu

from ipoc_cosim.design import Certificate, Design
from ipoc_cosim.fmu.bundling import ZIP_DATE_TIME, content_guid, write_zip
from ipoc_cosim.fmu.interface import (Interface, Unit, Variable, controller_interface, controller_model_name,
                                      plant_interface)
from ipoc_cosim.fmu.model_description import ModelDescriptionError, model_description_xml
from ipoc_cosim.paper import PAPER

GUID = "{12345678-1234-8234-9234-123456789abc}"


def _design(alpha: float | None = 0.9, region: bool = True) -> Design:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    return Design(theorem="theorem2", variant="exact", params=PAPER.params, box=PAPER.box, K=rng.normal(size=(16, 4)),
                  Z=a @ a.T + 4 * np.eye(4), bounds=np.array([[0.5, 0.6], [0.4, 1.0], [0.8, 1.0], [-3.0, 3.0]]),
                  C=np.eye(4)[:2], x0=PAPER.x0, alpha=alpha, lam=7.0 if alpha else None, mu=None, region=region,
                  certificate=Certificate({"lmi": 1e-3}, 0.0))


@pytest.fixture(scope="module")
def plant() -> Interface:
    return plant_interface(PAPER.params, PAPER.x0, 1e-3)


@pytest.fixture(scope="module")
def pdc() -> Interface:
    return controller_interface(_design(), "PdcTheorem2")


def test_plant_value_references(plant):
    """BRIEF.md's layout: u, the state, the parameters, then the four new derivatives."""
    names = ["u", "x_d", "dx_d", "phi", "dphi", "m0", "m1", "l", "g", "x_d0", "dx_d0", "phi0", "dphi0", "h_max",
             "der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)"]
    assert [v.name for v in plant.variables] == names
    assert [plant.vr(n) for n in names] == list(range(18))
    assert plant.states == ("x_d", "dx_d", "phi", "dphi")
    assert [plant.variable(f"der({s})").derivative_of for s in plant.states] == list(plant.states)
    assert plant.variable("phi0").start == PAPER.x0[2] and plant.variable("g").start == 9.81
    assert plant.variable("der(dphi)").unit == "rad/s2" and plant.variable("der(x_d)").unit == "m/s"
    assert plant.kind == "plant" and plant.model_name == "IpocPlant"


def test_controller_value_references(pdc):
    d = _design()
    for r in range(1, 17):
        for c in range(1, 5):
            assert pdc.vr(f"K[{r},{c}]") == 6 + 4 * (r - 1) + (c - 1)
            assert pdc.variable(f"K[{r},{c}]").start == d.K[r - 1, c - 1]
    for k in range(1, 5):
        assert pdc.vr(f"s_min[{k}]") == 70 + k - 1 and pdc.vr(f"s_max[{k}]") == 74 + k - 1
        assert pdc.variable(f"s_max[{k}]").start == d.bounds[k - 1, 1]
    for i in range(1, 5):
        for j in range(1, 5):
            assert pdc.vr(f"Q[{i},{j}]") == 82 + 4 * (i - 1) + (j - 1)
    assert [pdc.vr(n) for n in ("x_d", "dx_d", "phi", "dphi", "u", "V", "m0", "m1", "phi_max", "dphi_max")] == \
        [0, 1, 2, 3, 4, 5, 78, 79, 80, 81]
    # c_star (always), optional metadata in order (mu is None here), then Booleans, then Strings
    assert [v.name for v in pdc.variables[98:]] == ["c_star", "alpha", "lambda", "certificate_margin", "in_box",
                                                    "in_region", "region", "theorem", "variant"]
    assert pdc.states == () and pdc.kind == "pdc"
    for n in ("c_star", "alpha", "lambda", "certificate_margin", "region", "theorem", "variant"):
        v = pdc.variable(n)
        assert (v.causality, v.variability, v.initial) == ("local", "constant", "exact")
    assert [v.name for v in pdc.of_type("String")] == ["theorem", "variant"]
    assert pdc.variable("theorem").start == "theorem2" and pdc.variable("region").start is True
    lqr_like = controller_interface(_design(alpha=None, region=False), "PdcX")
    assert [v.name for v in lqr_like.variables[98:]] == ["c_star", "certificate_margin", "in_box", "in_region",
                                                         "region", "theorem", "variant"]


def test_model_names():
    assert controller_model_name("theorem2_region") == "PdcTheorem2Region"
    for bad in ("IpocPlant", "9x", "a-b"):
        with pytest.raises(ValueError, match="model_name"):
            controller_interface(_design(), bad)


@pytest.mark.parametrize("bad, match", [
    (dict(causality="parameter", variability="continuous", initial="exact"), "not allowed"),
    (dict(causality="input", variability="continuous", initial="exact"), "initial must be"),
    (dict(causality="output", variability="continuous", initial="calculated", start=1.0), "no start"),
    (dict(causality="parameter", variability="fixed", initial="exact", start=None), "needs a start"),
    (dict(causality="parameter", variability="fixed", initial="exact", start=math.nan), "finite"),
    (dict(type="Boolean", causality="output", variability="continuous", initial="calculated", start=None,
          unit=None), "cannot be continuous"),
    (dict(type="String", causality="local", variability="constant", initial="exact", start="a"), "unit"),
])
def test_variable_rejects_what_fmi_forbids(bad, match):
    kw = dict(name="x", type="Real", causality="parameter", variability="fixed", initial="exact", unit="m",
              start=1.0, description="d")
    kw.update(bad)
    with pytest.raises(ValueError, match=match):
        Variable(**kw)


def test_interface_rejects_bad_tables():
    a = Variable("a", "Real", "parameter", "fixed", "exact", "m", 1.0, "d")
    b = Variable("b", "Boolean", "local", "constant", "exact", None, True, "d")
    m = (Unit("m", m=1),)
    with pytest.raises(ValueError, match="twice"):
        Interface("plant", "P", "d", (a, a), m)
    with pytest.raises(ValueError, match="Reals first"):
        Interface("plant", "P", "d", (b, a), m)
    with pytest.raises(ValueError, match="no definition"):
        Interface("plant", "P", "d", (a,), ())
    y = Variable("y", "Real", "output", "continuous", "calculated", None, None, "d", dependencies=("zz",))
    with pytest.raises(ValueError, match="unknown variables"):
        Interface("plant", "P", "d", (a, y), m)


def _write_and_read(tmp_path, xml: bytes):
    (tmp_path / "modelDescription.xml").write_bytes(xml)
    fmu = tmp_path / "x.fmu"
    write_zip(fmu, {"modelDescription.xml": xml})
    return validate_fmu(str(fmu)), read_model_description(str(tmp_path))


@pytest.mark.parametrize("which", ["plant", "pdc"])
@pytest.mark.parametrize("cs, me", [(True, False), (True, True), (False, True)])
def test_model_description_valid_and_complete(tmp_path, plant, pdc, which, cs, me):
    """fmpy's validator (schema, variable names, ModelStructure) accepts every variant, and every attribute of
    the table reads back."""
    iface = plant if which == "plant" else pdc
    xml = model_description_xml(iface, guid=GUID, generation_tool="test", co_simulation=cs, model_exchange=me,
                                source_files=("all.c",), version="1.2.3")
    problems, md = _write_and_read(tmp_path, xml)
    assert problems == []
    assert md.guid == GUID and md.modelName == iface.model_name and md.version == "1.2.3"
    assert md.generationDateAndTime is None
    assert (md.coSimulation is not None) == cs and (md.modelExchange is not None) == me
    for el in (md.coSimulation, md.modelExchange):
        if el is not None:
            assert el.modelIdentifier == iface.model_name and not el.needsExecutionTool
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == ["all.c"]
    assert [v.name for v in md.modelVariables] == [v.name for v in iface.variables]
    for vr, (got, want) in enumerate(zip(md.modelVariables, iface.variables)):
        assert got.valueReference == vr and got.type == want.type
        # fmpy reads an input's absent initial as FMI 2.0's implicit "exact"
        want_initial = "exact" if want.causality == "input" else want.initial
        assert (got.causality, got.variability, got.initial) == (want.causality, want.variability, want_initial)
        assert got.unit == want.unit and got.description == want.description
        if want.type == "Real" and want.start is not None:
            assert float(got.start) == want.start  # repr round-trips exactly
        elif want.type == "Boolean" and want.start is not None:
            assert got.start == {True: "true", False: "false"}[want.start]
        elif want.start is not None:
            assert got.start == want.start
        assert (got.derivative.name if got.derivative is not None else None) == want.derivative_of
    for u in md.unitDefinitions:
        want_unit = iface.unit(u.name)
        assert {k: getattr(u.baseUnit, k) for k in ("kg", "m", "s", "rad") if getattr(u.baseUnit, k)} == \
            want_unit.exponents
    assert (md.defaultExperiment.startTime, md.defaultExperiment.stopTime, md.defaultExperiment.stepSize) == \
        ("0.0", "20.0", "0.001")
    outputs = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert outputs == {v.name: sorted(v.dependencies) for v in iface.with_causality("output")}
    assert [u.variable.name for u in md.derivatives] == [v.name for v in iface.derivatives]
    for u in md.derivatives:
        assert sorted(d.name for d in u.dependencies) == sorted(iface.variable(u.variable.name).dependencies)
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    if which == "plant":
        assert outputs == {"x_d": ["x_d"], "dx_d": ["dx_d"], "phi": ["phi"], "dphi": ["dphi"]}
        assert initial["x_d"] == ["x_d0"] and initial["der(phi)"] == ["dphi0"]
        assert initial["der(dphi)"] == sorted(["u", "phi0", "dphi0", "m0", "m1", "l", "g"])
        assert set(initial) == {"x_d", "dx_d", "phi", "dphi", "der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)"}
    else:
        assert outputs == {n: sorted(["x_d", "dx_d", "phi", "dphi"]) for n in ("u", "V", "in_box", "in_region")}
        assert set(initial) == {"u", "V", "in_box", "in_region"} and len(initial["u"]) == 4 + 64 + 8 + 2


def test_model_description_deterministic_and_guid_free(plant):
    a = model_description_xml(plant, guid=GUID, generation_tool="t", model_exchange=True)
    assert a == model_description_xml(plant, guid=GUID, generation_tool="t", model_exchange=True)
    b = model_description_xml(plant, guid="{00000000-0000-8000-8000-000000000000}", generation_tool="t",
                              model_exchange=True)
    assert a != b and a.replace(GUID.encode(), b"{00000000-0000-8000-8000-000000000000}") == b
    assert b"generationDateAndTime" not in a


def test_model_description_rejects_unknown_dependencies():
    p = Variable("p", "Real", "parameter", "fixed", "exact", None, 1.0, "d")
    y = Variable("y", "Real", "output", "continuous", "calculated", None, None, "d", dependencies=("p",))
    with pytest.raises(ModelDescriptionError, match="not knowns"):
        model_description_xml(Interface("plant", "P", "d", (p, y), ()), guid=GUID, generation_tool="t")
    with pytest.raises(ModelDescriptionError, match="co_simulation or model_exchange"):
        model_description_xml(Interface("plant", "P", "d", (p,), ()), guid=GUID, generation_tool="t",
                              co_simulation=False)


def test_write_zip_reproducible(tmp_path):
    files = {"b/x.txt": b"bb" * 100, "a.txt": b"a", "binaries/linux64/M.so": b"\x7fELF"}
    p1 = write_zip(tmp_path / "one.fmu", files)
    p2 = write_zip(tmp_path / "two.fmu", dict(reversed(list(files.items()))))
    assert p1.read_bytes() == p2.read_bytes()
    with zipfile.ZipFile(p1) as zf:
        infos = zf.infolist()
        assert [i.filename for i in infos] == ["a.txt", "b/x.txt", "binaries/linux64/M.so"]
        assert all(i.date_time == ZIP_DATE_TIME and i.compress_type == zipfile.ZIP_DEFLATED for i in infos)
        assert [(i.external_attr >> 16) & 0o777 for i in infos] == [0o644, 0o644, 0o755]
        assert {i.filename: zf.read(i) for i in infos} == files
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.fmu", "two.fmu"]  # no temporary left behind
    with pytest.raises(ValueError, match="relative file path"):
        write_zip(tmp_path / "bad.fmu", {"../x": b""})


def test_content_guid():
    g = content_guid(b"ab", b"c")
    assert g == content_guid(b"ab", b"c") and g != content_guid(b"a", b"bc") and g != content_guid(b"abc")
    assert len(g) == 38 and g[0] == "{" and g[-1] == "}" and g[15] == "8" and g[20] in "89ab"


def test_the_fuzzy_controller_table_is_the_pdc_table_with_g_za_zb():
    from ipoc_cosim.fmu.interface import (G_NAMES, ZA_NAMES, ZB_NAMES, controller_interface_from_values,
                                          fuzzy_controller_interface_from_values)

    eye = [[float(i == j) for j in range(4)] for i in range(4)]
    common = dict(bounds=[[0.0, 1.0]] * 4, m0=1.5, m1=0.3, phi_max=1.0, dphi_max=6.0,
                  metadata={"c_star": 0.5, "alpha": 0.7, "theorem": "fuzzy"})
    pdc = controller_interface_from_values("PdcA", "-", K=[[1.0] * 4] * 16, Q=eye, **common)
    fz = fuzzy_controller_interface_from_values("PdcA", "-", G=[[2.0] * 4] * 16, Za=eye,
                                                Zb=[[2 * v for v in r] for r in eye], **common)
    assert fz.kind == "fuzzy" and not any(n in fz for n in ("K[1,1]", "Q[1,1]"))
    assert [fz.vr(n) for n in G_NAMES] == [pdc.vr(n.replace("G", "K")) for n in G_NAMES]   # same place as K
    assert fz.vr(ZA_NAMES[0]) == pdc.vr("Q[1,1]") and fz.vr(ZB_NAMES[-1]) == pdc.vr("Q[4,4]") + 16
    assert fz.vr("c_star") == pdc.vr("c_star") + 16 and len(fz.variables) == len(pdc.variables) + 16
    assert fz.variable("Z_b[2,2]").start == 2.0 and fz.variable("G[16,4]").start == 2.0
    # G[j,c] times (Z^-1 x)_c, of the unit of x_c / Z[c,c], is a force (N)
    for c in range(4):
        g = fz.unit(fz.variable(f"G[1,{c + 1}]").unit).exponents
        z = fz.unit(fz.variable(f"Z_a[{c + 1},{c + 1}]").unit).exponents
        x = fz.unit(fz.variable(("x_d", "dx_d", "phi", "dphi")[c]).unit).exponents
        total = {b: g.get(b, 0) - z.get(b, 0) + x.get(b, 0) for b in ("kg", "m", "s", "rad")}
        assert {b: e for b, e in total.items() if e} == {"kg": 1, "m": 1, "s": -2}, c
    assert set(fz.variable("V").initial_dependencies) >= set(ZA_NAMES + ZB_NAMES)
