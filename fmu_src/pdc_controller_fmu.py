"""pythonfmu slave template of the PDC controller FMUs (``PdcTheorem1``, ``PdcTheorem2``, ``PdcLqr``, ...).

FMI 2.0 co-simulation, one FMU per design, gains baked in as parameter start values:

- inputs ``x_d`` (m), ``dx_d`` (m/s), ``phi`` (rad), ``dphi`` (rad/s);
- outputs ``u`` (N) = -sum_r h_r(s(x)) K[r,:] x (eq. (10)), ``V`` = x^T Q x and ``in_box`` (true while
  |phi| <= phi_max and |dphi| <= dphi_max, where the T–S model and so the design's guarantee hold). All three
  are computed from the *current* inputs (direct feedthrough): reading them right after setting the inputs,
  without a doStep, gives the fresh values (what a Gauss–Seidel master needs);
- tunable parameters ``K[r,c]`` (r = 1..16 in the public rule numbering r = 1 + 8 b1 + 4 b2 + 2 b3 + b4,
  c = 1..4 in state order), premise bounds ``s_min[k]``, ``s_max[k]`` (k = 1..4) and ``Q[i,j]``; fixed
  parameters: design-model masses ``m0``, ``m1`` (used by the premise s1), the box ``phi_max``, ``dphi_max``
  and the design's metadata (``theorem``, ``variant``, ``alpha``, ``lambda``, ``mu``, ``certificate_margin``,
  ``region``; informational: changing them does not change the law).

This file is a template: ``ipoc_cosim.fmu_build`` renames the class to the FMU's model name, rewrites the
build-time configuration block (names of the kernel package and of the support module, the design as JSON) and
saves the result under a module name unique to its content. Imported from the source checkout as is (with
``fmu_src/`` on sys.path), it uses ``ipoc_cosim`` as its kernels, but its placeholder CONFIG holds no design:
only the builder's rendering can be instantiated.

The law is evaluated lazily: setting inputs or parameters only marks the outputs stale, reading an output
recomputes it once. Errors (non-finite input, parameter out of range) are logged through pythonfmu's logger
and raised, which the FMI wrapper reports as an error status (fmi2Fatal in pythonfmu 0.7); the instance then
refuses every further step, and no error crashes the host (see the support module, ``fmu_src/_fmu_support.py``).
No module-level mutable state: everything lives on the instance.
"""
import importlib
import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, String
from pythonfmu.enums import Fmi2Initial

# --- build-time configuration (rewritten by ipoc_cosim.fmu_build) ---
KERNELS = "ipoc_cosim"
SUPPORT = "_fmu_support"
CONFIG = "{}"
# --- end of build-time configuration ---

_support = importlib.import_module(SUPPORT)
_pdc = _support.import_kernel(KERNELS, "pdc", __file__)

STATE_NAMES = ("x_d", "dx_d", "phi", "dphi")
PREMISES = ("s1 = 1/(m0 + m1 sin^2 phi)", "s2 = cos phi", "s3 = sin(phi)/phi", "s4 = dphi sin phi")
#: Value references of the fixed part of the Real layout.
U, V = 4, 5
K0 = 6                      # K[r,c] at K0 + 4 (r-1) + (c-1)
S_MIN0 = K0 + 64            # s_min[k] at S_MIN0 + k - 1
S_MAX0 = S_MIN0 + 4         # s_max[k] at S_MAX0 + k - 1
M0, M1, PHI_MAX, DPHI_MAX = S_MAX0 + 4, S_MAX0 + 5, S_MAX0 + 6, S_MAX0 + 7
Q0 = DPHI_MAX + 1           # Q[i,j] at Q0 + 4 (i-1) + (j-1)
META0 = Q0 + 16             # optional Real metadata from here on
META_REALS = (("alpha", "Decay rate alpha of Theorem 2 (informational)"),
              ("lambda", "Output bound lambda, ||y|| <= lambda with y = C x (informational)"),
              ("mu", "Input bound mu, |u| <= mu (informational)"),
              ("certificate_margin", "Smallest eigenvalue margin of the design's LMIs re-evaluated in numpy "
                                     "(informational)"))

_STEPPING = _support.STEPPING
_get_real = _support.get_real


@_support.fmu_slave
class PdcController(Fmi2Slave):
    """T–S fuzzy PDC law u = -sum_r h_r K_r x with the design's gains, V = x^T Q x and the box flag.

    ``_fail``/``_escape``/``_refuse_step``, fmi2Enter/ExitInitializationMode and the refused Integer calls come
    from the support module (``@_support.fmu_slave``).
    """

    def __init__(self, **kwargs: object) -> None:
        _support.initialize(self, kwargs, CONFIG, "T–S fuzzy PDC controller, eq. (10)")

    def _setup(self, cfg: dict) -> None:
        self._law = _pdc.pdc_scalar
        self._lyap = _pdc.lyapunov_scalar
        # Outputs are recomputed lazily: set when an input or a parameter they depend on changes.
        self._stale_u = self._stale_v = self._stale_box = True

        K = [[float(v) for v in row] for row in cfg["K"]]
        bounds = [[float(lo), float(hi)] for lo, hi in cfg["bounds"]]
        Q = [[float(v) for v in row] for row in cfg["Q"]]
        if len(K) != 16 or any(len(row) != 4 for row in K) or len(bounds) != 4 or len(Q) != 4 \
                or any(len(row) != 4 for row in Q):
            raise ValueError("controller configuration: K must be 16x4, bounds 4x2, Q 4x4")
        r = [0.0] * META0
        for i in range(16):
            for j in range(4):
                r[K0 + 4 * i + j] = K[i][j]
        for k in range(4):
            r[S_MIN0 + k], r[S_MAX0 + k] = bounds[k]
        r[M0], r[M1] = float(cfg["m0"]), float(cfg["m1"])
        r[PHI_MAX], r[DPHI_MAX] = float(cfg["phi_max"]), float(cfg["dphi_max"])
        for i in range(4):
            for j in range(4):
                r[Q0 + 4 * i + j] = Q[i][j]
        meta = [(name, desc, float(cfg[name])) for name, desc in META_REALS if cfg.get(name) is not None]
        r.extend(v for _, _, v in meta)
        self._r = r
        self._n_real = len(r)
        # Working copies the law reads (nested lists of floats, kept in sync with self._r by set_real).
        self._K, self._bounds, self._Q = K, bounds, Q
        self._m0, self._m1, self._phi_max, self._dphi_max = r[M0], r[M1], r[PHI_MAX], r[DPHI_MAX]
        self._bounds_ok = all(lo < hi for lo, hi in bounds)
        self._b = [False, bool(cfg.get("region", False))]        # in_box, region
        self._s = [str(cfg.get("theorem", "")), str(cfg.get("variant", ""))]  # theorem, variant

        inp, out, par = Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.parameter
        cont, fixed, tun = Fmi2Variability.continuous, Fmi2Variability.fixed, Fmi2Variability.tunable
        exact, calc = Fmi2Initial.exact, Fmi2Initial.calculated
        specs = [(n, inp, cont, None, f"State {n} of the plant (x = [x_d, dx_d, phi, dphi])") for n in STATE_NAMES]
        specs += [
            ("u", out, cont, calc, "Control force u = -sum_r h_r(x) K[r,:] x (PDC law, eq. (10)); "
                                   "direct feedthrough from the inputs"),
            ("V", out, cont, calc, "Lyapunov function V = x^T Q x of the design (Q = Z^-1)"),
        ]
        for i in range(16):
            b = ((i >> 3) & 1, (i >> 2) & 1, (i >> 1) & 1, i & 1)
            for j in range(4):
                specs.append((f"K[{i + 1},{j + 1}]", par, tun, exact,
                              f"PDC gain of rule {i + 1} (b1 b2 b3 b4 = {b[0]}{b[1]}{b[2]}{b[3]}; b_k = 0: the "
                              f"weight of s_k at its lower bound) on {STATE_NAMES[j]}"))
        for k in range(4):
            specs.append((f"s_min[{k + 1}]", par, tun, exact, f"Lower bound of premise {PREMISES[k]} over the box"))
        for k in range(4):
            specs.append((f"s_max[{k + 1}]", par, tun, exact, f"Upper bound of premise {PREMISES[k]} over the box"))
        specs += [
            ("m0", par, fixed, exact, "Cart mass of the design model, used by premise s1 (> 0)"),
            ("m1", par, fixed, exact, "Pendulum mass of the design model, used by premise s1 (> 0)"),
            ("phi_max", par, fixed, exact, "Modelling box |phi| <= phi_max, in (0, pi/2); sets in_box"),
            ("dphi_max", par, fixed, exact, "Modelling box |dphi| <= dphi_max (> 0); sets in_box"),
        ]
        for i in range(4):
            for j in range(4):
                specs.append((f"Q[{i + 1},{j + 1}]", par, tun, exact,
                              f"Lyapunov matrix entry ({STATE_NAMES[i]}, {STATE_NAMES[j]}), V = x^T Q x"))
        specs += [(name, par, fixed, exact, desc) for name, desc, _ in meta]
        _support.register_reals(self, specs, r)
        nb = self._n_real
        self.register_variable(Boolean(
            "in_box", causality=out, variability=Fmi2Variability.discrete, initial=calc,
            description="True while |phi| <= phi_max and |dphi| <= dphi_max (the T–S model is exact there)",
            getter=lambda: self.get_boolean([nb])[0], setter=None))
        self.register_variable(Boolean(
            "region", causality=par, variability=fixed, initial=exact,
            description="Whether the design imposed region containment (invariant ellipsoid inside the box; "
                        "informational)",
            getter=lambda: self._b[1], setter=lambda v: self.set_boolean([nb + 1], [v])))
        self.register_variable(String(
            "theorem", causality=par, variability=fixed, initial=exact,
            description="Design method: theorem1, theorem2 or lqr (informational)",
            getter=lambda: self._s[0], setter=lambda v: self.set_string([nb + 2], [v])))
        self.register_variable(String(
            "variant", causality=par, variability=fixed, initial=exact,
            description="T–S model variant the design was made on: exact or paper (informational)",
            getter=lambda: self._s[1], setter=lambda v: self.set_string([nb + 3], [v])))

    def _check_bounds(self) -> None:
        bad = [k + 1 for k, (lo, hi) in enumerate(self._bounds) if not lo < hi]
        self._bounds_ok = not bad
        if bad:
            k = bad[0]
            lo, hi = self._bounds[k - 1]
            self._fail(f"premise bounds must satisfy s_min[{k}] < s_max[{k}], got {lo!r} and {hi!r}")

    # ---- the law ------------------------------------------------------------------------------------
    def _compute_u(self) -> None:
        if not self._bounds_ok:
            self._check_bounds()
        r = self._r
        u = self._law(self._K, self._bounds, self._m0, self._m1, r[0], r[1], r[2], r[3])[0]
        if u - u != 0.0:  # NaN or +-inf (inf - inf is NaN)
            self._fail(f"u is not finite at x = ({r[0]!r}, {r[1]!r}, {r[2]!r}, {r[3]!r})")
        r[U] = u
        self._stale_u = False

    def _compute_v(self) -> None:
        r = self._r
        v = self._lyap(self._Q, (r[0], r[1], r[2], r[3]))
        if v - v != 0.0:
            self._fail(f"V is not finite at x = ({r[0]!r}, {r[1]!r}, {r[2]!r}, {r[3]!r})")
        r[V] = v
        self._stale_v = False

    def _compute_box(self) -> None:
        r = self._r
        self._b[0] = -self._phi_max <= r[2] <= self._phi_max and -self._dphi_max <= r[3] <= self._dphi_max
        self._stale_box = False

    def _leave_initialization(self) -> None:
        self._check_bounds()

    # ---- FMI ----------------------------------------------------------------------------------------
    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._error is None:
            return True
        try:
            self._refuse_step(current_time)
        except BaseException as exc:
            self._escape(exc, "doStep")
            raise

    def get_real(self, vrs: list[int]) -> list[float]:
        try:
            if self._stale_u and U in vrs:
                self._compute_u()
            if self._stale_v and V in vrs:
                self._compute_v()
        except BaseException as exc:
            self._escape(exc, "getReal")
            raise
        return _get_real(self, vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        try:
            self._set_real(vrs, values)
        except BaseException as exc:
            self._escape(exc, "setReal")
            raise

    def _set_real(self, vrs: list[int], values: list[float]) -> None:
        r = self._r
        bounds_changed = False
        self._stale_u = self._stale_v = self._stale_box = True
        for i, v in zip(vrs, values):
            if i < 4:
                if v - v != 0.0:  # NaN or +-inf (inf - inf is NaN)
                    self._fail(f"input {STATE_NAMES[i]} must be finite, got {v!r}")
                r[i] = v
                continue
            if i < K0 or i >= self._n_real:
                what = "an output and cannot be set" if i in (U, V) else "not a Real variable"
                self._fail(f"setReal: value reference {i} is {what}")
            v = float(v)
            name = self.vars[i].name
            if v - v != 0.0:
                self._fail(f"parameter {name} must be finite, got {v!r}")
            if i < S_MIN0:
                j = i - K0
                self._K[j >> 2][j & 3] = v
            elif i < M0:
                k = (i - S_MIN0) & 3
                self._bounds[k][0 if i < S_MAX0 else 1] = v
                bounds_changed = True
            elif i < Q0:  # fixed parameters
                if self._mode == _STEPPING:
                    if v != r[i]:
                        self._fail(f"{name} is a fixed parameter: it can only be changed before "
                                   f"exitInitializationMode")
                    continue
                if i == PHI_MAX:
                    if not 0.0 < v < 0.5 * math.pi:
                        self._fail(f"parameter phi_max must be in (0, pi/2) rad so that cos(phi_max) > 0, got {v!r}")
                    self._phi_max = v
                elif i == DPHI_MAX:
                    if not v > 0.0:
                        self._fail(f"parameter dphi_max must be > 0 rad/s, got {v!r}")
                    self._dphi_max = v
                else:
                    if not v > 0.0:
                        self._fail(f"parameter {name} must be > 0 kg, got {v!r}")
                    if i == M0:
                        self._m0 = v
                    else:
                        self._m1 = v
            elif i < META0:
                j = i - Q0
                self._Q[j >> 2][j & 3] = v
            elif self._mode == _STEPPING and v != r[i]:
                self._fail(f"{name} is a fixed parameter: it can only be changed before exitInitializationMode")
            r[i] = v
        if bounds_changed:
            if self._mode == _STEPPING:
                self._check_bounds()  # during initialization the pair may be set in two calls: checked on exit
            else:
                self._bounds_ok = all(lo < hi for lo, hi in self._bounds)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        try:
            nb = self._n_real
            if self._stale_box and nb in vrs:
                self._compute_box()
            return _support.read_values(self, "Boolean", vrs, nb, self._b)
        except BaseException as exc:
            self._escape(exc, "getBoolean")
            raise

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        try:
            nb = self._n_real
            for i, v in zip(vrs, values):
                if i != nb + 1:
                    self._fail(f"setBoolean: value reference {i} is not a settable Boolean (in_box is an output)")
                if self._mode == _STEPPING and bool(v) != self._b[1]:
                    self._fail("region is a fixed parameter: it can only be changed before exitInitializationMode")
                self._b[1] = bool(v)
        except BaseException as exc:
            self._escape(exc, "setBoolean")
            raise

    def get_string(self, vrs: list[int]) -> list[str]:
        try:
            return _support.read_values(self, "String", vrs, self._n_real + 2, self._s)
        except BaseException as exc:
            self._escape(exc, "getString")
            raise

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        try:
            n0 = self._n_real + 2
            for i, v in zip(vrs, values):
                if not 0 <= i - n0 < 2:
                    self._fail(f"setString: value reference {i} is not a String variable")
                if self._mode == _STEPPING and str(v) != self._s[i - n0]:
                    self._fail(f"{self.vars[i].name} is a fixed parameter: it can only be changed before "
                               f"exitInitializationMode (got {str(v)!r})")
                self._s[i - n0] = str(v)
        except BaseException as exc:
            self._escape(exc, "setString")
            raise
