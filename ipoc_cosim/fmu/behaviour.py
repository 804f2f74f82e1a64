"""What an FMU's code computes, against what its modelDescription declares: a fresh instance opened through
:mod:`ipoc_cosim.cosim.binding` (the master's :class:`~ipoc_cosim.cosim.binding.Slave`, FMI 2.0 or 3.0), set up
at t = 0 and in initialization mode (:func:`probe`); :func:`instantiated_values` reads what it carries,
:func:`behaviour_problems` compares a controller's u and V, or the plant's next state, with the project's kernels
(:mod:`ipoc_cosim.pdc`, :mod:`ipoc_cosim.plant`) on the declared values. This runs the FMU's code, as
``simulate`` would (docs/security.md).
"""
from __future__ import annotations

import os
import sys
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from ..cosim.binding import Slave, open_fmu
from ..errors import RunError
from .interface import DEFAULT_EXPERIMENT, STATE_NAMES
from .interface_check import fuzzy_gains, gain_names, pdc_gains, starts_of
from .platforms import fmpy_binary
from .validate3 import is_fmi3

__all__ = ["PLANT_PROBE", "PROBE_RTOL", "PROBE_STATES", "Probe", "behaviour_problems", "has_binary",
           "instantiated_values", "probe"]

#: States (x_d m, dx_d m/s, phi and dphi as fractions of the box) at which :func:`behaviour_problems` compares
#: a controller's u with the PDC law of its declared gains: spread over the box so every rule weighs in.
PROBE_STATES = ((0.1, -0.2, 0.5, -0.3), (-0.4, 0.3, -0.7, 0.6), (0.0, 0.0, 0.9, 0.9), (0.2, 0.5, -0.95, -0.8),
                 (-0.3, -0.1, 0.2, 0.95), (0.5, -0.5, -0.3, -0.1), (0.05, 0.1, 0.0, 0.0))
PROBE_RTOL = 1e-9  # the same formula in double precision: agreement to rounding, far below any gain's digit
PLANT_PROBE = (1e-3, 3.0)  # the plant's probe: one step h (s) with the force u (N)


def has_binary(path: "str | os.PathLike[str]", md: Any) -> bool:
    """The co-simulation FMU at ``path`` (fmpy's model description ``md``) carries a binary for this platform."""
    with zipfile.ZipFile(path) as zf:
        return fmpy_binary(md.coSimulation.modelIdentifier, 3 if is_fmi3(md) else 2) in zf.namelist()


class Probe:
    """An instantiated FMU read and written by the value references of fmpy's model description ``md`` (for
    FMI 3.0 its :func:`.validate3.scalar_view`: an element of an array is read through its array)."""

    def __init__(self, slave: Slave, md: Any) -> None:
        self.slave = slave
        self._element: dict[int, tuple[int, int, int]] = {}  # FMI 3.0 element vr -> (array vr, offset, size)
        for v in getattr(md, "fmi3_description", md).modelVariables if is_fmi3(md) else ():
            size = 1
            for d in v.dimensions:
                size *= int(d.start)
            if size > 1:
                self._element.update({v.valueReference + k: (v.valueReference, k, size) for k in range(size)})

    def get(self, vrs: Sequence[int]) -> list[float]:
        """The Real values of ``vrs``."""
        out = []
        for vr in vrs:
            head, k, size = self._element.get(vr, (vr, 0, 1))
            out.append(self.slave.get_float64_array(head, size)[k] if size > 1 else self.slave.get_reals([vr])[0])
        return out

    def set(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """Set scalar Real variables (the states of a controller, the plant's u)."""
        self.slave.set_reals(list(vrs), [float(v) for v in values])


@contextmanager
def probe(path: "str | os.PathLike[str]", md: Any) -> Iterator[Probe]:
    """A fresh instance of the co-simulation FMU at ``path`` (extracted into a private folder, removed after),
    set up at t = 0 and in initialization mode; freed (and sys.path restored: pythonfmu's loader puts the
    FMU's resources/ on it) at the end. Raises on any loading or FMI failure, with the FMU's last error message."""
    archive = open_fmu(Path(path), Path(path).name)
    slave = Slave("validate", archive)
    path_before = list(sys.path)
    try:
        try:
            slave.instantiate()
            slave.setup_experiment(0.0, DEFAULT_EXPERIMENT[1])
            slave.enter_initialization_mode()
            yield Probe(slave, md)
        except Exception as exc:
            if slave.log:  # the FMU's own reason
                raise RunError(f"{exc}: {slave.failure_message()}") from exc
            raise
        finally:
            slave.close()
    finally:
        sys.path[:] = path_before
        archive.remove()


def behaviour_problems(path: "str | os.PathLike[str]", md: Any) -> list[str]:
    """What the FMU's binary computes against what its modelDescription declares, without any design file
    (both backends): a controller's u at :data:`PROBE_STATES` must be the PDC law (:func:`ipoc_cosim.pdc.pdc_scalar`)
    of its declared K, s_min/s_max, m0 and m1, and V = x'Qx of its declared Q; the plant's state after one step
    of 1 ms with u = 3 N from its declared start state must be RK4 (:func:`ipoc_cosim.plant.rk4_step_scalar`) with
    its declared m0, m1, l, g and h_max. One line per disagreement (the first state where it shows); [] when
    they agree or the FMU is neither (the interface comparison reports that). This runs the FMU's code, as
    ``simulate`` would (docs/security.md)."""
    start = starts_of(md)
    by_name = {v.name: v for v in md.modelVariables}
    u = by_name.get("u")
    if u is None:
        return []
    try:
        if u.causality == "output":
            declared = {n: float(start[n]) for n in gain_names(start) + ["m0", "m1", "phi_max", "dphi_max"]}
        else:
            names = ("m0", "m1", "l", "g", "h_max") + tuple(f"{s}0" for s in STATE_NAMES)
            declared = {n: float(start[n]) for n in names}
    except (KeyError, TypeError, ValueError):
        return []  # incomplete or non-numeric start values: compare_with_interface reports them
    vr = {v.name: v.valueReference for v in md.modelVariables}
    try:
        with probe(path, md) as fmu:
            fmu.slave.exit_initialization_mode()
            if u.causality == "output":
                return _controller_behaviour(fmu, vr, declared)
            return _plant_behaviour(fmu, vr, declared)
    except Exception as exc:  # noqa: BLE001 — any loading or FMI failure is reported, never raised
        return [f"cannot run the FMU to compare what it computes with its modelDescription: "
                f"{str(exc).strip() or type(exc).__name__}"]


def _close(got: float, want: float) -> bool:
    return abs(got - want) <= PROBE_RTOL * max(1.0, abs(want))


def _controller_behaviour(fmu: Probe, vr: Mapping[str, int], d: Mapping[str, float]) -> list[str]:
    from ..fuzzy_lyapunov import fuzzy_law_scalar
    from ..pdc import pdc_scalar

    fuzzy = "G[1,1]" in d
    if fuzzy:
        G, bounds, Za, Zb = fuzzy_gains(d)
    else:
        K, bounds, Q = pdc_gains(d)
    inputs = [vr[n] for n in STATE_NAMES]
    for a, b, c, e in PROBE_STATES:
        x = (a, b, c * d["phi_max"], e * d["dphi_max"])
        fmu.set(inputs, list(x))
        got_u, got_v = fmu.get([vr["u"], vr["V"]])
        if fuzzy:
            want_u, want_v, _ = fuzzy_law_scalar(G, Za, Zb, bounds, d["m0"], d["m1"], *x)
        else:
            want_u = pdc_scalar(K, bounds, d["m0"], d["m1"], *x)[0]
            want_v = sum(x[i] * Q[i][j] * x[j] for i in range(4) for j in range(4))
        shown = ", ".join(f"{v:.4g}" for v in x)
        law, gains = (("fuzzy law", "G, Z_a, Z_b, s_min/s_max") if fuzzy else ("PDC law", "K, s_min/s_max"))
        if not _close(got_u, want_u):
            return [f"its binary computes u = {got_u!r} N at x = ({shown}), the {law} of the gains its "
                    f"modelDescription declares gives {want_u!r} N: the declared {gains}, m0 or m1 are not "
                    f"the ones it runs"]
        if not _close(got_v, want_v):
            what = "x'Z(phi)^-1 x of the declared Z_a, Z_b" if fuzzy else "x'Qx of the declared Q"
            return [f"its binary computes V = {got_v!r} at x = ({shown}), {what} gives {want_v!r}"]
    return []


def _plant_behaviour(fmu: Probe, vr: Mapping[str, int], d: Mapping[str, float]) -> list[str]:
    from ..plant import rk4_step_scalar, substeps

    h, force = PLANT_PROBE
    x0 = tuple(d[f"{s}0"] for s in STATE_NAMES)
    fmu.set([vr["u"]], [force])
    fmu.slave.step(0.0, h)
    got = fmu.get([vr[n] for n in STATE_NAMES])
    want = rk4_step_scalar(d["m0"], d["m1"], d["l"], d["g"], x0, force, h, substeps(h, d["h_max"]))
    bad = [n for n, g, w in zip(STATE_NAMES, got, want) if not _close(g, w)]
    if bad:
        k = STATE_NAMES.index(bad[0])
        return [f"its binary gives {bad[0]} = {got[k]!r} after a step of {h:g} s with u = {force:g} N, RK4 with the "
                f"m0, m1, l, g, h_max and start state its modelDescription declares gives {want[k]!r}: the declared "
                f"parameters are not the ones it runs"]
    return []


def instantiated_values(path: "str | os.PathLike[str]", md: Any, names: "list[str]") -> list[float]:
    """The values of the Real variables ``names`` in a fresh instance of the co-simulation FMU at ``path``
    (fmi2Instantiate, fmi2SetupExperiment, fmi2EnterInitializationMode, fmi2GetReal, no value set): what
    its binary or resources carry, whatever its modelDescription says. Raises on any FMI or loading failure."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with probe(path, md) as fmu:
        return fmu.get([vr[n] for n in names])
