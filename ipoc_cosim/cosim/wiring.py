"""A system's wiring checked against its FMUs' model interfaces: connections and start values.

:class:`Wiring` needs only the modelDescriptions (no FMU is extracted or instantiated), so the master, which
builds one for every run, and the SSP/OSP export refuse exactly the same systems with the same messages.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from ..errors import SystemSpecError
from .binding import FmuDescription, ModelVariable
from .schedule import Link
from .system import Connection

__all__ = ["Wiring"]


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _convert_value(var: ModelVariable, value: Any, where: str) -> Any:
    """Check a start value against the variable's type; return the value to set."""
    kind = var.kind
    if kind == "R" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind == "I" and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind == "I" and isinstance(value, float) and value.is_integer():
        return int(value)
    if kind == "B" and (isinstance(value, bool) or value in (0, 1)):
        return bool(value)
    if kind == "S" and isinstance(value, str):
        return value
    raise SystemSpecError(f"{where} is {var.type_name}; cannot set it to {value!r}")


class Wiring:
    """Instances (names, interfaces) and their connections, resolved: every connection is output -> input of
    one non-String type; :meth:`resolve_parameters` checks start values. Raises :class:`SystemSpecError`."""

    def __init__(self, names: Sequence[str], interfaces: Sequence[FmuDescription],
                 connections: Sequence[Connection]) -> None:
        self.names = list(names)
        self.interfaces = list(interfaces)
        self._connected: set[tuple[int, str]] = set()
        self.links: list[Link] = [self._resolve(conn) for conn in connections]
        self._connected = {(link.dst, link.input) for link in self.links}

    def is_connected(self, inst: int, name: str) -> bool:
        """Whether input ``name`` of instance ``inst`` is the target of a connection."""
        return (inst, name) in self._connected

    def index(self, name: str) -> int:
        if name not in self.names:
            raise SystemSpecError(f"unknown instance {name!r}; instances: {', '.join(self.names)}")
        return self.names.index(name)

    def _resolve(self, conn: Connection) -> Link:
        src, dst = self.index(conn.source_instance), self.index(conn.target_instance)
        out = self.variable(src, conn.source_variable, "output", f"connection '{conn}'")
        inp = self.variable(dst, conn.target_variable, "input", f"connection '{conn}'")
        if out.kind == "S" or inp.kind == "S":
            raise SystemSpecError(f"connection '{conn}': String variables cannot be connected")
        if out.kind != inp.kind:
            raise SystemSpecError(
                f"connection '{conn}': type mismatch, {conn.source} is {out.type_name} but {conn.target} is {inp.type_name}"
            )
        return Link(src, out.name, dst, inp.name, out.kind)

    def variable(self, inst: int, name: str, causality: str, where: str) -> ModelVariable:
        iface = self.interfaces[inst]
        allowed = iface.outputs if causality == "output" else iface.inputs
        full = f"{self.names[inst]}.{name}"
        var = iface.variables.get(name)
        if var is None:
            raise SystemSpecError(f"{where}: {self.names[inst]} has no variable {name!r}; "
                                  f"{causality}s: {iface.describe(allowed)}")
        if var.causality != causality:
            raise SystemSpecError(f"{where}: {full} is {_article(var.causality)} {var.causality}, not an {causality}; "
                                  f"{causality}s: {iface.describe(allowed)}")
        return var

    def _settable(self, inst: int) -> list[str]:
        iface = self.interfaces[inst]
        return [v.name for v in iface.variables.values()
                if (v.causality == "parameter" and v.variability != "constant")
                or (v.causality == "input" and (inst, v.name) not in self._connected)]

    def resolve_parameters(self, inst: int, values: Mapping[str, Any]) -> dict[str, tuple[ModelVariable, Any]]:
        iface = self.interfaces[inst]
        resolved: dict[str, tuple[ModelVariable, Any]] = {}
        settable = self._settable(inst)
        for name, value in values.items():
            where = f"parameter {self.names[inst]}.{name}"
            if name not in settable:
                var = iface.variables.get(name)
                if var is None:
                    why = f"unknown parameter {name!r}"
                elif (inst, name) in self._connected:
                    why = f"input {name!r} is connected and cannot be set"
                else:
                    why = f"{name!r} is {_article(var.causality)} {var.causality} ({var.variability}) and cannot be set"
                raise SystemSpecError(f"{self.names[inst]}: {why}; settable: {iface.describe(settable)}")
            var = iface.variables[name]
            resolved[name] = (var, _convert_value(var, value, where))
        return resolved
