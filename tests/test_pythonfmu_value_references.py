"""The pythonfmu slaves take every value reference from the interface table, by name (issue 18, defect 4).

The plant, the Theorem 2 controller and a fuzzy-law controller are built from their interface table with the
rows of each type permuted so that no variable keeps its value reference; those FMUs must behave as the ones
built from the table in its own order (the reference: tests/fmu_fixtures.py's ``built_fmus``, and a fuzzy
controller built here from the same numbers), bit for bit: a closed loop of 2 s at 1 ms, the controllers' outputs
at random states and after overriding gains, bounds and Q, the plant's der() and its refusals. A value reference
left as a constant in a template reads or writes another variable there and fails these comparisons."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmu_helpers import STATES, Fmu, expect_error
from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters
from ipoc_cosim.cosim import simulate
from ipoc_cosim.fmu.interface import (Interface, controller_interface, fuzzy_controller_interface_from_values,
                                      plant_interface)
from ipoc_cosim.fmu.pythonfmu_backend import build_pythonfmu_fmu
from ipoc_cosim.paper import PAPER

pytest_plugins = ("fmu_fixtures",)  # built_fmus, unzipped, open_fmu
slow = pytest.mark.slow  # every test but the last builds FMUs (five here, and the session's built_fmus)

DERS = tuple(f"der({n})" for n in STATES)


def deranged(interface: Interface, seed: int = 18) -> Interface:
    """``interface`` with the rows of each type (Reals, Booleans, Strings: the order FMI value references keep)
    permuted so that no variable keeps its value reference."""
    rng = np.random.default_rng(seed)
    rows = []
    for t in ("Real", "Boolean", "String"):
        block = interface.of_type(t)  # type: ignore[arg-type]
        perm = np.arange(len(block))
        while len(block) > 1 and np.any(perm == np.arange(len(block))):
            perm = rng.permutation(len(block))
        rows += [block[i] for i in perm]
    return Interface(interface.kind, interface.model_name, interface.description, tuple(rows), interface.units)


def _fuzzy_interface(design) -> Interface:
    """A fuzzy-law controller of Theorem 2's numbers: Z_a = Z_b = Q^-1 and G_j = K_j Z, so u is its PDC law."""
    Z = np.linalg.inv(design.Q)
    return fuzzy_controller_interface_from_values(
        "PdcFuzzyProbe", "fuzzy-law probe of the value references", G=(design.K @ Z).tolist(), Za=Z.tolist(),
        Zb=(1.01 * Z).tolist(), bounds=design.bounds.tolist(), m0=design.params.m0, m1=design.params.m1,
        phi_max=design.box.phi_max, dphi_max=design.box.dphi_max, metadata={"c_star": 1.5, "theorem": "fuzzy"})


@pytest.fixture(scope="module")
def moved(tmp_path_factory, designs) -> dict[str, tuple[Path, Path]]:
    """key -> (.fmu, extracted dir) of the FMUs built from permuted tables ("plant", "theorem2", "fuzzy") and of
    the fuzzy controller built from its table in order ("fuzzy_in_order")."""
    root = tmp_path_factory.mktemp("moved_vrs")
    fuzzy = _fuzzy_interface(designs["theorem2"])
    tables = {"plant": deranged(plant_interface(PAPER.params, PAPER.x0, 1e-3)),
              "theorem2": deranged(controller_interface(designs["theorem2"])),
              "fuzzy": deranged(fuzzy), "fuzzy_in_order": fuzzy}
    out = {}
    for key, iface in tables.items():
        fmu = build_pythonfmu_fmu(iface, root / key)
        out[key] = (fmu, Path(extract(str(fmu), unzipdir=str(root / f"{key}_x"))))
    return out


@pytest.fixture
def pair(moved, built_fmus, unzipped):
    """pair(key) -> (FMU built from the table in order, FMU built from the permuted table), both instantiated
    (freed after the test)."""
    opened: list[Fmu] = []

    def _open(key: str) -> tuple[Fmu, Fmu]:
        ref = (Fmu(*moved["fuzzy_in_order"], f"ref{len(opened)}") if key == "fuzzy"
               else Fmu(built_fmus[key], unzipped[key], f"ref{len(opened)}"))
        new = Fmu(*moved[key], f"moved{len(opened)}")
        opened.extend((ref, new))
        return ref, new

    yield _open
    for f in opened:
        f.free()


@slow
@pytest.mark.parametrize("key", ["plant", "theorem2", "fuzzy"])
def test_no_variable_keeps_its_value_reference(moved, built_fmus, key):
    ref = read_model_description(str(moved["fuzzy_in_order"][0] if key == "fuzzy" else built_fmus[key]))
    new = read_model_description(str(moved[key][0]))
    before = {v.name: v.valueReference for v in ref.modelVariables}
    after = {v.name: v.valueReference for v in new.modelVariables}
    assert set(before) == set(after) and len(before) >= 18
    assert [n for n in before if before[n] == after[n]] == []


@slow
def test_closed_loop_is_bit_for_bit_that_of_the_fmus_in_table_order(moved, built_fmus):
    def run(plant, controller):
        res = simulate(closed_loop_system(plant, controller, x0_parameters(PAPER.x0)), stop_time=2.0, step=1e-3,
                       progress=False)
        assert res.status == "completed" and res.steps == 2000
        return res.data

    ref = run(built_fmus["plant"], built_fmus["theorem2"])
    new = run(moved["plant"][0], moved["theorem2"][0])
    assert set(ref.dtype.names) == set(new.dtype.names) >= {"plant.phi", "controller.u", "controller.in_region"}
    assert np.ptp(ref["plant.phi"]) > 0.05  # the loop moves
    for name in ref.dtype.names:
        assert np.array_equal(ref[name], new[name]), name


def _states(design, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    b = design.box
    return np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-1.3, 1.3, n) * b.phi_max,
                            rng.uniform(-1.3, 1.3, n) * b.dphi_max])  # some outside the box


def _outputs(f: Fmu, X: np.ndarray) -> list[tuple]:
    out = []
    for x in X:
        f.slave.setReal(f.vr(STATES), [float(v) for v in x])
        out.append((*f.get("u", "V"), *f.slave.getBoolean(f.vr(["in_box", "in_region"]))))
    return out


@slow
@pytest.mark.parametrize("key", ["theorem2", "fuzzy"])
def test_controller_outputs_match_at_random_states_and_after_overrides(pair, designs, key):
    ref, new = pair(key)
    gain = "G[7,3]" if key == "fuzzy" else "K[7,3]"
    matrix = ("Z_b[2,3]", "Z_a[1,4]") if key == "fuzzy" else ("Q[2,3]", "Q[1,4]")
    X = _states(designs["theorem2"], 60, 7)
    for f in (ref, new):
        f.slave.setupExperiment(startTime=0.0)
        f.slave.enterInitializationMode()
    assert _outputs(ref, X[:10]) == _outputs(new, X[:10])           # during initialization
    for f in (ref, new):
        f.set(**{gain: 1.5 * f.get(gain)[0], "s_min[2]": 0.9 * f.get("s_min[2]")[0], "phi_max": 0.4})
        f.slave.exitInitializationMode()
    got = _outputs(ref, X)
    assert got == _outputs(new, X)
    assert {g[2] for g in got} == {False, True} and {g[3] for g in got} == {False, True}
    for f in (ref, new):
        f.set(**{matrix[0]: 1.1 * f.get(matrix[0])[0], matrix[1]: 0.9 * f.get(matrix[1])[0],
                 "s_max[4]": 1.2 * f.get("s_max[4]")[0]})
    changed = _outputs(ref, X)
    assert changed == _outputs(new, X) and [g[:2] for g in changed] != [g[:2] for g in got]
    assert ref.get("c_star") == new.get("c_star")
    assert ref.slave.getString(ref.vr(["theorem", "variant"])) == new.slave.getString(new.vr(["theorem", "variant"]))


@slow
@pytest.mark.parametrize("name, message", [
    ("u", "is an output and cannot be set"),
    ("c_star", "c_star is a constant (the certified level) and cannot be set"),
    ("m0", "m0 is a fixed parameter: it can only be changed before exitInitializationMode"),
])
def test_controller_refusals_name_the_variable_at_its_moved_value_reference(pair, name, message):
    _, new = pair("theorem2")
    new.init()
    expect_error(new.slave.setReal, new.vr([name]), [2.0])
    assert message in new.log_text()
    expect_error(new.slave.setBoolean, new.vr(["region"]), [True])
    assert "region is a constant" in new.log_text()


@slow
def test_plant_steps_derivatives_and_refusals_match(pair):
    ref, new = pair("plant")
    for f in (ref, new):
        f.init(x_d0=0.1, dx_d0=-0.2, phi0=0.2, dphi0=-0.4, m1=0.35)
    assert ref.get(*STATES) == new.get(*STATES) == [0.1, -0.2, 0.2, -0.4]
    for k, u in enumerate(np.linspace(-3.0, 4.0, 40)):
        for f in (ref, new):
            f.set(u=float(u))
            f.slave.doStep(k * 2e-3, 2e-3)  # two RK4 sub-steps each
        assert ref.get(*STATES, *DERS) == new.get(*STATES, *DERS)
        assert new.get(*DERS) == new.get(*STATES, *DERS)[4:]  # der() alone or with the states
    assert ref.get("phi") != [0.2]
    expect_error(new.slave.setReal, new.vr(["dx_d"]), [0.0])
    expect_error(new.slave.setReal, new.vr(["der(phi)"]), [0.0])
    assert "dx_d is an output" in new.log_text() and "der(phi) is a derivative" in new.log_text()


def test_a_table_without_a_variable_the_slave_reads_is_refused_by_name():
    from ipoc_cosim._fmu_src.python import _fmu_support as support

    table = [["u", "Real"], ["x_d", "Real"], ["in_box", "Boolean"]]
    slave = SimpleNamespace(modelName="Probe")
    assert support.value_references(slave, table, Real=("u", "x_d"), Boolean=("in_box",)) == {
        "u": 0, "x_d": 1, "in_box": 2}
    with pytest.raises(ValueError, match=r"Probe: .*\('phi', 'Real', None\)"):
        support.value_references(slave, table, Real=("u", "phi"))
    with pytest.raises(ValueError, match=r"\('in_box', 'Real', 'Boolean'\)"):
        support.value_references(slave, table, Real=("in_box",))
