"""The FMUs' variable reference (``docs/fmus.md``), generated from the interface tables and a plant interface
the caller gives (its start values are shown): ``python docs/generate.py --fmus`` writes it for the paper's
case."""
from __future__ import annotations

from .interface import DEFAULT_EXPERIMENT, PLANT_MODEL_NAME, Interface, Variable, controller_interface_from_values
from .interface import fuzzy_controller_interface_from_values

__all__ = ["MARKDOWN_COMMAND", "markdown", "markdown_table"]

MARKDOWN_COMMAND = "python docs/generate.py --fmus"


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|")


def _start_cell(v: Variable, starts: bool) -> str:
    if v.start is None:
        return ""
    if not starts and v.causality in ("parameter", "local"):
        return "design"
    if isinstance(v.start, bool):
        return "true" if v.start else "false"
    return f"`{v.start!r}`" if isinstance(v.start, float) else f"`{v.start}`"


def _deps(names: tuple[str, ...] | None) -> str:
    if names is None:
        return "all knowns"
    if not names:
        return "nothing"
    return ", ".join(f"`{n}`" for n in names) if len(names) <= 8 else f"{len(names)} variables: " + ", ".join(
        f"`{n}`" for n in names[:6]) + ", …"


def markdown_table(interface: Interface, *, starts: bool = True) -> str:
    """One FMU's variables as a Markdown table (vr = value reference), its ModelStructure and its units.
    ``starts=False`` writes "design" for the start values of parameters and constants."""
    lines = ["| vr | name | type | causality | variability | initial | unit | start | description |",
             "|---:|---|---|---|---|---|---|---|---|"]
    for vr, v in enumerate(interface.variables):
        lines.append(f"| {vr} | `{_cell(v.name)}` | {v.type} | {v.causality} | {v.variability} | {v.initial or ''} "
                     f"| {_cell(v.unit or '')} | {_cell(_start_cell(v, starts))} | {_cell(v.description)} |")
    lines += ["", "ModelStructure (dependencies):", ""]
    for what, variables, attr in (("Outputs", interface.with_causality("output"), "dependencies"),
                                  ("Derivatives", interface.derivatives, "dependencies"),
                                  ("InitialUnknowns", interface.initial_unknowns, "initial_dependencies")):
        for v in variables:
            lines.append(f"- {what}: `{v.name}` ← {_deps(getattr(v, attr))}")
    lines += ["", "Units: " + "; ".join(
        f"`{u.name}` = " + (" ".join(f"{b}^{e}" if e != 1 else b for b, e in u.exponents.items()) or "1")
        for u in interface.units) + "."]
    return "\n".join(lines)


def markdown(plant: Interface, starts_note: str) -> str:
    """docs/fmus.md: the plant ``plant`` (its start values shown; ``starts_note``: the sentence saying whose they
    are) and the controller layouts, PDC and fuzzy-Lyapunov (start values: the design's)."""
    pdc = _controller_layout()
    t0, t1, dt = DEFAULT_EXPERIMENT
    return "\n".join([
        "# FMU variable reference",
        "",
        "Generated from the interface tables of `ipoc_cosim/fmu/interface.py` (the one place the FMUs' variables",
        "are declared; every backend, the modelDescription writer and the validator read them) by",
        f"`{MARKDOWN_COMMAND}`; `tests/test_docs_fmus.py` checks that this file is that command's output.",
        "",
        "The value reference (vr) of a variable is its row: Reals first, then Booleans, then Strings, the same in",
        "the pythonfmu and the native FMUs. Dependencies follow FMI 2.0: Outputs and Derivatives depend on inputs",
        "and continuous states, InitialUnknowns on inputs and parameters. Every FMU's DefaultExperiment is",
        f"{t0:g}–{t1:g} s with a step of {dt:g} s.",
        "",
        f"## `{PLANT_MODEL_NAME}`: the plant",
        "",
        "Eq. (4): input force u, the state as outputs, each communication step h integrated by ceil(h/h_max) RK4",
        "sub-steps with u held; `der(...)` is eq. (4)'s right-hand side at the current state and input (for Model",
        f"Exchange). {starts_note}",
        "",
        markdown_table(plant),
        "",
        "## `Pdc<Name>`: one PDC controller per design",
        "",
        "`PdcTheorem1`, `PdcTheorem2`, `PdcLqr`, … (the model name is `Pdc` + the design name in CamelCase).",
        "u = −Σ_r h_r(x) K[r,:] x, direct feedthrough from the inputs; the design's gains K, premise bounds, Q,",
        "masses and box are the parameters' start values. `c_star`, the certified level (0 without a certificate),",
        "follows `Q[4,4]`; `alpha`, `lambda`, `mu`, `certificate_margin` are present only when the design defines",
        "them (in this order, after `c_star`): the value references of `in_box`, `in_region`, `region`, `theorem`,",
        "`variant` follow the last Real present. `in_region` (V ≤ c_star inside the box) says the state is in the",
        "certified set. Informational metadata are constants: no call can change them.",
        "",
        markdown_table(pdc, starts=False),
        "",
        "## `Pdc<Name>` of a fuzzy-Lyapunov design (`design --lyapunov fuzzy`)",
        "",
        "The same table with the fuzzy law's gains `G[j,c]` where `K[r,c]` is and the vertex matrices `Z_a[i,j]`,",
        "`Z_b[i,j]` of Z(φ) = w₀(φ) Z_a + w₁(φ) Z_b where `Q[i,j]` is (so `c_star` and the metadata come 16 later):",
        "u = −Σ_j h_j(x) G[j,:] Z(φ)⁻¹x, V = xᵀZ(φ)⁻¹x, w₀ = (s_max[2] − cos φ)/(s_max[2] − s_min[2]) with",
        "cos φ clipped to its bounds; `in_region` is V ≤ c_star inside the box.",
        "",
        markdown_table(_fuzzy_layout(), starts=False),
        "",
    ])


def _controller_layout() -> Interface:
    """A controller interface with every optional metadata variable, for the reference table."""
    eye = [[float(i == j) for j in range(4)] for i in range(4)]
    return controller_interface_from_values(
        "PdcName", "-", K=[[0.0] * 4 for _ in range(16)], bounds=[[0.0, 1.0]] * 4, Q=eye, m0=1.0, m1=1.0,
        phi_max=1.0, dphi_max=1.0,
        metadata={"alpha": 1.0, "lambda": 1.0, "mu": 1.0, "certificate_margin": 1.0, "region": False,
                  "theorem": "-", "variant": "-"})


def _fuzzy_layout() -> Interface:
    """A fuzzy-Lyapunov controller interface with every optional metadata variable, for the reference table."""
    eye = [[float(i == j) for j in range(4)] for i in range(4)]
    return fuzzy_controller_interface_from_values(
        "PdcName", "-", G=[[0.0] * 4 for _ in range(16)], Za=eye, Zb=eye, bounds=[[0.0, 1.0]] * 4, m0=1.0, m1=1.0,
        phi_max=1.0, dphi_max=1.0,
        metadata={"alpha": 1.0, "lambda": 1.0, "mu": 1.0, "certificate_margin": 1.0, "region": False,
                  "theorem": "-", "variant": "-"})
