"""Checks of a built FMU (:func:`validate_fmu`), split by job:

- here: fmpy's validator, the archive limits, needsExecutionTool, modelIdentifier, a binary for this platform,
  the DefaultExperiment and the GUID against the content (:func:`guid_problems`);
- :mod:`.interface_check`: the interface the FMU should have (given, or inferred from its own start values) and
  the modelDescription compared with it; :mod:`.validate3`: an FMI 3.0 FMU seen by those checks;
- :mod:`.design_claims`: a controller FMU against the design JSON beside it (``PdcTheorem2.fmu`` ->
  ``PdcTheorem2.json``, as ``build`` writes it), in its modelDescription and in what an instance holds;
- :mod:`.behaviour`: what its binary computes against what its modelDescription declares (an FMU one was
  handed, without any design file; docs/security.md), on an instance opened by :mod:`ipoc_cosim.cosim.binding`;
- :mod:`.pythonfmu_resources`: a pythonfmu FMU's slave module, kernels and support module;
- :mod:`.fmutool`: fmu-manipulation-toolbox's checker (run by ``ipoc-cosim validate``).

Every check returns the problems found as one-line strings (empty list: none), as ``fmpy.validation`` does.
"""
from __future__ import annotations

import os
import re
import zipfile
from pathlib import Path
from typing import Mapping

from ..archives import ArchiveError, check_archive
from .behaviour import behaviour_problems
from .bundling import guid_of_archive
from .design_claims import baked_gains_problems
from .interface import DEFAULT_EXPERIMENT, Interface
from .interface_check import compare_with_interface, interface_of
from .platforms import fmpy_binary
from .pythonfmu_resources import pythonfmu_resource_problems
from .validate3 import description3_problems, is_fmi3, scalar_view

__all__ = ["validate_fmu", "guid_problems"]


def validate_fmu(path: "str | os.PathLike[str]", interface: Interface | None = None) -> list[str]:
    """Problems found in an FMU built here (empty list: none).

    Runs ``fmpy.validation.validate_fmu``; compares the modelDescription with ``interface`` (default: the one
    inferred by :func:`interface_of`; then the model description text and start values are taken as they are),
    checks needsExecutionTool="false", the DefaultExperiment 0-20 s / 1 ms, a binary for this platform for each
    of CoSimulation and ModelExchange, and, for a pythonfmu FMU (``resources/slavemodule.txt``), the slave module
    and class its loader looks for and the bundled kernel package and support module (named by the hash of
    their content). The declared GUID must be its content's (:func:`guid_problems`). Without ``interface`` (an
    FMU one was handed), also :func:`baked_gains_problems` (a controller FMU against the design JSON beside it)
    and :func:`behaviour_problems` (what its binary computes against what it declares; not run when its content
    is already seen to be changed); with one (the builder's own check), the start values are compared with the
    interface's instead. The archive is checked against :func:`ipoc_cosim.archives.limits` first.

    An FMI 3.0 FMU (native) gets the same checks on its scalar view (:func:`.validate3.scalar_view`), its
    instantiationToken as the GUID, and, in place of the variable-by-variable comparison, its modelDescription
    must be the one the builder writes for the interface (:func:`.validate3.description3_problems`).
    """
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu as fmpy_validate

    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    if not zipfile.is_zipfile(path):
        return [f"{path}: not an FMU (not a zip archive)"]
    try:
        with zipfile.ZipFile(path) as zf:
            check_archive(zf, str(path))  # size, entries, links: before anything is read or extracted
    except ArchiveError as exc:
        return [str(exc)]
    problems = [f"fmpy: {p}" for p in fmpy_validate(str(path))]
    try:
        md = read_model_description(str(path), validate=False)
        with zipfile.ZipFile(path) as zf:
            files = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
            names = set(zf.namelist())
            resources = {n: data for n, data in files.items() if n.startswith("resources/")}
    except Exception as exc:  # unreadable archive or XML
        return problems + [f"cannot read {path}: {exc}"]

    fmi3_description = files.get("modelDescription.xml", b"") if is_fmi3(md) else None
    if fmi3_description is not None:
        md = scalar_view(md)
    kinds = [k for k in (md.coSimulation, md.modelExchange) if k is not None]
    if not kinds:
        return problems + ["neither a co-simulation nor a model-exchange FMU"]
    for k in kinds:
        if k.needsExecutionTool:
            problems.append(f'{type(k).__name__} must have needsExecutionTool="false"')
        if k.modelIdentifier != md.modelName:
            problems.append(f"modelIdentifier {k.modelIdentifier!r} differs from modelName {md.modelName!r}")
        binary = fmpy_binary(k.modelIdentifier, 3 if is_fmi3(md) else 2)
        if binary not in names:
            problems.append(f"no binary for this platform: {binary} is missing")
    de = md.defaultExperiment
    if de is None or tuple(float(v) if v is not None else None
                           for v in (de.startTime, de.stopTime, de.stepSize)) != DEFAULT_EXPERIMENT:
        t0, t1, dt = DEFAULT_EXPERIMENT
        problems.append(f"DefaultExperiment must be start {t0:g} s, stop {t1:g} s, step {dt:g} s")

    handed = interface is None  # an FMU one was handed, not the builder's own staged check
    if interface is None:
        try:
            interface = interface_of(md)
        except ValueError as exc:
            return problems + [str(exc)]
        problems += (compare_with_interface(md, interface, starts=False) if fmi3_description is None
                     else description3_problems(fmi3_description, interface))
        problems += baked_gains_problems(path, md)
    else:
        problems += (compare_with_interface(md, interface, starts=True) if fmi3_description is None
                     else description3_problems(fmi3_description, interface))
    tampered = guid_problems(files)
    if "resources/slavemodule.txt" in names:
        tampered += pythonfmu_resource_problems(md.modelName, resources)
    problems += tampered
    if handed and md.coSimulation is not None and fmpy_binary(md.coSimulation.modelIdentifier,
                                                               3 if is_fmi3(md) else 2) in names:
        if tampered:
            problems.append("not run (its content is not what was built here, see above): the values its "
                            "binary computes were not compared with its modelDescription")
        else:
            problems += behaviour_problems(path, md)
    return problems


def guid_problems(files: Mapping[str, bytes]) -> list[str]:
    """The declared GUID must be the one its content gives (:func:`.bundling.guid_of_archive`: the builder's
    recipe, over the modelDescription and every other file of a pythonfmu FMU, or the sources of a native one):
    an edited start value, source or resource changes it. [] when it matches."""
    m = re.search(rb'\s(?:guid|instantiationToken)="([^"]*)"', files.get("modelDescription.xml", b""))
    declared = m.group(1).decode("utf-8", "replace") if m else None
    expected = guid_of_archive(files)
    if expected is None:
        return [f"the GUID {declared!r} cannot be checked: not an FMU of this project's builders (no "
                f"resources/slavemodule.txt, no sources/config.h, or no GUID)"]
    if declared != expected:
        return [f"the GUID {declared} does not match the FMU's content (its content gives {expected}): "
                f"modelDescription.xml, a resource or a source was changed after the build"]
    return []
