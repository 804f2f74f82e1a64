"""Write a co-simulation system as libcosim's own configuration, ``OspSystemStructure.xml`` (version 0.1).

:func:`export_osp` writes the XML with the FMUs beside it: BaseStepSize, StartTime, EndTime, algorithm
``fixedStep``, the simulators with their ``InitialValues`` and one ``VariableConnection`` per connection.
libcosim's fixed-step algorithm is Jacobi: a system exported for Gauss–Seidel runs Jacobi there (the file says
so in a comment). The document is validated against the OSP schema embedded in libcosimc
(:func:`osp_schema`, read from the shared library libcosimpy installs; no libcosim call is made) when
libcosimpy is installed. The system is checked against its FMUs first, as for SSP (:mod:`.write`).
"""
from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Any

from ..atomic import atomic_write
from ..errors import SystemSpecError
from ..cosim.system import DEFAULT_ALGORITHM
from .schema import validate_xml
from .write import (ParameterOverrides, check_experiment, export_members, resolve_system, spare_fmus, type_tag,
                    xml_value)

__all__ = ["OSP_CONFIG_NAMESPACE", "OSP_FILE", "export_osp", "osp_schema", "validate_osp"]

OSP_FILE = "OspSystemStructure.xml"
OSP_CONFIG_NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


@lru_cache(maxsize=1)
def osp_schema() -> bytes | None:
    """The OspSystemStructure XSD that libcosim validates configurations against (embedded in libcosimc,
    extracted from the shared library); None if libcosimpy is missing or the schema is not found."""
    try:
        from libcosimpy import _internal
    except ImportError:
        return None
    folder = Path(_internal.__file__).resolve().parent / "libcosimc"
    for name in ("libcosimc.so", "cosimc.dll"):
        lib = folder / name
        if lib.is_file():
            data = lib.read_bytes()
            marker = data.find(b'targetNamespace="' + OSP_CONFIG_NAMESPACE.encode() + b'"')
            start = data.rfind(b"<xs:schema", 0, marker) if marker >= 0 else -1
            end = data.find(b"</xs:schema>", marker)
            if start >= 0 and end > start:
                return data[start:end + len(b"</xs:schema>")]
    return None


def export_osp(system_or_fmus: Any, directory: "str | os.PathLike[str]", *, step: float | None = None,
               stop_time: float | None = None, start_time: float | None = None, algorithm: str | None = None,
               parameters: ParameterOverrides | None = None) -> Path:
    """Write ``directory/OspSystemStructure.xml`` and the FMUs beside it (libcosim's configuration format).

    Arguments as for :func:`~ipoc_cosim.ssp.write.export_ssp`. Returns the XML file's path. The XML is validated
    against the OSP schema embedded in libcosimc if libcosimpy is installed (:func:`osp_schema`), else parsed back.
    """
    from lxml import etree

    system = resolve_system(system_or_fmus)
    step_, stop, start, alg = check_experiment(
        step if step is not None else system.step, stop_time if stop_time is not None else system.stop_time,
        start_time if start_time is not None else system.start_time, algorithm or system.algorithm or DEFAULT_ALGORITHM)
    spare_fmus(system, [(Path(directory) / OSP_FILE, "directory")])
    members = export_members(system, parameters)
    N = OSP_CONFIG_NAMESPACE
    root = etree.Element(f"{{{N}}}OspSystemStructure", nsmap={None: N}, version="0.1")
    if alg != "jacobi":
        root.append(etree.Comment(f" exported from a {alg} system: libcosim's fixedStep algorithm steps every "
                                  f"simulator on the previous step's values (Jacobi) "))
    etree.SubElement(root, f"{{{N}}}StartTime").text = repr(start)
    if stop is not None:
        etree.SubElement(root, f"{{{N}}}EndTime").text = repr(stop)
    etree.SubElement(root, f"{{{N}}}BaseStepSize").text = repr(step_)
    etree.SubElement(root, f"{{{N}}}Algorithm").text = "fixedStep"
    sims = etree.SubElement(root, f"{{{N}}}Simulators")
    for m in members:
        sim = etree.SubElement(sims, f"{{{N}}}Simulator", name=m.name, source=m.file_name, stepSize=repr(step_))
        if m.values:
            ivs = etree.SubElement(sim, f"{{{N}}}InitialValues")
            by_name = {v.name: v for v in m.md.modelVariables}
            for var_name, value in m.values.items():
                iv = etree.SubElement(ivs, f"{{{N}}}InitialValue", variable=var_name)
                etree.SubElement(iv, f"{{{N}}}{type_tag(by_name[var_name].type)}", value=xml_value(value))
    if system.connections:
        conns = etree.SubElement(root, f"{{{N}}}Connections")
        for c in system.connections:
            vc = etree.SubElement(conns, f"{{{N}}}VariableConnection")
            etree.SubElement(vc, f"{{{N}}}Variable", simulator=c.source_instance, name=c.source_variable)
            etree.SubElement(vc, f"{{{N}}}Variable", simulator=c.target_instance, name=c.target_variable)
    xml = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    problems = validate_osp(xml)
    if problems:
        raise SystemSpecError(f"the exported {OSP_FILE} would not be valid: " + "; ".join(problems[:5]))
    folder = Path(directory)
    for m in members:
        target = folder / m.file_name
        if not (target.is_file() and target.read_bytes() == m.data):
            atomic_write(target, lambda handle, data=m.data: handle.write(data))
    return atomic_write(folder / OSP_FILE, lambda handle: handle.write(xml))


def validate_osp(xml: bytes) -> list[str]:
    """Problems of an OspSystemStructure document against libcosim's embedded schema; [] if valid.

    Without libcosimpy only well-formedness and the root element are checked.
    """
    from lxml import etree

    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        return [f"{OSP_FILE}: not well-formed XML: {exc}"]
    if doc.tag != f"{{{OSP_CONFIG_NAMESPACE}}}OspSystemStructure":
        return [f"{OSP_FILE}: the root element is {doc.tag}, expected OspSystemStructure"]
    return validate_xml(xml, _xml_schema(), OSP_FILE)


@lru_cache(maxsize=1)
def _xml_schema() -> Any:
    from lxml import etree

    text = osp_schema()
    return None if text is None else etree.XMLSchema(etree.fromstring(text))
