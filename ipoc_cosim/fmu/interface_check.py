"""The interface an FMU of this project should have, inferred from its own start values (:func:`interface_of`),
and what differs between a model description and an interface (:func:`compare_with_interface`); a controller's
gains read by the interface table's names (:func:`gain_names`, :func:`pdc_gains`, :func:`fuzzy_gains`).

The model descriptions are fmpy's (an FMI 3.0 one through :func:`.validate3.scalar_view`).
"""
from __future__ import annotations

from typing import Any, Mapping

from ..errors import InputError
from .interface import (BOUND_NAMES, G_NAMES, K_NAMES, PLANT_MODEL_NAME, Q_NAMES, STATE_NAMES, ZA_NAMES, ZB_NAMES,
                        Interface, controller_interface_from_values, fuzzy_controller_interface_from_values,
                        plant_interface)
from .model_description import start_text

__all__ = ["FUZZY_GAIN_NAMES", "PDC_GAIN_NAMES", "compare_with_interface", "fuzzy_gains", "gain_names",
           "interface_of", "pdc_gains", "starts_of"]


def starts_of(md: Any) -> dict[str, Any]:
    """Variable name -> declared start value (None where none) of fmpy's model description ``md``."""
    return {v.name: v.start for v in md.modelVariables}


def interface_of(md: Any) -> Interface:
    """The interface an FMU of this project with the model description ``md`` (fmpy's) should have, built from
    its own start values (a missing gain, bound, Q entry or metadata variable takes a placeholder: the
    comparison reports it; the plant's m0, m1, l, g and a controller's m0, m1, phi_max, dphi_max take none).
    InputError if it is neither the plant nor a controller, or its start values cannot make one, naming the
    variable."""
    by_name = {v.name: v for v in md.modelVariables}
    start = starts_of(md)
    u = by_name.get("u")

    def real(name: str, default: float) -> float:
        try:
            return float(start[name]) if start.get(name) is not None else default
        except ValueError:
            raise InputError(f"start value of {name} is not a number: {start[name]!r}") from None

    def declared(name: str, what: str) -> float:
        """A start value the interface cannot be made without (no placeholder stands in for a plant's or a
        controller's parameters)."""
        if start.get(name) is None:
            raise InputError(f"{what}: declares no start value of {name}, so its interface cannot be inferred")
        return real(name, 0.0)

    if md.modelName == PLANT_MODEL_NAME and u is not None and u.causality == "input":
        from ..params import Params

        p = {n: declared(n, "plant FMU") for n in ("m0", "m1", "l", "g")}
        try:
            params = Params(**p)
            return plant_interface(params, [real(f"{n}0", 0.0) for n in STATE_NAMES], real("h_max", 1e-3))
        except (TypeError, ValueError) as exc:
            raise InputError(f"plant FMU: {exc}") from None
    if u is None or u.causality != "output":
        raise InputError("neither the plant FMU (input u) nor a controller FMU (output u) of ipoc_cosim")
    m0, m1, phi_max, dphi_max = (declared(n, "controller FMU") for n in ("m0", "m1", "phi_max", "dphi_max"))
    try:
        bounds = [[real(f"s_min[{k}]", 0.0), real(f"s_max[{k}]", 1.0)] for k in range(1, 5)]
        Q = [[real(f"Q[{i},{j}]", float(i == j)) for j in range(1, 5)] for i in range(1, 5)]
        meta: dict[str, object] = {n: real(n, 0.0) for n in ("alpha", "lambda", "mu", "certificate_margin")
                                   if n in start}
        meta["c_star"] = real("c_star", 0.0)
        meta["region"] = start.get("region") in (True, "true", "1")
        meta["theorem"], meta["variant"] = str(start.get("theorem") or ""), str(start.get("variant") or "")
        if "G[1,1]" in start:  # a fuzzy-Lyapunov controller
            G = [[real(f"G[{r},{c}]", 0.0) for c in range(1, 5)] for r in range(1, 17)]
            Za, Zb = ([[real(f"Z_{ab}[{i},{j}]", float(i == j)) for j in range(1, 5)] for i in range(1, 5)]
                      for ab in "ab")
            return fuzzy_controller_interface_from_values(
                md.modelName, md.description or "-", G=G, Za=Za, Zb=Zb, bounds=bounds, m0=m0, m1=m1,
                phi_max=phi_max, dphi_max=dphi_max, metadata=meta)
        K = [[real(f"K[{r},{c}]", 0.0) for c in range(1, 5)] for r in range(1, 17)]
        return controller_interface_from_values(md.modelName, md.description or "-", K=K, bounds=bounds, Q=Q,
                                                m0=m0, m1=m1, phi_max=phi_max, dphi_max=dphi_max, metadata=meta)
    except (TypeError, ValueError) as exc:
        raise InputError(f"controller FMU: {exc}") from None


PDC_GAIN_NAMES = [*K_NAMES, *BOUND_NAMES, *Q_NAMES]  # the interface table's names, in its order


FUZZY_GAIN_NAMES = [*G_NAMES, *BOUND_NAMES, *ZA_NAMES, *ZB_NAMES]


def gain_names(start: Mapping[str, Any]) -> list[str]:
    """The gain variables of a controller FMU: a fuzzy-Lyapunov one (G, Z_a, Z_b) or a PDC one (K, Q)."""
    return FUZZY_GAIN_NAMES if "G[1,1]" in start else PDC_GAIN_NAMES


def fuzzy_gains(values: Mapping[str, float]) -> tuple[list[list[float]], ...]:
    """G (16, 4), bounds (4, 2), Z_a, Z_b (4, 4) of a fuzzy-Lyapunov controller's values."""
    G = [[values[f"G[{r},{c}]"] for c in range(1, 5)] for r in range(1, 17)]
    bounds = [[values[f"s_min[{k}]"], values[f"s_max[{k}]"]] for k in range(1, 5)]
    Za, Zb = ([[values[f"Z_{ab}[{i},{j}]"] for j in range(1, 5)] for i in range(1, 5)] for ab in "ab")
    return G, bounds, Za, Zb


def pdc_gains(values: Mapping[str, float]) -> tuple[list[list[float]], list[list[float]], list[list[float]]]:
    """K (16, 4), bounds (4, 2), Q (4, 4) of a PDC controller's values."""
    K = [[values[f"K[{r},{c}]"] for c in range(1, 5)] for r in range(1, 17)]
    bounds = [[values[f"s_min[{k}]"], values[f"s_max[{k}]"]] for k in range(1, 5)]
    Q = [[values[f"Q[{i},{j}]"] for j in range(1, 5)] for i in range(1, 5)]
    return K, bounds, Q


def _start_text(v: Any) -> str | None:
    if v.start is None:
        return None
    if v.type == "Real":
        return repr(float(v.start))
    if v.type == "Boolean":
        return "true" if v.start in (True, "true", "1") else "false"
    return str(v.start)


def compare_with_interface(md: Any, interface: Interface, *, starts: bool = True) -> list[str]:
    """Differences between a model description (fmpy's) and ``interface``: the variables (order = value
    reference, type, causality, variability, initial, unit, description, derivative, and start values if
    ``starts``), the unit definitions, ModelStructure's Outputs, Derivatives and InitialUnknowns with their
    dependencies, and (if ``starts``) the model's description."""
    problems: list[str] = []
    if md.modelName != interface.model_name:
        problems.append(f"modelName is {md.modelName!r}, expected {interface.model_name!r}")
    if starts and md.description != interface.description:
        problems.append("the model description differs from the interface's")
    got = {v.name: v for v in md.modelVariables}
    missing = [v.name for v in interface.variables if v.name not in got]
    if missing:
        problems.append(f"{interface.kind} FMU lacks the variable{'s' if len(missing) > 1 else ''} "
                        f"{', '.join(missing)}")
    extra = [n for n in got if n not in interface]
    if extra:
        problems.append(f"unexpected variables: {extra}")
    for vr, want in enumerate(interface.variables):
        v = got.get(want.name)
        if v is None:
            continue
        where = f"variable {want.name}"
        initial = "exact" if want.causality == "input" else want.initial  # fmpy fills in FMI's default
        for attr, have, expected in (("value reference", v.valueReference, vr), ("type", v.type, want.type),
                                     ("causality", v.causality, want.causality),
                                     ("variability", v.variability, want.variability),
                                     ("initial", v.initial, initial)):
            if have != expected:
                problems.append(f"{where} has {attr} {have!r}, expected {expected!r}")
        if v.unit != want.unit:
            problems.append(f"{where} has no unit, expected {want.unit!r}" if v.unit is None else
                            f"{where} has unit {v.unit!r}, expected {want.unit!r}")
        if v.description != want.description:
            problems.append(f"{where} has the description {v.description!r}, expected {want.description!r}")
        derivative = v.derivative.name if v.derivative is not None else None
        if derivative != want.derivative_of:
            problems.append(f"{where} is the derivative of {derivative!r}, expected {want.derivative_of!r}")
        if starts:
            expected = start_text(want) if want.start is not None else None
            if _start_text(v) != expected:
                problems.append(f"{where} has start {v.start!r}, expected {expected!r}")

    units = {u.name: {b: getattr(u.baseUnit, b) for b in ("kg", "m", "s", "rad")
                      if u.baseUnit is not None and getattr(u.baseUnit, b)} for u in md.unitDefinitions}
    for unit in interface.units:
        if unit.name not in units:
            problems.append(f"unit {unit.name!r} has no definition")
        elif units[unit.name] != unit.exponents:
            problems.append(f"unit {unit.name!r} is defined as {units[unit.name]}, expected {unit.exponents}")

    def deps(unknowns: Any) -> dict[str, list[str] | None]:
        return {u.variable.name: (sorted(d.name for d in u.dependencies) if u.dependencies is not None else None)
                for u in unknowns}

    def compare(what: str, have: Mapping[str, list[str] | None], want: Mapping[str, list[str] | None]) -> None:
        if set(have) != set(want):
            problems.append(f"ModelStructure/{what} lists {sorted(have)}, expected {sorted(want)}")
        for name in set(have) & set(want):
            if have[name] != want[name]:
                shown = have[name] if have[name] is not None else "none"
                problems.append(f"{what} entry of {name} must declare dependencies on {want[name] or 'nothing'}, "
                                f"got {shown}")

    def table(variables: Any, attr: str) -> dict[str, list[str] | None]:
        return {v.name: (sorted(getattr(v, attr)) if getattr(v, attr) is not None else None) for v in variables}

    compare("Outputs", deps(md.outputs), table(interface.with_causality("output"), "dependencies"))
    compare("Derivatives", deps(md.derivatives), table(interface.derivatives, "dependencies"))
    compare("InitialUnknowns", deps(md.initialUnknowns), table(interface.initial_unknowns, "initial_dependencies"))
    return problems
