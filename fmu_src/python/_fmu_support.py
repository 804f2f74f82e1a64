"""What the pythonfmu slaves of ipoc_cosim's FMUs (``IpocPlant``, the PDC controllers) share: setup, the FMI
state, error reporting and the workaround for pythonfmu 0.7's reference-count bug on exceptions.

``ipoc_cosim.fmu.pythonfmu_backend`` bundles this file in every FMU's ``resources/`` as ``_ipoc_fmu_support_<8 hex of its
SHA-256>`` (same content, same name: FMUs share it safely in one process, different versions never collide) and
writes that name into the slave script's ``SUPPORT``. It is one plain module: once imported it no longer needs
its file, so the extraction folder of the FMU that imported it first may be deleted.

The slave class stays in the slave script and subclasses ``Fmi2Slave`` directly (what pythonfmu's loader and
builder look for); the class decorator :func:`fmu_slave` gives it the shared methods. Apart from
:func:`get_real` (fmi2GetReal on the slave's value list, plain list code) only cold paths live here:
instantiation, the variable registration from the interface table, errors, refused calls; the slaves' own
per-step code (setReal, doStep, the controller's lazy outputs) stays in the slave scripts.

Errors: pythonfmu turns any Python exception into an FMI error status (fmi2Fatal in pythonfmu 0.7, which has
no other way to report an error from Python). A slave logs the reason first through pythonfmu's logger
(:func:`fail`), remembers it and refuses every further step; every FMI entry point gives back the references
the 0.7 wrapper wrongly drops on an exception (:func:`give_back_references`), so errors never crash the host.

A slave using this module calls :func:`initialize` from its ``__init__`` (which sets ``_mode``, ``_error``,
``_wrapped`` and calls the slave's ``_setup(cfg)``), registers its variables from the interface table the builder
wrote into its configuration (:func:`register_table`: ``ipoc_cosim.fmu.interface`` is the one source of names,
causalities, start values and value references), takes the value references it uses from that table by name
(:func:`value_references`; a slave writes none) and provides ``_leave_initialization()`` (its checks and caching on
fmi2ExitInitializationMode).
No module-level mutable state: everything lives on the instance.
"""
from __future__ import annotations

import ctypes
import importlib
import json
import os
import sys
from types import ModuleType
from typing import Any, Callable, NoReturn, Sequence

from pythonfmu import Boolean, Fmi2Slave, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

#: FMI states of a slave (``_mode``).
INSTANTIATED, INITIALIZATION, STEPPING = 0, 1, 2


class SlaveError(RuntimeError):
    """An error this slave detected and already logged."""


def give_back_references(slave: Fmi2Slave) -> None:
    """Compensate pythonfmu 0.7's exception handling before an exception leaves an FMI call.

    On any Python exception the C++ wrapper (PySlaveInstance::handle_py_exception -> cleanPyObject)
    Py_XDECREFs its references to the slave instance, its class and its log queue but keeps using them:
    after a couple of errors the instance is freed under the wrapper and the host process crashes. One
    Py_IncRef of each per escaping exception restores the balance (the final fmi2FreeInstance releases them).
    Only for instances created by the wrapper (pythonfmu 0.7's binary, bundled in the FMU at build time).
    """
    incref = ctypes.pythonapi.Py_IncRef
    for obj in (slave, type(slave), slave.log_queue):
        incref(ctypes.py_object(obj))


def import_kernel(kernels: str, name: str, slave_file: str) -> ModuleType:
    """``<kernels>.<name>``, the FMU's copy of a kernel module (``slave_file``: the slave script's ``__file__``).

    Another FMU built from the same kernels (same hash, same content) may have imported the package from its
    own extraction folder, which its importer may have deleted since (fmpy's simulate_fmu does): this FMU's
    copy then joins the package's search path, ahead of the others.
    """
    package = sys.modules.get(kernels)
    own = os.path.join(os.path.dirname(os.path.abspath(slave_file)), kernels)
    if package is not None and os.path.isdir(own) and own not in list(getattr(package, "__path__", ())):
        package.__path__.insert(0, own)
    return importlib.import_module(kernels + "." + name)


# ---- instantiation ----------------------------------------------------------------------------------------
def initialize(slave: Fmi2Slave, kwargs: dict[str, Any], config: str, description: str) -> None:
    """A slave's ``__init__``: Fmi2Slave's, the common metadata and state, then ``slave._setup(cfg)``.

    ``config`` is the slave script's JSON configuration (its ``description`` and ``version`` are the model's;
    ``description`` is the fallback). The DefaultExperiment is 0-20 s at 1 ms. Instances created by
    pythonfmu's C++ wrapper (it passes its ``logger``) are marked ``_wrapped``: the wrapper drops its
    reference to the class when instantiation fails, which is given back here.
    """
    try:
        Fmi2Slave.__init__(slave, **kwargs)
        cfg = json.loads(config)
        slave.description = cfg.get("description", description)
        slave.version = cfg.get("version")
        slave.default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)
        slave._mode = INSTANTIATED
        slave._error = None
        slave._wrapped = "logger" in kwargs
        slave._setup(cfg)
    except BaseException:
        if "logger" in kwargs:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(type(slave)))
        raise


def register_table(slave: Fmi2Slave, table: Sequence[Sequence[Any]]) -> None:
    """Register the FMU's variables from the builder's copy of its interface table (``ipoc_cosim.fmu.interface``):
    rows ``[name, type, causality, variability, initial, start, description]``, value reference = row index,
    Reals first, then Booleans, then Strings.

    Sets the slave's values by type: ``_r`` (Reals), ``_b`` (Booleans), ``_s`` (Strings), each from the start
    values (0.0 / False / "" where there is none), and ``_n_real``, ``_n_bool``. The getters read those lists
    and the setters go through the slave's own ``set_real``/``set_boolean``/``set_string`` (pythonfmu uses
    them only to write the modelDescription at build time, which the builder replaces by the table's).
    """
    slave._r, slave._b, slave._s = [], [], []
    lists = {"Real": (slave._r, Real, 0.0, "set_real"), "Boolean": (slave._b, Boolean, False, "set_boolean"),
             "String": (slave._s, String, "", "set_string")}
    for vr, (name, kind, causality, variability, initial, start, description) in enumerate(table):
        values, cls, default, setter = lists[kind]
        j = len(values)
        values.append(default if start is None else type(default)(start))
        slave.register_variable(cls(
            name, causality=Fmi2Causality[causality], variability=Fmi2Variability[variability],
            initial=None if initial is None else Fmi2Initial[initial], description=description,
            getter=(lambda v=values, i=j: v[i]),
            setter=None if variability == "constant" else
            (lambda x, i=vr, f=setter: getattr(slave, f)([i], [x]))), nested=False)
    slave._n_real, slave._n_bool = len(slave._r), len(slave._b)


def value_references(slave: Fmi2Slave, table: Sequence[Sequence[Any]], **needed: Sequence[str]) -> dict[str, int]:
    """Name -> value reference (row index) of every variable of the interface table, the one place value
    references are written. ``needed`` maps a type ("Real", "Boolean", "String") to the names of that type the
    slave's code reads; ValueError if one is missing or has another type (a template and a table that drifted
    apart)."""
    vr = {row[0]: i for i, row in enumerate(table)}
    bad = [(name, kind, table[vr[name]][1] if name in vr else None) for kind, names in needed.items()
           for name in names if name not in vr or table[vr[name]][1] != kind]
    if bad:
        raise ValueError(f"{slave.modelName}: the interface table lacks variables the slave reads "
                         f"(name, type expected, type found): {bad[:5]}")
    return vr


# ---- errors -----------------------------------------------------------------------------------------------
def fail(slave: Fmi2Slave, message: str) -> NoReturn:
    """Log an error through pythonfmu's logger, remember it (the first one), and raise :class:`SlaveError`."""
    if slave._error is None:
        slave._error = message
    log_error(slave, message)
    raise SlaveError(f"{slave.modelName}: {message}")


def log_error(slave: Fmi2Slave, message: str) -> None:
    """Queue ``<model>: message`` with status fmi2Error in pythonfmu's logger."""
    # The wrapper hands the text to the FMI logger as a printf format: escape '%'.
    slave.log(f"{slave.modelName}: {message}".replace("%", "%%"), Fmi2Status.error)


def escape(slave: Fmi2Slave, exc: BaseException, where: str) -> None:
    """An exception is leaving the FMI call ``where``: log it if unexpected, then undo the wrapper's
    reference bug (call it in the ``except`` clause, then re-raise)."""
    if not isinstance(exc, SlaveError):
        message = f"{where}: unexpected {type(exc).__name__}: {exc}"
        if slave._error is None:
            slave._error = message
        log_error(slave, message)
    if slave._wrapped:
        give_back_references(slave)


def refuse_step(slave: Fmi2Slave, current_time: float) -> NoReturn:
    """Fail a doStep of an instance in error."""
    fail(slave, f"doStep refused at t = {current_time!r} s: the instance is in error "
                f"(earlier error: {slave._error})")


def get_real(slave: Fmi2Slave, vrs: Sequence[int]) -> list[float]:
    """fmi2GetReal on the slave's Real values ``_r`` (by value reference): per macro step, plain list code."""
    r = slave._r
    try:
        try:
            return [r[i] for i in vrs]
        except (IndexError, TypeError):
            fail(slave, f"getReal: no Real variable among value references {list(vrs)}")
    except BaseException as exc:
        escape(slave, exc, "getReal")
        raise


def read_values(slave: Fmi2Slave, kind: str, vrs: Sequence[int], first: int, values: Sequence[Any]) -> list[Any]:
    """fmi2Get<kind> on a block of variables: ``values[i - first]`` per value reference i; fails on one
    outside the block."""
    n = len(values)
    out = []
    for i in vrs:
        if not 0 <= i - first < n:
            fail(slave, f"get{kind}: value reference {i} is not a {kind} variable")
        out.append(values[i - first])
    return out


def no_variables(kind: str) -> Callable[..., NoReturn]:
    """The FMI method ``kind`` (e.g. "getInteger") of an FMU without variables of that type: always fails."""
    def method(self: Fmi2Slave, vrs: Sequence[int], values: Sequence[Any] = ()) -> NoReturn:
        try:
            fail(self, f"{kind}: this FMU has no {kind[3:]} variables (value references {list(vrs)})")
        except BaseException as exc:
            escape(self, exc, kind)
            raise

    method.__name__ = method.__qualname__ = kind[:3] + "_" + kind[3:].lower()
    return method


# ---- FMI state --------------------------------------------------------------------------------------------
def enter_initialization_mode(slave: Fmi2Slave) -> None:
    """fmi2EnterInitializationMode."""
    slave._mode = INITIALIZATION


def exit_initialization_mode(slave: Fmi2Slave) -> None:
    """fmi2ExitInitializationMode: refused after an error, else the slave's ``_leave_initialization()``
    checks, then step mode."""
    try:
        if slave._error is not None:
            fail(slave, f"cannot leave initialization mode after an error: {slave._error}")
        slave._leave_initialization()
        slave._mode = STEPPING
    except BaseException as exc:
        escape(slave, exc, "exitInitializationMode")
        raise


def fmu_slave(cls: type) -> type:
    """Class decorator of a slave: gives ``cls`` the shared methods it does not define itself; returns it.

    ``_fail`` (:func:`fail`), ``_escape`` (:func:`escape`), ``_refuse_step`` (:func:`refuse_step`),
    fmi2Enter/ExitInitializationMode, fmi2GetReal on ``_r`` (:func:`get_real`), and fmi2Get/Set of Integer,
    Boolean and String variables refusing every call (:func:`no_variables`; an FMU with variables of a type
    defines its own get/set for it). The class stays a direct subclass of Fmi2Slave: pythonfmu's loader looks
    for ``class <Name>(Fmi2Slave):``.
    """
    shared: dict[str, Callable[..., Any]] = {
        "_fail": fail, "_escape": escape, "_refuse_step": refuse_step, "get_real": get_real,
        "enter_initialization_mode": enter_initialization_mode,
        "exit_initialization_mode": exit_initialization_mode,
    }
    for kind in ("Integer", "Boolean", "String"):
        shared[f"get_{kind.lower()}"] = no_variables(f"get{kind}")
        shared[f"set_{kind.lower()}"] = no_variables(f"set{kind}")
    for name, method in shared.items():
        if name not in vars(cls):
            setattr(cls, name, method)
    return cls
