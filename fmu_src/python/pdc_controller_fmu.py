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
rendering can be instantiated. No value reference is written here: the slave looks each variable up by name in
the table (the state, the gains, the bounds and Q or Z_a, Z_b by the element names the builder lists in
``vectors``, in state order and row-major), once, at instantiation; the per-step code uses the value references
kept then (instance attributes, an ``operator.itemgetter`` for the state).

The law is evaluated lazily: setting inputs or parameters only marks the outputs stale, reading an output
recomputes it once. Errors (non-finite input, parameter out of range) are logged through pythonfmu's logger
and raised, which the FMI wrapper reports as an error status (fmi2Fatal in pythonfmu 0.7); the instance then
refuses every further step, and no error crashes the host (see the support module,
``fmu_src/python/_fmu_support.py``).
A fuzzy-Lyapunov controller (interface kind "fuzzy") uses the same template: G[j,c] in K's place, Z_a[i,j] and
Z_b[i,j] in Q's, u = -sum_j h_j G[j,:] Z(phi)^-1 x and V = x^T Z(phi)^-1 x
from the kernel ``fuzzy_lyapunov.fuzzy_law_scalar``.
No module-level mutable state: everything lives on the instance.
"""
import importlib
import math
from operator import itemgetter

from pythonfmu import Fmi2Slave

# --- build-time configuration (rewritten by ipoc_cosim.fmu.pythonfmu_backend) ---
KERNELS = "ipoc_cosim"
SUPPORT = "_fmu_support"
CONFIG = "{}"
# --- end of build-time configuration ---

_support = importlib.import_module(SUPPORT)
_pdc = _support.import_kernel(KERNELS, "pdc", __file__)

#: The scalar variables the slave reads by name, by type (the vectors' names come with the table, in CONFIG).
_FIXED_PARAMETERS = ("m0", "m1", "phi_max", "dphi_max")
_REALS = ("u", "V", "c_star") + _FIXED_PARAMETERS
_BOOLEANS = ("in_box", "in_region", "region")
#: What setReal does with a Real, by value reference (the slave's ``_slots``): set an element of a working copy
#: (gain, Q, Z), of the premise bounds, a fixed parameter (attribute), or refuse (output, constant).
_CELL, _BOUND, _FIXED, _OUTPUT, _CONSTANT = range(5)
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
        table, vec = cfg["variables"], cfg["vectors"]
        self._fuzzy = cfg["kind"] == "fuzzy"
        matrices = ("Z_a", "Z_b") if self._fuzzy else ("Q",)
        vectors = ("state", "gain", "s_min", "s_max") + matrices
        vr = _support.value_references(self, table, Real=_REALS + tuple(n for k in vectors for n in vec[k]),
                                       Boolean=_BOOLEANS)
        if self._fuzzy:
            self._fuzzy_law = _support.import_kernel(KERNELS, "fuzzy_lyapunov", __file__).fuzzy_law_scalar
        self._law = _pdc.pdc_scalar
        self._lyap = _pdc.lyapunov_scalar
        # Outputs are recomputed lazily: set when an input or a parameter they depend on changes.
        self._stale_u = self._stale_v = self._stale_box = self._stale_region = True

        _support.register_table(self, table)  # _r (Reals), _b (in_box, in_region, region), _s (theorem, variant)
        r, nr = self._r, self._n_real
        state = tuple(vr[n] for n in vec["state"])
        self._inputs = frozenset(state)
        self._x = itemgetter(*state)  # self._r -> the state tuple (x_d, dx_d, phi, dphi)
        self._vr_u, self._vr_v, self._vr_c_star = vr["u"], vr["V"], vr["c_star"]
        self._vr_phi, self._vr_dphi = vr["phi"], vr["dphi"]
        self._vr_in_box, self._vr_in_region, self._vr_region = vr["in_box"], vr["in_region"], vr["region"]
        self._b_in_box, self._b_in_region = self._vr_in_box - nr, self._vr_in_region - nr  # indices in self._b
        # Working copies the law reads (nested lists of floats, kept in sync with self._r by set_real), and
        # what setReal does at each value reference.
        width = len(state)  # a matrix row: one entry per state
        slots: dict[int, tuple] = {vr["u"]: (_OUTPUT,), vr["V"]: (_OUTPUT,)}

        def matrix(names: list[str]) -> list[list[float]]:
            rows = [[r[vr[name]] for name in names[i:i + width]] for i in range(0, len(names), width)]
            slots.update({vr[name]: (_CELL, rows[k // width], k % width) for k, name in enumerate(names)})
            return rows

        self._K = matrix(vec["gain"])                               # G of a fuzzy controller
        self._Q = matrix(vec["Z_a" if self._fuzzy else "Q"])        # Z_a of a fuzzy controller
        self._Zb = matrix(vec["Z_b"]) if self._fuzzy else None
        self._bounds = [[r[vr[lo]], r[vr[hi]]] for lo, hi in zip(vec["s_min"], vec["s_max"])]
        for k, (lo, hi) in enumerate(zip(vec["s_min"], vec["s_max"])):
            slots[vr[lo]], slots[vr[hi]] = (_BOUND, self._bounds[k], 0), (_BOUND, self._bounds[k], 1)
        for name in _FIXED_PARAMETERS:  # cached as self._m0, ... (the law's arguments)
            slots[vr[name]] = (_FIXED, "_" + name)
            setattr(self, "_" + name, r[vr[name]])
        slots.update({i: (_CONSTANT,) for i, row in enumerate(table[:nr]) if row[3] == "constant"})
        unknown = [row[0] for i, row in enumerate(table[:nr]) if i not in slots and i not in self._inputs]
        if unknown:
            raise ValueError(f"{self.modelName}: the slave does not know the Real variables {unknown[:5]}")
        self._slots = slots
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
        x = self._x(r)
        if self._fuzzy:  # one Z(phi) solve gives u and V
            u, v, _ = self._fuzzy_law(self._K, self._Q, self._Zb, self._bounds, self._m0, self._m1, *x)
            if v - v != 0.0:
                self._fail(f"V is not finite at x = {x!r}")
            r[self._vr_v] = v
            self._stale_v = False
        else:
            u = self._law(self._K, self._bounds, self._m0, self._m1, *x)[0]
        if u - u != 0.0:  # NaN or +-inf (inf - inf is NaN)
            self._fail(f"u is not finite at x = {x!r}")
        r[self._vr_u] = u
        self._stale_u = False

    def _compute_v(self) -> None:
        r = self._r
        if self._fuzzy:
            self._compute_u()  # sets V too
            return
        x = self._x(r)
        v = self._lyap(self._Q, x)
        if v - v != 0.0:
            self._fail(f"V is not finite at x = {x!r}")
        r[self._vr_v] = v
        self._stale_v = False

    def _compute_box(self) -> None:
        r = self._r
        phi, dphi = r[self._vr_phi], r[self._vr_dphi]
        self._b[self._b_in_box] = -self._phi_max <= phi <= self._phi_max and -self._dphi_max <= dphi <= self._dphi_max
        self._stale_box = False

    def _compute_region(self) -> None:
        if self._stale_v:
            self._compute_v()
        if self._stale_box:
            self._compute_box()
        self._b[self._b_in_region] = self._b[self._b_in_box] and self._r[self._vr_v] <= self._r[self._vr_c_star]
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
            if self._stale_u and self._vr_u in vrs:
                self._compute_u()
            if self._stale_v and self._vr_v in vrs:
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
        inputs = self._inputs
        bounds_changed = False
        self._stale_u = self._stale_v = self._stale_box = self._stale_region = True
        for i, v in zip(vrs, values):
            if i in inputs:
                if v - v != 0.0:  # NaN or +-inf (inf - inf is NaN)
                    self._fail(f"input {self.vars[i].name} must be finite, got {v!r}")
                r[i] = v
                continue
            slot = self._slots.get(i)
            if slot is None or slot[0] == _OUTPUT:
                what = "not a Real variable" if slot is None else "an output and cannot be set"
                self._fail(f"setReal: value reference {i} is {what}")
            v = float(v)
            name = self.vars[i].name
            if v - v != 0.0:
                self._fail(f"parameter {name} must be finite, got {v!r}")
            kind = slot[0]
            if kind == _CELL:
                slot[1][slot[2]] = v
            elif kind == _BOUND:
                slot[1][slot[2]] = v
                bounds_changed = True
            elif kind == _FIXED:
                if self._mode == _STEPPING:
                    if v != r[i]:
                        self._fail(f"{name} is a fixed parameter: it can only be changed before "
                                   f"exitInitializationMode")
                    continue
                self._check_fixed(name, v)
                setattr(self, slot[1], v)
            elif name == "c_star":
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

    def _check_fixed(self, name: str, v: float) -> None:
        """Fail unless ``v`` is a valid value of the fixed parameter ``name`` (phi_max, dphi_max, m0 or m1)."""
        if name == "phi_max":
            if not 0.0 < v < 0.5 * math.pi:
                self._fail(f"parameter phi_max must be in (0, pi/2) rad so that cos(phi_max) > 0, got {v!r}")
        elif name == "dphi_max":
            if not v > 0.0:
                self._fail(f"parameter dphi_max must be > 0 rad/s, got {v!r}")
        elif not v > 0.0:
            self._fail(f"parameter {name} must be > 0 kg, got {v!r}")

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        try:
            if self._stale_box and self._vr_in_box in vrs:
                self._compute_box()
            if self._stale_region and self._vr_in_region in vrs:
                self._compute_region()
            return _support.read_values(self, "Boolean", vrs, self._n_real, self._b)
        except BaseException as exc:
            self._escape(exc, "getBoolean")
            raise

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        try:
            for i, v in zip(vrs, values):
                if i == self._vr_region:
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
