"""Order of the data exchange at one communication point (variable-level Gauss–Seidel).

Nodes are "read output o" and "set input u". A connection y -> u makes "set u" wait
for "read y" when y is a direct-feedthrough output; "read o" waits for every
connected input that o depends on (modelDescription ModelStructure/Outputs; no
``dependencies`` attribute means all inputs). Outputs that depend on no connected
input are read right after doStep and are available from the start of the exchange.
A cycle is an algebraic loop and is reported by variable names.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import SystemSpecError
from .binding import FmuDescription

__all__ = ["Link", "Node", "Op", "Schedule", "build_schedule"]


@dataclass(frozen=True)
class Link:
    """A resolved connection: instance indices, variable names and value kind."""

    src: int
    output: str
    dst: int
    input: str
    kind: str


@dataclass(frozen=True)
class Op:
    """One batched FMI call: read outputs or set inputs of one instance, one value kind."""

    action: str  # "read" or "set"
    inst: int
    kind: str
    names: tuple[str, ...]


@dataclass
class Schedule:
    """Feedthrough classification and the exchange order.

    Attributes:
        feedthrough: per instance, outputs that depend on a connected input
            (read during the exchange, after their inputs are set).
        exchange: ordered ops; every connected input is set exactly once and every
            feedthrough output is read exactly once.
    """

    feedthrough: list[frozenset[str]]
    exchange: list[Op]


Node = tuple[str, int, str]  # ("out" | "in", instance index, variable name)


def build_schedule(names: Sequence[str], interfaces: Sequence[FmuDescription], links: Sequence[Link]) -> Schedule:
    """Classify feedthrough outputs and order the exchange; raise SystemSpecError on an algebraic loop."""
    connected = [set() for _ in interfaces]
    source: dict[tuple[int, str], Link] = {}
    for link in links:
        connected[link.dst].add(link.input)
        source[(link.dst, link.input)] = link
    feedthrough = [
        frozenset(o for o in iface.outputs if iface.variables[o].kind != "S" and iface.dependencies[o] & connected[i])
        for i, iface in enumerate(interfaces)
    ]
    kind_of = {(i, v.name): v.kind for i, iface in enumerate(interfaces) for v in iface.variables.values()}
    preds: dict[Node, set[Node]] = {}
    for i, iface in enumerate(interfaces):
        for out in iface.outputs:
            if out in feedthrough[i]:
                preds[("out", i, out)] = {("in", i, u) for u in iface.dependencies[out] & connected[i]}
        for u in sorted(connected[i], key=iface.inputs.index):
            link = source[(i, u)]
            preds[("in", i, u)] = {("out", link.src, link.output)} if link.output in feedthrough[link.src] else set()
    order = _node_order(interfaces)
    exchange = _kahn_batched(preds, kind_of, order, names)
    return Schedule(feedthrough=feedthrough, exchange=exchange)


def _node_order(interfaces: Sequence[FmuDescription]) -> dict[Node, int]:
    """Stable order of nodes: by instance, then modelDescription order of variables."""
    order: dict[Node, int] = {}
    for i, iface in enumerate(interfaces):
        for pos, name in enumerate(iface.variables):
            order[("out", i, name)] = i * 1_000_000 + pos
            order[("in", i, name)] = i * 1_000_000 + pos
    return order


def _kahn_batched(preds: dict[Node, set[Node]], kind_of: dict[tuple[int, str], str],
                  order: dict[Node, int], names: Sequence[str]) -> list[Op]:
    """Topological order that batches ready nodes of one instance and kind into one call.

    Reads go first whenever possible; sets that unblock a pending read come next;
    the remaining sets (into inputs no output depends on) are deferred so that they
    batch together at the end.
    """
    pending = dict(preds)
    done: set[Node] = set()
    needed_inputs = {p for node, ps in preds.items() if node[0] == "out" for p in ps}
    ops: list[Op] = []
    while pending:
        ready = [n for n, ps in pending.items() if ps <= done]
        reads = [n for n in ready if n[0] == "out"]
        unblocking = [n for n in ready if n[0] == "in" and n in needed_inputs]
        chosen = reads or unblocking or [n for n in ready if n[0] == "in"]
        if not chosen:
            raise SystemSpecError(_loop_message(pending, done, names))
        ops.extend(_batch(chosen, kind_of, order))
        for n in chosen:
            done.add(n)
            del pending[n]
    return ops


def _batch(nodes: list[Node], kind_of: dict[tuple[int, str], str], order: dict[Node, int]) -> list[Op]:
    groups: dict[tuple[str, int, str], list[Node]] = {}
    for node in sorted(nodes, key=order.__getitem__):
        action = "read" if node[0] == "out" else "set"
        groups.setdefault((action, node[1], kind_of[(node[1], node[2])]), []).append(node)
    return [Op(action, inst, kind, tuple(n[2] for n in group))
            for (action, inst, kind), group in sorted(groups.items(), key=lambda kv: order[kv[1][0]])]


def _loop_message(pending: dict[Node, set[Node]], done: set[Node], names: Sequence[str]) -> str:
    """Describe one cycle among the blocked nodes, in signal direction."""
    node = min(pending)
    path: list[Node] = []
    seen: dict[Node, int] = {}
    while node not in seen:
        seen[node] = len(path)
        path.append(node)
        node = min(p for p in pending[node] if p not in done)
    cycle = list(reversed(path[seen[node]:]))
    while cycle[0][0] != "out":
        cycle.append(cycle.pop(0))
    cycle.append(cycle[0])
    text = f"{names[cycle[0][1]]}.{cycle[0][2]}"
    for prev, cur in itertools.pairwise(cycle):
        arrow = " -> " if prev[0] == "out" else " => "
        text += f"{arrow}{names[cur[1]]}.{cur[2]}"
    return (
        f"algebraic loop: {text} ('->' connection, '=>' output depends directly on input); "
        "break it with an FMU whose outputs do not depend on its inputs, or declare the dependencies "
        "(ModelStructure/Outputs) in the modelDescription.xml"
    )
