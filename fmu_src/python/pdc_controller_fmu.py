"""pythonfmu slave template of the PDC controller FMUs (``PdcTheorem1``, ``PdcTheorem2``, ``PdcLqr``, ...).

FMI 2.0 co-simulation, one FMU per design, gains baked in as parameter start values:

- inputs ``x_d`` (m), ``dx_d`` (m/s), ``phi`` (rad), ``dphi`` (rad/s);
- outputs ``u`` (N) = -sum_r h_r(s(x)) K[r,:] x (eq. (10)), ``V`` = x^T Q x, ``in_box`` (true while
  |phi| <= phi_max and |dphi| <= dphi_max, where the T–S model and so the design's guarantee hold) and
  ``in_region`` (true while V <= c_star in the box: the certified set). All are computed from the *current* inputs (direct feedthrough): reading them right after setting the inputs,
  without a doStep, gives the fresh values (what a Gauss–Seidel master needs);
- tunable parameters ``K[r,c]`` (r = 1..16 in the public rule numbering r = 1 + 8 b1 + 4 b2 + 2 b3 + b4,
  c = 1..4 in state order), premise bounds ``s_min[k]``, ``s_max[k]`` (k = 1..4) and ``Q[i,j]``; fixed
  parameters: design-model masses ``m0``, ``m1`` (used by the premise s1), the box ``phi_max``, ``dphi_max``;
  constants (informational, cannot be set): the certified level ``c_star`` (0 without a certificate), the
  design's metadata ``alpha``, ``lambda``, ``mu``,
  ``certificate_margin`` (those the design defines), ``region``, ``theorem``, ``variant``.

This file is a template: ``ipoc_cosim.fmu.pythonfmu_backend`` renames the class to the FMU's model name, rewrites the
build-time configuration block (names of the kernel package and of the support module, the interface table of
``ipoc_cosim.fmu.interface`` as JSON, whose start values are the design's gains, bounds and Q) and saves the
result under a module name unique to its content. Its placeholder CONFIG holds no table: only the builder's
rendering can be instantiated. The value-reference constants below are checked against the table.

The law is evaluated lazily: setting inputs or parameters only marks the outputs stale, reading an output
recomputes it once. Errors (non-finite input, parameter out of range) are logged through pythonfmu's logger
and raised, which the FMI wrapper reports as an error status (fmi2Fatal in pythonfmu 0.7); the instance then
refuses every further step, and no error crashes the host (see the support module,
``fmu_src/python/_fmu_support.py``).
A fuzzy-Lyapunov controller (interface kind "fuzzy") uses the same template: G[j,c] in K's place, Z_a[i,j] and
Z_b[i,j] in Q's (c_star and the metadata 16 later), u = -sum_j h_j G[j,:] Z(phi)^-1 x and V = x^T Z(phi)^-1 x
from the kernel ``fuzzy_lyapunov.fuzzy_law_scalar``.
No module-level mutable state: everything lives on the instance.
"""
import importlib
import math

from pythonfmu import Fmi2Slave

# --- build-time configuration (rewritten by ipoc_cosim.fmu.pythonfmu_backend) ---
KERNELS = "ipoc_cosim"
SUPPORT = "_fmu_support"
CONFIG = "{}"
# --- end of build-time configuration ---

_support = importlib.import_module(SUPPORT)
_pdc = _support.import_kernel(KERNELS, "pdc", __file__)

STATE_NAMES = ("x_d", "dx_d", "phi", "dphi")
#: Value references of the fixed part of the Real layout.
U, V = 4, 5
K0 = 6                      # K[r,c] at K0 + 4 (r-1) + (c-1)
S_MIN0 = K0 + 64            # s_min[k] at S_MIN0 + k - 1
S_MAX0 = S_MIN0 + 4         # s_max[k] at S_MAX0 + k - 1
M0, M1, PHI_MAX, DPHI_MAX = S_MAX0 + 4, S_MAX0 + 5, S_MAX0 + 6, S_MAX0 + 7
Q0 = DPHI_MAX + 1           # Q[i,j] at Q0 + 4 (i-1) + (j-1)
C_STAR = Q0 + 16            # the certified level (a constant, always declared)
META0 = C_STAR + 1          # optional Real metadata (constants) from here on
#: A fuzzy-Lyapunov controller (interface kind "fuzzy"): G[j,c] where K is, Z_a and Z_b (16 each) where Q is.
FUZZY_SHIFT = 16            # its c_star and metadata come 16 later
_LAYOUT = {**dict(enumerate(STATE_NAMES)), U: "u", V: "V", M0: "m0", M1: "m1", PHI_MAX: "phi_max",
           DPHI_MAX: "dphi_max", C_STAR: "c_star"}
_LAYOUT.update({K0 + 4 * i + j: f"K[{i + 1},{j + 1}]" for i in range(16) for j in range(4)})
_LAYOUT.update({S_MIN0 + k: f"s_min[{k + 1}]" for k in range(4)})
_LAYOUT.update({S_MAX0 + k: f"s_max[{k + 1}]" for k in range(4)})
_LAYOUT.update({Q0 + 4 * i + j: f"Q[{i + 1},{j + 1}]" for i in range(4) for j in range(4)})


def _fuzzy_layout() -> dict:
    """The fixed Real layout of a fuzzy-Lyapunov controller."""
    out = {k: v for k, v in _LAYOUT.items() if not (K0 <= k < S_MIN0 or k >= Q0)}
    out.update({K0 + 4 * i + j: f"G[{i + 1},{j + 1}]" for i in range(16) for j in range(4)})
    out.update({Q0 + 4 * i + j: f"Z_a[{i + 1},{j + 1}]" for i in range(4) for j in range(4)})
    out.update({Q0 + 16 + 4 * i + j: f"Z_b[{i + 1},{j + 1}]" for i in range(4) for j in range(4)})
    out[C_STAR + FUZZY_SHIFT] = "c_star"
    return out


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
        table = cfg["variables"]
        self._fuzzy = table[K0][0] == "G[1,1]"
        shift = FUZZY_SHIFT if self._fuzzy else 0
        self._c_star, self._meta0 = C_STAR + shift, META0 + shift
        if self._fuzzy:
            self._fuzzy_law = _support.import_kernel(KERNELS, "fuzzy_lyapunov", __file__).fuzzy_law_scalar
        self._law = _pdc.pdc_scalar
        self._lyap = _pdc.lyapunov_scalar
        # Outputs are recomputed lazily: set when an input or a parameter they depend on changes.
        self._stale_u = self._stale_v = self._stale_box = self._stale_region = True

        _support.check_layout(self, table, _fuzzy_layout() if self._fuzzy else _LAYOUT)
        _support.register_table(self, table)  # _r (Reals), _b (in_box, region), _s (theorem, variant)
        nr = self._n_real
        _support.check_layout(self, table, {nr: "in_box", nr + 1: "in_region", nr + 2: "region", nr + 3: "theorem",
                                            nr + 4: "variant"})
        r = self._r
        # Working copies the law reads (nested lists of floats, kept in sync with self._r by set_real).
        self._K = [r[K0 + 4 * i:K0 + 4 * i + 4] for i in range(16)]
        self._bounds = [[r[S_MIN0 + k], r[S_MAX0 + k]] for k in range(4)]
        self._Q = [r[Q0 + 4 * i:Q0 + 4 * i + 4] for i in range(4)]  # Z_a of a fuzzy controller
        self._Zb = [r[Q0 + 16 + 4 * i:Q0 + 20 + 4 * i] for i in range(4)] if self._fuzzy else None
        self._m0, self._m1, self._phi_max, self._dphi_max = r[M0], r[M1], r[PHI_MAX], r[DPHI_MAX]
        self._bounds_ok = all(lo < hi for lo, hi in self._bounds)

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
        if self._fuzzy:  # one Z(phi) solve gives u and V
            u, v, _ = self._fuzzy_law(self._K, self._Q, self._Zb, self._bounds, self._m0, self._m1, r[0], r[1], r[2],
                                      r[3])
            if v - v != 0.0:
                self._fail(f"V is not finite at x = ({r[0]!r}, {r[1]!r}, {r[2]!r}, {r[3]!r})")
            r[V] = v
            self._stale_v = False
        else:
            u = self._law(self._K, self._bounds, self._m0, self._m1, r[0], r[1], r[2], r[3])[0]
        if u - u != 0.0:  # NaN or +-inf (inf - inf is NaN)
            self._fail(f"u is not finite at x = ({r[0]!r}, {r[1]!r}, {r[2]!r}, {r[3]!r})")
        r[U] = u
        self._stale_u = False

    def _compute_v(self) -> None:
        r = self._r
        if self._fuzzy:
            self._compute_u()  # sets V too
            return
        v = self._lyap(self._Q, (r[0], r[1], r[2], r[3]))
        if v - v != 0.0:
            self._fail(f"V is not finite at x = ({r[0]!r}, {r[1]!r}, {r[2]!r}, {r[3]!r})")
        r[V] = v
        self._stale_v = False

    def _compute_box(self) -> None:
        r = self._r
        self._b[0] = -self._phi_max <= r[2] <= self._phi_max and -self._dphi_max <= r[3] <= self._dphi_max
        self._stale_box = False

    def _compute_region(self) -> None:
        if self._stale_v:
            self._compute_v()
        if self._stale_box:
            self._compute_box()
        self._b[1] = self._b[0] and self._r[V] <= self._r[self._c_star]
        self._stale_region = False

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
        self._stale_u = self._stale_v = self._stale_box = self._stale_region = True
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
            elif i < self._meta0:
                j = i - Q0
                if j < 16:
                    self._Q[j >> 2][j & 3] = v
                elif j < 32 and self._fuzzy:
                    self._Zb[(j - 16) >> 2][j & 3] = v
                else:
                    self._fail(f"{name} is a constant (the certified level) and cannot be set (got {v!r})")
            else:
                self._fail(f"{name} is a constant (informational metadata of the design) and cannot be set "
                           f"(got {v!r})")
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
            if self._stale_region and nb + 1 in vrs:
                self._compute_region()
            return _support.read_values(self, "Boolean", vrs, nb, self._b)
        except BaseException as exc:
            self._escape(exc, "getBoolean")
            raise

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        try:
            nb = self._n_real
            for i, v in zip(vrs, values):
                if i == nb + 2:
                    self._fail(f"region is a constant (informational metadata of the design) and cannot be set "
                               f"(got {bool(v)!r})")
                self._fail(f"setBoolean: value reference {i} is not a settable Boolean (in_box and in_region are "
                           f"outputs)")
        except BaseException as exc:
            self._escape(exc, "setBoolean")
            raise

    def get_string(self, vrs: list[int]) -> list[str]:
        try:
            return _support.read_values(self, "String", vrs, self._n_real + self._n_bool, self._s)
        except BaseException as exc:
            self._escape(exc, "getString")
            raise

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        try:
            n0 = self._n_real + self._n_bool
            for i, v in zip(vrs, values):
                if not 0 <= i - n0 < len(self._s):
                    self._fail(f"setString: value reference {i} is not a String variable")
                self._fail(f"{self.vars[i].name} is a constant (informational metadata of the design) and cannot "
                           f"be set (got {str(v)!r})")
        except BaseException as exc:
            self._escape(exc, "setString")
            raise
