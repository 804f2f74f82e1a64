"""FMI cross-check artefacts for the built FMUs, as the FMI cross-check and the Reference-FMUs ship them.

For an FMU with model name ``<Model>`` the build writes beside it

* ``<Model>_ref.opt``: ``StartTime``, ``StopTime``, ``StepSize`` (the communication step) and ``RelTol``;
* ``<Model>_in.csv`` (FMUs with inputs): time and every input, one row per communication point;
* ``<Model>_ref.csv``: time and every output, the expected result of that experiment.

CSV files follow the cross-check format: first column ``time``, quoted headers, comma separated, ``%.17g``;
Booleans as 0/1. The references are computed by the design core (:mod:`ipoc_cosim.plant`,
:mod:`ipoc_cosim.pdc`), not by running the FMU.

Experiments (0–5 s at the FMUs' default step of 1 ms; the files stay below the cross-check's 1 MB limit):

* **IpocPlant**: the force profile :func:`force_profile` as ``u``, the FMU's start values (its parameters and
  x0, as built); ``x`` at t_k from RK4 sub-steps (as the FMU does) with u held at u(t_{k-1}).
* **Pdc...** (a controller): the inputs are the design's own closed loop from its x0 (else the plant FMU's)
  (sampled-data reference, Gauss–Seidel, 1 ms); the reference holds u = PDC law, V = x^T Q x, in_box and in_region.

Sampling convention (that of fmpy's ``simulate_fmu`` and of the cross-check tools built on it): inputs are
set at t_k and held over [t_k, t_{k+1}]; the row at t_{k+1} holds the outputs read right after that step.
The row at t_0 holds the outputs after initialization with the inputs at t_0. For the plant this is the
state at t_{k+1}; for a direct-feedthrough controller it means ``u(t_{k+1}) = pdc(x(t_k))`` (and
``u(t_0) = pdc(x(t_0))``).
"""
from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cosim.recorder import read_csv, write_csv
from ..design import Design
from ..errors import InputError
from ..params import Params
from .interface import controller_model_name

__all__ = ["CrossCheck", "DEFAULT_STOP", "DEFAULT_STEP", "force_profile", "plant_case", "controller_case",
           "write_crosscheck", "read_crosscheck", "files_of"]

DEFAULT_STOP = 5.0      # s
DEFAULT_STEP = 1e-3     # s, the FMUs' DefaultExperiment step
REL_TOL = 1e-6          # RelTol written to the .opt file (the FMUs step with fixed-step RK4; informational)


@dataclass(frozen=True)
class CrossCheck:
    """One FMU's cross-check experiment.

    inputs: structured float64 array ("time", input names...), shape (N+1,), or None for an FMU without inputs;
    reference: structured float64 array ("time", output names...), shape (N+1,).
    start_time, stop_time, step [s]; rel_tol: RelTol of the .opt file.
    """

    model_name: str
    start_time: float
    stop_time: float
    step: float
    rel_tol: float
    inputs: np.ndarray | None
    reference: np.ndarray

    def options_text(self) -> str:
        """The ``<Model>_ref.opt`` content."""
        return (f"StartTime, {self.start_time!r}\nStopTime, {self.stop_time!r}\n"
                f"StepSize, {self.step!r}\nRelTol, {self.rel_tol!r}\n")

    def write(self, folder: "str | os.PathLike[str]") -> dict[str, Path]:
        """Write the files into ``folder`` (atomically): {"opt": ..., "ref": ..., "in": ...}."""
        from ..atomic import atomic_write_text

        folder = Path(folder)
        names = files_of(folder, self.model_name)
        out = {"opt": atomic_write_text(names["opt"], self.options_text()),
               "ref": write_csv(names["ref"], self.reference)}
        if self.inputs is not None:
            out["in"] = write_csv(names["in"], self.inputs)
        return out


def files_of(folder: "str | os.PathLike[str]", model_name: str) -> dict[str, Path]:
    """The three artefact paths of ``model_name`` in ``folder``: keys "opt", "ref", "in"."""
    folder = Path(folder)
    return {"opt": folder / f"{model_name}_ref.opt", "ref": folder / f"{model_name}_ref.csv",
            "in": folder / f"{model_name}_in.csv"}


def _grid(start: float, stop: float, step: float) -> np.ndarray:
    n = round((stop - start) / step)
    if n < 1 or abs(n * step - (stop - start)) > 1e-9 * max(1.0, stop - start):
        raise InputError(f"step {step!r} s does not divide [{start!r}, {stop!r}] s")
    return start + step * np.arange(n + 1)


def _table(t: np.ndarray, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    data = np.empty(t.shape[0], dtype=[("time", np.float64)] + [(n, np.float64) for n in columns])
    data["time"] = t
    for name, values in columns.items():
        data[name] = values
    return data


def force_profile(t: np.ndarray) -> np.ndarray:
    """The plant's test force (N) at times t (s), shape of t: two sines, 4 N at 0.5 Hz and 1.5 N at 1.7 Hz."""
    t = np.asarray(t, dtype=float)
    return 4.0 * np.sin(2.0 * math.pi * 0.5 * t) + 1.5 * np.sin(2.0 * math.pi * 1.7 * t + 0.3)


def plant_case(params: Params, x0: Iterable[float], h_max: float = 1e-3, *,
               model_name: str = "IpocPlant", start_time: float = 0.0, stop_time: float = DEFAULT_STOP,
               step: float = DEFAULT_STEP) -> CrossCheck:
    """The plant FMU's experiment: u = :func:`force_profile`; states by RK4 with the FMU's sub-stepping.

    params, x0 and h_max [s] must be the FMU's start values.
    """
    from ..plant import rk4_step_scalar, substeps

    p = params
    state = tuple(float(v) for v in x0)
    if len(state) != 4:
        raise InputError(f"x0 needs 4 entries, got {len(state)}")
    t = _grid(start_time, stop_time, step)
    u = force_profile(t)
    x = np.empty((t.shape[0], 4))
    x[0] = state
    n_sub = substeps(step, h_max)
    for k in range(t.shape[0] - 1):
        state = rk4_step_scalar(p.m0, p.m1, p.l, p.g, state, float(u[k]), step, n_sub)
        x[k + 1] = state
    names = ("x_d", "dx_d", "phi", "dphi")
    return CrossCheck(model_name, start_time, stop_time, step, REL_TOL, _table(t, {"u": u}),
                      _table(t, {n: x[:, i] for i, n in enumerate(names)}))


def controller_case(design: Design, model_name: str | None = None, *, x0: Iterable[float], start_time: float = 0.0,
                    stop_time: float = DEFAULT_STOP, step: float = DEFAULT_STEP) -> CrossCheck:
    """A controller FMU's experiment: its design's closed loop from design.x0 (else from ``x0``, the plant FMU's)
    as inputs; reference u, V, in_box, in_region (of the PDC law and x^T Q x, or of the fuzzy law and
    x^T Z(phi)^-1 x)."""
    from ..pdc import lyapunov_scalar, pdc_scalar
    from ..reference import sampled

    t = _grid(start_time, stop_time, step)
    x0 = design.x0 if len(design.x0) == 4 else tuple(float(v) for v in x0)
    traj = sampled(design.params, design, x0, stop_time - start_time, step, semantics="gauss-seidel")
    x = traj.x
    if not np.all(np.isfinite(x)):
        raise InputError(f"design {design.name!r}: its closed loop diverges within {stop_time - start_time:g} s; "
                         f"no cross-check input trajectory")
    # outputs at t_{k+1} are computed from the inputs held over [t_k, t_{k+1}]; at t_0 from x(t_0)
    held = np.vstack([x[:1], x[:-1]])
    K, bounds, Q = design.K.tolist(), design.bounds.tolist(), design.Q.tolist()
    m0, m1 = design.params.m0, design.params.m1
    phi_max, dphi_max = design.box.phi_max, design.box.dphi_max
    if design.law == "fuzzy-lyapunov":  # u and V of the fuzzy law, the kernel its controller FMU carries
        from ..fuzzy_lyapunov import fuzzy_law_scalar

        G, Za, Zb = design.G.tolist(), design.Z.tolist(), design.Zb.tolist()
        uv = np.array([fuzzy_law_scalar(G, Za, Zb, bounds, m0, m1, *map(float, s))[:2] for s in held])
        u, v = uv[:, 0], uv[:, 1]
    else:
        u = np.array([pdc_scalar(K, bounds, m0, m1, *map(float, s))[0] for s in held])
        v = np.array([lyapunov_scalar(Q, tuple(map(float, s))) for s in held])
    box = (np.abs(held[:, 2]) <= phi_max) & (np.abs(held[:, 3]) <= dphi_max)
    cs = design.certified_set()
    in_region = box & (v <= (cs.c if cs is not None else 0.0))
    names = ("x_d", "dx_d", "phi", "dphi")
    return CrossCheck(model_name or controller_model_name(design), start_time, stop_time, step, REL_TOL,
                      _table(t, {n: x[:, i] for i, n in enumerate(names)}),
                      _table(t, {"u": u, "V": v, "in_box": box.astype(float), "in_region": in_region.astype(float)}))


def write_crosscheck(fmus: Mapping[str, "str | os.PathLike[str]"], designs: Mapping[str, Design], *,
                     params: Params, x0: Iterable[float], h_max: float = 1e-3) -> dict[str, dict[str, Path]]:
    """Write every FMU's artefacts beside it. ``fmus`` as returned by :func:`ipoc_cosim.fmu.build.build_all`
    ("plant" and the design keys); the plant's params/x0/h_max are its start values (x0 also starts the closed
    loop of a design without its own). Returns key -> files."""
    x0 = tuple(float(v) for v in x0)
    out: dict[str, dict[str, Path]] = {}
    for key, fmu in fmus.items():
        fmu = Path(fmu)
        if key == "plant":
            case = plant_case(params, x0, h_max, model_name=fmu.stem)
        else:
            case = controller_case(designs[key], fmu.stem, x0=x0)
        out[key] = case.write(fmu.parent)
    return out


def read_crosscheck(folder: "str | os.PathLike[str]", model_name: str) -> tuple[dict[str, float], np.ndarray | None,
                                                                              np.ndarray]:
    """(options from ``_ref.opt``, inputs or None, reference) of ``model_name`` in ``folder``."""
    names = files_of(folder, model_name)
    options: dict[str, float] = {}
    for line in names["opt"].read_text(encoding="utf-8").splitlines():
        key, sep, value = line.partition(",")
        if sep:
            options[key.strip()] = float(value)
    missing = [k for k in ("StartTime", "StopTime", "StepSize", "RelTol") if k not in options]
    if missing:
        raise InputError(f"{names['opt']}: missing {', '.join(missing)}")
    inputs = read_csv(names["in"]) if names["in"].is_file() else None
    return options, inputs, read_csv(names["ref"])
