"""pythonfmu slave of the plant FMU ``IpocPlant``: the inverted pendulum on a cart, eq. (4) of the paper.

FMI 2.0 co-simulation. Input ``u`` (N, force on the cart); outputs the state ``x_d`` (m), ``dx_d`` (m/s),
``phi`` (rad), ``dphi`` (rad/s) at the end of the last step. Each communication step h is integrated with
n = substeps(h, h_max) classic RK4 sub-steps of length h/n <= h_max, u held constant over the step.

This file is a template: ``ipoc_cosim.fmu_build`` rewrites the build-time configuration block below (the names
of the kernel package and of the support module bundled in the FMU's resources, and the JSON start values) and
saves the result under a module name unique to its content. Run from the source checkout as is (with
``fmu_src/`` on sys.path), it uses ``ipoc_cosim`` as its kernels and ``fmu_src/_fmu_support.py``.

Performance: the FMI wrapper calls ``get_real`` (the support module's), ``set_real`` and ``do_step`` once per
macro step, so these are plain-float list code (no per-call dicts, no numpy); parameters are cached on set.
Errors and FMI state: see the support module (``fmu_src/_fmu_support.py``): every error is logged through
pythonfmu's logger, then raised (fmi2Fatal); the instance then refuses every further step, and no error
crashes the host. No module-level mutable state: everything lives on the instance.
"""
import importlib
from types import MappingProxyType

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial

# --- build-time configuration (rewritten by ipoc_cosim.fmu_build) ---
KERNELS = "ipoc_cosim"
SUPPORT = "_fmu_support"
CONFIG = '{"m0": 1.5, "m1": 0.3, "l": 0.3, "g": 9.81, "x0": [0.0, 0.0, 0.5235987755982988, 0.0], "h_max": 0.001}'
# --- end of build-time configuration ---

_support = importlib.import_module(SUPPORT)
_plant = _support.import_kernel(KERNELS, "plant", __file__)

#: Value references (0-based, registration order) of the Real variables.
U, X_D, DX_D, PHI, DPHI, M0, M1, L, G, X_D0, DX_D0, PHI0, DPHI0, H_MAX = range(14)
N_REAL = 14
#: Initial-state parameter vr -> state output vr.
_STATE_OF = MappingProxyType({X_D0: X_D, DX_D0: DX_D, PHI0: PHI, DPHI0: DPHI})
_POSITIVE = MappingProxyType({M0: ("m0", "kg"), M1: ("m1", "kg"), L: ("l", "m"), G: ("g", "m/s^2"),
                              H_MAX: ("h_max", "s")})
_STEPPING = _support.STEPPING


@_support.fmu_slave
class IpocPlant(Fmi2Slave):
    """Inverted pendulum on a cart, eq. (4); RK4 with sub-steps no longer than h_max.

    ``_fail``/``_escape``/``_refuse_step``, fmi2Enter/ExitInitializationMode, fmi2GetReal (on ``_r``) and the
    refused Integer, Boolean and String calls come from the support module (``@_support.fmu_slave``).
    """

    def __init__(self, **kwargs: object) -> None:
        _support.initialize(self, kwargs, CONFIG, "Inverted pendulum on a cart, eq. (4)")

    def _setup(self, cfg: dict) -> None:
        self._rk4 = _plant.rk4_step_scalar
        self._substeps = _plant.substeps
        x0 = [float(v) for v in cfg["x0"]]
        # All Real values by value reference: input, state outputs, parameters.
        self._r = [0.0, x0[0], x0[1], x0[2], x0[3], float(cfg["m0"]), float(cfg["m1"]), float(cfg["l"]),
                   float(cfg["g"]), x0[0], x0[1], x0[2], x0[3], float(cfg["h_max"])]
        self._cache_parameters()

        par, fixed, exact = Fmi2Causality.parameter, Fmi2Variability.fixed, Fmi2Initial.exact
        out, cont, calc = Fmi2Causality.output, Fmi2Variability.continuous, Fmi2Initial.calculated
        _support.register_reals(self, [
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
        ], self._r)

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

    def _leave_initialization(self) -> None:
        self._cache_parameters()

    # ---- FMI: the per-step calls --------------------------------------------------------------------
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
                self._refuse_step(current_time)
            if step_size != self._h_last:
                if not (step_size > 0.0 and step_size - step_size == 0.0):
                    self._fail(f"communication step size must be finite and > 0 s, got {step_size!r}")
                self._n_last = self._substeps(step_size, self._h_max)
                self._h_last = step_size
            r = self._r
            try:
                a, b, c, d = self._rk4(self._m0, self._m1, self._l, self._g, (r[1], r[2], r[3], r[4]), r[0],
                                       step_size, self._n_last)
            except (ValueError, OverflowError):  # math.sin(inf) inside a sub-step: the state diverged
                a = b = c = d = float("nan")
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
