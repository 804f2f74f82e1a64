"""The validator's interface inference (ipoc_cosim/fmu/interface_check.py): the interface an FMU one was handed
should have comes from its own start values; a plant's m0, m1, l, g and a controller's m0, m1, phi_max, dphi_max
have no stand-in (never the paper's): without them the inference refuses, naming the variable."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from ipoc_cosim.errors import InputError
from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.interface_check import interface_of
from ipoc_cosim.fmu.model_description import start_text
from ipoc_cosim.params import Params


def _md(interface, drop: str = ""):
    """What interface_of reads of fmpy's model description, for ``interface`` (``drop``: a start left out)."""
    variables = [SimpleNamespace(name=v.name, causality=v.causality,
                                 start=None if v.name == drop or v.start is None else start_text(v))
                 for v in interface.variables]
    return SimpleNamespace(modelName=interface.model_name, description=interface.description,
                           modelVariables=variables)


def test_the_interface_comes_from_the_declared_start_values(designs):
    plant = plant_interface(Params(m0=2.0, m1=0.4, l=0.5, g=9.7), (0.1, 0.0, -0.2, 0.0), 5e-4)
    assert interface_of(_md(plant)) == plant
    for name in ("theorem1", "theorem2", "lqr"):
        ctrl = controller_interface(designs[name])
        assert interface_of(_md(ctrl)) == ctrl, name


@pytest.mark.parametrize("kind, name", [("plant", "m0"), ("plant", "g"), ("controller", "m1"),
                                        ("controller", "phi_max"), ("controller", "dphi_max")])
def test_a_missing_parameter_is_refused_by_name(designs, kind, name):
    d = designs["theorem2"]
    iface = plant_interface(d.params, (0.0, 0.0, 0.1, 0.0), 1e-3) if kind == "plant" else controller_interface(d)
    with pytest.raises(InputError, match=rf"{kind} FMU: declares no start value of {name}, so its interface"):
        interface_of(_md(iface, drop=name))
