"""pythonfmu slave of the plant FMU ``IpocPlant``: the inverted pendulum on a cart, eq. (4) of the paper.

FMI 2.0 co-simulation. Input ``u`` (N, force on the cart); outputs the state ``x_d`` (m), ``dx_d`` (m/s),
``phi`` (rad), ``dphi`` (rad/s) at the end of the last step. Each communication step h is integrated with
n = substeps(h, h_max) classic RK4 sub-steps of length h/n <= h_max (at most the kernel's MAX_SUBSTEPS:
a step needing more fails), u held constant over the step. The locals
``der(x_d)`` .. ``der(dphi)`` are eq. (4)'s right-hand side at the current state and the held u.

This file is a template: ``ipoc_cosim.fmu.pythonfmu_backend`` rewrites the build-time configuration block below (the
names of the kernel package and of the support module bundled in the FMU's resources, and the interface table
of ``ipoc_cosim.fmu.interface`` as JSON: names, causalities, start values) and saves the result under a module
name unique to its content. The placeholder CONFIG holds no table: only the builder's rendering can be
instantiated. No value reference is written here: the slave looks each variable up by name in the table (the
state, initial-state and der() vectors by the element names the builder lists in ``vectors``), once, at
instantiation.

Performance: the FMI wrapper calls ``get_real``, ``set_real`` and ``do_step`` once per macro step, so these
are plain-float list code (no per-call dicts, no numpy; the value references they use are instance attributes
and ``operator.itemgetter`` tuples made at instantiation); parameters are cached on set.
Errors and FMI state: see the support module (``fmu_src/python/_fmu_support.py``): every error is logged through
pythonfmu's logger, then raised (fmi2Fatal); the instance then refuses every further step, and no error
crashes the host. No module-level mutable state: everything lives on the instance.
"""
import importlib
from operator import itemgetter
from types import MappingProxyType

from pythonfmu import Fmi2Slave

# --- build-time configuration (rewritten by ipoc_cosim.fmu.pythonfmu_backend) ---
KERNELS = "ipoc_cosim"
SUPPORT = "_fmu_support"
CONFIG = "{}"
# --- end of build-time configuration ---

_support = importlib.import_module(SUPPORT)
_plant = _support.import_kernel(KERNELS, "plant", __file__)

#: The model's parameters that must be > 0, with their units (for the messages), in the kernels' argument order.
_POSITIVE = MappingProxyType({"m0": "kg", "m1": "kg", "l": "m", "g": "m/s^2", "h_max": "s"})
_STEPPING = _support.STEPPING
_get_real = _support.get_real


@_support.fmu_slave
class IpocPlant(Fmi2Slave):
    """Inverted pendulum on a cart, eq. (4); RK4 with sub-steps no longer than h_max.

    ``_fail``/``_escape``/``_refuse_step``, fmi2Enter/ExitInitializationMode and the refused Integer, Boolean
    and String calls come from the support module (``@_support.fmu_slave``).
    """

    def __init__(self, **kwargs: object) -> None:
        _support.initialize(self, kwargs, CONFIG, "Inverted pendulum on a cart, eq. (4)")

    def _setup(self, cfg: dict) -> None:
        self._rk4 = _plant.rk4_step_scalar
        self._rhs = _plant.rhs_scalar
        self._substeps = _plant.substeps
        self._substep_refusal = _plant.substep_refusal
        table, vec = cfg["variables"], cfg["vectors"]
        vr = _support.value_references(self, table, Real=("u", *_POSITIVE, *vec["state"], *vec["initial"],
                                                          *vec["derivative"]))
        _support.register_table(self, table)  # self._r: all Real values by value reference
        self._vr_u = vr["u"]
        self._state_vrs = tuple(vr[n] for n in vec["state"])
        self._x = itemgetter(*self._state_vrs)                   # self._r -> the state tuple (x_d, dx_d, phi, dphi)
        self._der_vrs = tuple(vr[n] for n in vec["derivative"])  # in state order
        self._outputs, self._ders = frozenset(self._state_vrs), frozenset(self._der_vrs)
        #: Initial-state parameter vr -> state output vr.
        self._state_of = {vr[p]: vr[n] for p, n in zip(vec["initial"], vec["state"])}
        self._positive = {vr[n]: (n, unit) for n, unit in _POSITIVE.items()}
        self._parameters = frozenset(self._positive) | frozenset(self._state_of)
        self._parameters_of = itemgetter(*(vr[n] for n in _POSITIVE))  # self._r -> (m0, m1, l, g, h_max)
        r = self._r
        for p, s in self._state_of.items():  # the outputs start at the initial state
            r[s] = r[p]
        self._cache_parameters()

    def _check_parameter(self, vr: int, v: float) -> None:
        if v - v != 0.0:  # NaN or +-inf (inf - inf is NaN)
            self._fail(f"parameter {self.vars[vr].name} must be finite, got {v!r}")
        spec = self._positive.get(vr)
        if spec is not None and not v > 0.0:
            self._fail(f"parameter {spec[0]} must be > 0 {spec[1]}, got {v!r}")

    def _cache_parameters(self) -> None:
        self._m0, self._m1, self._l, self._g, self._h_max = self._parameters_of(self._r)
        self._h_last = -1.0
        self._n_last = 1

    def _leave_initialization(self) -> None:
        self._cache_parameters()

    # ---- FMI: the per-step calls --------------------------------------------------------------------
    def get_real(self, vrs: list[int]) -> list[float]:
        if not self._ders.isdisjoint(vrs):  # computed when read (Model Exchange's use, not the hot path)
            self._update_derivatives()
        return _get_real(self, vrs)

    def _update_derivatives(self) -> None:
        r = self._r
        der = self._rhs(self._m0, self._m1, self._l, self._g, *self._x(r), r[self._vr_u])
        for i, v in zip(self._der_vrs, der):
            r[i] = v

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        r = self._r
        u = self._vr_u
        try:
            for i, v in zip(vrs, values):
                if i == u:
                    if v - v != 0.0:  # NaN or +-inf
                        self._fail(f"input u must be finite, got {v!r}")
                    r[u] = v
                elif i in self._outputs:
                    self._fail(f"{self.vars[i].name} is an output and cannot be set")
                elif i in self._parameters:
                    v = float(v)
                    self._check_parameter(i, v)
                    if self._mode == _STEPPING:
                        if v != r[i]:
                            self._fail(f"{self.vars[i].name} is a fixed parameter: it can only be changed "
                                       f"before exitInitializationMode")
                        continue
                    r[i] = v
                    state = self._state_of.get(i)
                    if state is not None:  # outputs show the initial state as soon as it is set
                        r[state] = v
                    self._cache_parameters()
                elif i in self._ders:
                    self._fail(f"{self.vars[i].name} is a derivative (computed from the state) and cannot be set")
                else:
                    self._fail(f"setReal: no Real variable with value reference {i}")
        except BaseException as exc:
            self._escape(exc, "setReal")
            raise

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._error is not None:
                self._refuse_step(current_time)
            if step_size != self._h_last:
                if not (step_size > 0.0 and step_size - step_size == 0.0):
                    self._fail(f"communication step size must be finite and > 0 s, got {step_size!r}")
                refusal = self._substep_refusal(step_size, self._h_max)  # more than the kernel's MAX_SUBSTEPS
                if refusal is not None:
                    self._fail(f"doStep: {refusal}: use a larger h_max or a smaller step")
                self._n_last = self._substeps(step_size, self._h_max)
                self._h_last = step_size
            r = self._r
            try:
                a, b, c, d = self._rk4(self._m0, self._m1, self._l, self._g, self._x(r), r[self._vr_u], step_size,
                                       self._n_last)
            except (ValueError, OverflowError):  # math.sin(inf) inside a sub-step: the state diverged
                a = b = c = d = float("nan")
            if (a - a) + (b - b) + (c - c) + (d - d) != 0.0:
                self._fail(f"the state became non-finite in the step from t = {current_time!r} s "
                           f"(h = {step_size!r} s, u = {r[self._vr_u]!r} N)")
            i, j, k, m = self._state_vrs
            r[i] = a
            r[j] = b
            r[k] = c
            r[m] = d
            return True
        except BaseException as exc:
            self._escape(exc, "doStep")
            raise
