"""System description: FMU instances, connections between them, and the system file.

A system file is JSON::

    {"instances": [{"name": "plant", "fmu": "Plant.fmu", "parameters": {"phi0": 0.5}}, ...],
     "connections": ["plant.x -> ctrl.x", "ctrl.u -> plant.u"],
     "step": 0.001, "stop_time": 20.0, "algorithm": "gauss-seidel"}

FMU paths in the file are relative to the file's folder. Only structural checks
happen here; variables are checked against the FMUs by the Master. SSP 1.0 files are read by
:mod:`ipoc_cosim.ssp` (``load_system`` reads either kind).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from ..errors import SystemSpecError

__all__ = ["ALGORITHMS", "Connection", "DEFAULT_ALGORITHM", "Instance", "ParameterValue", "System", "check_algorithm",
           "group_parameter_overrides", "iter_parameter_items"]

#: The master's algorithms, by the names every reader (system files, SSP, the sweep, the CLI) accepts.
ALGORITHMS: tuple[str, ...] = ("gauss-seidel", "jacobi")
#: The algorithm used when neither the call nor the system names one.
DEFAULT_ALGORITHM: str = ALGORITHMS[0]


def check_algorithm(algorithm: Any, where: str = "", *, error: type[Exception] = SystemSpecError) -> str:
    """``algorithm`` if it is one of :data:`ALGORITHMS`, else ``error("[<where>: ]unknown algorithm 'x';
    allowed: gauss-seidel, jacobi")``."""
    if not isinstance(algorithm, str) or algorithm not in ALGORITHMS:
        raise error(f"{where + ': ' if where else ''}unknown algorithm {algorithm!r}; allowed: {', '.join(ALGORITHMS)}")
    return algorithm
ParameterValue = float | int | bool | str

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_SYSTEM_KEYS = {"instances", "connections", "step", "stop_time", "start_time", "algorithm"}
_INSTANCE_KEYS = {"name", "fmu", "parameters"}


def _check_instance_name(name: object) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise SystemSpecError(
            f"invalid instance name {name!r}: use letters, digits, '_' or '-', starting with a letter or '_'"
        )
    return name


@dataclass(frozen=True)
class Instance:
    """One FMU instance of the system.

    Args:
        name: instance name (identifier-like, no '.'), used as column prefix.
        fmu: path to the .fmu file, or the FMU's bytes.
        parameters: start values to set at initialization, by variable name.
    """

    name: str
    fmu: Path | bytes
    parameters: Mapping[str, ParameterValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_instance_name(self.name)
        fmu = self.fmu
        if isinstance(fmu, (bytearray, memoryview)):
            fmu = bytes(fmu)
        elif isinstance(fmu, (str, os.PathLike)):
            fmu = Path(fmu)
        elif not isinstance(fmu, bytes):
            raise SystemSpecError(
                f"instance {self.name!r}: fmu must be a path or bytes, not {type(self.fmu).__name__}"
            )
        object.__setattr__(self, "fmu", fmu)
        params = dict(self.parameters or {})
        for key, value in params.items():
            if not isinstance(key, str):
                raise SystemSpecError(f"instance {self.name!r}: parameter names must be strings, got {key!r}")
            if not isinstance(value, (bool, int, float, str)):
                raise SystemSpecError(
                    f"instance {self.name!r}: parameter {key!r} must be a number, bool or string, "
                    f"not {type(value).__name__}"
                )
        object.__setattr__(self, "parameters", params)


@dataclass(frozen=True)
class Connection:
    """A signal from an output of one instance to an input of another (or the same).

    Args:
        source_instance, source_variable: the output ("plant", "x").
        target_instance, target_variable: the input fed by it ("ctrl", "x").
    """

    source_instance: str
    source_variable: str
    target_instance: str
    target_variable: str

    @classmethod
    def parse(cls, text: str) -> Connection:
        """Parse ``"a.y -> b.u"`` (instance names end at the first '.')."""
        if not isinstance(text, str) or text.count("->") != 1:
            raise SystemSpecError(f"invalid connection {text!r}: expected 'instance.output -> instance.input'")
        left, right = (part.strip() for part in text.split("->"))
        src_inst, src_var = _split_endpoint(left, text)
        dst_inst, dst_var = _split_endpoint(right, text)
        return cls(src_inst, src_var, dst_inst, dst_var)

    @property
    def source(self) -> str:
        """Output endpoint as "instance.variable"."""
        return f"{self.source_instance}.{self.source_variable}"

    @property
    def target(self) -> str:
        """Input endpoint as "instance.variable"."""
        return f"{self.target_instance}.{self.target_variable}"

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


def _split_endpoint(endpoint: str, text: str) -> tuple[str, str]:
    instance, dot, variable = endpoint.partition(".")
    if not dot or not instance or not variable:
        raise SystemSpecError(f"invalid connection {text!r}: endpoint {endpoint!r} is not 'instance.variable'")
    if not _NAME.match(instance):
        raise SystemSpecError(f"invalid connection {text!r}: {instance!r} is not a valid instance name")
    return instance, variable


def _as_connection(item: Connection | str) -> Connection:
    if isinstance(item, Connection):
        return item
    if isinstance(item, str):
        return Connection.parse(item)
    raise SystemSpecError(f"invalid connection {item!r}: expected a Connection or 'a.y -> b.u'")


@dataclass(frozen=True)
class System:
    """FMU instances plus connections, and optional default experiment settings.

    Args:
        instances: the instances (unique names), in the order used for logging.
        connections: Connection objects or "a.y -> b.u" strings.
        step: default communication step [s]; stop_time, start_time: default horizon [s].
        algorithm: default master algorithm, "gauss-seidel" or "jacobi".
    """

    instances: tuple[Instance, ...]
    connections: tuple[Connection, ...] = ()
    step: float | None = None
    stop_time: float | None = None
    start_time: float | None = None
    algorithm: str | None = None

    def __post_init__(self) -> None:
        instances = tuple(self.instances)
        if not instances:
            raise SystemSpecError("a system needs at least one instance")
        for inst in instances:
            if not isinstance(inst, Instance):
                raise SystemSpecError(f"instances must be Instance objects, got {type(inst).__name__}")
        object.__setattr__(self, "instances", instances)
        object.__setattr__(self, "connections", tuple(_as_connection(c) for c in self.connections))
        self._check_names()
        self._check_connections()
        self._check_defaults()

    def _check_names(self) -> None:
        seen: set[str] = set()
        for inst in self.instances:
            if inst.name in seen:
                raise SystemSpecError(f"duplicate instance name {inst.name!r}")
            seen.add(inst.name)

    def _check_connections(self) -> None:
        names = [inst.name for inst in self.instances]
        fed: dict[str, Connection] = {}
        for conn in self.connections:
            for inst in (conn.source_instance, conn.target_instance):
                if inst not in names:
                    raise SystemSpecError(
                        f"connection '{conn}': unknown instance {inst!r}; instances: {', '.join(names)}"
                    )
            if conn.target in fed:
                raise SystemSpecError(
                    f"input {conn.target} is fed twice: by {fed[conn.target].source} and by {conn.source}"
                )
            fed[conn.target] = conn

    def _check_defaults(self) -> None:
        for key in ("step", "stop_time", "start_time"):
            value = getattr(self, key)
            if value is not None:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise SystemSpecError(f"system {key} must be a number, got {value!r}")
                object.__setattr__(self, key, float(value))
        if self.algorithm is not None:
            check_algorithm(self.algorithm)

    def instance(self, name: str) -> Instance:
        """The instance called ``name``."""
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise SystemSpecError(f"unknown instance {name!r}; instances: {', '.join(i.name for i in self.instances)}")

    # -- system files -----------------------------------------------------------

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], base_dir: str | os.PathLike = ".") -> System:
        """Build a system from a decoded system file; relative FMU paths are taken from ``base_dir``."""
        if not isinstance(spec, Mapping):
            raise SystemSpecError("a system file must contain a JSON object")
        unknown = set(spec) - _SYSTEM_KEYS
        if unknown:
            raise SystemSpecError(
                f"unknown system key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(_SYSTEM_KEYS))}"
            )
        if "instances" not in spec:
            raise SystemSpecError("a system file needs an 'instances' list")
        base = Path(base_dir)
        instances = tuple(_instance_from_dict(item, base) for item in _as_list(spec["instances"], "instances"))
        connections = tuple(_as_list(spec.get("connections", []), "connections"))
        return cls(
            instances=instances,
            connections=connections,
            step=spec.get("step"),
            stop_time=spec.get("stop_time"),
            start_time=spec.get("start_time"),
            algorithm=spec.get("algorithm"),
        )

    def to_dict(self, base_dir: str | os.PathLike = ".") -> dict[str, Any]:
        """The system-file form; FMU paths are written relative to ``base_dir``."""
        base = Path(base_dir).resolve()
        spec: dict[str, Any] = {
            "instances": [_instance_to_dict(inst, base) for inst in self.instances],
            "connections": [str(conn) for conn in self.connections],
        }
        for key in ("step", "stop_time", "start_time", "algorithm"):
            value = getattr(self, key)
            if value is not None:
                spec[key] = value
        return spec

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> System:
        """Read a system file; FMU paths are relative to the file's folder."""
        path = Path(path)
        if not path.is_file():
            raise SystemSpecError(f"system file {str(path)!r} does not exist")
        try:
            spec = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise SystemSpecError(f"system file {str(path)!r} is not valid JSON: {exc}") from None
        except RecursionError:
            raise SystemSpecError(f"system file {str(path)!r} is nested too deeply to read") from None
        return cls.from_dict(spec, base_dir=path.resolve().parent)

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write the system file atomically, FMU paths relative to its folder."""
        path = Path(path)
        spec = self.to_dict(base_dir=path.resolve().parent)
        return atomic_write_text(path, json.dumps(spec, indent=2) + "\n")


def _as_list(value: Any, key: str) -> list[Any]:
    if not isinstance(value, list):
        raise SystemSpecError(f"system file: {key!r} must be a list")
    return value


def _instance_from_dict(item: Any, base: Path) -> Instance:
    if not isinstance(item, Mapping):
        raise SystemSpecError(f"system file: each instance must be an object, got {item!r}")
    unknown = set(item) - _INSTANCE_KEYS
    if unknown:
        raise SystemSpecError(
            f"instance {item.get('name')!r}: unknown key(s) {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(sorted(_INSTANCE_KEYS))}"
        )
    if "name" not in item or "fmu" not in item:
        raise SystemSpecError(f"system file: each instance needs 'name' and 'fmu', got {dict(item)!r}")
    fmu = item["fmu"]
    if not isinstance(fmu, str):
        raise SystemSpecError(f"instance {item['name']!r}: 'fmu' must be a path string")
    path = Path(fmu)
    if not path.is_absolute():
        path = (base / path).resolve()
    parameters = item.get("parameters", {})
    if not isinstance(parameters, Mapping):
        raise SystemSpecError(f"instance {item['name']!r}: 'parameters' must be an object")
    return Instance(name=item["name"], fmu=path, parameters=dict(parameters))


def _instance_to_dict(inst: Instance, base: Path) -> dict[str, Any]:
    if isinstance(inst.fmu, bytes):
        raise SystemSpecError(f"instance {inst.name!r}: an FMU given as bytes cannot be written to a system file")
    absolute = Path(inst.fmu).resolve()
    try:
        fmu = os.path.relpath(absolute, base)
    except ValueError:  # e.g. another drive on Windows
        fmu = str(absolute)
    entry: dict[str, Any] = {"name": inst.name, "fmu": Path(fmu).as_posix()}
    if inst.parameters:
        entry["parameters"] = dict(inst.parameters)
    return entry


def iter_parameter_items(params: Mapping[str, Mapping[str, ParameterValue]] | None) -> Iterable[tuple[str, str, ParameterValue]]:
    """Flatten ``{"inst": {"var": value}}`` into (instance, variable, value) triples."""
    for inst, values in (params or {}).items():
        if not isinstance(values, Mapping):
            raise SystemSpecError(f"parameter overrides for {inst!r} must be a mapping of variable -> value")
        for name, value in values.items():
            yield inst, name, value


def group_parameter_overrides(
    instance_names: Iterable[str], params: Mapping[str, Mapping[str, ParameterValue]] | None
) -> dict[str, dict[str, ParameterValue]]:
    """``{"inst": {"var": value}}`` checked against the instance names (one-line error naming the unknown one)."""
    names = list(instance_names)
    grouped: dict[str, dict[str, ParameterValue]] = {}
    for inst, var, value in iter_parameter_items(params):
        if inst not in names:
            raise SystemSpecError(f"parameter overrides: unknown instance {inst!r}; instances: {', '.join(names)}")
        grouped.setdefault(inst, {})[var] = value
    return grouped
