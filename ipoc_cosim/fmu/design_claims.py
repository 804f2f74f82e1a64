"""A controller FMU against the design JSON beside it (``PdcTheorem2.fmu`` -> ``PdcTheorem2.json``, as ``build``
writes it): the gains, bounds, Q and design metadata it declares and what an instance holds must be the design's,
with the certificate holding at the baked gains (:func:`ipoc_cosim.certify.check_baked_gains`,
:func:`ipoc_cosim.certify.check_baked_fuzzy`).
"""
from __future__ import annotations

import os
from typing import Any, Mapping

from .behaviour import has_binary, instantiated_values
from .interface_check import fuzzy_gains, gain_names, pdc_gains, starts_of

__all__ = ["CLAIMS", "baked_gains_problems"]

#: The design metadata a controller FMU declares and the design JSON must agree with.
CLAIMS = ("alpha", "lambda", "mu", "certificate_margin", "c_star", "m0", "m1", "phi_max", "dphi_max")


def _baked(values: Mapping[str, float], design: Any, claims: Mapping[str, Any]) -> list[str]:
    """check_baked_gains (PDC) or check_baked_fuzzy (fuzzy-Lyapunov) on a controller's values."""
    from ..certify import check_baked_fuzzy, check_baked_gains

    if "G[1,1]" in values:
        G, bounds, Za, Zb = fuzzy_gains(values)
        return check_baked_fuzzy(G, Za, Zb, bounds, design, claims)
    K, bounds, Q = pdc_gains(values)
    return check_baked_gains(K, Q, bounds, design, claims)


def baked_gains_problems(path: "str | os.PathLike[str]", md: Any) -> list[str]:
    """What contradicts the design JSON beside a controller FMU (``certify.design_file_for``) in the gains
    K (16, 4), bounds s_min/s_max (4, 2), Q (4, 4) and metadata baked into the FMU (``md``: fmpy's model
    description): :func:`ipoc_cosim.certify.check_baked_gains` on the modelDescription's start values, and the
    values an instance holds (:func:`instantiated_values`) must be those start values (else they are checked
    too). One line each, prefixed with the JSON's name. [] for the plant, for a controller without a design
    JSON beside it, or when the start values are incomplete (the interface comparison reports those)."""
    from ..certify import design_file_for
    from ..design import Design

    by_name = {v.name: v for v in md.modelVariables}
    u = by_name.get("u")
    json_path = design_file_for(path)
    if u is None or u.causality != "output" or json_path is None:
        return []
    start = starts_of(md)
    reals = gain_names(start) + [n for n in CLAIMS if start.get(n) is not None]
    try:
        declared = {n: float(start[n]) for n in reals}
    except (KeyError, TypeError, ValueError):
        return []
    claims: dict[str, Any] = {n: declared[n] for n in CLAIMS if n in declared}
    if "region" in start:
        claims["region"] = start["region"] in (True, "true", "1")
    claims.update({n: str(start[n]) for n in ("theorem", "variant") if start.get(n) is not None})
    try:
        design = Design.load(json_path)
    except ValueError as exc:
        return [f"{json_path.name} (the design beside the FMU) cannot be loaded: {exc}"]
    problems = _baked(declared, design, claims)
    if md.coSimulation is not None and has_binary(path, md):
        try:
            held = dict(zip(reals, instantiated_values(path, md, reals)))
        except Exception as exc:  # noqa: BLE001 — any loading or FMI failure is reported, never raised
            problems.append(f"cannot instantiate the FMU to read the values it carries: {str(exc).strip() or exc!r}")
        else:
            differ = [n for n in reals if held[n] != declared[n]]  # exact: both are the same double when built here
            if differ:
                n = differ[0]
                problems.append(f"an instance holds {len(differ)} value(s) other than the modelDescription's start "
                                f"values, e.g. {n} = {held[n]!r} (start {declared[n]!r})")
                held_claims = {**claims, **{c: held[c] for c in CLAIMS if c in held}}
                problems += [f"as instantiated: {p}" for p in _baked(held, design, held_claims)]
    return [f"{json_path.name}: {p}" for p in problems]
