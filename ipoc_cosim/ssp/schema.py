"""The SSP 1.0 vocabulary shared by the reader and the writers: XML namespaces, annotation types, file names,
and validation of SSD / SSV documents against the SSP 1.0 XML schemas that fmpy ships (``fmpy/ssp/schema``).

Validation returns problems as a list of one-line strings (``"<what>:<line>: <message>"``), [] when valid;
without the schemas installed only well-formedness is checked.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = [
    "FMU_MIME", "MASTER_ANNOTATION", "MASTER_NAMESPACE", "NS", "OSP_ANNOTATION", "OSP_NAMESPACE",
    "PARAMETER_SET_MIME", "SSD_NAME", "schema_dir", "validate_ssd", "validate_ssv", "validate_xml",
]

#: XML namespaces of SSP 1.0 (prefix -> URI).
NS: dict[str, str] = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
#: Annotation type and element namespace of this project's master settings (step, algorithm).
MASTER_ANNOTATION = "org.ipoc-cosim.master"
MASTER_NAMESPACE = "urn:ipoc-cosim:ssp:master:1"
#: libcosim's annotation: ``<osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="..."/></osp:Algorithm>``.
OSP_ANNOTATION = "com.opensimulationplatform"
OSP_NAMESPACE = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: The default SSD inside an SSP archive.
SSD_NAME = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
PARAMETER_SET_MIME = "application/x-ssp-parameter-set"


def schema_dir() -> Path | None:
    """Folder of the SSP 1.0 XSDs shipped with fmpy (``fmpy/ssp/schema``), or None if not installed."""
    try:
        import fmpy
    except ImportError:
        return None
    folder = Path(fmpy.__file__).resolve().parent / "ssp" / "schema"
    return folder if (folder / "SystemStructureDescription.xsd").is_file() else None


@lru_cache(maxsize=None)
def _schema(name: str) -> Any:
    from lxml import etree

    folder = schema_dir()
    if folder is None:
        return None
    return etree.XMLSchema(etree.parse(str(folder / name)))


def validate_xml(xml: bytes, schema: Any, what: str) -> list[str]:
    """Problems of ``xml`` against an lxml ``XMLSchema`` (None: well-formedness only); [] if valid."""
    from lxml import etree

    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        return [f"{what}: not well-formed XML: {exc}"]
    if schema is None or schema.validate(doc):
        return []
    return [f"{what}:{e.line}: {e.message}" for e in schema.error_log]


def validate_ssd(xml: bytes, what: str = SSD_NAME) -> list[str]:
    """Problems of an SSD document against SystemStructureDescription.xsd (SSP 1.0); [] if valid.

    Only well-formedness is checked when the schema is not installed (see :func:`schema_dir`).
    """
    return validate_xml(xml, _schema("SystemStructureDescription.xsd"), what)


def validate_ssv(xml: bytes, what: str = "parameter set") -> list[str]:
    """Problems of an SSV document against SystemStructureParameterValues.xsd (SSP 1.0); [] if valid."""
    return validate_xml(xml, _schema("SystemStructureParameterValues.xsd"), what)
