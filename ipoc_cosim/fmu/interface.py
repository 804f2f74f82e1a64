"""Every FMU's variables, declared once: the table every backend, the modelDescription writer and the
validator read.

An :class:`Interface` is one FMU: its model name, description, unit definitions and the tuple of
:class:`Variable` rows. The value reference of a variable is its index in that tuple (Reals first, then
Booleans, then Strings: what the pythonfmu FMUs have always had). ``dependencies`` are the step-mode
dependencies of outputs and derivatives (ModelStructure Outputs/Derivatives; FMI 2.0's knowns there: inputs
and continuous states); ``initial_dependencies`` those at initialization (InitialUnknowns: inputs, parameters
and states with initial exact).

``python docs/generate.py --fmus`` writes the reference tables (``docs/fmus.md``, see :mod:`.docs`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable, Literal, Mapping, Sequence

from ..checks import finite, positive
from ..errors import InputError
from ..params import STATE_NAMES, STATE_UNITS  # re-exported: the FMUs' state variables are the design's

if TYPE_CHECKING:  # the table is built from these; the design core never imports this package
    from ..design import Design
    from ..params import Params

__all__ = [
    "VarType", "Unit", "Variable", "Interface", "plant_interface", "controller_interface",
    "controller_interface_from_values", "controller_model_name",
    "check_model_name", "PLANT_MODEL_NAME", "STATE_NAMES", "STATE_UNITS", "K_NAMES", "BOUND_NAMES", "Q_NAMES",
    "CONTROLLER_METADATA", "DEFAULT_EXPERIMENT", "UNITLESS_OK",
    "fuzzy_controller_interface", "fuzzy_controller_interface_from_values", "G_NAMES", "ZA_NAMES", "ZB_NAMES",
]

VarType = Literal["Real", "Boolean", "String"]

PLANT_MODEL_NAME = "IpocPlant"
K_NAMES: tuple[str, ...] = tuple(f"K[{r},{c}]" for r in range(1, 17) for c in range(1, 5))
BOUND_NAMES: tuple[str, ...] = (tuple(f"s_min[{k}]" for k in range(1, 5))
                                + tuple(f"s_max[{k}]" for k in range(1, 5)))
Q_NAMES: tuple[str, ...] = tuple(f"Q[{i},{j}]" for i in range(1, 5) for j in range(1, 5))
#: A controller's informational constants; the Real ones are present only when the design defines them.
CONTROLLER_METADATA: tuple[str, ...] = ("alpha", "lambda", "mu", "certificate_margin", "region", "theorem", "variant")
#: startTime, stopTime, stepSize (s) of every FMU's DefaultExperiment.
DEFAULT_EXPERIMENT: tuple[float, float, float] = (0.0, 20.0, 1e-3)
#: Real variables that legitimately carry no unit (mixed-unit quantities).
UNITLESS_OK: frozenset[str] = frozenset({"lambda", "certificate_margin"})

_TYPES = ("Real", "Boolean", "String")
_CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
_VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = frozenset({PLANT_MODEL_NAME, "PdcController", "Fmi2Slave"})
#: FMI 2.0 (table in section 2.2.7): allowed ``initial`` values per (causality, variability).
_INITIAL: dict[tuple[str, str], tuple[str | None, ...]] = {
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("input", "discrete"): (None,), ("input", "continuous"): (None,),
    ("output", "constant"): ("exact",), ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "constant"): ("exact",), ("local", "fixed"): ("calculated", "approx"),
    ("local", "tunable"): ("calculated", "approx"), ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
}


@dataclass(frozen=True)
class Unit:
    """An FMI unit definition: its name and the exponents of the SI base units it is made of."""

    name: str
    kg: int = 0
    m: int = 0
    s: int = 0
    rad: int = 0

    @property
    def exponents(self) -> dict[str, int]:
        """Non-zero exponents by base unit, in the order kg, m, s, rad."""
        return {b: e for b, e in (("kg", self.kg), ("m", self.m), ("s", self.s), ("rad", self.rad)) if e}


@dataclass(frozen=True)
class Variable:
    """One FMI 2.0 scalar variable (see the module docstring for the dependency fields)."""

    name: str
    type: VarType
    causality: str
    variability: str
    initial: str | None
    unit: str | None
    start: float | bool | str | None
    description: str
    dependencies: tuple[str, ...] | None = None
    derivative_of: str | None = None
    initial_dependencies: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        where = f"variable {self.name!r}"
        if self.type not in _TYPES:
            raise InputError(f"{where}: type must be one of {', '.join(_TYPES)}, got {self.type!r}")
        if self.causality not in _CAUSALITIES:
            raise InputError(f"{where}: causality must be one of {', '.join(_CAUSALITIES)}, got {self.causality!r}")
        if self.variability not in _VARIABILITIES:
            raise InputError(f"{where}: variability must be one of {', '.join(_VARIABILITIES)}, "
                             f"got {self.variability!r}")
        allowed = _INITIAL.get((self.causality, self.variability))
        if allowed is None:
            raise InputError(f"{where}: causality {self.causality!r} with variability {self.variability!r} is not "
                             f"allowed by FMI 2.0")
        if self.initial not in allowed:
            raise InputError(f"{where}: initial must be one of {allowed} for causality {self.causality!r} and "
                             f"variability {self.variability!r}, got {self.initial!r}")
        if self.type != "Real" and self.variability == "continuous":
            raise InputError(f"{where}: a {self.type} cannot be continuous (use discrete)")
        if self.type != "Real" and self.unit is not None:
            raise InputError(f"{where}: only Real variables carry a unit, got {self.unit!r}")
        needs_start = self.causality == "input" or self.initial in ("exact", "approx")
        if needs_start and self.start is None:
            raise InputError(f"{where}: an input or a variable with initial {self.initial!r} needs a start value")
        if not needs_start and self.start is not None:
            raise InputError(f"{where}: a variable with initial 'calculated' has no start value, got {self.start!r}")
        if self.start is not None:
            kind = {"Real": (int, float), "Boolean": (bool,), "String": (str,)}[self.type]
            if not isinstance(self.start, kind) or (self.type == "Real" and isinstance(self.start, bool)):
                raise InputError(f"{where}: start of a {self.type} must be a {kind[0].__name__}, got {self.start!r}")
            if self.type == "Real" and not math.isfinite(self.start):
                raise InputError(f"{where}: start must be finite, got {self.start!r}")
        if not self.description:
            raise InputError(f"{where}: needs a description")
        if self.derivative_of is not None and (self.type != "Real" or self.variability != "continuous"):
            raise InputError(f"{where}: a derivative must be a continuous Real")


def _by_name(variables: Iterable[Variable]) -> dict[str, int]:
    return {v.name: i for i, v in enumerate(variables)}


@dataclass(frozen=True)
class Interface:
    """One FMU's variable table. Value reference = index in ``variables``."""

    kind: Literal["plant", "pdc", "fuzzy"]
    model_name: str
    description: str
    variables: tuple[Variable, ...]
    units: tuple[Unit, ...]
    _index: dict[str, int] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.kind not in ("plant", "pdc", "fuzzy"):
            raise InputError(f"Interface.kind must be 'plant', 'pdc' or 'fuzzy', got {self.kind!r}")
        if not _IDENTIFIER.match(self.model_name):
            raise InputError(f"model_name must be an identifier ([A-Za-z_][A-Za-z0-9_]*), got {self.model_name!r}")
        index = _by_name(self.variables)
        if len(index) != len(self.variables):
            seen: set[str] = set()
            dup = next(v.name for v in self.variables if v.name in seen or seen.add(v.name))
            raise InputError(f"{self.model_name}: variable {dup!r} is declared twice")
        order = [_TYPES.index(v.type) for v in self.variables]
        if order != sorted(order):
            raise InputError(f"{self.model_name}: variables must be Reals first, then Booleans, then Strings")
        unit_names = {u.name for u in self.units}
        for v in self.variables:
            if v.unit is not None and v.unit not in unit_names:
                raise InputError(f"{self.model_name}: unit {v.unit!r} of {v.name} has no definition in units")
            for deps in (v.dependencies, v.initial_dependencies):
                missing = [d for d in deps or () if d not in index]
                if missing:
                    raise InputError(f"{self.model_name}: {v.name} depends on unknown variables {missing}")
            if v.derivative_of is not None:
                state = self.variables[index[v.derivative_of]] if v.derivative_of in index else None
                if state is None or state.type != "Real" or state.variability != "continuous":
                    raise InputError(f"{self.model_name}: {v.name} is the derivative of {v.derivative_of!r}, "
                                     f"which is not a continuous Real of this FMU")
        object.__setattr__(self, "_index", index)

    def vr(self, name: str) -> int:
        """Value reference of the variable ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"{self.model_name} has no variable {name!r}") from None

    def variable(self, name: str) -> Variable:
        return self.variables[self.vr(name)]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def of_type(self, t: VarType) -> tuple[Variable, ...]:
        """The variables of type ``t``, in value-reference order."""
        if t not in _TYPES:
            raise InputError(f"type must be one of {', '.join(_TYPES)}, got {t!r}")
        return tuple(v for v in self.variables if v.type == t)

    def with_causality(self, *causalities: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality in causalities)

    @property
    def derivatives(self) -> tuple[Variable, ...]:
        """The ``der(x)`` variables, in value-reference order."""
        return tuple(v for v in self.variables if v.derivative_of is not None)

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the continuous states (those with a der() variable), in the order of their derivatives."""
        return tuple(v.derivative_of for v in self.derivatives)  # type: ignore[misc]

    @property
    def initial_unknowns(self) -> tuple[Variable, ...]:
        """ModelStructure/InitialUnknowns (FMI 2.0): outputs with initial calculated/approx, calculated parameters,
        and the states and derivatives with initial calculated/approx; in value-reference order."""
        states = set(self.states)
        return tuple(v for v in self.variables
                     if (v.causality == "output" and v.initial in ("calculated", "approx"))
                     or v.causality == "calculatedParameter"
                     or ((v.name in states or v.derivative_of is not None) and v.initial in ("calculated", "approx")))

    def unit(self, name: str) -> Unit:
        """The definition of the unit ``name``."""
        for u in self.units:
            if u.name == name:
                return u
        raise KeyError(f"{self.model_name} defines no unit {name!r}")


# ---- units ------------------------------------------------------------------------------------------
_BASE = ("kg", "m", "s", "rad")
_STATE_EXPONENTS: tuple[dict[str, int], ...] = ({"m": 1}, {"m": 1, "s": -1}, {"rad": 1}, {"rad": 1, "s": -1})
_NAMED_UNITS: dict[str, dict[str, int]] = {
    "1": {}, "kg": {"kg": 1}, "1/kg": {"kg": -1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "s": {"s": 1}, "1/s": {"s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2}, "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1}, "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
}
_K_UNITS = ("N/m", "N.s/m", "N/rad", "N.s/rad")


def _unit_name(exps: Mapping[str, int]) -> str:
    """Name of a product of base units, e.g. {m: -2, s: 1} -> 's/m2'."""
    def factor(base: str, e: int) -> str:
        return base if e == 1 else f"{base}{e}"
    num = [factor(b, exps[b]) for b in _BASE if exps.get(b, 0) > 0]
    den = [factor(b, -exps[b]) for b in _BASE if exps.get(b, 0) < 0]
    text = ".".join(num) or "1"
    if den:
        text += "/" + (den[0] if len(den) == 1 else "(" + ".".join(den) + ")")
    return text


def _q_exponents(i: int, j: int) -> dict[str, int]:
    """Base-unit exponents of Q[i,j] (0-based) such that x^T Q x is dimensionless."""
    exps = {b: -_STATE_EXPONENTS[i].get(b, 0) - _STATE_EXPONENTS[j].get(b, 0) for b in _BASE}
    return {b: e for b, e in exps.items() if e}


def _units(variables: Sequence[Variable], extra: Mapping[str, Mapping[str, int]] = {}) -> tuple[Unit, ...]:
    """Unit definitions of the units used by ``variables``, in order of first use."""
    known = {**_NAMED_UNITS, **extra}
    out: dict[str, Unit] = {}
    for v in variables:
        if v.unit is not None and v.unit not in out:
            out[v.unit] = Unit(v.unit, **known[v.unit])
    return tuple(out.values())


def _real(name: str, causality: str, variability: str, initial: str | None, unit: str | None,
          start: float | None, description: str, **kw: object) -> Variable:
    return Variable(name, "Real", causality, variability, initial, unit,
                    None if start is None else float(start), description, **kw)  # type: ignore[arg-type]


# ---- the plant --------------------------------------------------------------------------------------
def plant_interface(params: "Params", x0: Sequence[float], h_max: float) -> Interface:
    """The plant FMU ``IpocPlant``: eq. (4), input u (N), the state as outputs, the parameters m0, m1 (kg),
    l (m), g (m/s2), the initial state x_d0..dphi0 and h_max (s, RK4 sub-step bound) with these start values,
    and der(x_d)..der(dphi), eq. (4)'s right-hand side at the current state and input (Model Exchange)."""
    from ..params import Params

    if not isinstance(params, Params):
        raise TypeError(f"params must be an ipoc_cosim.params.Params, got {type(params).__name__}")
    h_max = positive(h_max, "h_max", "s")
    x0 = tuple(finite(v, f"x0[{i}]") for i, v in enumerate(x0))
    if len(x0) != 4:
        raise InputError(f"x0 must have 4 entries (x_d, dx_d, phi, dphi), got {len(x0)}")

    par, fixed, exact = "parameter", "fixed", "exact"
    state_desc = ("Cart position", "Cart velocity", "Pendulum angle from the upright", "Pendulum angular velocity")
    variables = [_real("u", "input", "continuous", None, "N", 0.0,
                       "Force on the cart (held constant over a communication step)")]
    for n, un, d in zip(STATE_NAMES, STATE_UNITS, state_desc):
        variables.append(_real(n, "output", "continuous", "calculated", un, None, f"{d} at the end of the last step",
                               dependencies=(n,), initial_dependencies=(f"{n}0",)))
    variables += [
        _real("m0", par, fixed, exact, "kg", params.m0, "Cart mass (> 0)"),
        _real("m1", par, fixed, exact, "kg", params.m1, "Pendulum mass (> 0)"),
        _real("l", par, fixed, exact, "m", params.l, "Pendulum length l of eq. (4) (> 0)"),
        _real("g", par, fixed, exact, "m/s2", params.g,
              "Gravitational acceleration (> 0; the paper's printed 0.3 is a typo)"),
    ]
    init_desc = ("Initial cart position", "Initial cart velocity", "Initial pendulum angle",
                 "Initial pendulum angular velocity")
    for n, un, d, v in zip(STATE_NAMES, STATE_UNITS, init_desc, x0):
        variables.append(_real(f"{n}0", par, fixed, exact, un, v, f"{d} (shown in {n} from the moment it is set)"))
    variables.append(_real("h_max", par, fixed, exact, "s", h_max,
                           "Longest internal RK4 sub-step (> 0): each communication step h uses ceil(h/h_max) "
                           "equal sub-steps"))
    # eq. (4): der(x_d) = dx_d, der(phi) = dphi; the accelerations depend on phi, dphi, u (not on x_d).
    accel = ("phi", "dphi", "u")
    accel0 = ("u", "phi0", "dphi0", "m0", "m1", "l", "g")
    ders = (("x_d", "m/s", "Cart velocity dx_d/dt = dx_d", ("dx_d",), ("dx_d0",)),
            ("dx_d", "m/s2", "Cart acceleration d(dx_d)/dt of eq. (4) at the current state and input", accel,
             accel0),
            ("phi", "rad/s", "Pendulum angular velocity dphi/dt = dphi", ("dphi",), ("dphi0",)),
            ("dphi", "rad/s2", "Pendulum angular acceleration d(dphi)/dt of eq. (4) at the current state and input",
             accel, accel0))
    for n, un, d, deps, deps0 in ders:
        variables.append(_real(f"der({n})", "local", "continuous", "calculated", un, None, d,
                               dependencies=deps, derivative_of=n, initial_dependencies=deps0))
    description = ("Inverted pendulum on a cart, eq. (4) of Nguyen & Tran, ETASR 2023 (doi:10.48084/etasr.6577): "
                   "input force u, outputs the state x = [x_d, dx_d, phi, dphi] at the end of the last step. "
                   "Each communication step h is integrated by ceil(h/h_max) classic RK4 sub-steps with u held "
                   "constant; the initial-state parameters show in the outputs as soon as they are set. "
                   f"Start values: m0 = {params.m0:g} kg, m1 = {params.m1:g} kg, l = {params.l:g} m, "
                   f"g = {params.g:g} m/s2, h_max = {h_max:g} s.")
    return Interface("plant", PLANT_MODEL_NAME, description, tuple(variables), _units(variables))


# ---- the controllers --------------------------------------------------------------------------------
_THEOREM_LABEL = {
    "theorem1": "Theorem 1 (common Lyapunov matrix, LMIs (11))",
    "theorem2": "Theorem 2 (decay rate alpha and output constraint ||y|| <= lambda, LMIs (13)-(17))",
    "lqr": "LQR baseline on the linearisation at the origin (the same gain in all 16 rules)",
    "fuzzy": "fuzzy Lyapunov design (V = x^T Z(phi)^-1 x, Z(phi) = w0(phi) Z_a + w1(phi) Z_b)",
}
_PREMISES = ("s1 = 1/(m0 + m1 sin^2 phi)", "s2 = cos phi", "s3 = sin(phi)/phi", "s4 = dphi sin phi")
_META_REALS = (("alpha", "1/s", "Decay rate alpha of Theorem 2 (informational)"),
               ("lambda", None, "Output bound lambda, ||y|| <= lambda with y = C x (informational)"),
               ("mu", "N", "Input bound mu, |u| <= mu (informational)"),
               ("certificate_margin", None, "Smallest eigenvalue margin of the design's LMIs re-evaluated in numpy "
                                            "(informational)"))


def controller_model_name(design: "Design | str") -> str:
    """FMU model name (= modelIdentifier, class name) of a design's controller: 'Pdc' + CamelCase(name).

    theorem1 -> PdcTheorem1, theorem2 -> PdcTheorem2, lqr -> PdcLqr, theorem2_region -> PdcTheorem2Region.
    ``design`` is a :class:`~ipoc_cosim.design.Design` (its ``name``) or the name itself.
    """
    name = design if isinstance(design, str) else design.name
    parts = [p for p in re.split(r"[^0-9A-Za-z]+", name) if p]
    if not parts:
        raise InputError(f"design name {name!r} has no letters or digits to make a model name from")
    return "Pdc" + "".join(p[:1].upper() + p[1:] for p in parts)


def check_model_name(model_name: str) -> str:
    """``model_name`` if it can name a controller FMU (an identifier, not reserved); else InputError."""
    if not _IDENTIFIER.match(model_name):
        raise InputError(f"model_name must be an identifier ([A-Za-z_][A-Za-z0-9_]*), got {model_name!r}")
    if model_name in _RESERVED:
        raise InputError(f"model_name {model_name!r} is reserved")
    return model_name


def _controller_description(design: "Design", model_name: str) -> str:
    p, b = design.params, design.box
    parts = [f"T-S fuzzy PDC controller {model_name} (design '{design.name}'): "
             f"{_THEOREM_LABEL.get(design.theorem, design.theorem)}, on the {design.variant} T-S model of the "
             f"inverted pendulum on a cart (m0 = {p.m0:g} kg, m1 = {p.m1:g} kg, l = {p.l:g} m, g = {p.g:g} m/s2), "
             f"box |phi| <= {b.phi_max:.6g} rad, |dphi| <= {b.dphi_max:.6g} rad/s."]
    extras = [f"{k} = {v:.6g}" for k, v in (("alpha", design.alpha), ("lambda", design.lam), ("mu", design.mu))
              if v is not None]
    extras.append("region containment " + ("on" if design.region else "off"))
    if design.certificate.margins:
        extras.append(f"certificate: min LMI eigenvalue margin {design.certificate.min_margin:.3e}")
    if design.solver:
        extras.append(f"solver {design.solver} ({design.status or '-'})")
    parts.append(" " + ", ".join(extras) + ".")
    parts.append(" u = -sum_r h_r(x) K[r,:] x (direct feedthrough), V = x^T Q x, in_box = the state is in the box, "
                 "in_region = V <= c_star in the box (the certified set).")
    return "".join(parts)


def _controller_metadata(design: "Design") -> dict[str, object]:
    """A controller's constants: the certified level c_star (0 without a certified set) and the design's metadata."""
    margin = design.certificate.min_margin if design.certificate.margins else None
    cs = design.certified_set()
    return {"c_star": cs.c if cs is not None else 0.0, "alpha": design.alpha, "lambda": design.lam, "mu": design.mu,
            "certificate_margin": margin if margin is not None and math.isfinite(margin) else None,
            "region": bool(design.region), "theorem": str(design.theorem), "variant": str(design.variant)}


def controller_interface(design: "Design", model_name: str | None = None) -> Interface:
    """A PDC controller FMU with ``design``'s gains K (16x4), premise bounds (4x2), Q (4x4), design-model masses
    and box baked in as parameter start values, and its metadata as constants. ``model_name`` defaults to
    :func:`controller_model_name`."""
    from ..design import Design

    if not isinstance(design, Design):
        raise TypeError(f"design must be an ipoc_cosim.design.Design, got {type(design).__name__}")
    if design.law == "fuzzy-lyapunov":
        return fuzzy_controller_interface(design, model_name)
    model_name = check_model_name(model_name or controller_model_name(design))
    metadata = _controller_metadata(design)
    return controller_interface_from_values(
        model_name, _controller_description(design, model_name), K=design.K.tolist(), bounds=design.bounds.tolist(),
        Q=design.Q.tolist(), m0=design.params.m0, m1=design.params.m1, phi_max=design.box.phi_max,
        dphi_max=design.box.dphi_max, metadata=metadata)


def controller_interface_from_values(model_name: str, description: str, *, K: Sequence[Sequence[float]],
                                     bounds: Sequence[Sequence[float]], Q: Sequence[Sequence[float]], m0: float,
                                     m1: float, phi_max: float, dphi_max: float,
                                     metadata: Mapping[str, object]) -> Interface:
    """A controller interface from the numbers themselves: K (16x4), bounds (4x2: [s_min, s_max]), Q (4x4),
    m0, m1 (kg), phi_max (rad), dphi_max (rad/s); ``metadata``: the Real ones (alpha, lambda, mu,
    certificate_margin) present when not None, region (bool), theorem, variant (str)."""
    inp, out, par = "input", "output", "parameter"
    cont, fixed, tun, exact, calc = "continuous", "fixed", "tunable", "exact", "calculated"
    if len(K) != 16 or any(len(row) != 4 for row in K) or len(bounds) != 4 or any(len(b) != 2 for b in bounds) \
            or len(Q) != 4 or any(len(row) != 4 for row in Q):
        raise InputError("controller interface: K must be 16x4, bounds 4x2, Q 4x4")

    variables = [_real(n, inp, cont, None, un, 0.0, f"State {n} of the plant (x = [x_d, dx_d, phi, dphi])")
                 for n, un in zip(STATE_NAMES, STATE_UNITS)]
    variables += [
        _real("u", out, cont, calc, "N", None, "Control force u = -sum_r h_r(x) K[r,:] x (PDC law, eq. (10)); "
              "direct feedthrough from the inputs", dependencies=STATE_NAMES,
              initial_dependencies=STATE_NAMES + K_NAMES + BOUND_NAMES + ("m0", "m1")),
        _real("V", out, cont, calc, "1", None, "Lyapunov function V = x^T Q x of the design (Q = Z^-1)",
              dependencies=STATE_NAMES, initial_dependencies=STATE_NAMES + Q_NAMES),
    ]
    for i in range(16):
        b = ((i >> 3) & 1, (i >> 2) & 1, (i >> 1) & 1, i & 1)
        for j in range(4):
            variables.append(_real(
                f"K[{i + 1},{j + 1}]", par, tun, exact, _K_UNITS[j], K[i][j],
                f"PDC gain of rule {i + 1} (b1 b2 b3 b4 = {b[0]}{b[1]}{b[2]}{b[3]}; b_k = 0: the weight of s_k at "
                f"its lower bound) on {STATE_NAMES[j]}"))
    premise_units = ("1/kg", "1", "1", "rad/s")
    for side, col, word in (("s_min", 0, "Lower"), ("s_max", 1, "Upper")):
        for k in range(4):
            variables.append(_real(f"{side}[{k + 1}]", par, tun, exact, premise_units[k], bounds[k][col],
                                   f"{word} bound of premise {_PREMISES[k]} over the box"))
    variables += [
        _real("m0", par, fixed, exact, "kg", m0, "Cart mass of the design model, used by premise s1 (> 0)"),
        _real("m1", par, fixed, exact, "kg", m1,
              "Pendulum mass of the design model, used by premise s1 (> 0)"),
        _real("phi_max", par, fixed, exact, "rad", phi_max,
              "Modelling box |phi| <= phi_max, in (0, pi/2); sets in_box"),
        _real("dphi_max", par, fixed, exact, "rad/s", dphi_max,
              "Modelling box |dphi| <= dphi_max (> 0); sets in_box"),
    ]
    q_units: dict[str, dict[str, int]] = {}
    for i in range(4):
        for j in range(4):
            exps = _q_exponents(i, j)
            un = _unit_name(exps)
            q_units[un] = exps
            variables.append(_real(f"Q[{i + 1},{j + 1}]", par, tun, exact, un, Q[i][j],
                                   f"Lyapunov matrix entry ({STATE_NAMES[i]}, {STATE_NAMES[j]}), V = x^T Q x"))
    variables.append(_real("c_star", "local", "constant", exact, "1", finite(metadata.get("c_star", 0.0), "c_star"),
                           "Certified level c*: {V <= c*} lies in the box, so a state there is certified to "
                           "converge (the design's certificate); 0: no certificate (LQR)"))
    for name, un, desc in _META_REALS:
        if metadata.get(name) is not None:
            variables.append(_real(name, "local", "constant", exact, un, finite(metadata[name], name), desc))
    variables += [
        Variable("in_box", "Boolean", out, "discrete", calc, None, None,
                 "True while |phi| <= phi_max and |dphi| <= dphi_max (the T–S model is exact there)",
                 dependencies=STATE_NAMES, initial_dependencies=STATE_NAMES + ("phi_max", "dphi_max")),
        Variable("in_region", "Boolean", out, "discrete", calc, None, None,
                 "True while V <= c_star and the state is in the box: inside the certified set, from where the "
                 "design's certificate guarantees convergence (never true without a certificate, c_star = 0)",
                 dependencies=STATE_NAMES, initial_dependencies=STATE_NAMES + Q_NAMES + ("phi_max", "dphi_max")),
        Variable("region", "Boolean", "local", "constant", exact, None, bool(metadata.get("region", False)),
                 "Whether the design imposed region containment (invariant ellipsoid inside the box; "
                 "informational)"),
        Variable("theorem", "String", "local", "constant", exact, None, str(metadata.get("theorem", "")),
                 "Design method: theorem1, theorem2 or lqr (informational)"),
        Variable("variant", "String", "local", "constant", exact, None, str(metadata.get("variant", "")),
                 "T–S model variant the design was made on: exact or paper (informational)"),
    ]
    return Interface("pdc", model_name, description, tuple(variables), _units(variables, q_units))



# ---- the fuzzy-Lyapunov controllers ------------------------------------------------------------------
#: The fuzzy law's gains G[j,c] (j = 1..16 in the rule numbering, c = 1..4) and the vertex matrices of Z(phi).
G_NAMES: tuple[str, ...] = tuple(f"G[{r},{c}]" for r in range(1, 17) for c in range(1, 5))
ZA_NAMES: tuple[str, ...] = tuple(f"Z_a[{i},{j}]" for i in range(1, 5) for j in range(1, 5))
ZB_NAMES: tuple[str, ...] = tuple(f"Z_b[{i},{j}]" for i in range(1, 5) for j in range(1, 5))
_G_UNITS = ("N.m", "N.m/s", "N.rad", "N.rad/s")  # G_j Z^-1 x is a force: G[j,c] has the unit of N times x_c
_FUZZY_LAW = ("u = -sum_j h_j(x) G[j,:] Z(phi)^-1 x with Z(phi) = w0(phi) Z_a + w1(phi) Z_b, w0 = (s_max[2] - "
              "cos phi)/(s_max[2] - s_min[2]) (cos phi clipped to its bounds)")


def fuzzy_controller_interface(design: "Design", model_name: str | None = None) -> Interface:
    """The controller FMU of a fuzzy-Lyapunov design (``design.law == "fuzzy-lyapunov"``): its gains G (16x4),
    Z_a (= ``design.Z``), Z_b, premise bounds, design-model masses and box as parameter start values, its
    metadata as constants; outputs u, V = x^T Z(phi)^-1 x, in_box and in_region (V <= c_star in the box)."""
    from ..design import Design

    if not isinstance(design, Design):
        raise TypeError(f"design must be an ipoc_cosim.design.Design, got {type(design).__name__}")
    if design.law != "fuzzy-lyapunov":
        raise InputError(f"{design.name}: a fuzzy controller FMU needs a fuzzy-Lyapunov design, got law {design.law}")
    model_name = check_model_name(model_name or controller_model_name(design))
    metadata = _controller_metadata(design)
    description = _controller_description(design, model_name).replace(
        " u = -sum_r h_r(x) K[r,:] x (direct feedthrough), V = x^T Q x,",
        f" {_FUZZY_LAW} (direct feedthrough), V = x^T Z(phi)^-1 x,")
    return fuzzy_controller_interface_from_values(
        model_name, description, G=design.G.tolist(), Za=design.Z.tolist(), Zb=design.Zb.tolist(),
        bounds=design.bounds.tolist(), m0=design.params.m0, m1=design.params.m1, phi_max=design.box.phi_max,
        dphi_max=design.box.dphi_max, metadata=metadata)


def _z_exponents(i: int, j: int) -> dict[str, int]:
    """Base-unit exponents of Z[i,j] (0-based): Z^-1 has Q's units, so Z[i,j] has those of x_i x_j."""
    return {b: -e for b, e in _q_exponents(i, j).items()}


def fuzzy_controller_interface_from_values(model_name: str, description: str, *, G: Sequence[Sequence[float]],
                                           Za: Sequence[Sequence[float]], Zb: Sequence[Sequence[float]],
                                           bounds: Sequence[Sequence[float]], m0: float, m1: float, phi_max: float,
                                           dphi_max: float, metadata: Mapping[str, object]) -> Interface:
    """A fuzzy controller interface from the numbers: G (16x4), Z_a, Z_b (4x4), bounds (4x2), m0, m1 (kg), box.

    The PDC controller's table (:func:`controller_interface_from_values`) with G[j,c] in place of K[r,c] and
    Z_a[i,j], Z_b[i,j] in place of Q[i,j] (same value references for G; c_star and the metadata 16 later)."""
    from dataclasses import replace

    if len(G) != 16 or any(len(row) != 4 for row in G) or any(
            len(Z) != 4 or any(len(row) != 4 for row in Z) for Z in (Za, Zb)):
        raise InputError("fuzzy controller interface: G must be 16x4, Z_a and Z_b 4x4")
    base = controller_interface_from_values(model_name, description, K=G, bounds=bounds,
                                            Q=[[0.0] * 4 for _ in range(4)], m0=m0, m1=m1, phi_max=phi_max,
                                            dphi_max=dphi_max, metadata=metadata)
    gains = G_NAMES + BOUND_NAMES + ("m0", "m1")
    z_deps = ZA_NAMES + ZB_NAMES + ("s_min[2]", "s_max[2]")  # w0(phi) weighs by the bounds of s2 = cos phi
    z_units: dict[str, dict[str, int]] = {"N.m": {"kg": 1, "m": 2, "s": -2}, "N.m/s": {"kg": 1, "m": 2, "s": -3},
                                          "N.rad": {"kg": 1, "m": 1, "s": -2, "rad": 1},
                                          "N.rad/s": {"kg": 1, "m": 1, "s": -3, "rad": 1}}
    variables: list[Variable] = []
    for v in base.variables:
        if v.name in K_NAMES:
            r, c = K_NAMES.index(v.name) // 4, K_NAMES.index(v.name) % 4
            variables.append(replace(v, name=G_NAMES[4 * r + c], unit=_G_UNITS[c], description=v.description.replace(
                "PDC gain of rule", "Fuzzy-law gain G of rule").replace(f" on {STATE_NAMES[c]}",
                                                                         f", column {c + 1}")))
        elif v.name == "Q[1,1]":
            for label, Z, names in (("a", Za, ZA_NAMES), ("b", Zb, ZB_NAMES)):
                where = "|phi| = phi_max (w0 = 1)" if label == "a" else "phi = 0 (w1 = 1)"
                for k, n in enumerate(names):
                    i, j = divmod(k, 4)
                    exps = _z_exponents(i, j)
                    un = _unit_name(exps)
                    z_units[un] = exps
                    variables.append(_real(n, "parameter", "tunable", "exact", un, Z[i][j],
                                           f"Z_{label} entry ({STATE_NAMES[i]}, {STATE_NAMES[j]}): Z(phi) at {where}"))
        elif v.name in Q_NAMES:
            continue
        elif v.name == "u":
            variables.append(replace(v, description=f"Control force {_FUZZY_LAW}; direct feedthrough from the inputs",
                                     initial_dependencies=STATE_NAMES + gains + ZA_NAMES + ZB_NAMES))
        elif v.name == "V":
            variables.append(replace(v, description="Fuzzy Lyapunov function V = x^T Z(phi)^-1 x of the design",
                                     initial_dependencies=STATE_NAMES + z_deps))
        elif v.name == "in_region":
            variables.append(replace(v, initial_dependencies=STATE_NAMES + z_deps + ("phi_max", "dphi_max")))
        elif v.name == "theorem":
            variables.append(replace(v, description="Design method: fuzzy (informational)"))
        else:
            variables.append(v)
    return Interface("fuzzy", model_name, description, tuple(variables), _units(variables, z_units))
