"""``documentation/index.html`` of an FMU, generated from its interface table (the FMI 2.0 documentation entry
point): what the model is (the interface's description, with the paper's citation), the design's metadata (a
controller's theorem, variant, alpha, lambda, mu, certificate margin, region, its certified region: the level c*
and the box phi_max, dphi_max), a link to the closed-loop response figure when there is one, the FMU's
capabilities and binaries, and every variable with its value reference, causality, variability, unit, start value
and description. Pure: same interface, same bytes.
"""
from __future__ import annotations

import html
from typing import Sequence

from .interface import Interface, Variable

__all__ = ["documentation_html", "DOCUMENTATION_FILE", "METADATA", "CITATION"]

DOCUMENTATION_FILE = "documentation/index.html"
#: The paper the models and designs come from.
CITATION = ("T. V. A. Nguyen and N. H. Tran, \u201cA T-S Fuzzy Approach with Extended LMI Conditions for Inverted "
            "Pendulum on a Cart\u201d, Engineering, Technology & Applied Science Research, 2023, "
            "doi:10.48084/etasr.6577")
#: A controller's design metadata (constants of its interface), in the order shown.
METADATA: tuple[str, ...] = ("theorem", "variant", "alpha", "lambda", "mu", "certificate_margin", "region", "c_star",
                              "phi_max", "dphi_max")


def _start(v: Variable) -> str:
    if v.start is None:
        return ""
    if v.type == "Real":
        return repr(float(v.start))  # type: ignore[arg-type]
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return str(v.start)


def _row(cells: Sequence[str], tag: str = "td") -> str:
    return "<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>"


def documentation_html(interface: Interface, *, capabilities: Sequence[str] = (),
                       binaries: Sequence[str] = (), figure: str | None = None, caption: str = "") -> bytes:
    """The page (UTF-8) for ``interface``; ``capabilities``: lines on what the FMU supports; ``binaries``: its
    platform folders; ``figure``: the closed-loop response image's path relative to the page, if any, and
    ``caption`` the sentence on what it shows (:meth:`.response.FigureCase.caption`)."""
    name = html.escape(interface.model_name)
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">', f"<title>{name}</title>",
             "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:2px 6px;text-align:left;vertical-align:top}</style>",
             "</head>", "<body>", f"<h1>{name}</h1>", f"<p>{html.escape(interface.description)}</p>",
             f"<p>From: {html.escape(CITATION)}.</p>"]
    meta = [(n, _start(interface.variable(n))) for n in METADATA if n in interface]
    if meta:
        parts += ["<h2>Design</h2>", "<table>", *(_row([n, v]) for n, v in meta), "</table>",
                  "<p>Certified region: {V &lt;= c_star} inside the box |phi| &lt;= phi_max, |dphi| &lt;= dphi_max "
                  "(V: the design's Lyapunov function, output V; c_star = 0: no certified set).</p>"]
    if figure:
        f = html.escape(figure)
        parts += ["<h2>Closed-loop response</h2>",
                  f"<p>{html.escape(caption, quote=False)}</p>",
                  f'<p><a href="{f}"><img src="{f}" alt="closed-loop response" width="700"></a></p>']
    if capabilities or binaries:
        parts += ["<h2>This FMU</h2>", "<ul>", *(f"<li>{html.escape(c)}</li>" for c in capabilities)]
        if binaries:
            parts.append(f"<li>binaries: {html.escape(', '.join(binaries))}</li>")
        parts.append("</ul>")
    parts += ["<h2>Variables</h2>", "<table>",
              _row(["name", "value reference", "causality", "variability", "unit", "start", "description"], "th")]
    parts += [_row([v.name, str(interface.vr(v.name)), v.causality, v.variability, v.unit or "", _start(v),
                    v.description]) for v in interface.variables]
    parts += ["</table>", "</body>", "</html>", ""]
    return "\n".join(parts).encode("utf-8")
