import math

import pytest

from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Box, Params, Preset, initial_state


def test_paper_preset_uses_earth_gravity():
    assert PAPER.params == Params(1.5, 0.3, 0.3, 9.81)
    assert PAPER.box == Box(math.pi / 3, 6.0)
    assert PAPER.x0 == (0.0, 0.0, math.pi / 6, 0.0)


@pytest.mark.parametrize("field, value", [("m0", 0.0), ("m1", -1.0), ("l", 0.0), ("g", -9.81),
                                          ("g", math.nan), ("m0", math.inf)])
def test_bad_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Params(**{**PAPER.params.as_dict(), field: value})


@pytest.mark.parametrize("kw", [{"phi_max": math.pi / 2}, {"phi_max": 2.0}, {"phi_max": 0.0}, {"dphi_max": 0.0},
                                {"dphi_max": math.nan}])
def test_bad_box(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        Box(**{**PAPER.box.as_dict(), **kw})


def test_x0_outside_box_or_wrong_shape():
    with pytest.raises(ValueError, match="modelling box"):
        Preset(PAPER.params, PAPER.box, x0=(0, 0, 1.2, 0))
    with pytest.raises(ValueError, match="4 entries"):
        initial_state([0, 0, 0], PAPER.box)
    with pytest.raises(ValueError, match="x0.dphi"):
        initial_state([0, 0, 0, math.nan], PAPER.box)
