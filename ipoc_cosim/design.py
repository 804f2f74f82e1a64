"""The Design value: what an LMI synthesis (or the LQR baseline) returns, with a JSON round-trip.

K: (16, 4) PDC gains in the public rule numbering; Z: (4, 4) with G_r = K_r Z; Q = Z^-1 (Lyapunov matrix,
V = x^T Q x); bounds: (4, 2) premise [min, max] the memberships use.

Certified designs (:mod:`ipoc_cosim.certified_lmi`) add: ``lyapunov`` ("quadratic" or "fuzzy"), ``robust``
(relative radius of the box on m0, m1, l, or None), ``objective`` (None, "alpha" or "area"). A fuzzy design
(theorem "fuzzy") has V = x^T Z(phi)^-1 x with Z(phi) = w0(phi) Z_a + w1(phi) Z_b (Z holds Z_a, ``Zb``
Z_b) and the law u = -sum_j h_j G_j Z(phi)^-1 x (``G`` (16, 4)); its K = G Z_b^-1 is the law's gain at
phi = 0 only, not a PDC law (:attr:`Design.law` says which law a design has).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write_text
from .checks import is_real
from .errors import InputError
from .certified_blocks import LYAPUNOV, OBJECTIVES
from .certify import design_problems, recompute
from .lmi_blocks import Certificate
from .memberships import BITS
from .params import Box, Params

__all__ = ["Design", "FORMAT", "THEOREMS"]

THEOREMS: tuple[str, ...] = ("theorem1", "theorem2", "lqr", "fuzzy")
FORMAT = "ipoc-cosim-design/1"


@dataclass(frozen=True)
class Design:
    """A PDC design for the IPOC (see module docstring for shapes)."""

    theorem: str
    variant: str
    params: Params
    box: Box
    K: np.ndarray
    Z: np.ndarray
    bounds: np.ndarray
    C: np.ndarray
    x0: tuple[float, ...]
    alpha: float | None = None
    lam: float | None = None
    mu: float | None = None
    region: bool = False
    solver: str = ""
    status: str = ""
    times: dict[str, float] = field(default_factory=dict)
    certificate: Certificate = field(default_factory=lambda: Certificate({}, 0.0))
    options: dict[str, Any] = field(default_factory=dict)
    lyapunov: str = "quadratic"
    robust: float | None = None
    objective: str | None = None
    Zb: np.ndarray | None = None
    G: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.theorem not in THEOREMS:
            raise InputError(f"theorem must be one of {', '.join(THEOREMS)}, got {self.theorem!r}")
        if self.lyapunov not in LYAPUNOV:
            raise InputError(f"lyapunov must be one of {', '.join(LYAPUNOV)}, got {self.lyapunov!r}")
        if self.objective is not None and self.objective not in OBJECTIVES:
            raise InputError(f"objective must be one of {', '.join(OBJECTIVES)} or null, got {self.objective!r}")
        fuzzy = self.theorem == "fuzzy"
        if fuzzy != (self.lyapunov == "fuzzy") or fuzzy != (self.Zb is not None) or fuzzy != (self.G is not None):
            raise InputError("a fuzzy design (theorem 'fuzzy') has lyapunov 'fuzzy', Zb and G; no other design has")
        if self.robust is not None and not (is_real(self.robust) and 0 < self.robust < 1):
            raise InputError(f"robust must be a relative radius in (0, 1) or null, got {self.robust!r}")
        extra = (("Zb", (4, 4)), ("G", (16, 4))) if fuzzy else ()
        for name, shape in (("K", (16, 4)), ("Z", (4, 4)), ("bounds", (4, 2))) + extra:
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise InputError(f"Design.{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise InputError(f"Design.{name} must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        C = np.array(self.C, dtype=float)
        C.setflags(write=False)
        object.__setattr__(self, "C", C)

    @property
    def law(self) -> str:
        """"pdc" (u = -sum_r h_r K_r x) or "fuzzy-lyapunov" (u = -sum_j h_j G_j Z(phi)^-1 x)."""
        return "fuzzy-lyapunov" if self.theorem == "fuzzy" else "pdc"

    @property
    def lyapunov_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Z_a, Z_b) of V (a quadratic V: (Z, Z))."""
        return (self.Z, self.Zb if self.Zb is not None else self.Z)

    def certified_set(self):
        """The certified set {V <= c*} inside the box and its (phi, dphi) slice
        (:class:`ipoc_cosim.containment.CertifiedSet`); None for the LQR baseline (no T–S certificate)."""
        if self.theorem == "lqr":
            return None
        from .containment import certified_set

        return certified_set(*self.lyapunov_vertices, self.bounds, self.box, self.x0 or None)

    @property
    def Q(self) -> np.ndarray:
        """Lyapunov matrix Q = Z^-1 (4, 4), symmetrised."""
        q = np.linalg.inv(self.Z)
        return 0.5 * (q + q.T)

    def level_set_extent(self, x0) -> tuple[float, float, bool]:
        """The Lyapunov level set {x^T Q x <= x0^T Q x0} through x0 (shape (4,)): its largest |phi| (rad) and
        |dphi| (rad/s), and whether it lies inside the modelling box (only then is the T–S guarantee certified
        along every trajectory from x0)."""
        x = np.asarray(x0, dtype=float)
        c = float(x @ self.Q @ x)
        phi, dphi = math.sqrt(c * self.Z[2, 2]), math.sqrt(c * self.Z[3, 3])
        return phi, dphi, bool(phi <= self.box.phi_max and dphi <= self.box.dphi_max)

    @property
    def name(self) -> str:
        return self.options.get("name") or self.theorem

    def summary(self) -> str:
        """Lines for humans: feasibility, alpha, certificate margin, the 16 gains (public rule numbering)."""
        lines = [f"{self.name}: {self.theorem} on the {self.variant} T–S model, g = {self.params.g:g} m/s^2, "
                 f"solver {self.solver or '-'} ({self.status or '-'})"]
        extras = [f"{k} = {v:.6g}" for k, v in (("alpha", self.alpha), ("lambda", self.lam), ("mu", self.mu))
                  if v is not None]
        if self.region:
            extras.append("region containment on")
        if self.lyapunov == "fuzzy":
            extras.append("fuzzy Lyapunov function V = x'Z(phi)^-1 x")
        if self.robust is not None:
            extras.append(f"robust over m0, m1, l within +-{100 * self.robust:g} % (certificate at every vertex)")
        if self.objective is not None:
            extras.append(f"objective: {'largest alpha' if self.objective == 'alpha' else 'largest certified slice'}")
        if extras:
            lines.append("  " + ", ".join(extras))
        if self.options.get("alpha_tol") is not None:
            upper = self.options.get("alpha_upper")
            lines.append(f"  largest alpha found by bisection to {self.options['alpha_tol']:g}"
                         + (f": feasible at {self.alpha:g}, infeasible at {upper:g}" if upper is not None else ""))
        cs = self.certified_set()
        if cs is not None:
            lines.append(f"  certified set V <= c* = {cs.c:.4g} (bound by {cs.binding}): (phi, dphi) slice "
                         f"{cs.area:.4g} rad^2/s, {100 * cs.fill:.3g} % of the box slice"
                         + ("" if cs.x0_certified is None else
                            f"; x0 {'certified' if cs.x0_certified else 'NOT certified'} (V(x0) = {cs.x0_level:.4g})")
                         + ("" if self.variant == "exact" else " (printed T–S model: not a certificate for eq. (4))"))
        if self.x0 and self.lyapunov == "quadratic":
            phi, dphi, inside = self.level_set_extent(self.x0)
            lines.append(f"  level set through x0 reaches |phi| <= {phi:.3g} rad, |dphi| <= {dphi:.3g} rad/s: "
                         + ("inside the modelling box" if inside else
                            f"NOT inside the box (|phi| <= {self.box.phi_max:.3g}, |dphi| <= {self.box.dphi_max:.3g})"))
        if self.certificate.margins:
            lines.append(f"  certificate: min eigenvalue margin {self.certificate.min_margin:.3e} "
                         f"({self.certificate.worst}) over {len(self.certificate.margins)} LMIs")
        if self.times:
            lines.append("  times: " + ", ".join(f"{k} {v:.3f} s" for k, v in self.times.items()))
        if self.law == "fuzzy-lyapunov":
            lines.append("  G_j = [g_x_d, g_dx_d, g_phi, g_dphi] (u = -sum_j h_j G_j Z(phi)^-1 x), rule j = 1 + 8 b1 + 4 b2 + 2 b3 + b4:")
            rows = self.G
        else:
            lines.append("  K_r = [k_x_d, k_dx_d, k_phi, k_dphi] (u = -sum_r h_r K_r x), rule r = 1 + 8 b1 + 4 b2 + 2 b3 + b4:")
            rows = self.K
        for r, (k, bits) in enumerate(zip(rows, BITS), start=1):
            lines.append(f"    rule {r:2d} (b1..b4 = {''.join(map(str, bits))}): " + "  ".join(f"{v:+11.5g}" for v in k))
        return "\n".join(lines)

    # ---- JSON -------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "theorem": self.theorem, "variant": self.variant,
            "params": self.params.as_dict(), "box": self.box.as_dict(),
            "K": self.K.tolist(), "Z": self.Z.tolist(), "Q": self.Q.tolist(),
            "bounds": self.bounds.tolist(), "C": self.C.tolist(), "x0": list(self.x0),
            "alpha": self.alpha, "lambda": self.lam, "mu": self.mu, "region": self.region,
            "solver": self.solver, "status": self.status, "times": dict(self.times),
            "certificate": {"margins": dict(self.certificate.margins), "tol": self.certificate.tol,
                            "min_margin": self.certificate.min_margin if self.certificate.margins else None},
            "options": dict(self.options),
            "lyapunov": self.lyapunov, "robust": self.robust, "objective": self.objective,
            "Zb": None if self.Zb is None else self.Zb.tolist(), "G": None if self.G is None else self.G.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Design":
        """The design a JSON object describes, its certificate recomputed from its own Z, G = K Z and model
        (:mod:`ipoc_cosim.certify`); raises InputError (one line) when the stated certificate, Q or bounds
        contradict the gains, or the object is malformed."""
        if not isinstance(d, dict):
            raise InputError(f"a design is a JSON object, got a JSON {_json_kind(d)}")
        if d.get("format") != FORMAT:
            raise InputError(f"not an ipoc-cosim design (format must be {FORMAT!r}, got {d.get('format')!r})")
        missing = [k for k in ("theorem", "variant", "params", "box", "K", "Z", "bounds", "C", "x0") if k not in d]
        if missing:
            raise InputError(f"design is missing {', '.join(missing)}")
        cert = d.get("certificate") or {}
        if not isinstance(cert, dict) or not isinstance(cert.get("margins", {}), dict):
            raise InputError("design 'certificate' must be an object with 'margins' (name → number)")
        for k in ("params", "box", "times", "options"):
            if k in d and not isinstance(d[k], dict):
                raise InputError(f"design {k!r} must be a JSON object, got a JSON {_json_kind(d[k])}")
        try:
            design = cls(
                theorem=d["theorem"], variant=d["variant"], params=Params(**d["params"]), box=Box(**d["box"]),
                K=_array(d["K"], "K"), Z=_array(d["Z"], "Z"), bounds=_array(d["bounds"], "bounds"),
                C=_array(d["C"], "C"), x0=tuple(float(v) for v in d["x0"]), alpha=_opt_float(d, "alpha"),
                lam=_opt_float(d, "lambda"), mu=_opt_float(d, "mu"), region=bool(d.get("region", False)),
                solver=str(d.get("solver", "")), status=str(d.get("status", "")), times=dict(d.get("times", {})),
                options=dict(d.get("options", {})), lyapunov=str(d.get("lyapunov", "quadratic")),
                robust=_opt_float(d, "robust"), objective=d.get("objective"),
                Zb=None if d.get("Zb") is None else _array(d["Zb"], "Zb"),
                G=None if d.get("G") is None else _array(d["G"], "G"),
            )
        except TypeError as exc:
            raise InputError(f"design has a field of the wrong type: {exc}") from None
        stored = {str(k): float(v) for k, v in (cert.get("margins") or {}).items()}
        problems = design_problems(design, stored, _array(d["Q"], "Q") if "Q" in d else None)
        if problems:
            raise InputError(f"{design.name} design contradicts its gains: {problems[0]}"
                             + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
        return replace(design, certificate=recompute(design))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> "Design":
        return cls.from_dict(json.loads(text))

    def save(self, path: "str | os.PathLike[str]") -> Path:
        """Write the design as JSON atomically (temp file + rename)."""
        return atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: "str | os.PathLike[str]") -> "Design":
        path = Path(path)
        if path.is_dir():
            raise InputError(f"{path} is a folder, expected a design JSON file")
        if not path.is_file():
            raise InputError(f"design file not found: {path}")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path} is not a readable design JSON file: {exc}") from None
        try:
            return cls.from_json(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{path} is not a valid design JSON file: {exc}") from None
        except RecursionError:
            raise InputError(f"{path} is not a design JSON file: it is nested too deeply to read") from None
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: {exc}") from None


def _json_kind(v: Any) -> str:
    return {list: "array", str: "string", bool: "boolean", type(None): "null", dict: "object"}.get(
        type(v), "number")


def _array(v: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"design {name!r} must be an array of numbers") from None
    return arr


def _opt_float(d: dict[str, Any], key: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"design {key!r} must be a number or null, got a JSON {_json_kind(v)}")
    return float(v)
