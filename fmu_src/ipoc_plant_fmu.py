"""pythonfmu slave of the plant FMU ``IpocPlant``: the inverted pendulum on a cart, eq. (4) of the paper.

FMI 2.0 co-simulation. Input ``u`` (N, force on the cart); outputs the state ``x_d`` (m), ``dx_d`` (m/s),
``phi`` (rad), ``dphi`` (rad/s) at the end of the last step. Each communication step h is integrated with
n = substeps(h, h_max) classic RK4 sub-steps of length h/n <= h_max, u held constant over the step.

This file is a template: ``ipoc_cosim.fmu_build`` rewrites the build-time configuration block below (the name
of the kernel package bundled in the FMU's resources and the JSON start values) and saves the result under a
module name unique to its content. Run from the source checkout as is, it uses ``ipoc_cosim`` as its kernels.

Performance: the FMI wrapper calls ``get_real``/``set_real``/``do_step`` once per macro step, so these are
overridden with plain-float list code (no per-call dicts, no numpy); parameters are cached on set.
Errors: pythonfmu turns any Python exception into an FMI error status (fmi2Fatal in pythonfmu 0.7, which
has no other way to report an error from Python); the message is logged first through pythonfmu's logger,
the instance then refuses every further step. Every FMI entry point gives back the references the 0.7
wrapper wrongly drops on an exception (:func:`give_back_references`), so errors never crash the host.
No module-level mutable state: everything lives on the instance.
"""
import ctypes
import importlib
import json
import os
import sys
from types import MappingProxyType
from xml.etree.ElementTree import Element

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

# --- build-time configuration (rewritten by ipoc_cosim.fmu_build) ---
KERNELS = "ipoc_cosim"
CONFIG = '{"m0": 1.5, "m1": 0.3, "l": 0.3, "g": 9.81, "x0": [0.0, 0.0, 0.5235987755982988, 0.0], "h_max": 0.001}'
# --- end of build-time configuration ---


def _import_kernel(name: str):
    """``KERNELS.<name>``. Another FMU built from the same kernels (same hash, same content) may have imported
    the package from its own extraction folder, which its importer may have deleted since (fmpy's
    simulate_fmu does): this FMU's copy then joins the package's search path, ahead of the others."""
    package = sys.modules.get(KERNELS)
    own = os.path.join(os.path.dirname(os.path.abspath(__file__)), KERNELS)
    if package is not None and os.path.isdir(own) and own not in list(getattr(package, "__path__", ())):
        package.__path__.insert(0, own)
    return importlib.import_module(KERNELS + "." + name)


_plant = _import_kernel("plant")

#: Value references (0-based, registration order) of the Real variables.
U, X_D, DX_D, PHI, DPHI, M0, M1, L, G, X_D0, DX_D0, PHI0, DPHI0, H_MAX = range(14)
N_REAL = 14
#: Initial-state parameter vr -> state output vr.
_STATE_OF = MappingProxyType({X_D0: X_D, DX_D0: DX_D, PHI0: PHI, DPHI0: DPHI})
_POSITIVE = MappingProxyType({M0: ("m0", "kg"), M1: ("m1", "kg"), L: ("l", "m"), G: ("g", "m/s^2"),
                              H_MAX: ("h_max", "s")})

_INSTANTIATED, _INITIALIZATION, _STEPPING = 0, 1, 2


class _ExactReal(Real):
    """A Real whose start value is written with repr() (shortest round-trip) instead of pythonfmu's .16g."""

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.start is not None:
            node.find("Real").set("start", repr(float(self.start)))
        return node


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


class IpocPlant(Fmi2Slave):
    """Inverted pendulum on a cart, eq. (4); RK4 with sub-steps no longer than h_max."""

    def __init__(self, **kwargs: object) -> None:
        try:
            self._setup(**kwargs)
        except BaseException:
            if "logger" in kwargs:  # the wrapper drops its class reference on a failed instantiation too
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(type(self)))
            raise

    def _setup(self, **kwargs) -> None:
        super().__init__(**kwargs)
        cfg = json.loads(CONFIG)
        self.description = cfg.get("description", "Inverted pendulum on a cart, eq. (4)")
        self.version = cfg.get("version")
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)
        self._rk4 = _plant.rk4_step_scalar
        self._substeps = _plant.substeps
        x0 = [float(v) for v in cfg["x0"]]
        # All Real values by value reference: input, state outputs, parameters.
        self._r = [0.0, x0[0], x0[1], x0[2], x0[3], float(cfg["m0"]), float(cfg["m1"]), float(cfg["l"]),
                   float(cfg["g"]), x0[0], x0[1], x0[2], x0[3], float(cfg["h_max"])]
        self._mode = _INSTANTIATED
        self._error = None
        # Instantiated by pythonfmu's C++ wrapper (it passes its logger), not by the builder or a test?
        self._wrapped = "logger" in kwargs
        self._cache_parameters()

        par, fixed, exact = Fmi2Causality.parameter, Fmi2Variability.fixed, Fmi2Initial.exact
        out, cont, calc = Fmi2Causality.output, Fmi2Variability.continuous, Fmi2Initial.calculated
        specs = [
            ("u", Fmi2Causality.input, cont, None, "Force on the cart (held constant over a communication step)"),
            ("x_d", out, cont, calc, "Cart position at the end of the last step"),
            ("dx_d", out, cont, calc, "Cart velocity at the end of the last step"),
            ("phi", out, cont, calc, "Pendulum angle from the upright at the end of the last step"),
            ("dphi", out, cont, calc, "Pendulum angular velocity at the end of the last step"),
            ("m0", par, fixed, exact, "Cart mass (> 0)"),
            ("m1", par, fixed, exact, "Pendulum mass (> 0)"),
            ("l", par, fixed, exact, "Pendulum length l of eq. (4) (> 0)"),
            ("g", par, fixed, exact, "Gravitational acceleration (> 0; the paper's printed 0.3 is a typo)"),
            ("x_d0", par, fixed, exact, "Initial cart position (shown in x_d from the moment it is set)"),
            ("dx_d0", par, fixed, exact, "Initial cart velocity (shown in dx_d from the moment it is set)"),
            ("phi0", par, fixed, exact, "Initial pendulum angle (shown in phi from the moment it is set)"),
            ("dphi0", par, fixed, exact, "Initial pendulum angular velocity (shown in dphi from the moment it is set)"),
            ("h_max", par, fixed, exact,
             "Longest internal RK4 sub-step (> 0): each communication step h uses ceil(h/h_max) equal sub-steps"),
        ]
        r = self._r
        for vr, (name, causality, variability, initial, description) in enumerate(specs):
            self.register_variable(_ExactReal(
                name, causality=causality, variability=variability, initial=initial, description=description,
                getter=(lambda i=vr: r[i]), setter=(lambda v, i=vr: self.set_real([i], [v]))))

    # ---- errors -------------------------------------------------------------------------------------
    def _fail(self, message: str) -> None:
        """Log an error through pythonfmu's logger, remember it, and raise :class:`SlaveError`."""
        if self._error is None:
            self._error = message
        self._log_error(message)
        raise SlaveError(f"IpocPlant: {message}")

    def _log_error(self, message: str) -> None:
        # The wrapper hands the text to the FMI logger as a printf format: escape '%'.
        self.log(f"IpocPlant: {message}".replace("%", "%%"), Fmi2Status.error)

    def _escape(self, exc: BaseException, where: str) -> None:
        """An exception is leaving an FMI call: log it if unexpected, then undo the wrapper's reference bug."""
        if not isinstance(exc, SlaveError):
            message = f"{where}: unexpected {type(exc).__name__}: {exc}"
            if self._error is None:
                self._error = message
            self._log_error(message)
        if self._wrapped:
            give_back_references(self)

    def _check_parameter(self, vr: int, v: float) -> None:
        if v - v != 0.0:  # NaN or +-inf (inf - inf is NaN)
            self._fail(f"parameter {self.vars[vr].name} must be finite, got {v!r}")
        spec = _POSITIVE.get(vr)
        if spec is not None and not v > 0.0:
            self._fail(f"parameter {spec[0]} must be > 0 {spec[1]}, got {v!r}")

    def _cache_parameters(self) -> None:
        r = self._r
        self._m0, self._m1, self._l, self._g, self._h_max = r[M0], r[M1], r[L], r[G], r[H_MAX]
        self._h_last = -1.0
        self._n_last = 1

    # ---- FMI ----------------------------------------------------------------------------------------
    def enter_initialization_mode(self) -> None:
        self._mode = _INITIALIZATION

    def exit_initialization_mode(self) -> None:
        try:
            if self._error is not None:
                self._fail(f"cannot leave initialization mode after an error: {self._error}")
            self._mode = _STEPPING
            self._cache_parameters()
        except BaseException as exc:
            self._escape(exc, "exitInitializationMode")
            raise

    def get_real(self, vrs: list[int]) -> list[float]:
        r = self._r
        try:
            try:
                return [r[i] for i in vrs]
            except (IndexError, TypeError):
                self._fail(f"getReal: no Real variable among value references {list(vrs)}")
        except BaseException as exc:
            self._escape(exc, "getReal")
            raise

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        r = self._r
        try:
            for i, v in zip(vrs, values):
                if i == U:
                    if v - v != 0.0:  # NaN or +-inf
                        self._fail(f"input u must be finite, got {v!r}")
                    r[U] = v
                elif X_D <= i <= DPHI:
                    self._fail(f"{self.vars[i].name} is an output and cannot be set")
                elif M0 <= i < N_REAL:
                    v = float(v)
                    self._check_parameter(i, v)
                    if self._mode == _STEPPING:
                        if v != r[i]:
                            self._fail(f"{self.vars[i].name} is a fixed parameter: it can only be changed "
                                       f"before exitInitializationMode")
                        continue
                    r[i] = v
                    state = _STATE_OF.get(i)
                    if state is not None:  # outputs show the initial state as soon as it is set
                        r[state] = v
                    self._cache_parameters()
                else:
                    self._fail(f"setReal: no Real variable with value reference {i}")
        except BaseException as exc:
            self._escape(exc, "setReal")
            raise

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._error is not None:
                self._fail(f"doStep refused at t = {current_time!r} s: the instance is in error "
                           f"(earlier error: {self._error})")
            if step_size != self._h_last:
                if not (step_size > 0.0 and step_size - step_size == 0.0):
                    self._fail(f"communication step size must be finite and > 0 s, got {step_size!r}")
                self._n_last = self._substeps(step_size, self._h_max)
                self._h_last = step_size
            r = self._r
            a, b, c, d = self._rk4(self._m0, self._m1, self._l, self._g, (r[1], r[2], r[3], r[4]), r[0],
                                   step_size, self._n_last)
            if (a - a) + (b - b) + (c - c) + (d - d) != 0.0:
                self._fail(f"the state became non-finite in the step from t = {current_time!r} s "
                           f"(h = {step_size!r} s, u = {r[0]!r} N)")
            r[1] = a
            r[2] = b
            r[3] = c
            r[4] = d
            return True
        except BaseException as exc:
            self._escape(exc, "doStep")
            raise

    def _no_variables(self, kind: str, vrs: list[int]) -> None:
        try:
            self._fail(f"{kind}: this FMU has no {kind[3:]} variables (value references {list(vrs)})")
        except BaseException as exc:
            self._escape(exc, kind)
            raise

    def get_integer(self, vrs: list[int]) -> list[int]:
        self._no_variables("getInteger", vrs)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._no_variables("setInteger", vrs)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        self._no_variables("getBoolean", vrs)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._no_variables("setBoolean", vrs)

    def get_string(self, vrs: list[int]) -> list[str]:
        self._no_variables("getString", vrs)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._no_variables("setString", vrs)
