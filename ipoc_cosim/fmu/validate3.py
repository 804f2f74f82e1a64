"""What :mod:`.validate` needs to check an FMI 3.0 FMU of this project with its FMI 2.0 checks.

- :func:`scalar_view`: fmpy's FMI 3.0 model description seen as the interface table's scalars (the arrays K, s_min,
  s_max, Q split into ``K[r,c]``... with their start values and value references, ``time`` left out), so that
  :func:`.interface_check.interface_of`, the baked-gains and the behaviour checks read it as they read an FMI 2.0
  one;
- :func:`description3_problems`: the modelDescription must be, byte for byte, the one the builder writes for the
  interface (:func:`.model_description3.model_description3_xml`) with the declared token, generation tool and
  default experiment;
- the instance those checks run is :mod:`ipoc_cosim.cosim.binding`'s, for FMI 3.0 as for FMI 2.0
  (:class:`.behaviour.Probe` reads an array element through its array).
"""
from __future__ import annotations

import re
from itertools import product
from types import SimpleNamespace
from typing import Any

from .interface import Interface
from .model_description3 import TIME_NAME, model_description3_xml

__all__ = ["scalar_view", "description3_problems", "is_fmi3"]

_TYPE2 = {"Float64": "Real", "Boolean": "Boolean", "String": "String"}


def is_fmi3(md: Any) -> bool:
    return str(getattr(md, "fmiVersion", "")) == "3.0"


def _scalar(v: Any, name: str, vr: int, start: Any) -> SimpleNamespace:
    return SimpleNamespace(name=name, valueReference=vr, start=start, type=_TYPE2.get(v.type, v.type),
                           causality=v.causality, variability=v.variability, initial=v.initial, unit=v.unit,
                           description=v.description, derivative=v.derivative, declaredType=None,
                           dimensions=[])


def scalar_view(md: Any) -> Any:
    """``md`` (fmpy's FMI 3.0 ModelDescription) as a namespace whose ``modelVariables`` are the scalars."""
    out = []
    for v in md.modelVariables:
        if v.name == TIME_NAME and v.causality == "independent":
            continue
        if not v.dimensions:
            out.append(_scalar(v, v.name, v.valueReference, v.start))
            continue
        dims = [int(d.start) for d in v.dimensions]
        starts = str(v.start).split() if v.start is not None else []
        for k, idx in enumerate(product(*(range(1, d + 1) for d in dims))):
            start = starts[k] if k < len(starts) else None
            out.append(_scalar(v, f"{v.name}[{','.join(map(str, idx))}]", v.valueReference + k, start))
    import attrs  # fmpy's ModelDescription is an attrs class with slots: a namespace of its fields

    view = SimpleNamespace(**{name: getattr(md, name) for name in attrs.fields_dict(type(md))})
    view.modelVariables = out
    view.fmi3_description = md  # the arrays, for an instance (behaviour.Probe)
    return view


def description3_problems(description: bytes, interface: Interface) -> list[str]:
    """[] if ``description`` (modelDescription.xml bytes) is what the builder writes for ``interface``."""
    text = description.decode("utf-8", "replace")

    def attr(name: str) -> str | None:
        m = re.search(rf'\s{name}="([^"]*)"', text)
        return m.group(1) if m else None

    token, tool = attr("instantiationToken"), attr("generationTool")
    de = re.search(r'<DefaultExperiment startTime="([^"]*)" stopTime="([^"]*)" stepSize="([^"]*)"', text)
    if token is None or tool is None or de is None:
        return ["the FMI 3.0 modelDescription lacks instantiationToken, generationTool or DefaultExperiment"]
    from .native import LOG_CATEGORIES

    want = model_description3_xml(interface, token=token, generation_tool=tool.replace("&amp;", "&"),
                                  default_experiment=tuple(float(x) for x in de.groups()),  # type: ignore[arg-type]
                                  log_categories=LOG_CATEGORIES)
    if want == description:
        return []
    got_lines, want_lines = description.splitlines(), want.splitlines()
    k = next((i for i, (a, b) in enumerate(zip(got_lines, want_lines)) if a != b), min(len(got_lines),
                                                                                          len(want_lines)))
    line = got_lines[k].decode("utf-8", "replace").strip()[:160] if k < len(got_lines) else "(end)"
    return [f"the FMI 3.0 modelDescription differs from the one its interface gives, from line {k + 1}: {line}"]
