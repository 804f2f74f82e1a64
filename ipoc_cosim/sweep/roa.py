"""Region-of-attraction areas of a dense (phi0, dphi0) map: how conservative each certificate is.

For a grid sweep over phi0 and dphi0 (every other axis one value: x_d0 = dx_d0 = 0 and the design's plant
parameters), each grid point stands for a cell of area d_phi * d_dphi (rad^2/s, the grid spacings). Per
controller:

* converged area = (stabilised points) * cell area: the map's estimate of the slice x_d = dx_d = 0 of
  the region of attraction (within the grid's window);
* certified area = pi * c* / sqrt(det Q[2:4, 2:4]): the area of the slice of the certified set
  {x^T Q x <= c*} (:func:`ipoc_cosim.sweep.region.certified_region`), an ellipse;
* ratio = converged area / certified area, kept in the file for old readers but no longer printed: it is not a
  property of the method (it grows with the window, a slow certified design scores badly by the final-state
  test, a design without an objective has an arbitrary certified area); the honest measure is
  :mod:`ipoc_cosim.sweep.conservatism` (fill, convergence into the certified set, a widened window).

``covers`` says whether the grid window holds the whole certified slice (otherwise the certified area is
still exact but the converged area counts only what the window shows).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..atomic import atomic_write_text
from ..design import Design
from ..errors import InputError
from .region import certified_region
from .spec import AXES, SweepSpec

__all__ = ["ROA_FILE", "ROA_SIZE", "RoaArea", "read_roa", "roa_areas", "roa_axes", "roa_lines", "write_roa"]

ROA_FILE = "sweep_roa.json"
#: Grid points per axis of the ``--roa`` preset (100 x 100 = 10,000 points per design).
ROA_SIZE = 100


@dataclass(frozen=True)
class RoaArea:
    """One controller's areas (rad^2/s); certified_* are None without a certificate (LQR)."""

    controller: str
    points: int
    stabilised: int
    cell_area: float
    converged_area: float
    certified_area: float | None
    ratio: float | None
    inside: int | None
    inside_stabilised: int | None
    covers: bool | None
    certified: bool | None
    ellipsoid_inside: int | None = None  # starts in the design ellipsoid {x'Qx <= 1} (designs with an x0)
    ellipsoid_stabilised: int | None = None


def roa_axes(designs: Mapping[str, Design], size: int = ROA_SIZE) -> dict[str, str]:
    """The ``--roa`` preset's (phi0, dphi0) axes: |phi0| <= 1.5 rad and |dphi0| <= 2 * the largest box
    dphi_max, ``size`` values each (the modelling box and the certified slices lie inside)."""
    if isinstance(size, bool) or not isinstance(size, int) or size < 2:
        raise InputError(f"--roa-size must be an integer >= 2, got {size!r}")
    d = 2.0 * max(float(x.box.dphi_max) for x in designs.values())
    return {"phi0": f"-1.5:1.5:{size}", "dphi0": f"{-d!r}:{d!r}:{size}"}


def roa_areas(spec: SweepSpec, designs: Mapping[str, Design], rows: Sequence[Mapping[str, Any]]) -> list[RoaArea]:
    """The areas per controller (see the module docstring). Raises ValueError unless ``spec`` is a grid
    over phi0 and dphi0 (>= 2 values each) with x_d0 = dx_d0 = 0 and one value for m0, m1, l."""
    if not spec.grid:
        raise InputError("--roa needs a grid, not --random")
    phi = np.asarray(spec.axes["phi0"].values)
    dphi = np.asarray(spec.axes["dphi0"].values)
    if len(phi) < 2 or len(dphi) < 2:
        raise InputError("--roa needs at least 2 values of phi0 and of dphi0")
    for a in AXES[2:]:
        if len(spec.axes[a].values) != 1:
            raise InputError(f"--roa maps (phi0, dphi0): --{a.replace('_', '-')} must be a single value")
    if spec.axes["x_d0"].values[0] != 0.0 or spec.axes["dx_d0"].values[0] != 0.0:
        raise InputError("--roa maps the slice x_d0 = dx_d0 = 0 (where the certified set is drawn)")
    spacing = [np.diff(v) for v in (phi, dphi)]
    if any(not np.allclose(s, s[0], rtol=1e-9, atol=0) for s in spacing):
        raise InputError("--roa needs evenly spaced phi0 and dphi0 values ('LO:HI:N')")
    cell = float(spacing[0][0] * spacing[1][0])
    out = []
    for name, design in designs.items():
        mine = [r for r in rows if r["controller"] == name]
        stab = sum(bool(r["stabilised"]) for r in mine)
        region = certified_region(design)
        if region is None:
            out.append(RoaArea(name, len(mine), stab, cell, stab * cell, None, None, None, None, None, None))
            continue
        qs = 0.5 * (design.Q[2:4, 2:4] + design.Q[2:4, 2:4].T)
        cert = math.pi * region.c / math.sqrt(float(np.linalg.det(qs)))
        inside = [r for r in mine if r["V0"] <= region.c]
        covers = bool(region.slice_phi <= max(abs(phi[0]), abs(phi[-1])) and
                      region.slice_dphi <= max(abs(dphi[0]), abs(dphi[-1])))
        ellipsoid = [r for r in mine if r["V0"] <= 1.0] if design.x0 else None
        out.append(RoaArea(name, len(mine), stab, cell, stab * cell, cert, stab * cell / cert, len(inside),
                           sum(bool(r["stabilised"]) for r in inside), covers, region.certified,
                           None if ellipsoid is None else len(ellipsoid),
                           None if ellipsoid is None else sum(bool(r["stabilised"]) for r in ellipsoid)))
    return out


def roa_lines(areas: Sequence[RoaArea]) -> list[str]:
    """One line per controller for the summary."""
    lines = []
    for a in areas:
        head = f"  {a.controller:10s} RoA map: {a.stabilised} of {a.points} stabilised, area {a.converged_area:.4g} rad^2/s"
        if a.certified_area is None:
            lines.append(head + " (no certificate)")
            continue
        note = "" if a.covers else "; the grid does not cover the certified slice"
        note += "" if a.certified else "; printed T-S model: not a certificate"
        lines.append(f"{head}; certified slice {a.certified_area:.4g} rad^2/s "
                     f"({a.inside_stabilised}/{a.inside} certified starts stabilised{note})")
        if a.ellipsoid_inside is not None:
            lines.append(f"  {'':10s} design ellipsoid x'Qx <= 1 (not a certificate outside the box): "
                         f"{a.ellipsoid_stabilised}/{a.ellipsoid_inside} starts inside stabilised")
    return lines


def write_roa(path: "str | Path", areas: Sequence[RoaArea], spec: SweepSpec,
              conservatism: Sequence[Mapping[str, Any]] = ()) -> Path:
    """Write the areas (and the conservatism records of :mod:`.conservatism`) as JSON (atomically)."""
    doc = {"grid": {a: spec.axes[a].to_dict() for a in ("phi0", "dphi0")},
           "controllers": {a.controller: asdict(a) for a in areas},
           "conservatism": {r["controller"]: dict(r) for r in conservatism}}
    return atomic_write_text(Path(path), json.dumps(doc, indent=1) + "\n")


def read_roa(path: "str | Path") -> list[RoaArea]:
    """The areas :func:`write_roa` wrote, in its order. Raises InputError (one line) for another file."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        return [RoaArea(**entry) for entry in doc["controllers"].values()]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{path} is not a RoA file written by sweep --roa: {exc}") from None
