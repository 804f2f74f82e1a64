"""Co-simulation FMUs on fmpy: loading (FMI 2.0; FMI 3.0 through :mod:`.fmi3_binding`), what the master reads
from a modelDescription (:class:`FmuDescription`), one running instance.

The hot-path functions (get/set/doStep) are the raw ctypes symbols of the FMU's
shared library without argtypes; callers pass ready-made ctypes objects and check
the returned fmi2Status integer themselves. Log messages from every instance go
through one fmpy logger proxy and are kept per instance (last ``LOG_KEEP``), keyed
on the componentEnvironment each instance gets at fmi2Instantiate (pythonfmu's
wrapper passes it back with every message); an instance's log holds the messages
of its current run only (cleared when the next run prepares it).
"""

from __future__ import annotations

import collections
import io
import itertools
import os
import shutil
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from ctypes import byref, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import fmpy
from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import (
    ModelDescription,
    ValidationError,
    read_model_description,
)

from ..archives import ArchiveError, check_archive
from .._compat import pythonfmu as pythonfmu_shim
from ..errors import RunError, SystemSpecError, one_line
from ..fmu.platforms import fmpy_binary

__all__ = ["FmiCallFailed", "FmuArchive", "FmuDescription", "KIND_NAMES", "KIND_OF_TYPE", "LOG_KEEP", "ModelVariable",
           "STATUS_NAMES", "Slave", "open_fmu", "read_fmu", "status_name"]

LOG_KEEP = 50
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
_LEVELS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
_FAILURE_LEVELS = ("[ERROR]", "[FATAL]")
#: pythonfmu's wrapper logs this (with fmi2Fatal) for any Python exception; it carries no reason ("unknown
#: error") when the slave had queued a log message first, which is how a slave reports its own reason.
_PYTHONFMU_GENERIC = "Fatal py exception encountered:"

# value kinds: R = fmi2Real, I = fmi2Integer (Integer, Enumeration), B = fmi2Boolean, S = fmi2String
KIND_OF_TYPE = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B", "String": "S",
                "Float64": "R", "Int32": "I"}  # FMI 3.0's names of the same kinds
KIND_NAMES = {"R": "Real", "I": "Integer", "B": "Boolean", "S": "String"}
_GETTERS = {"R": "fmi2GetReal", "I": "fmi2GetInteger", "B": "fmi2GetBoolean", "S": "fmi2GetString"}
_SETTERS = {"R": "fmi2SetReal", "I": "fmi2SetInteger", "B": "fmi2SetBoolean", "S": "fmi2SetString"}


def status_name(status: int) -> str:
    """Human name of an fmi2Status value."""
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"status {status}"


# ----------------------------------------------------------------------------------
# logging: one proxied C callback for all instances, dispatched on componentEnvironment

_LOGS: dict[int, collections.deque[str]] = {}
_SINKS: dict[int, Callable[[str], None]] = {}
_ENV_IDS = itertools.count(1)


def _dispatch_log(env: int | None, instance: bytes | None, status: int, category: bytes | None,
                  message: bytes | None) -> None:
    """fmi2CallbackLogger: keep the message for its instance (unknown ones are printed as fmpy does)."""
    log = _LOGS.get(env) if env is not None else None
    if log is None:
        printLogMessage(env, instance, status, category, message or b"")
        return
    level = _LEVELS[status] if 0 <= status < len(_LEVELS) else str(status)
    cat = (category or b"").decode("utf-8", "replace")
    text = (message or b"").decode("utf-8", "replace")
    line = f"[{level}] {cat + ': ' if cat else ''}{text}"
    log.append(line)
    sink = _SINKS.get(env)
    if sink is not None:
        sink(one_line(f"[{level}] {(instance or b'').decode('utf-8', 'replace')}: {cat + ': ' if cat else ''}{text}"))


_LOGGER_FUNC = fmi2CallbackLoggerTYPE(_dispatch_log)
_ALLOC_FUNC = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_FREE_FUNC = fmi2CallbackFreeMemoryTYPE(fmpy.free)


def _install_logger_proxy() -> None:
    """Make the (process-global) fmpy logger proxy forward to ``_dispatch_log``."""
    from fmpy.logging import addLoggerProxy

    probe = fmi2CallbackFunctions()
    probe.logger = _LOGGER_FUNC
    addLoggerProxy(byref(probe))


def _make_callbacks(env_id: int) -> fmi2CallbackFunctions:
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _LOGGER_FUNC
    callbacks.allocateMemory = _ALLOC_FUNC
    callbacks.freeMemory = _FREE_FUNC
    callbacks.componentEnvironment = env_id
    from fmpy.logging import addLoggerProxy

    addLoggerProxy(byref(callbacks))
    return callbacks


# ----------------------------------------------------------------------------------
# model interface


@dataclass(frozen=True)
class ModelVariable:
    """A scalar variable of an FMU: name, value reference, kind (R/I/B/S), causality."""

    name: str
    vr: int
    kind: str
    causality: str
    variability: str
    initial: str | None

    @property
    def type_name(self) -> str:
        return KIND_NAMES[self.kind]


@dataclass
class FmuDescription:
    """What the master needs from a modelDescription.

    Attributes:
        variables: by name; outputs, inputs: names in modelDescription order.
        dependencies: per output, the set of input names it depends on directly
            (FMI 2.0: no ``dependencies`` attribute means all inputs).
    """

    model_name: str
    model_identifier: str
    guid: str
    generation_tool: str
    variables: dict[str, ModelVariable]
    outputs: list[str]
    inputs: list[str]
    dependencies: dict[str, frozenset[str]] = field(default_factory=dict)
    fmi_version: str = "2.0"

    @classmethod
    def from_model_description(cls, md: ModelDescription) -> FmuDescription:
        variables: dict[str, ModelVariable] = {}
        for var in md.modelVariables:
            kind = KIND_OF_TYPE.get(var.type)
            if kind is None or getattr(var, "dimensions", None) or var.causality == "independent":
                continue  # FMI 3.0 arrays and time are not exchanged
            variables[var.name] = ModelVariable(
                var.name, int(var.valueReference), kind, var.causality or "local",
                var.variability or "continuous", var.initial,
            )
        outputs = [v.name for v in variables.values() if v.causality == "output"]
        inputs = [v.name for v in variables.values() if v.causality == "input"]
        all_inputs = frozenset(inputs)
        declared = {u.variable.name: u for u in md.outputs if u.variable is not None}
        deps: dict[str, frozenset[str]] = {}
        for name in outputs:
            unknown = declared.get(name)
            if unknown is None or unknown.dependencies is None:
                deps[name] = all_inputs
            else:
                deps[name] = frozenset(d.name for d in unknown.dependencies if d.name in all_inputs)
        return cls(
            model_name=md.modelName or "",
            model_identifier=md.coSimulation.modelIdentifier,
            guid=md.guid,
            generation_tool=md.generationTool or "",
            variables=variables,
            outputs=outputs,
            inputs=inputs,
            dependencies=deps,
            fmi_version=md.fmiVersion,
        )

    def describe(self, names: list[str], limit: int = 12) -> str:
        """Comma-separated list of ``names`` (shortened after ``limit``)."""
        if not names:
            return "none"
        shown = ", ".join(names[:limit])
        return shown + (f", ... ({len(names)} in total)" if len(names) > limit else "")


# ----------------------------------------------------------------------------------
# FMU files


@dataclass
class FmuArchive:
    """An FMU extracted once into a private temporary folder."""

    label: str
    unzipdir: Path
    model_description: ModelDescription
    interface: FmuDescription

    def remove(self) -> None:
        """Delete the extracted folder."""
        shutil.rmtree(self.unzipdir, ignore_errors=True)


def read_fmu(source: Path | bytes, label: str) -> ModelDescription:
    """The checks of :func:`open_fmu` without the extraction (for an importer that extracts the FMU itself):
    the FMU's model description. Raises SystemSpecError as :func:`open_fmu` does."""
    with _checked_archive(source, label) as (_, md, _where):
        return md


def open_fmu(source: Path | bytes, label: str) -> FmuArchive:
    """Validate and extract an FMI 2.0 or 3.0 co-simulation FMU (path or bytes).

    Raises SystemSpecError (an InputError) for a missing file, a non-FMU, a wrong FMI
    version, no CoSimulation interface, or no binary for this platform.
    """
    with _checked_archive(source, label) as (archive, md, where):
        unzipdir = Path(tempfile.mkdtemp(prefix="ipoc_cosim_fmu_"))
        try:
            archive.extractall(unzipdir)
        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
            shutil.rmtree(unzipdir, ignore_errors=True)
            raise SystemSpecError(f"{where} is a damaged FMU (the zip archive is corrupt: {exc}); rebuild or "
                               f"copy it again") from None
        except (IsADirectoryError, NotADirectoryError, FileExistsError) as exc:  # a name both file and folder
            shutil.rmtree(unzipdir, ignore_errors=True)
            raise SystemSpecError(f"{where} is a damaged FMU: entry {Path(exc.filename or '').name!r} is both a "
                                  f"file and a folder in the archive") from None
        except BaseException:
            shutil.rmtree(unzipdir, ignore_errors=True)
            raise
    return FmuArchive(label, unzipdir, md, FmuDescription.from_model_description(md))


@contextmanager
def _checked_archive(source: Path | bytes, label: str) -> Iterator[tuple[zipfile.ZipFile, ModelDescription, str]]:
    """The FMU's open archive (limits checked), its model description (checked) and how messages name it."""
    if isinstance(source, bytes):
        opener: Any = io.BytesIO(source)
        where = f"{label} (FMU given as {len(source)} bytes)"
    else:
        path = Path(source)
        if path.is_dir():
            raise SystemSpecError(f"{label}: {str(path)!r} is a folder, expected an FMU file")
        if not path.is_file():
            raise SystemSpecError(f"{label}: FMU file {str(path)!r} does not exist")
        opener = path
        where = f"{label} ({str(path)!r})"
    if not zipfile.is_zipfile(opener):
        raise SystemSpecError(f"{where} is not an FMU: not a zip archive")
    with zipfile.ZipFile(opener) as archive:
        try:
            check_archive(archive, where)  # size, entry count, links: before anything is extracted
        except ArchiveError as exc:
            raise SystemSpecError(str(exc)) from None
        names = set(archive.namelist())
        if "modelDescription.xml" not in names:
            raise SystemSpecError(f"{where} is not an FMU: no modelDescription.xml in the archive")
        md = _read_description(opener, where)
        _check_description(md, names, where)
        yield archive, md, where


def _read_description(source: Path | io.BytesIO, where: str) -> ModelDescription:
    if isinstance(source, io.BytesIO):
        source.seek(0)
    try:
        return read_model_description(source)
    except ValidationError as exc:
        problems = "; ".join(exc.problems[:3])
        raise SystemSpecError(f"{where}: invalid modelDescription.xml: {problems}") from None
    except Exception as exc:  # noqa: BLE001 - any parse failure means an unusable FMU
        raise SystemSpecError(f"{where}: unreadable modelDescription.xml: {exc}") from None


def _check_description(md: ModelDescription, names: set[str], where: str) -> None:
    if md.fmiVersion not in ("2.0", "3.0"):
        raise SystemSpecError(f"{where}: FMI version {md.fmiVersion} is not supported; only FMI 2.0 and 3.0")
    if md.coSimulation is None:
        raise SystemSpecError(f"{where}: the FMU has no CoSimulation interface (Model Exchange only)")
    binary = fmpy_binary(md.coSimulation.modelIdentifier, 2 if md.fmiVersion == "2.0" else 3)
    if binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise SystemSpecError(
            f"{where}: no binary for this platform ({binary.split('/')[1]}); binaries for: "
            f"{', '.join(platforms) or 'none'}"
        )


# ----------------------------------------------------------------------------------
# running instance


class FmiCallFailed(RunError):
    """Internal: an FMI call returned a status worse than fmi2Warning."""

    def __init__(self, slave: Slave, function: str, status: int) -> None:
        super().__init__(f"{slave.name}: {function} returned {status_name(status)}")
        self.slave = slave
        self.function = function
        self.status = status


class Slave:
    """One instantiated FMU (an fmpy FMU2Slave) with raw ctypes entry points.

    Attributes:
        component: the fmi2Component as c_void_p, passed to the raw functions.
        get, set: raw fmi2Get*/fmi2Set* per kind ("R", "I", "B", "S").
        do_step: raw fmi2DoStep(component, c_double t, c_double h, int) -> status.
        log: the instance's last ``LOG_KEEP`` log messages.
        state: "fresh" (just instantiated), "used", "error" (after fmi2Error: reset
            next time) or "fatal" (after fmi2Fatal: abandoned and re-instantiated).
    """

    def __init__(self, name: str, archive: FmuArchive, *, debug_logging: bool = False,
                 sink: Callable[[str], None] | None = None) -> None:
        self.name = name
        self.debug_logging = debug_logging
        self.archive = archive
        self.interface = archive.interface
        self.env_id = next(_ENV_IDS)
        self.log: collections.deque[str] = collections.deque(maxlen=LOG_KEEP)
        _LOGS[self.env_id] = self.log
        if sink is not None:
            _SINKS[self.env_id] = sink
        self._callbacks = _make_callbacks(self.env_id)
        self.fmu: Any = None  # fmpy's FMU2Slave or FMU3Slave
        self._dll: Any = None  # the library's raw functions by FMI 2.0 name (fmi3_binding.Fmi2Calls for FMI 3.0)
        self.component = c_void_p()
        self.get: dict[str, Callable[..., int]] = {}
        self.set: dict[str, Callable[..., int]] = {}
        self.do_step: Callable[..., int] = _unset
        self.state = "fresh"
        self._abandoned: list[Any] = []

    # -- life cycle -----------------------------------------------------------------

    def instantiate(self) -> None:
        """Load the library and call fmi2Instantiate (logging on, so errors are reported); an FMI 3.0 FMU:
        fmi3InstantiateCoSimulation, its functions called through :class:`.fmi3_binding.Fmi2Calls`."""
        iface = self.interface
        if iface.fmi_version == "3.0":
            self._instantiate3()
            return
        cwd = os.getcwd()
        try:
            fmu = FMU2Slave(
                guid=iface.guid,
                unzipDirectory=str(self.archive.unzipdir),
                modelIdentifier=iface.model_identifier,
                instanceName=self.name,
            )
        finally:
            os.chdir(cwd)
        _install_logger_proxy()
        try:
            fmu.instantiate(visible=False, callbacks=self._callbacks, loggingOn=True)
        except Exception:  # noqa: BLE001 - fmpy raises a bare Exception on a NULL component
            fmu.freeLibrary()
            raise FmiCallFailed(self, "fmi2Instantiate", 4) from None
        self._bind(fmu, fmu.dll)

    def _instantiate3(self) -> None:
        from .fmi3_binding import Fmi2Calls, instantiate_fmi3

        iface, name = self.interface, self.name.encode("utf-8")
        env = self.env_id
        cwd = os.getcwd()
        try:
            fmu = instantiate_fmi3(iface.guid, str(self.archive.unzipdir), iface.model_identifier, self.name,
                                   lambda status, category, message: _dispatch_log(env, name, status, category,
                                                                                   message))
        except Exception:  # noqa: BLE001 - fmpy raises a bare Exception on a NULL instance
            raise FmiCallFailed(self, "fmi3InstantiateCoSimulation", 4) from None
        finally:
            os.chdir(cwd)
        self._bind(fmu, Fmi2Calls(fmu.dll))

    def _bind(self, fmu: Any, dll: Any) -> None:
        self.fmu = fmu
        self._dll = dll
        self.component = c_void_p(fmu.component)
        self.get = {kind: dll[fn] for kind, fn in _GETTERS.items()}
        self.set = {kind: dll[fn] for kind, fn in _SETTERS.items()}
        self.do_step = dll["fmi2DoStep"]
        self.state = "fresh"
        if self.debug_logging:
            self.check("fmi2SetDebugLogging", dll["fmi2SetDebugLogging"](self.component, c_int(1), c_size_t(0), None))

    def _raw(self, function: str) -> Callable[..., int]:
        assert self.fmu is not None
        return self._dll[function]

    def check(self, function: str, status: int) -> None:
        """Raise FmiCallFailed if ``status`` is worse than fmi2Warning."""
        if status > 1:
            self.note_failure(status)
            raise FmiCallFailed(self, function, status)

    def note_failure(self, status: int) -> None:
        """Remember that a call returned ``status`` (fmi2Error/fmi2Fatal change the state)."""
        if status == 3 and self.state != "fatal":
            self.state = "error"
        elif status >= 4:
            self.state = "fatal"

    def prepare(self) -> None:
        """Bring the instance to the freshly-instantiated state: fmi2Reset, or a new instance.

        The log then holds only what the new run logs (and, on a fresh instance, its instantiation):
        messages of an earlier run, e.g. the error that made it fatal, must not pass for this run's.
        """
        _install_logger_proxy()
        if self.state != "fresh":
            self.log.clear()
        if self.fmu is None:
            self.instantiate()
        elif self.state == "fatal":
            self._abandon()
            self.instantiate()
        elif self.state != "fresh":
            if self._raw("fmi2Reset")(self.component) > 1:
                self._abandon()
                self.instantiate()
        self.state = "used"

    def _abandon(self) -> None:
        """Drop an instance that may not be called any more (FMI 2.0: no calls after fmi2Fatal)."""
        if self.fmu is not None:
            self._abandoned.append(self.fmu)  # keep the library loaded; never call it again
        self.fmu = None
        self.component = c_void_p()

    def setup_experiment(self, start_time: float, stop_time: float) -> None:
        status = self._raw("fmi2SetupExperiment")(
            self.component, c_int(0), c_double(0.0), c_double(start_time), c_int(1), c_double(stop_time)
        )
        self.check("fmi2SetupExperiment", status)

    def enter_initialization_mode(self) -> None:
        self.check("fmi2EnterInitializationMode", self._raw("fmi2EnterInitializationMode")(self.component))

    def exit_initialization_mode(self) -> None:
        self.check("fmi2ExitInitializationMode", self._raw("fmi2ExitInitializationMode")(self.component))

    def terminate(self) -> None:
        """fmi2Terminate at the end of a run, ignoring its status (skipped in error states)."""
        if self.fmu is not None and self.state == "used":
            self._raw("fmi2Terminate")(self.component)

    def save_state(self) -> bytes:
        """The instance's FMU state, serialized (fmi2GetFMUstate + fmi2SerializeFMUstate, or FMI 3.0's)."""
        state, size = c_void_p(), c_size_t()
        self.check("fmi2GetFMUstate", self._raw("fmi2GetFMUstate")(self.component, byref(state)))
        try:
            self.check("fmi2SerializedFMUstateSize",
                       self._raw("fmi2SerializedFMUstateSize")(self.component, state, byref(size)))
            buffer = (c_char * size.value)()
            self.check("fmi2SerializeFMUstate", self._raw("fmi2SerializeFMUstate")(self.component, state, buffer,
                                                                                      size))
            return bytes(buffer)
        finally:
            self._raw("fmi2FreeFMUstate")(self.component, byref(state))

    def load_state(self, data: bytes) -> None:
        """Restore a state :meth:`save_state` gave (in an instance of the same FMU)."""
        state = c_void_p()
        buffer = (c_char * len(data)).from_buffer_copy(data)
        self.check("fmi2DeSerializeFMUstate",
                   self._raw("fmi2DeSerializeFMUstate")(self.component, buffer, c_size_t(len(data)), byref(state)))
        try:
            self.check("fmi2SetFMUstate", self._raw("fmi2SetFMUstate")(self.component, state))
        finally:
            self._raw("fmi2FreeFMUstate")(self.component, byref(state))

    def set_value(self, var: ModelVariable, value: Any) -> None:
        """Set one variable of any kind (not for the hot loop)."""
        vr = (c_uint * 1)(var.vr)
        if var.kind == "R":
            buffer: Any = (c_double * 1)(value)
        elif var.kind in ("I", "B"):
            buffer = (c_int * 1)(int(value))
        else:
            buffer = (c_char_p * 1)(str(value).encode("utf-8"))
        self.check(_SETTERS[var.kind], self.set[var.kind](self.component, vr, c_size_t(1), buffer))

    # -- single values, checked (the validator's probes; not for the hot loop) --------------------------

    def get_reals(self, vrs: Sequence[int]) -> list[float]:
        """fmi2GetReal (FMI 3.0: fmi3GetFloat64 of scalars) of the value references ``vrs``."""
        n = len(vrs)
        values = (c_double * n)()
        self.check(_GETTERS["R"], self.get["R"](self.component, (c_uint * n)(*vrs), c_size_t(n), values))
        return list(values)

    def set_reals(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """fmi2SetReal (FMI 3.0: fmi3SetFloat64 of scalars) of the value references ``vrs``."""
        n = len(vrs)
        self.check(_SETTERS["R"], self.set["R"](self.component, (c_uint * n)(*vrs), c_size_t(n),
                                                (c_double * n)(*values)))

    def get_float64_array(self, vr: int, size: int) -> list[float]:
        """FMI 3.0: the ``size`` values of the Float64 array variable with value reference ``vr``."""
        values = (c_double * size)()
        status = self._dll.dll.fmi3GetFloat64(self.component, (c_uint * 1)(vr), c_size_t(1), values, c_size_t(size))
        self.check("fmi3GetFloat64", status)
        return list(values)

    def step(self, t: float, h: float) -> None:
        """fmi2DoStep from ``t`` over ``h`` (s), checked."""
        self.check("fmi2DoStep", self.do_step(self.component, c_double(t), c_double(h), c_int(1)))

    def close(self) -> None:
        """fmi2FreeInstance (not after fmi2Fatal), unload the library, forget the log entry.

        A pythonfmu binary's interpreter state is released first (:mod:`ipoc_cosim._compat.pythonfmu`): dlclose never
        unloads it, and left to the exit-time destructors it is freed twice.
        """
        try:
            if self.fmu is not None:
                pythonfmu_shim.release(self.fmu.dll)
                if self.state == "fatal":
                    self._abandon()
                else:
                    if self.component.value:
                        self._raw("fmi2FreeInstance")(self.component)
                    self.fmu.freeLibrary()
        finally:
            self.fmu = None
            self.component = c_void_p()
            _LOGS.pop(self.env_id, None)
            _SINKS.pop(self.env_id, None)

    def last_message(self) -> str:
        """The latest log message on one line, or a placeholder."""
        if not self.log:
            return "no FMU log message"
        return one_line(self.log[-1])

    def failure_message(self) -> str:
        """Why the instance failed, on one line: its latest ERROR/FATAL message that says something.

        pythonfmu's generic fmi2Fatal text ("Fatal py exception encountered: … unknown error"), logged after
        the slave's own ERROR message, is passed over for that message; without any ERROR/FATAL message,
        the latest message (:meth:`last_message`).
        """
        failures = [line for line in reversed(self.log) if line.startswith(_FAILURE_LEVELS)]
        for line in failures:
            if not (_PYTHONFMU_GENERIC in line and line.rstrip().endswith("unknown error")):
                return one_line(line)
        return one_line(failures[0]) if failures else self.last_message()


def _unset(*_args: Any) -> int:
    raise RunError("FMU instance is not instantiated")
