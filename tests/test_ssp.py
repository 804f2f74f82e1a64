"""SSP 1.0 and OSP export: schema validity, read-back, our master and libcosim on the exported system."""
from __future__ import annotations

import argparse
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from ipoc_cosim import cli
from ipoc_cosim.cosim import Master, System, simulate
from ipoc_cosim.errors import InputError, SystemSpecError
from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters
from ipoc_cosim.cli.cmd_export_ssp import add_parser
from ipoc_cosim.paper import PAPER
from ipoc_cosim.ssp import (NS, OSP_FILE, export_osp, export_ssp, load_system, read_ssp, schema_dir, validate_osp,
                            validate_ssd, validate_ssv)

pytestmark = pytest.mark.slow  # builds the paper FMUs, runs libcosim

pytest_plugins = ("fmu_fixtures",)  # built_fmus

STOP, STEP = 5.0, 1e-3
PHI0 = 0.41
OVERRIDES = {"controller": {"K[3,3]": -123.456789012345, "s_max[4]": 6.5}, "plant": {"dphi0": -0.05}}


@pytest.fixture(scope="module")
def system(built_fmus):
    x0 = x0_parameters(PAPER.x0) | {"phi0": PHI0}
    return closed_loop_system(built_fmus["plant"], built_fmus["theorem2"], x0)


@pytest.fixture(scope="module")
def exported(system, tmp_path_factory):
    """The closed loop exported twice (Gauss–Seidel and Jacobi), plus an OSP folder (Jacobi)."""
    root = tmp_path_factory.mktemp("ssp")
    gs = export_ssp(system, root / "gs.ssp", step=STEP, stop_time=STOP, algorithm="gauss-seidel",
                    parameters=OVERRIDES)
    jac = export_ssp(system, root / "jacobi.ssp", step=STEP, stop_time=STOP, algorithm="jacobi",
                     parameters=OVERRIDES)
    osp = export_osp(system, root / "osp", step=STEP, stop_time=STOP, algorithm="jacobi", parameters=OVERRIDES)
    return {"gs": gs, "jacobi": jac, "osp": osp, "root": root}


@pytest.fixture(scope="module")
def direct(system):
    """The system run directly by our master, both algorithms."""
    return {alg: simulate(system, STOP, step=STEP, algorithm=alg, parameters=OVERRIDES)
            for alg in ("gauss-seidel", "jacobi")}


def _ssd(path: Path) -> bytes:
    with zipfile.ZipFile(path) as zf:
        return zf.read("SystemStructure.ssd")


def _max_dev(a, b) -> float:
    assert a.columns == b.columns
    return max(float(np.max(np.abs(a[c] - b[c]))) for c in a.columns)


# ---- the archive --------------------------------------------------------------------------------------------
def test_archive_layout(exported, built_fmus):
    with zipfile.ZipFile(exported["gs"]) as zf:
        names = set(zf.namelist())
        assert names == {"SystemStructure.ssd", "resources/IpocPlant.fmu", "resources/PdcTheorem2.fmu",
                         "resources/plant.ssv", "resources/controller.ssv"}
        assert zf.read("resources/IpocPlant.fmu") == built_fmus["plant"].read_bytes()
        assert zf.read("resources/PdcTheorem2.fmu") == built_fmus["theorem2"].read_bytes()


def test_ssd_and_ssv_pass_the_ssp_schemas(exported):
    assert schema_dir() is not None, "fmpy's SSP schemas are expected to be installed"
    assert validate_ssd(_ssd(exported["gs"])) == []
    with zipfile.ZipFile(exported["gs"]) as zf:
        for name in ("resources/plant.ssv", "resources/controller.ssv"):
            assert validate_ssv(zf.read(name), name) == []


def test_fmpy_reads_the_archive(exported):
    """fmpy's own SSP reader (schema-validating, independent of ours) parses the archive and its .ssv files."""
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(exported["gs"]), validate=True)
    assert [e.name for e in ssd.system.elements] == ["plant", "controller"]
    assert len(ssd.system.connections) == 5
    ctrl = ssd.system.elements[1]
    (binding,) = ctrl.parameterBindings
    assert binding.source == "resources/controller.ssv"
    values = {p.name: float(p.value) for p in binding.parameterValues[0].parameters}
    assert values == OVERRIDES["controller"]


def test_schema_validation_finds_problems(exported):
    root = etree.fromstring(_ssd(exported["gs"]))
    conn = root.find(f".//{{{NS['ssd']}}}Connector")
    conn.set("kind", "sideways")
    del root.find(f".//{{{NS['ssd']}}}Component").attrib["source"]
    problems = validate_ssd(etree.tostring(root))
    assert any("sideways" in p for p in problems) and any("source" in p for p in problems)
    assert validate_ssv(b"<ssv:ParameterSet xmlns:ssv='" + NS["ssv"].encode() + b"' version='1.0'/>")


def test_ssd_content(exported):
    root = etree.fromstring(_ssd(exported["gs"]))
    q = {"ssd": NS["ssd"], "ssc": NS["ssc"]}
    plant = root.find("ssd:System/ssd:Elements/ssd:Component[@name='plant']", q)
    assert plant.get("source") == "resources/IpocPlant.fmu"
    kinds = {c.get("name"): c.get("kind") for c in plant.findall("ssd:Connectors/ssd:Connector", q)}
    assert kinds == {"u": "input", "x_d": "output", "dx_d": "output", "phi": "output", "dphi": "output",
                     "x_d0": "parameter", "dx_d0": "parameter", "phi0": "parameter", "dphi0": "parameter"}
    u = plant.find("ssd:Connectors/ssd:Connector[@name='u']/ssc:Real", q)
    assert u.get("unit") == "N"
    ctrl = root.find("ssd:System/ssd:Elements/ssd:Component[@name='controller']", q)
    in_box = ctrl.find("ssd:Connectors/ssd:Connector[@name='in_box']", q)
    assert in_box.get("kind") == "output" and in_box.find("ssc:Boolean", q) is not None
    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.findall("ssd:System/ssd:Connections/ssd:Connection", q)]
    assert ("controller", "u", "plant", "u") in conns and len(conns) == 5
    units = {u.get("name") for u in root.findall("ssd:Units/ssc:Unit", q)}
    assert {"N", "m", "m/s", "rad", "rad/s"} <= units
    de = root.find("ssd:DefaultExperiment", q)
    assert float(de.get("startTime")) == 0.0 and float(de.get("stopTime")) == STOP
    ann = {a.get("type"): a for a in de.findall("ssd:Annotations/ssc:Annotation", q)}
    master = ann["org.ipoc-cosim.master"][0]
    assert master.get("algorithm") == "gauss-seidel" and float(master.get("stepSize")) == STEP
    osp = ann["com.opensimulationplatform"][0][0]
    assert osp.tag.endswith("FixedStepAlgorithm") and float(osp.get("baseStepSize")) == STEP


def test_read_back(exported, system, tmp_path):
    back = load_system(exported["gs"])
    assert [i.name for i in back.instances] == ["plant", "controller"]
    assert back.connections == system.connections
    assert (back.step, back.stop_time, back.start_time, back.algorithm) == (STEP, STOP, 0.0, "gauss-seidel")
    assert back.instance("plant").parameters == system.instance("plant").parameters | OVERRIDES["plant"]
    assert back.instance("controller").parameters == OVERRIDES["controller"]  # bit-exact Reals
    assert Path(back.instance("plant").fmu).read_bytes() == Path(system.instance("plant").fmu).read_bytes()
    # the unpacked archive (a folder, or its .ssd file) reads the same
    with zipfile.ZipFile(exported["gs"]) as zf:
        zf.extractall(tmp_path / "unpacked")
    for source in (tmp_path / "unpacked", tmp_path / "unpacked" / "SystemStructure.ssd"):
        again = load_system(source)
        assert again.connections == back.connections
        assert [i.parameters for i in again.instances] == [i.parameters for i in back.instances]
        assert Path(again.instance("plant").fmu) == (tmp_path / "unpacked" / "resources" / "IpocPlant.fmu")


@pytest.mark.parametrize("key, algorithm", [("gs", "gauss-seidel"), ("jacobi", "jacobi")])
def test_our_master_runs_the_ssp_as_the_direct_run(exported, direct, key, algorithm):
    result = simulate(load_system(exported[key]))   # step, horizon, algorithm and values from the file
    assert result.algorithm == algorithm and result.steps == round(STOP / STEP)
    assert _max_dev(result, direct[algorithm]) <= 1e-12


def test_libcosim_runs_the_exported_configurations(exported, direct):
    libcosim = pytest.importorskip("ipoc_cosim.interop.libcosim")
    if not libcosim.available():
        pytest.skip("libcosimpy is not installed")
    runs = {"osp": libcosim.run_osp(exported["osp"].parent),
            "ssp": libcosim.run_ssp(exported["jacobi"]),
            "ssp, step given": libcosim.run_ssp(exported["gs"], step=STEP)}
    for name, result in runs.items():
        assert result.steps == round(STOP / STEP), name
        assert _max_dev(result, direct["jacobi"]) <= 1e-9, name
    assert _max_dev(runs["osp"], runs["ssp"]) == 0.0


def test_osp_file(exported, built_fmus):
    folder = exported["osp"].parent
    assert exported["osp"].name == OSP_FILE
    assert (folder / "IpocPlant.fmu").read_bytes() == built_fmus["plant"].read_bytes()
    assert (folder / "PdcTheorem2.fmu").is_file()
    xml = exported["osp"].read_bytes()
    assert validate_osp(xml) == []
    root = etree.fromstring(xml)
    n = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    assert root.findtext("o:BaseStepSize", namespaces=n) == repr(STEP)
    iv = root.find("o:Simulators/o:Simulator[@name='controller']/o:InitialValues/"
                   "o:InitialValue[@variable='K[3,3]']/o:Real", n)
    assert float(iv.get("value")) == OVERRIDES["controller"]["K[3,3]"]
    assert validate_osp(xml.replace(b"<BaseStepSize>", b"<BaseStep>").replace(b"</BaseStepSize>", b"</BaseStep>"))


def test_osp_notes_a_gauss_seidel_system(system, tmp_path):
    xml = export_osp(system, tmp_path, step=STEP, stop_time=STOP, algorithm="gauss-seidel").read_text()
    assert "Jacobi" in xml and "<Algorithm>fixedStep</Algorithm>" in xml


# ---- bad input ----------------------------------------------------------------------------------------------
def test_export_refuses_bad_input(system, tmp_path):
    with pytest.raises(SystemSpecError, match="does not divide"):
        export_ssp(system, tmp_path / "a.ssp", step=3e-3, stop_time=STOP)
    with pytest.raises(SystemSpecError, match="unknown parameter 'nope'; settable: m0, "):
        export_ssp(system, tmp_path / "a.ssp", step=STEP, parameters={"plant": {"nope": 1.0}})
    with pytest.raises(SystemSpecError, match="cannot be set"):
        export_ssp(system, tmp_path / "a.ssp", step=STEP, parameters={"plant": {"x_d": 1.0}})
    with pytest.raises(SystemSpecError, match=r"'region' is a local \(constant\) and cannot be set"):
        export_ssp(system, tmp_path / "a.ssp", step=STEP, parameters={"controller": {"region": True}})
    with pytest.raises(SystemSpecError, match="unknown instance"):
        export_ssp(system, tmp_path / "a.ssp", step=STEP, parameters={"ghost": {"a": 1.0}})
    with pytest.raises(SystemSpecError, match="needs a communication step"):
        export_ssp(system, tmp_path / "a.ssp")
    assert not (tmp_path / "a.ssp").exists()


def test_reading_refuses_bad_packages(exported, tmp_path):
    with pytest.raises(SystemSpecError, match="does not exist"):
        load_system(tmp_path / "missing.ssp")
    (tmp_path / "not.ssp").write_text("hello")
    with pytest.raises(SystemSpecError, match="not an SSP archive"):
        load_system(tmp_path / "not.ssp")
    with pytest.raises(SystemSpecError, match="unknown kind"):
        load_system(exported["osp"])
    # a connection to an undeclared connector
    ssd = _ssd(exported["gs"]).replace(b'endConnector="u"', b'endConnector="force"')
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(exported["gs"]) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, ssd if name == "SystemStructure.ssd" else src.read(name))
    with pytest.raises(SystemSpecError, match="declares no connector 'force'"):
        read_ssp(bad)
    # schema violations are reported before anything else
    invalid = tmp_path / "invalid.ssp"
    with zipfile.ZipFile(exported["gs"]) as src, zipfile.ZipFile(invalid, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, data.replace(b'kind="input"', b'kind="sideways"') if name.endswith(".ssd") else data)
    with pytest.raises(SystemSpecError, match="not valid SSP 1.0"):
        read_ssp(invalid)


def test_load_system_reads_json(system, tmp_path):
    path = system.to_json(tmp_path / "system.json")
    assert load_system(path) == System.from_json(path)


# ---- the export-ssp command -----------------------------------------------------------------------------------
def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ipoc-cosim")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_export_ssp_command(built_fmus, tmp_path, capsys):
    out, osp = tmp_path / "cli.ssp", tmp_path / "osp"
    code = _cli(["export-ssp", str(built_fmus["plant"]), str(built_fmus["theorem1"]), "--out", str(out),
                 "--osp-dir", str(osp), "--step", "2e-3", "--stop", "4", "--algorithm", "jacobi",
                 "--set", "plant.phi0=0.25", "--set", "controller.K[1,2]=-7.5"])
    assert code == 0
    text = capsys.readouterr().out
    assert f"wrote {out}" in text and OSP_FILE in text
    back = load_system(out)
    assert (back.step, back.stop_time, back.algorithm) == (2e-3, 4.0, "jacobi")
    assert back.instance("plant").parameters == {"phi0": 0.25}
    assert back.instance("controller").parameters == {"K[1,2]": -7.5}
    assert (osp / OSP_FILE).is_file() and (osp / "PdcTheorem1.fmu").is_file()
    # a system file in, an archive out
    again = tmp_path / "again.ssp"
    assert _cli(["export-ssp", str(out), "--out", str(again)]) == 0
    assert load_system(again).instance("controller").parameters == {"K[1,2]": -7.5}


def test_export_ssp_command_bad_input(built_fmus, tmp_path):
    # the command line's own checks (cli/_args.py) raise UsageError, the SSP writer's SystemSpecError: both
    # are InputErrors (exit 2)
    with pytest.raises(InputError, match="instance.variable=value"):
        _cli(["export-ssp", str(built_fmus["plant"]), str(built_fmus["theorem1"]), "--set", "phi0=1"])
    with pytest.raises(InputError, match="file not found"):
        _cli(["export-ssp", str(tmp_path / "nope.fmu"), str(built_fmus["theorem1"])])
    with pytest.raises(InputError, match="takes a plant FMU and a controller FMU"):
        _cli(["export-ssp", str(built_fmus["plant"])])


# ---- connections and start values checked against the FMUs ----------------------------------------------------
BAD_SYSTEMS = {
    "unknown source": ({"controller.u -> plant.u": "controller.uu -> plant.u"}, {},
                       "connection 'controller.uu -> plant.u': controller has no variable 'uu'; outputs: u, V, in_box"),
    "unknown target": ({"controller.u -> plant.u": "controller.u -> plant.force"}, {},
                       "connection 'controller.u -> plant.force': plant has no variable 'force'; inputs: u"),
    "output to output": ({"plant.x_d -> controller.x_d": "plant.x_d -> controller.u"}, {},
                         "connection 'plant.x_d -> controller.u': controller.u is an output, not an input; "
                         "inputs: x_d, dx_d, phi, dphi"),
    "input as source": ({"plant.x_d -> controller.x_d": "plant.u -> controller.x_d"}, {},
                        "connection 'plant.u -> controller.x_d': plant.u is an input, not an output; "
                        "outputs: x_d, dx_d, phi, dphi"),
    "type mismatch": ({"controller.u -> plant.u": "controller.in_box -> plant.u"}, {},
                      "connection 'controller.in_box -> plant.u': type mismatch, controller.in_box is Boolean "
                      "but plant.u is Real"),
    "unknown parameter": ({}, {"plant": {"phi00": 0.1}},
                          "plant: unknown parameter 'phi00'; settable: m0, m1, l, g, x_d0, dx_d0, phi0, dphi0, h_max"),
    "output as parameter": ({}, {"controller": {"V": 1.0}},
                            "controller: 'V' is an output (continuous) and cannot be set; settable: K[1,1], "),
    "connected input as parameter": ({}, {"plant": {"u": 1.0}},
                                     "plant: input 'u' is connected and cannot be set; settable: m0, "),
}


def _bad_system_file(folder: Path, built_fmus, case: str) -> Path:
    """The plant + Theorem 1 loop as a system file, with one connection replaced / start values added."""
    replace, parameters, _ = BAD_SYSTEMS[case]
    spec = closed_loop_system(built_fmus["plant"], built_fmus["theorem1"]).to_dict(folder)
    spec["connections"] = [replace.get(c, c) for c in spec["connections"]]
    assert len(spec["connections"]) == 5 and (not replace or set(replace.values()) <= set(spec["connections"]))
    for inst in spec["instances"]:
        inst["parameters"] = parameters.get(inst["name"], {})
    path = folder / "system.json"
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize("case", sorted(BAD_SYSTEMS))
def test_export_checks_the_system_against_the_fmus(built_fmus, tmp_path, case):
    """The export refuses what the master refuses, with the master's message, and writes nothing."""
    system = System.from_json(_bad_system_file(tmp_path, built_fmus, case))
    message = BAD_SYSTEMS[case][2]
    with pytest.raises(SystemSpecError) as from_export:
        export_ssp(system, tmp_path / "out.ssp", step=STEP, stop_time=STOP)
    assert str(from_export.value).startswith(message)
    with pytest.raises(SystemSpecError) as from_osp:
        export_osp(system, tmp_path / "osp", step=STEP, stop_time=STOP)
    assert str(from_osp.value) == str(from_export.value)
    with pytest.raises(SystemSpecError) as from_master:
        Master(system, step=STEP)
    assert str(from_master.value) == str(from_export.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["system.json"]


@pytest.mark.parametrize("case", sorted(BAD_SYSTEMS))
def test_export_ssp_command_checks_the_system_against_the_fmus(built_fmus, tmp_path, capsys, case):
    source = _bad_system_file(tmp_path, built_fmus, case)
    code = cli.main(["export-ssp", str(source), "--out", str(tmp_path / "out.ssp"),
                     "--osp-dir", str(tmp_path / "osp")])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == "" and "Traceback" not in captured.err
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith("ipoc-cosim export-ssp: error: " + BAD_SYSTEMS[case][2])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["system.json"]


@pytest.mark.parametrize("item, message", [
    ("plant.phi00=0.1", "plant: unknown parameter 'phi00'; settable: m0, "),
    ("controller.u=0", "controller: 'u' is an output (continuous) and cannot be set; settable: K[1,1], "),
    ("controller.region=true", "controller: 'region' is a local (constant) and cannot be set; settable: K[1,1], "),
])
def test_export_ssp_command_checks_set_values(built_fmus, tmp_path, capsys, item, message):
    out = tmp_path / "out.ssp"
    code = cli.main(["export-ssp", str(built_fmus["plant"]), str(built_fmus["theorem1"]), "--out", str(out),
                     "--set", item])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == "" and "Traceback" not in captured.err
    assert captured.err.strip().splitlines()[-1].startswith("ipoc-cosim export-ssp: error: " + message)
    assert list(tmp_path.iterdir()) == []
