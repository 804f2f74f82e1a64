"""What a sweep covers and how each point is judged: the axes, the sample, the run settings, validation.

Axes (in this order everywhere: point arrays have shape (n, 7) with columns in :data:`AXES` order):

=========  =======  ===================================================  ===============================
axis       unit     meaning                                              allowed values
=========  =======  ===================================================  ===============================
phi0       rad      initial pendulum angle                               -pi/2 < phi0 < pi/2
dphi0      rad/s    initial angular velocity                             |dphi0| <= 100
x_d0       m        initial cart position                                |x_d0| < track limit
dx_d0      m/s      initial cart velocity                                |dx_d0| <= 100
m0         kg       plant cart mass (the controllers keep their design)  0 < m0 <= 1000
m1         kg       plant pendulum mass                                  0 < m1 <= 1000
l          m        plant pendulum length                                0 < l <= 1000
=========  =======  ===================================================  ===============================

The bounds on dphi0, dx_d0 and the plant parameters are sanity bounds against typos; the bound on phi0
keeps the initial state in the upper half-plane (a point with |phi| >= pi/2 counts as diverged, see
:mod:`ipoc_cosim.sweep.evaluate`).

An axis is given as text: a single value ``"0.3"``, a list ``"0.8,1.0,1.2"``, or a range
``"LO:HI:N"`` (N evenly spaced values, both ends included) for a grid, ``"LO:HI"`` (uniform) for a
random sample. Numbers may use ``pi`` with + - * / (``"-pi/3:pi/3:15"``).

A grid is the Cartesian product of the axes' values (``np.meshgrid(..., indexing="ij")`` in
:data:`AXES` order, phi0 slowest). A random sample draws ``samples`` points with
``numpy.random.default_rng(seed)``, one axis after the other in :data:`AXES` order. Every controller
is run on the same points.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .. import numbers
from ..checks import finite, positive
from ..cosim.system import DEFAULT_ALGORITHM, check_algorithm
from ..errors import InputError
from ..judge import check_substeps

__all__ = ["AXES", "Axis", "BATCHES_PER_WORKER", "ENGINES", "MAX_AUTO_BATCH", "MAX_POINTS", "STATUSES",
           "SweepSettings", "SweepSpec", "UNITS", "parse_axis", "parse_number"]

AXES: tuple[str, ...] = ("phi0", "dphi0", "x_d0", "dx_d0", "m0", "m1", "l")
UNITS: dict[str, str] = {"phi0": "rad", "dphi0": "rad/s", "x_d0": "m", "dx_d0": "m/s", "m0": "kg", "m1": "kg",
                         "l": "m"}
ENGINES: tuple[str, ...] = ("fmu", "reference", "batch")
#: Outcome of a point (see :mod:`ipoc_cosim.sweep.evaluate`).
STATUSES: tuple[str, ...] = ("ok", "diverged", "fmu_error")
#: Largest number of points a sweep may have (all controllers together).
MAX_POINTS = 1_000_000
#: Largest automatic batch (points per task; see :func:`ipoc_cosim.sweep.runner.auto_batch_size`).
MAX_AUTO_BATCH = 32
#: Batches per worker the automatic batch size aims at (load balance vs. task overhead).
BATCHES_PER_WORKER = 16
_SANITY = 100.0     # |dphi0| (rad/s), |dx_d0| (m/s)
_PARAM_MAX = 1000.0  # m0, m1 (kg), l (m)


# ---- numbers ----------------------------------------------------------------------------------------
def parse_number(text: str, what: str) -> float:
    """A finite number in the shared syntax of every command (:mod:`ipoc_cosim.numbers`: ``-pi/3``, ``2*pi``)."""
    try:
        return numbers.parse_number(text, what)
    except ValueError:
        raise InputError(f"{what}: {text!r} is not a number ({numbers.SYNTAX})") from None


# ---- axes -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One axis: explicit ``values`` (a grid's values, or one fixed value), or a uniform [low, high] range
    for a random sample (``values`` empty then)."""

    name: str
    values: tuple[float, ...] = ()
    low: float | None = None
    high: float | None = None

    @property
    def uniform(self) -> bool:
        return self.low is not None

    def to_dict(self) -> dict[str, Any]:
        if self.uniform:
            return {"uniform": [self.low, self.high]}
        return {"values": list(self.values)}


def parse_axis(name: str, text: "str | float", random: bool = False) -> Axis:
    """An axis from its text form (see the module docstring); ``random`` selects the random-sample rules."""
    if name not in AXES:
        raise InputError(f"unknown sweep axis {name!r}; axes: {', '.join(AXES)}")
    what = f"--{name.replace('_', '-')}"
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return Axis(name, (finite(float(text), what),))
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{what}: expected a value, a list 'a,b,c' or a range 'LO:HI:N', got {text!r}")
    if ":" in text:
        parts = text.split(":")
        if random:
            if len(parts) != 2:
                raise InputError(f"{what}: a random sample takes a range 'LO:HI' (uniform), got {text!r}")
            lo, hi = (parse_number(p, what) for p in parts)
            if not lo < hi:
                raise InputError(f"{what}: the range 'LO:HI' needs LO < HI, got {text!r}")
            return Axis(name, (), lo, hi)
        if len(parts) != 3:
            raise InputError(f"{what}: a grid range is 'LO:HI:N' (N values, ends included), got {text!r}")
        lo, hi = parse_number(parts[0], what), parse_number(parts[1], what)
        try:
            n = int(parts[2])
        except ValueError:
            raise InputError(f"{what}: N in 'LO:HI:N' must be an integer >= 1, got {parts[2]!r}") from None
        if n < 1:
            raise InputError(f"{what}: N in 'LO:HI:N' must be an integer >= 1, got {n}")
        if n > 1 and not lo < hi:
            raise InputError(f"{what}: the range 'LO:HI:N' needs LO < HI, got {text!r}")
        return Axis(name, tuple(float(v) for v in np.linspace(lo, hi, n)) if n > 1 else (lo,))
    values = tuple(parse_number(p, what) for p in text.split(",") if p.strip())
    if random and len(values) != 1:
        raise InputError(f"{what}: a random sample takes one fixed value or a range 'LO:HI', got {text!r}")
    if len(set(values)) != len(values):
        raise InputError(f"{what}: the list {text!r} repeats a value")
    return Axis(name, values)


def _allowed(name: str, track_limit: float) -> tuple[str, Any]:
    """(description of the allowed range, predicate) of an axis."""
    if name == "phi0":
        return "-pi/2 < phi0 < pi/2 rad", lambda v: abs(v) < math.pi / 2
    if name == "dphi0":
        return f"|dphi0| <= {_SANITY:g} rad/s", lambda v: abs(v) <= _SANITY
    if name == "x_d0":
        return f"|x_d0| < track limit {track_limit:g} m", lambda v: abs(v) < track_limit
    if name == "dx_d0":
        return f"|dx_d0| <= {_SANITY:g} m/s", lambda v: abs(v) <= _SANITY
    return f"0 < {name} <= {_PARAM_MAX:g} {UNITS[name]}", lambda v: 0.0 < v <= _PARAM_MAX


# ---- the sample -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """The points of a sweep: every axis of :data:`AXES`, and ``samples`` (None: a grid; N: N random points
    drawn with ``seed``)."""

    axes: Mapping[str, Axis]
    samples: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        missing = [a for a in AXES if a not in self.axes]
        if missing:
            raise InputError(f"sweep axes missing: {', '.join(missing)}")
        extra = [a for a in self.axes if a not in AXES]
        if extra:
            raise InputError(f"unknown sweep axis {extra[0]!r}; axes: {', '.join(AXES)}")
        if self.samples is not None:
            if isinstance(self.samples, bool) or not isinstance(self.samples, int) or not 1 <= self.samples <= MAX_POINTS:
                raise InputError(f"--random: the number of samples must be an integer in [1, {MAX_POINTS}], "
                                 f"got {self.samples!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"--seed must be an integer >= 0, got {self.seed!r}")
        for name in AXES:
            axis = self.axes[name]
            if axis.uniform and self.samples is None:
                raise InputError(f"--{name.replace('_', '-')}: a uniform range 'LO:HI' needs --random N; "
                                 f"a grid takes 'LO:HI:N'")
            if not axis.uniform and not axis.values:
                raise InputError(f"--{name.replace('_', '-')}: no values")
            if self.samples is not None and not axis.uniform and len(axis.values) != 1:
                raise InputError(f"--{name.replace('_', '-')}: a random sample takes one fixed value or 'LO:HI'")
        object.__setattr__(self, "axes", {a: self.axes[a] for a in AXES})
        if self.size > MAX_POINTS:
            raise InputError(f"the grid has {self.size} points; at most {MAX_POINTS} are allowed")

    @classmethod
    def from_text(cls, texts: Mapping[str, "str | float"], samples: int | None = None, seed: int = 0) -> SweepSpec:
        """Parse every axis from text (see the module docstring); ``texts`` must give all of :data:`AXES`."""
        missing = [a for a in AXES if a not in texts]
        if missing:
            raise InputError(f"sweep axes missing: {', '.join(missing)}")
        return cls({a: parse_axis(a, texts[a], samples is not None) for a in AXES}, samples, seed)

    @property
    def grid(self) -> bool:
        return self.samples is None

    @property
    def size(self) -> int:
        """Number of points per controller."""
        if self.samples is not None:
            return self.samples
        return math.prod(len(self.axes[a].values) for a in AXES)

    def points(self) -> np.ndarray:
        """The points, shape (size, 7), columns in :data:`AXES` order (phi0 rad, dphi0 rad/s, x_d0 m,
        dx_d0 m/s, m0 kg, m1 kg, l m)."""
        if self.samples is None:
            mesh = np.meshgrid(*(np.asarray(self.axes[a].values, dtype=float) for a in AXES), indexing="ij")
            return np.stack([m.reshape(-1) for m in mesh], axis=1)
        rng = np.random.default_rng(self.seed)
        cols = []
        for a in AXES:
            axis = self.axes[a]
            if axis.uniform:
                cols.append(rng.uniform(axis.low, axis.high, self.samples))
            else:
                cols.append(np.full(self.samples, axis.values[0]))
        return np.stack(cols, axis=1)

    def check(self, track_limit: float) -> None:
        """Raise a one-line ValueError naming the first axis with a value outside its allowed range."""
        for a in AXES:
            axis = self.axes[a]
            desc, ok = _allowed(a, track_limit)
            ends = (axis.low, axis.high) if axis.uniform else axis.values
            for v in ends:
                if not ok(v):
                    raise InputError(f"--{a.replace('_', '-')}: {v:.6g} is outside the allowed range {desc}")

    def to_dict(self) -> dict[str, Any]:
        return {"mode": "grid" if self.grid else "random", "samples": self.samples, "seed": self.seed,
                "axes": {a: self.axes[a].to_dict() for a in AXES}}


# ---- run settings -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSettings:
    """How each point is simulated and judged.

    engine: "fmu" (co-simulation of the plant and controller FMUs), "reference" (the sampled-data
    reference ODE, :func:`ipoc_cosim.reference.sampled`, same semantics, point by point) or "batch" (the
    same loop vectorised over all points of a chunk, :mod:`ipoc_cosim.sweep.batch`); stop (s) > 0; step (s) > 0
    dividing stop; algorithm "gauss-seidel" or "jacobi" (the reference uses the matching semantics);
    tol: a point is stabilised when it ran without diverging and max_i |x_i(stop)| <= tol (max-norm of
    the final state in SI units, > 0); track_limit (m, > 0): peak |x_d| above it is flagged; band: the
    settling band of :func:`ipoc_cosim.metrics.settling_time`, in (0, 1); g (m/s^2, > 0) and h_max (s,
    > 0, the plant's RK4 sub-step bound) are the plant's, the same for every point.
    """

    engine: str = "fmu"
    stop: float = 10.0
    step: float = 1e-3
    algorithm: str = DEFAULT_ALGORITHM
    tol: float = 0.05
    track_limit: float = 1.0
    band: float = 0.02
    g: float = 9.81
    h_max: float = 1e-3

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise InputError(f"--engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        check_algorithm(self.algorithm, "--algorithm", error=InputError)
        for name, flag in (("stop", "--stop"), ("step", "--step"), ("tol", "--tol"),
                           ("track_limit", "--track-limit"), ("g", "--g"), ("h_max", "--h-max")):
            object.__setattr__(self, name, positive(getattr(self, name), flag))
        if isinstance(self.band, bool) or not isinstance(self.band, (int, float)) or not 0 < self.band < 1:
            raise InputError(f"--band must be in (0, 1), got {self.band!r}")
        object.__setattr__(self, "band", float(self.band))
        if self.step > self.stop:
            raise InputError(f"--step ({self.step:g} s) must not exceed --stop ({self.stop:g} s)")
        ratio = self.stop / self.step
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise InputError(f"--step {self.step:g} s does not divide --stop {self.stop:g} s "
                             f"({ratio:.6g} steps); choose a step giving a whole number of steps")
        if round(ratio) > 100_000_000:
            raise InputError(f"--stop/--step gives {round(ratio)} steps per point; at most 1e8 are allowed")
        check_substeps(self.step, self.h_max, "--h-max")  # the plant FMUs' sub-step limit, before any point

    @property
    def steps(self) -> int:
        """Macro steps per point."""
        return round(self.stop / self.step)

    def to_dict(self) -> dict[str, Any]:
        return {"engine": self.engine, "stop": self.stop, "step": self.step, "algorithm": self.algorithm,
                "tol": self.tol, "track_limit": self.track_limit, "band": self.band, "g": self.g,
                "h_max": self.h_max}
