"""Step-response metrics of a closed-loop trajectory.

Settling time of a signal s: the first sample time after the last sample with |s| > band * max|s| (the band
is relative to the signal's own peak absolute value, around the target 0); 0 if it never leaves the band,
inf if it is still outside at the last sample.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["BAND", "Metrics", "metrics", "settling_time"]

BAND = 0.02


def settling_time(t: np.ndarray, s: np.ndarray, band: float = BAND) -> float:
    """Settling time (s) of s(t) into |s| <= band * max|s|."""
    s = np.abs(np.asarray(s, dtype=float))
    peak = float(s.max()) if s.size else 0.0
    if peak == 0.0:
        return 0.0
    outside = np.nonzero(s > band * peak)[0]
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    return math.inf if k == len(t) - 1 else float(t[k + 1])


@dataclass(frozen=True)
class Metrics:
    """Peaks (m, N, rad/s, rad), settling times (s, 2 % band) and the final state of a run."""

    peak_xd: float
    peak_u: float
    peak_dphi: float
    peak_phi: float
    settle_xd: float
    settle_phi: float
    final_state: tuple[float, float, float, float]
    band: float = BAND

    def as_dict(self) -> dict:
        d = asdict(self)
        d["final_state"] = list(self.final_state)
        return d


def metrics(t: np.ndarray, x: np.ndarray, u: np.ndarray, band: float = BAND) -> Metrics:
    """Metrics of a trajectory: t (N,), x (N, 4), u (N,)."""
    x = np.asarray(x, dtype=float)
    return Metrics(peak_xd=float(np.max(np.abs(x[:, 0]))), peak_u=float(np.max(np.abs(u))),
                   peak_dphi=float(np.max(np.abs(x[:, 3]))), peak_phi=float(np.max(np.abs(x[:, 2]))),
                   settle_xd=settling_time(t, x[:, 0], band), settle_phi=settling_time(t, x[:, 2], band),
                   final_state=tuple(float(v) for v in x[-1]), band=band)
