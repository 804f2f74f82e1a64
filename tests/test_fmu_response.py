"""The closed-loop response figure inside a controller FMU (ipoc_cosim/fmu/response.py): the run it draws is the
project's reference ODE (reference.sampled) of the plant and x0 it is given (the paper's here, and another) under
the design itself, bit for bit, though rebuilt from the interface's start values alone; the caption names that
case; the SVG is the same bytes twice and draws that run; a plant interface has no figure."""
from __future__ import annotations

import re

import numpy as np
import pytest

from ipoc_cosim.fmu.interface import controller_interface, plant_interface
from ipoc_cosim.fmu.response import RESPONSE_T_END, FigureCase, response, response_svg
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import Params
from ipoc_cosim.reference import sampled

CASE = FigureCase(PAPER.params, PAPER.x0, "paper's")


@pytest.mark.parametrize("name", ["theorem1", "theorem2", "lqr"])
def test_response_is_the_reference_of_the_design(designs, name):
    d = designs[name]
    traj = response(controller_interface(d), CASE)
    ref = sampled(d.params, d, PAPER.x0, RESPONSE_T_END, h=1e-3)
    assert traj is not None and traj.x.shape == (10001, 4)
    assert np.array_equal(traj.t, ref.t) and np.array_equal(traj.x, ref.x) and np.array_equal(traj.u, ref.u)
    assert traj.x[0].tolist() == list(PAPER.x0)
    assert np.all(np.abs(traj.x[-1]) < 1e-2)  # the paper's designs settle within 10 s


def test_the_figure_runs_the_case_it_is_given(designs):
    """Another plant (l, g; the masses stay the controller's) and x0: the reference run of that case, and the
    caption says so with its numbers (x0 entries that are multiples of pi as the number syntax writes them)."""
    d = designs["theorem2"]
    case = FigureCase(Params(m0=d.params.m0, m1=d.params.m1, l=0.5, g=9.7), (0.1, 0.0, -np.pi / 12, 0.0))
    traj = response(controller_interface(d), case, t_end=1.0)
    ref = sampled(case.params, d, case.x0, 1.0, h=1e-3)
    assert np.array_equal(traj.x, ref.x) and np.array_equal(traj.u, ref.u)
    assert not np.array_equal(traj.x, response(controller_interface(d), CASE, t_end=1.0).x)
    assert case.caption().startswith("The plant (l = 0.5 m, g = 9.7 m/s^2, the design's masses) under this "
                                     "controller's law from x0 = (0.1, 0, -pi/12, 0), ")
    assert CASE.caption().startswith("The paper's plant (l = 0.3 m, g = 9.81 m/s^2, the design's masses) under "
                                     "this controller's law from the paper's x0 = (0, 0, pi/6, 0), ")


def test_a_plant_has_no_response(designs):
    assert response(plant_interface(designs["theorem2"].params, PAPER.x0, 1e-3), CASE) is None


def test_svg_is_reproducible_and_draws_the_run(designs):
    traj = response(controller_interface(designs["theorem2"]), CASE)
    svg = response_svg(traj, "PdcTheorem2")
    assert svg == response_svg(traj, "PdcTheorem2")
    text = svg.decode()
    assert "<svg" in text and "Date" not in text and "PdcTheorem2" in text
    # five curves (x_d, dx_d, phi, dphi, u: the clipped paths of more than two points; grid lines have two),
    # each over the whole 10 s
    paths = [np.array(re.findall(r"[ML] ([-\d.]+) ([-\d.]+)", p), dtype=float)
             for p in re.findall(r'<path d="([^"]*)"\s*clip-path', text)]
    curves = [c for c in paths if len(c) > 2]
    assert len(curves) == 5 and all(len(c) > 20 for c in curves)
    assert len({(c[0, 0], c[-1, 0]) for c in curves}) == 1
    # the four states share one axis, y_pixel = a + b * value: a from x_d(0) = 0, b from the highest state
    # value; then every curve's lowest and highest pixel are its run's extremes (to half a pixel)
    states = traj.x[::10]
    a = curves[0][0, 1]
    top = int(np.argmax(states.max(axis=0)))
    b = (curves[top][:, 1].min() - a) / states[:, top].max()
    assert b < 0  # SVG's y grows downwards
    for j in range(4):
        assert curves[j][:, 1].min() == pytest.approx(a + b * states[:, j].max(), abs=0.5), j
        assert curves[j][:, 1].max() == pytest.approx(a + b * states[:, j].min(), abs=0.5), j
    # another run draws other bytes
    other = type(traj)(traj.t, traj.x * 0.5, traj.u)
    assert response_svg(other, "PdcTheorem2") != svg
