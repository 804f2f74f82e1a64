"""Write a co-simulation system as an SSP 1.0 package (:func:`export_ssp`), and the checks every export shares.

* :func:`export_ssp` writes ``system.ssp``, a zip holding

  - ``SystemStructure.ssd``: one ``ssd:Component`` per instance (``source="resources/<FMU>.fmu"``) with a
    typed ``ssd:Connector`` (unit included) for every input and output of its FMU and for every parameter it
    sets, the ``ssd:Connections``, the ``ssd:Units`` used, and ``ssd:DefaultExperiment`` (startTime, stopTime)
    with two annotations: this project's master settings (type ``org.ipoc-cosim.master``:
    ``<ipoc:Master stepSize=".." algorithm=".."/>``) and libcosim's (type ``com.opensimulationplatform``:
    ``<osp:Algorithm><osp:FixedStepAlgorithm baseStepSize=".."/></osp:Algorithm>``, so libcosim can run the
    archive as it stands);
  - ``resources/*.fmu``, and per instance with start values ``resources/<instance>.ssv`` (an
    ``ssv:ParameterSet``) bound by ``ssd:ParameterBindings``.

  Before anything is written, every connection and start value is checked against the FMUs' modelDescriptions
  by the master's own checks (:class:`~ipoc_cosim.cosim.wiring.Wiring`: variables exist, output -> input, same type, settable parameters), and the SSD
  and SSV documents are validated against the SSP 1.0 schemas fmpy ships.
  :func:`ipoc_cosim.ssp.read_ssp` (or :func:`ipoc_cosim.ssp.load_system`) reads the archive back.
* :func:`resolve_system` and :func:`export_members` are shared with the OSP writer (:mod:`.osp`).

Real values are written with ``repr`` (shortest round-trip form), so they are read back bit-exact.
"""
from __future__ import annotations

import datetime as _dt
import io
import os
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..atomic import atomic_write, check_spares_inputs
from ..checks import finite, positive
from ..errors import InputError, SystemSpecError
from ..cosim.binding import FmuDescription
from ..cosim.schedule import build_schedule
from ..cosim.system import DEFAULT_ALGORITHM, Instance, ParameterValue, System, check_algorithm, group_parameter_overrides
from ..cosim.wiring import Wiring
from .schema import (MASTER_ANNOTATION, MASTER_NAMESPACE, NS, OSP_ANNOTATION, OSP_NAMESPACE, SSD_NAME, validate_ssd,
                     validate_ssv)

__all__ = ["Member", "check_experiment", "export_members", "export_ssp", "resolve_system", "xml_value", "type_tag"]

_TOOL = "ipoc_cosim"
_SAFE = re.compile(r"[^A-Za-z0-9_.\-]+")

ParameterOverrides = Mapping[str, Mapping[str, ParameterValue]]


# ---- the system and its FMUs ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Member:
    """One instance as exported: its FMU bytes and file name, model description, start values."""

    name: str
    data: bytes
    file_name: str
    md: Any
    values: dict[str, ParameterValue]


def resolve_system(system_or_fmus: Any) -> System:
    """A System as given, or the closed loop of a (plant FMU, controller FMU) pair
    (:func:`ipoc_cosim.experiment.closed_loop_system`: instances "plant" and "controller")."""
    if isinstance(system_or_fmus, System):
        return system_or_fmus
    if isinstance(system_or_fmus, (list, tuple)) and len(system_or_fmus) == 2:
        from ..closed_loop import closed_loop_system

        return closed_loop_system(system_or_fmus[0], system_or_fmus[1])
    raise SystemSpecError("export needs a System or a (plant FMU, controller FMU) pair, got "
                          f"{type(system_or_fmus).__name__}")


def _fmu_bytes(inst: Instance) -> bytes:
    if isinstance(inst.fmu, bytes):
        return inst.fmu
    path = Path(inst.fmu)
    if not path.is_file():
        raise SystemSpecError(f"instance {inst.name!r}: FMU file {str(path)!r} does not exist")
    return path.read_bytes()


def spare_fmus(system: System, outputs: list[tuple[Any, str]]) -> None:
    """SystemSpecError (before any work) if an output is the FMU file of an instance: an export never replaces
    one of its inputs (:func:`ipoc_cosim.atomic.check_spares_inputs`)."""
    inputs = [(i.fmu, f"the FMU of instance {i.name!r}") for i in system.instances if not isinstance(i.fmu, bytes)]
    try:
        check_spares_inputs(outputs, inputs)
    except InputError as exc:
        raise SystemSpecError(str(exc)) from None


def try_values(system: System, parameters: ParameterOverrides, step: float, start: float) -> None:
    """The start values given (``--set``) must be ones the FMUs accept: one communication step of the system
    with them (the FMUs are instantiated and initialised, as ``simulate`` would); SystemSpecError naming the
    FMU's reason otherwise (``--set plant.m0=-1``: ``m0 must be > 0 kg``). Runs the FMUs' code."""
    from ..cosim import CosimError, Master

    try:
        with Master(system, step=step, start_time=start) as master:
            master.run(start + step, parameters=parameters, progress=False)
    except CosimError as exc:
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise SystemSpecError(f"the start values given are refused by the FMUs: {exc}") from None


def export_members(system: System, parameters: ParameterOverrides | None) -> list[Member]:
    """Read every FMU's modelDescription and check the system against them before anything is written."""
    from fmpy import read_model_description

    overrides = group_parameter_overrides((inst.name for inst in system.instances), parameters)
    found: list[tuple[Instance, bytes, str, Any]] = []
    used: dict[str, bytes] = {}
    for inst in system.instances:
        data = _fmu_bytes(inst)
        try:
            md = read_model_description(io.BytesIO(data), validate=False)
        except Exception as exc:  # not an FMU, broken XML
            raise SystemSpecError(f"instance {inst.name!r}: cannot read the FMU's modelDescription: {exc}") from None
        if md.coSimulation is None:
            raise SystemSpecError(f"instance {inst.name!r}: the FMU has no co-simulation interface")
        stem = Path(inst.fmu).stem if not isinstance(inst.fmu, bytes) else md.coSimulation.modelIdentifier
        file_name = _SAFE.sub("_", stem) + ".fmu"
        if file_name in used and used[file_name] != data:
            file_name = _SAFE.sub("_", f"{inst.name}_{stem}") + ".fmu"
        used[file_name] = data
        found.append((inst, data, file_name, md))
    # the master's own checks (a Master builds the same Wiring), so an export refuses what simulate refuses
    interfaces = [FmuDescription.from_model_description(md) for *_, md in found]
    wiring = Wiring([inst.name for inst in system.instances], interfaces, system.connections)
    # ... and the master's exchange order: an algebraic loop, which simulate refuses, is refused before writing
    build_schedule([inst.name for inst in system.instances], interfaces, wiring.links)
    members = []
    for i, (inst, data, file_name, md) in enumerate(found):
        values: dict[str, ParameterValue] = {}
        for given in (inst.parameters, overrides.get(inst.name, {})):
            values.update({k: v for k, (_, v) in wiring.resolve_parameters(i, given).items()})
        members.append(Member(inst.name, data, file_name, md, values))
    return members


def check_experiment(step: Any, stop_time: Any, start_time: Any, algorithm: Any) -> tuple[float, float | None, float, str]:
    if step is None:
        raise SystemSpecError("export needs a communication step (argument 'step' or the system's step)")
    step = positive(step, "step", "s", error=SystemSpecError)
    start = finite(0.0 if start_time is None else start_time, "start_time", "s", error=SystemSpecError)
    stop = None if stop_time is None else finite(stop_time, "stop_time", "s", error=SystemSpecError)
    if stop is not None:
        from ..cosim import count_steps

        count_steps(start, stop, step)  # refuses a step that does not divide the horizon
    check_algorithm(algorithm)
    return step, stop, start, algorithm


# ---- SSD / SSV ----------------------------------------------------------------------------------------------
def xml_value(value: ParameterValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


#: SSP 1.0's type of an FMI type (FMI 3.0's Float64 and Int32 are SSP's Real and Integer).
_SSP_TYPE = {"Enumeration": "Integer", "Float64": "Real", "Int32": "Integer"}


def type_tag(value_type: str) -> str:
    return _SSP_TYPE.get(value_type, value_type)


def _ssv(member: Member) -> bytes:
    from lxml import etree

    E = etree.Element
    root = E(f"{{{NS['ssv']}}}ParameterSet", nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]},
             version="1.0", name=member.name, generationTool=_TOOL)
    params = etree.SubElement(root, f"{{{NS['ssv']}}}Parameters")
    by_name = {v.name: v for v in member.md.modelVariables}
    for name, value in member.values.items():
        p = etree.SubElement(params, f"{{{NS['ssv']}}}Parameter", name=name)
        var = by_name[name]
        attrs = {"value": xml_value(value)}
        if type_tag(var.type) == "Real" and getattr(var, "unit", None):
            attrs["unit"] = var.unit
        etree.SubElement(p, f"{{{NS['ssv']}}}{type_tag(var.type)}", attrs)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _unit_element(parent: Any, unit: Any) -> None:
    from lxml import etree

    u = etree.SubElement(parent, f"{{{NS['ssc']}}}Unit", name=unit.name)
    attrs: dict[str, str] = {}
    base = unit.baseUnit
    if base is not None:
        for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            v = getattr(base, key, 0)
            if v:
                attrs[key] = str(int(v))
        for key, default in (("factor", 1.0), ("offset", 0.0)):
            v = getattr(base, key, default)
            if v != default:
                attrs[key] = repr(float(v))
    etree.SubElement(u, f"{{{NS['ssc']}}}BaseUnit", attrs)


def _ssd(system: System, members: list[Member], name: str, step: float, stop: float | None, start: float,
         algorithm: str) -> bytes:
    from lxml import etree

    SSD, SSC = NS["ssd"], NS["ssc"]
    nsmap = {"ssd": SSD, "ssc": SSC, "ssv": NS["ssv"], "osp": OSP_NAMESPACE, "ipoc": MASTER_NAMESPACE}
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ")
    root = etree.Element(f"{{{SSD}}}SystemStructureDescription", nsmap=nsmap, version="1.0", name=name,
                         generationTool=_TOOL, generationDateAndTime=now)
    sys_el = etree.SubElement(root, f"{{{SSD}}}System", name=name,
                              description=f"{len(members)} FMU instance(s), {len(system.connections)} connection(s)")
    elements = etree.SubElement(sys_el, f"{{{SSD}}}Elements")
    units: dict[str, Any] = {}
    for m in members:
        comp = etree.SubElement(elements, f"{{{SSD}}}Component", name=m.name, type="application/x-fmu-sharedlibrary",
                                source=f"resources/{m.file_name}", implementation="CoSimulation")
        if m.md.description:
            comp.set("description", m.md.description)
        conns = etree.SubElement(comp, f"{{{SSD}}}Connectors")
        defined = {u.name: u for u in m.md.unitDefinitions}
        for var in m.md.modelVariables:
            kind = var.causality if var.causality in ("input", "output") else (
                "parameter" if var.name in m.values else None)
            if kind is None or getattr(var, "dimensions", None):  # FMI 3.0 arrays are not connectors
                continue
            c = etree.SubElement(conns, f"{{{SSD}}}Connector", name=var.name, kind=kind)
            if var.description:
                c.set("description", var.description)
            typ = etree.SubElement(c, f"{{{SSC}}}{type_tag(var.type)}")
            if type_tag(var.type) == "Real" and getattr(var, "unit", None):
                typ.set("unit", var.unit)
                if var.unit in defined:
                    units.setdefault(var.unit, defined[var.unit])
        if m.values:
            pb = etree.SubElement(comp, f"{{{SSD}}}ParameterBindings")
            etree.SubElement(pb, f"{{{SSD}}}ParameterBinding", type="application/x-ssp-parameter-set",
                             source=f"resources/{_ssv_name(m)}")
    if system.connections:
        conn_el = etree.SubElement(sys_el, f"{{{SSD}}}Connections")
        for c in system.connections:
            etree.SubElement(conn_el, f"{{{SSD}}}Connection", startElement=c.source_instance,
                             startConnector=c.source_variable, endElement=c.target_instance,
                             endConnector=c.target_variable)
    if units:
        units_el = etree.SubElement(root, f"{{{SSD}}}Units")
        for unit in units.values():
            _unit_element(units_el, unit)
    de = etree.SubElement(root, f"{{{SSD}}}DefaultExperiment", startTime=repr(start))
    if stop is not None:
        de.set("stopTime", repr(stop))
    anns = etree.SubElement(de, f"{{{SSD}}}Annotations")
    ours = etree.SubElement(anns, f"{{{SSC}}}Annotation", type=MASTER_ANNOTATION)
    etree.SubElement(ours, f"{{{MASTER_NAMESPACE}}}Master", stepSize=repr(step), algorithm=algorithm)
    osp = etree.SubElement(anns, f"{{{SSC}}}Annotation", type=OSP_ANNOTATION)
    alg = etree.SubElement(osp, f"{{{OSP_NAMESPACE}}}Algorithm")
    etree.SubElement(alg, f"{{{OSP_NAMESPACE}}}FixedStepAlgorithm", baseStepSize=repr(step))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _ssv_name(member: Member) -> str:
    return _SAFE.sub("_", member.name) + ".ssv"


def export_ssp(system_or_fmus: Any, path: "str | os.PathLike[str]", *, step: float | None = None,
               stop_time: float | None = None, start_time: float | None = None, algorithm: str | None = None,
               parameters: ParameterOverrides | None = None, name: str | None = None) -> Path:
    """Write an SSP 1.0 archive of a system (see the module docstring); returns ``path``.

    system_or_fmus: a :class:`System` or a (plant FMU, controller FMU) pair (see :func:`resolve_system`).
    step [s], stop_time [s], start_time [s] and algorithm ("gauss-seidel" / "jacobi") default to the system's
    (start 0, algorithm "gauss-seidel"); a step is required and must divide the horizon. parameters:
    ``{"instance": {"variable": value}}`` start values over the instances' own. name: the SSD/system name
    (default: the file stem). The archive is written atomically, after the connections and start values pass
    the master's checks against the FMUs and its SSD and SSV documents pass the SSP schemas (else a one-line
    :class:`SystemSpecError` naming the offender, and nothing is written).
    """
    system = resolve_system(system_or_fmus)
    step_, stop, start, alg = check_experiment(
        step if step is not None else system.step, stop_time if stop_time is not None else system.stop_time,
        start_time if start_time is not None else system.start_time, algorithm or system.algorithm or DEFAULT_ALGORITHM)
    path = Path(path)
    spare_fmus(system, [(path, "path")])
    members = export_members(system, parameters)
    if parameters:
        try_values(system, parameters, step_, start)
    ssd = _ssd(system, members, name or path.stem or "system", step_, stop, start, alg)
    problems = validate_ssd(ssd)
    files: dict[str, bytes] = {SSD_NAME: ssd}
    for m in members:
        files.setdefault(f"resources/{m.file_name}", m.data)
        if m.values:
            ssv = _ssv(m)
            problems += validate_ssv(ssv, f"resources/{_ssv_name(m)}")
            files[f"resources/{_ssv_name(m)}"] = ssv
    if problems:
        raise SystemSpecError("the exported SSP would not be valid SSP 1.0: " + "; ".join(problems[:5]))

    def write(handle: Any) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for arcname, data in files.items():
                info = zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o100644 << 16
                zf.writestr(info, data, compress_type=zipfile.ZIP_STORED if arcname.endswith(".fmu")
                            else zipfile.ZIP_DEFLATED)

    return atomic_write(path, write)
