"""Build the plant FMU ``IpocPlant`` and one PDC controller FMU per design with pythonfmu, fix their
modelDescription.xml, and validate them (fmpy's validator, project checks, fmu-manipulation-toolbox).

FMI 2.0 co-simulation. The slaves come from the templates in ``fmu_src/`` at the repository root:
``ipoc_plant_fmu.py`` and ``pdc_controller_fmu.py``, and share the support module ``fmu_src/_fmu_support.py``
(setup, FMI state, error reporting, pythonfmu 0.7 workarounds). For each FMU the builder

1. copies ``plant.py``, ``memberships.py`` and ``pdc.py`` of this package into a private package
   ``_ipoc_kernels_<8 hex of their SHA-256>`` (same content, same name: FMUs built from the same kernels
   share it safely in one process; different versions never collide; the host's ``ipoc_cosim`` is never
   used by an FMU), bundled in the FMU's ``resources/``, and the support module the same way, as
   ``_ipoc_fmu_support_<8 hex of its SHA-256>.py``;
2. renders the template: class renamed to the model name (``IpocPlant``, ``PdcTheorem1`` ...), the kernel
   package and support module names and the start values (JSON) written into its configuration block, saved
   under a module name unique to its content (``_fmu_<model>_<8 hex>``; pythonfmu imports a slave module once
   per process);
3. builds with ``pythonfmu.builder.FmuBuilder`` (``needsExecutionTool="false"``), restoring ``sys.path`` and
   ``sys.modules`` afterwards;
4. rewrites modelDescription.xml inside the archive (see :func:`fix_model_description`) and validates the
   result (:func:`validate_fmu`) before moving it into place atomically.

The built FMUs need only a Python with numpy at run time (pythonfmu embeds itself in every FMU).
"""
from __future__ import annotations

import ast
import hashlib
import json
import logging
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping
from xml.etree import ElementTree as ET

from .design import Design
from .params import PAPER, Params

__all__ = [
    "PLANT_MODEL_NAME", "PLANT_INPUTS", "PLANT_OUTPUTS", "PLANT_PARAMETERS", "CONTROLLER_INPUTS",
    "CONTROLLER_OUTPUTS", "CONTROLLER_PARAMETERS", "K_NAMES", "Q_NAMES", "BOUND_NAMES", "DEFAULT_EXPERIMENT",
    "FmuBuildError", "kernel_package", "support_module", "controller_model_name", "build_plant_fmu",
    "build_controller_fmu", "build_all", "fix_model_description", "validate_fmu", "fmutool_check",
]

PLANT_MODEL_NAME = "IpocPlant"
STATE_NAMES: tuple[str, ...] = ("x_d", "dx_d", "phi", "dphi")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "rad", "rad/s")
PLANT_INPUTS: tuple[str, ...] = ("u",)
PLANT_OUTPUTS: tuple[str, ...] = STATE_NAMES
PLANT_PARAMETERS: tuple[str, ...] = ("m0", "m1", "l", "g", "x_d0", "dx_d0", "phi0", "dphi0", "h_max")
CONTROLLER_INPUTS: tuple[str, ...] = STATE_NAMES
CONTROLLER_OUTPUTS: tuple[str, ...] = ("u", "V", "in_box")
K_NAMES: tuple[str, ...] = tuple(f"K[{r},{c}]" for r in range(1, 17) for c in range(1, 5))
BOUND_NAMES: tuple[str, ...] = tuple(f"s_min[{k}]" for k in range(1, 5)) + tuple(f"s_max[{k}]" for k in range(1, 5))
Q_NAMES: tuple[str, ...] = tuple(f"Q[{i},{j}]" for i in range(1, 5) for j in range(1, 5))
CONTROLLER_PARAMETERS: tuple[str, ...] = K_NAMES + BOUND_NAMES + ("m0", "m1", "phi_max", "dphi_max") + Q_NAMES
#: Metadata parameters of a controller FMU; the Real ones are present only when the design defines them.
CONTROLLER_METADATA: tuple[str, ...] = ("alpha", "lambda", "mu", "certificate_margin", "region", "theorem", "variant")
#: startTime, stopTime, stepSize (s) of every FMU's DefaultExperiment.
DEFAULT_EXPERIMENT: tuple[float, float, float] = (0.0, 20.0, 1e-3)
#: Real variables that legitimately carry no unit (mixed-unit quantities).
UNITLESS_OK: frozenset[str] = frozenset({"lambda", "certificate_margin"})

KERNEL_FILES: tuple[str, ...] = ("plant.py", "memberships.py", "pdc.py")
_KERNEL_INIT = ('"""Private copy of ipoc_cosim\'s scalar kernels (plant.py, memberships.py, pdc.py) bundled in an '
                'FMU.\n\nThe package name carries a hash of the three files: it never collides with another '
                'version."""\n')
_KERNEL_ALLOWED_IMPORTS = frozenset({"__future__", "math", "numpy"})
SUPPORT_FILE = "_fmu_support.py"
SUPPORT_PREFIX = "_ipoc_fmu_support_"
#: The support module talks to pythonfmu and the interpreter (reference counts): standard library and pythonfmu.
_SUPPORT_ALLOWED_IMPORTS = frozenset({"__future__", "ctypes", "importlib", "json", "math", "os", "sys", "types",
                                      "typing", "xml", "pythonfmu"})
_CONFIG_BLOCK = re.compile(r"^# --- build-time configuration.*?^# --- end of build-time configuration ---\n",
                           re.S | re.M)
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_CLASS_LINE = re.compile(r"^class (\w+)\(\s*Fmi2Slave\s*\)\s*:", re.M)  # what pythonfmu's C++ loader looks for
_BUILD_LOCK = threading.RLock()

_FMU_SRC = Path(__file__).resolve().parent.parent / "fmu_src"
_PLANT_TEMPLATE = "ipoc_plant_fmu.py"
_CONTROLLER_TEMPLATE = "pdc_controller_fmu.py"
_TEMPLATE_CLASS = {_PLANT_TEMPLATE: "IpocPlant", _CONTROLLER_TEMPLATE: "PdcController"}

_THEOREM_LABEL = {
    "theorem1": "Theorem 1 (common Lyapunov matrix, LMIs (11))",
    "theorem2": "Theorem 2 (decay rate alpha and output constraint ||y|| <= lambda, LMIs (13)-(17))",
    "lqr": "LQR baseline on the linearisation at the origin (the same gain in all 16 rules)",
}

log = logging.getLogger(__name__)


class FmuBuildError(RuntimeError):
    """A build could not be completed or produced an FMU that fails validation."""


# ---- units ------------------------------------------------------------------------------------------
_BASE = ("kg", "m", "s", "rad")
_NAMED_UNITS: dict[str, dict[str, int]] = {
    "1": {}, "kg": {"kg": 1}, "1/kg": {"kg": -1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "s": {"s": 1}, "1/s": {"s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1},
    "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1}, "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
}
_STATE_EXPONENTS: tuple[dict[str, int], ...] = ({"m": 1}, {"m": 1, "s": -1}, {"rad": 1}, {"rad": 1, "s": -1})
_K_UNITS = ("N/m", "N.s/m", "N/rad", "N.s/rad")


def _unit_name(exps: Mapping[str, int]) -> str:
    """Name of a product of base units, e.g. {m: -2, s: 1} -> 's/m2'."""
    def factor(base: str, e: int) -> str:
        return base if e == 1 else f"{base}{e}"
    num = [factor(b, exps[b]) for b in _BASE if exps.get(b, 0) > 0]
    den = [factor(b, -exps[b]) for b in _BASE if exps.get(b, 0) < 0]
    text = ".".join(num) or "1"
    if den:
        text += "/" + (den[0] if len(den) == 1 else "(" + ".".join(den) + ")")
    return text


def _q_unit(i: int, j: int) -> tuple[str, dict[str, int]]:
    """Unit of Q[i,j] (0-based) such that x^T Q x is dimensionless."""
    exps = {b: -_STATE_EXPONENTS[i].get(b, 0) - _STATE_EXPONENTS[j].get(b, 0) for b in _BASE}
    exps = {b: e for b, e in exps.items() if e}
    return _unit_name(exps), exps


def _plant_units() -> dict[str, str]:
    units = {"u": "N", "m0": "kg", "m1": "kg", "l": "m", "g": "m/s2", "h_max": "s"}
    for n, un in zip(STATE_NAMES, STATE_UNITS):
        units[n] = un
        units[f"{n}0"] = un
    return units


def _controller_units() -> dict[str, str]:
    units = dict(zip(STATE_NAMES, STATE_UNITS))
    units.update({"u": "N", "V": "1", "m0": "kg", "m1": "kg", "phi_max": "rad", "dphi_max": "rad/s",
                  "alpha": "1/s", "mu": "N"})
    for name, c in zip(K_NAMES, [c for _ in range(16) for c in range(4)]):
        units[name] = _K_UNITS[c]
    for k, un in enumerate(("1/kg", "1", "1", "rad/s"), start=1):
        units[f"s_min[{k}]"] = un
        units[f"s_max[{k}]"] = un
    for i in range(4):
        for j in range(4):
            units[f"Q[{i + 1},{j + 1}]"] = _q_unit(i, j)[0]
    return units


def _unit_exponents(name: str) -> dict[str, int]:
    if name in _NAMED_UNITS:
        return _NAMED_UNITS[name]
    for i in range(4):
        for j in range(4):
            qn, exps = _q_unit(i, j)
            if qn == name:
                return exps
    raise KeyError(f"unknown unit {name!r}")


# ---- kernels and templates --------------------------------------------------------------------------
def kernel_package() -> tuple[str, dict[str, bytes]]:
    """The private kernel package: its name ``_ipoc_kernels_<8 hex>`` and files (name -> bytes).

    The hash covers the three kernel files (name and content); the package's ``__init__.py`` is constant.
    Raises :class:`FmuBuildError` if a kernel imports anything but math, numpy or its sibling kernels.
    """
    here = Path(__file__).resolve().parent
    files: dict[str, bytes] = {}
    digest = hashlib.sha256()
    for name in KERNEL_FILES:
        data = (here / name).read_bytes()
        _check_kernel_imports(name, data)
        files[name] = data
        digest.update(name.encode() + b"\0" + data + b"\0")
    files["__init__.py"] = _KERNEL_INIT.encode()
    return f"_ipoc_kernels_{digest.hexdigest()[:8]}", files


def support_module() -> tuple[str, bytes]:
    """The support module shared by the slaves: its name ``_ipoc_fmu_support_<8 hex>`` and content.

    The hash covers the content of ``fmu_src/_fmu_support.py``. Raises :class:`FmuBuildError` if it imports
    anything but the standard modules it needs and pythonfmu.
    """
    path = _FMU_SRC / SUPPORT_FILE
    if not path.is_file():
        raise FmuBuildError(f"FMU support module not found: {path} (the builder needs the fmu_src/ directory "
                            f"of the source tree)")
    data = path.read_bytes()
    _check_imports(SUPPORT_FILE, data, _SUPPORT_ALLOWED_IMPORTS, (),
                   "the FMU support module may import only " + ", ".join(sorted(_SUPPORT_ALLOWED_IMPORTS)))
    return f"{SUPPORT_PREFIX}{hashlib.sha256(data).hexdigest()[:8]}", data


def _check_kernel_imports(name: str, data: bytes) -> None:
    _check_imports(name, data, _KERNEL_ALLOWED_IMPORTS, [Path(n).stem for n in KERNEL_FILES],
                   f"the FMU kernels may import only math, numpy and each other ({', '.join(KERNEL_FILES)})")


def _check_imports(name: str, data: bytes, allowed: Iterable[str], siblings: Iterable[str], rule: str) -> None:
    """Raise FmuBuildError if ``data`` (Python source) imports a top-level module outside ``allowed``, or
    a relative one other than ``from .<sibling> import``."""
    allowed, siblings = frozenset(allowed), frozenset(siblings)
    for node in ast.walk(ast.parse(data, filename=name)):
        if isinstance(node, ast.Import):
            mods = [a.name.split(".")[0] for a in node.names]
            bad = [m for m in mods if m not in allowed]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                bad = [] if node.level == 1 and (node.module or "") in siblings else [f"{'.' * node.level}{node.module or ''}"]
            else:
                bad = [] if (node.module or "").split(".")[0] in allowed else [node.module or ""]
        else:
            continue
        if bad:
            raise FmuBuildError(f"{name} imports {', '.join(bad)}: {rule}")


def _template(name: str) -> str:
    path = _FMU_SRC / name
    if not path.is_file():
        raise FmuBuildError(f"FMU slave template not found: {path} (the builder needs the fmu_src/ directory "
                            f"of the source tree)")
    return path.read_text(encoding="utf-8")


def _render(template: str, template_class: str, model_name: str, kernels: str, support: str,
            config: Mapping[str, Any]) -> str:
    """Template with its class renamed and its configuration block replaced."""
    block = ("# --- build-time configuration (written by ipoc_cosim.fmu_build) ---\n"
             f"KERNELS = {kernels!r}\n"
             f"SUPPORT = {support!r}\n"
             f"CONFIG = {json.dumps(config, allow_nan=False, sort_keys=True)!r}\n"
             "# --- end of build-time configuration ---\n")
    text, n = _CONFIG_BLOCK.subn(lambda _: block, template)
    if n != 1:
        raise FmuBuildError("slave template: expected exactly one build-time configuration block")
    text, n = re.subn(rf"^class {template_class}\(Fmi2Slave\):", f"class {model_name}(Fmi2Slave):", text,
                      flags=re.M)
    if n != 1:
        raise FmuBuildError(f"slave template: expected exactly one 'class {template_class}(Fmi2Slave):' line")
    return text


def _package_version() -> str:
    try:
        from importlib.metadata import version
        return version("ipoc-cosim")
    except Exception:  # not installed: the source tree's version
        return "0.1.0"


# ---- names ------------------------------------------------------------------------------------------
def controller_model_name(design: "Design | str") -> str:
    """FMU model name (= modelIdentifier, class name) of a design's controller: 'Pdc' + CamelCase(name).

    theorem1 -> PdcTheorem1, theorem2 -> PdcTheorem2, lqr -> PdcLqr, theorem2_region -> PdcTheorem2Region.
    ``design`` is a :class:`Design` (its ``name``) or the name itself.
    """
    name = design if isinstance(design, str) else design.name
    parts = [p for p in re.split(r"[^0-9A-Za-z]+", name) if p]
    if not parts:
        raise ValueError(f"design name {name!r} has no letters or digits to make a model name from")
    return "Pdc" + "".join(p[:1].upper() + p[1:] for p in parts)


def _check_model_name(model_name: str) -> str:
    if not _IDENTIFIER.match(model_name):
        raise ValueError(f"model_name must be an identifier ([A-Za-z_][A-Za-z0-9_]*), got {model_name!r}")
    if model_name in (PLANT_MODEL_NAME, "PdcController", "Fmi2Slave"):
        raise ValueError(f"model_name {model_name!r} is reserved")
    return model_name


# ---- building ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Spec:
    """What the modelDescription fix-up needs to know about one FMU (variable names as in the slave)."""

    model_name: str
    description: str
    units: Mapping[str, str]
    #: Outputs' dependencies in step mode (inputs only; FMI 2.0 §3.3.1).
    output_dependencies: Mapping[str, tuple[str, ...]]
    #: InitialUnknowns' dependencies (inputs and exact parameters), per output.
    initial_dependencies: Mapping[str, tuple[str, ...]]


def _finite(name: str, value: Any) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _build(template_name: str, model_name: str, config: dict[str, Any], spec: _Spec, dest_dir: Path,
           validate: bool) -> Path:
    """Render, build with pythonfmu, fix the XML, validate, move into dest_dir/<model_name>.fmu."""
    from pythonfmu.builder import FmuBuilder

    kernels, kernel_files = kernel_package()
    support, support_data = support_module()
    config = dict(config, description=spec.description, version=_package_version())
    script = _render(_template(template_name), _TEMPLATE_CLASS[template_name], model_name, kernels, support,
                     config)
    module = f"_fmu_{model_name.lower()}_{hashlib.sha256(script.encode()).hexdigest()[:8]}"
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    target = dest_dir / f"{model_name}.fmu"

    with _BUILD_LOCK, tempfile.TemporaryDirectory(prefix="ipoc_fmu_build_") as tmp:
        src = Path(tmp) / "src"
        kdir = src / kernels
        kdir.mkdir(parents=True)
        for name, data in kernel_files.items():
            (kdir / name).write_bytes(data)
        support_file = src / f"{support}.py"
        support_file.write_bytes(support_data)
        script_file = src / f"{module}.py"
        script_file.write_text(script, encoding="utf-8")
        out = Path(tmp) / "out"
        out.mkdir()
        modules_before = set(sys.modules)
        try:
            raw = Path(FmuBuilder.build_FMU(script_file, dest=out, project_files=[kdir, support_file],
                                            needsExecutionTool=False, canHandleVariableCommunicationStepSize=True,
                                            canBeInstantiatedOnlyOncePerProcess=False))
        except Exception as exc:
            raise FmuBuildError(f"pythonfmu could not build {model_name}: {exc}") from exc
        finally:
            # pythonfmu leaves the script folder on sys.path and the slave module imported: undo that, so
            # that FMUs loaded later in this process import their own resources.
            while str(src) in sys.path:
                sys.path.remove(str(src))
            for name in set(sys.modules) - modules_before:
                if name in (module, kernels, support) or name.startswith(kernels + "."):
                    del sys.modules[name]
        with zipfile.ZipFile(raw) as zf:
            entries = [(info, zf.read(info)) for info in zf.infolist()]
        md = next((data for info, data in entries if info.filename == "modelDescription.xml"), None)
        if md is None:
            raise FmuBuildError(f"pythonfmu wrote no modelDescription.xml for {model_name}")
        fixed = fix_model_description(md, spec)
        staged = Path(tmp) / f"{model_name}.fmu"
        with zipfile.ZipFile(staged, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            md_info = zipfile.ZipInfo("modelDescription.xml", date_time=entries[0][0].date_time)
            md_info.external_attr = 0o100644 << 16  # regular file, rw-r--r--
            zf.writestr(md_info, fixed, compress_type=zipfile.ZIP_DEFLATED)
            for info, data in entries:
                if info.filename != "modelDescription.xml":
                    copy = zipfile.ZipInfo(info.filename, date_time=info.date_time)
                    copy.external_attr = info.external_attr  # keep the file modes pythonfmu recorded
                    zf.writestr(copy, data, compress_type=zipfile.ZIP_DEFLATED)
        if validate:
            problems = validate_fmu(staged)
            if problems:
                raise FmuBuildError(f"{model_name}: the built FMU fails validation:\n  - " + "\n  - ".join(problems))
        fd, part = tempfile.mkstemp(dir=dest_dir, prefix=f".{model_name}.", suffix=".fmu.part")
        os.close(fd)
        try:
            shutil.copyfile(staged, part)
            os.chmod(part, 0o644)  # mkstemp makes 0600
            os.replace(part, target)
        except BaseException:
            Path(part).unlink(missing_ok=True)
            raise
    log.info("built %s", target)
    return target


def build_plant_fmu(dest_dir: "str | os.PathLike[str]", *, h_max: float = 1e-3, params: Params | None = None,
                    x0: Iterable[float] | None = None, validate: bool = True) -> Path:
    """Build ``dest_dir/IpocPlant.fmu``.

    h_max: default of the sub-step bound (s, > 0); params: start values of m0, m1, l, g (default: the paper
    preset, g = 9.81 m/s^2); x0: start values of x_d0, dx_d0, phi0, dphi0 (default: the paper's
    (0, 0, pi/6, 0)). ``validate`` runs :func:`validate_fmu` and raises :class:`FmuBuildError` on a problem.
    """
    h_max = _finite("h_max", h_max)
    if h_max <= 0.0:
        raise ValueError(f"h_max must be > 0 s, got {h_max!r}")
    params = params if params is not None else PAPER.params
    if not isinstance(params, Params):
        raise TypeError(f"params must be an ipoc_cosim.params.Params, got {type(params).__name__}")
    x0 = tuple(_finite(f"x0[{i}]", v) for i, v in enumerate(PAPER.x0 if x0 is None else x0))
    if len(x0) != 4:
        raise ValueError(f"x0 must have 4 entries (x_d, dx_d, phi, dphi), got {len(x0)}")
    config = {"m0": params.m0, "m1": params.m1, "l": params.l, "g": params.g, "x0": list(x0), "h_max": h_max}
    description = ("Inverted pendulum on a cart, eq. (4) of Nguyen & Tran, ETASR 2023 (doi:10.48084/etasr.6577): "
                   "input force u, outputs the state x = [x_d, dx_d, phi, dphi] at the end of the last step. "
                   "Each communication step h is integrated by ceil(h/h_max) classic RK4 sub-steps with u held "
                   "constant; the initial-state parameters show in the outputs as soon as they are set. "
                   f"Start values: m0 = {params.m0:g} kg, m1 = {params.m1:g} kg, l = {params.l:g} m, "
                   f"g = {params.g:g} m/s2, h_max = {h_max:g} s.")
    spec = _Spec(
        model_name=PLANT_MODEL_NAME, description=description, units=_plant_units(),
        output_dependencies={n: () for n in PLANT_OUTPUTS},
        initial_dependencies={n: (f"{n}0",) for n in PLANT_OUTPUTS},
    )
    return _build(_PLANT_TEMPLATE, PLANT_MODEL_NAME, config, spec, Path(dest_dir), validate)


def _controller_description(design: Design, model_name: str) -> str:
    p, b = design.params, design.box
    parts = [f"T-S fuzzy PDC controller {model_name} (design '{design.name}'): "
             f"{_THEOREM_LABEL.get(design.theorem, design.theorem)}, on the {design.variant} T-S model of the "
             f"inverted pendulum on a cart (m0 = {p.m0:g} kg, m1 = {p.m1:g} kg, l = {p.l:g} m, g = {p.g:g} m/s2), "
             f"box |phi| <= {b.phi_max:.6g} rad, |dphi| <= {b.dphi_max:.6g} rad/s."]
    extras = [f"{k} = {v:.6g}" for k, v in (("alpha", design.alpha), ("lambda", design.lam), ("mu", design.mu))
              if v is not None]
    extras.append("region containment " + ("on" if design.region else "off"))
    if design.certificate.margins:
        extras.append(f"certificate: min LMI eigenvalue margin {design.certificate.min_margin:.3e}")
    if design.solver:
        extras.append(f"solver {design.solver} ({design.status or '-'})")
    parts.append(" " + ", ".join(extras) + ".")
    parts.append(" u = -sum_r h_r(x) K[r,:] x (direct feedthrough), V = x^T Q x, in_box = the state is in the box.")
    return "".join(parts)


def build_controller_fmu(design: Design, dest_dir: "str | os.PathLike[str]", *, model_name: str | None = None,
                         validate: bool = True) -> Path:
    """Build ``dest_dir/<model_name>.fmu``, the PDC controller of ``design`` with its gains baked in.

    model_name defaults to :func:`controller_model_name` (theorem1 -> PdcTheorem1, theorem2 -> PdcTheorem2,
    lqr -> PdcLqr). ``validate`` runs :func:`validate_fmu` and raises :class:`FmuBuildError` on a problem.
    """
    if not isinstance(design, Design):
        raise TypeError(f"design must be an ipoc_cosim.design.Design, got {type(design).__name__}")
    model_name = _check_model_name(model_name or controller_model_name(design))
    margin = design.certificate.min_margin if design.certificate.margins else None
    config = {
        "K": design.K.tolist(), "bounds": design.bounds.tolist(), "Q": design.Q.tolist(),
        "m0": design.params.m0, "m1": design.params.m1,
        "phi_max": design.box.phi_max, "dphi_max": design.box.dphi_max,
        "theorem": design.theorem, "variant": design.variant, "region": bool(design.region),
        "alpha": design.alpha, "lambda": design.lam, "mu": design.mu,
        "certificate_margin": margin if margin is not None and math.isfinite(margin) else None,
    }
    for key in ("alpha", "lambda", "mu"):
        if config[key] is not None:
            config[key] = _finite(key, config[key])
    u_deps = STATE_NAMES + K_NAMES + BOUND_NAMES + ("m0", "m1")
    spec = _Spec(
        model_name=model_name, description=_controller_description(design, model_name), units=_controller_units(),
        output_dependencies={n: STATE_NAMES for n in CONTROLLER_OUTPUTS},
        initial_dependencies={"u": u_deps, "V": STATE_NAMES + Q_NAMES,
                              "in_box": STATE_NAMES + ("phi_max", "dphi_max")},
    )
    return _build(_CONTROLLER_TEMPLATE, model_name, config, spec, Path(dest_dir), validate)


def build_all(dest_dir: "str | os.PathLike[str]", designs: Mapping[str, Design], *, h_max: float = 1e-3,
              params: Params | None = None, validate: bool = True, crosscheck: bool = True) -> dict[str, Path]:
    """Build the plant FMU and one controller FMU per design into dest_dir; write each design's JSON beside it.

    Returns {"plant": .../IpocPlant.fmu, <key>: .../<ModelName>.fmu for each key of ``designs``}; the design
    JSON is ``<ModelName>.json``. Model names come from :func:`controller_model_name` and must be distinct.
    The plant's start values default to the first design's plant parameters (else the paper preset).
    ``crosscheck`` also writes each FMU's cross-check artefacts beside it (``<Model>_ref.opt``,
    ``<Model>_ref.csv``, ``<Model>_in.csv``; see :mod:`ipoc_cosim.crosscheck`).
    """
    if not designs:
        raise ValueError("designs must contain at least one Design")
    names: dict[str, str] = {}
    for key, design in designs.items():
        if not isinstance(design, Design):
            raise TypeError(f"designs[{key!r}] must be a Design, got {type(design).__name__}")
        name = controller_model_name(design)
        if name in names.values():
            other = next(k for k, v in names.items() if v == name)
            raise ValueError(f"designs {other!r} and {key!r} would both build {name}.fmu: give them distinct "
                             f"names (Design.options['name'])")
        names[key] = name
    dest = Path(dest_dir)
    if params is None:
        params = next(iter(designs.values())).params
    out: dict[str, Path] = {"plant": build_plant_fmu(dest, h_max=h_max, params=params, validate=validate)}
    for key, design in designs.items():
        out[key] = build_controller_fmu(design, dest, model_name=names[key], validate=validate)
        design.save(dest / f"{names[key]}.json")
    if crosscheck:
        from .crosscheck import write_crosscheck

        write_crosscheck(out, designs, params=params, h_max=h_max)
    return out


# ---- modelDescription.xml fix-up --------------------------------------------------------------------
_ROOT_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
               "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure")
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


def fix_model_description(xml: bytes, spec: _Spec) -> bytes:
    """Make pythonfmu 0.7's modelDescription.xml valid FMI 2.0 and complete. Returns the new XML (UTF-8).

    pythonfmu writes no InitialUnknowns, Outputs without dependencies, no units, and leaves the
    variability of Boolean/Integer/String variables at the default "continuous" unless the slave sets it.
    This sets, per variable: the unit (and UnitDefinitions for all units used); variability fixed for
    parameters and discrete for non-Real inputs/outputs where "continuous" would be illegal; no ``initial``
    on inputs (not allowed in FMI 2.0), ``exact`` on parameters, no start on ``calculated`` ones. It rebuilds
    ModelStructure: every output in Outputs with its step-mode dependencies (``""`` for the plant: no direct
    feedthrough; the four inputs for a controller) and every output with initial="calculated" in
    InitialUnknowns with its dependencies on inputs and parameters. It sets the model description,
    ``needsExecutionTool="false"`` and the DefaultExperiment 0-20 s, step 1 ms.
    """
    root = ET.fromstring(xml)
    if root.tag != "fmiModelDescription" or root.get("fmiVersion") != "2.0":
        raise FmuBuildError("not an FMI 2.0 modelDescription")
    if root.get("modelName") != spec.model_name:
        raise FmuBuildError(f"modelName is {root.get('modelName')!r}, expected {spec.model_name!r}")
    root.set("description", spec.description)
    root.set("version", _package_version())
    root.set("generationTool", f"{root.get('generationTool', 'PythonFMU')} via ipoc_cosim.fmu_build")
    root.set("variableNamingConvention", "structured")

    cs = root.find("CoSimulation")
    if cs is None or cs.get("modelIdentifier") != spec.model_name:
        raise FmuBuildError("CoSimulation element missing or with the wrong modelIdentifier")
    cs.set("needsExecutionTool", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")

    mv = root.find("ModelVariables")
    if mv is None:
        raise FmuBuildError("ModelVariables missing")
    variables = list(mv.findall("ScalarVariable"))
    index = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    used_units: list[str] = []
    for sv in variables:
        name = sv.get("name")
        typ = next((c for c in sv if c.tag in _TYPES), None)
        if typ is None:
            raise FmuBuildError(f"variable {name!r} has no type element")
        if not sv.get("description"):
            raise FmuBuildError(f"variable {name!r} has no description")
        causality = sv.get("causality", "local")
        if causality in ("parameter", "calculatedParameter"):
            if sv.get("variability") not in ("fixed", "tunable"):
                sv.set("variability", "fixed")
        elif typ.tag != "Real" and sv.get("variability", "continuous") == "continuous":
            sv.set("variability", "discrete")
        elif sv.get("variability") is None:
            sv.set("variability", "continuous")
        if causality == "input":
            sv.attrib.pop("initial", None)
        elif causality == "parameter":
            sv.set("initial", "exact")
        elif causality == "output" and sv.get("initial") is None:
            sv.set("initial", "calculated")  # the FMI 2.0 default, made explicit
        if sv.get("initial") == "calculated":
            typ.attrib.pop("start", None)
        if typ.tag == "Real" and name in spec.units:
            unit = spec.units[name]
            typ.set("unit", unit)
            if unit not in used_units:
                used_units.append(unit)

    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure"):
        for el in root.findall(tag):
            root.remove(el)
    units_el = ET.Element("UnitDefinitions")
    for unit in used_units:
        u = ET.SubElement(units_el, "Unit", name=unit)
        exps = _unit_exponents(unit)
        ET.SubElement(u, "BaseUnit", {b: str(exps[b]) for b in _BASE if exps.get(b)})
    t0, t1, dt = DEFAULT_EXPERIMENT
    de = ET.Element("DefaultExperiment", startTime=repr(t0), stopTime=repr(t1), stepSize=repr(dt))

    ms = ET.Element("ModelStructure")
    outputs = [sv.get("name") for sv in variables if sv.get("causality") == "output"]
    if set(outputs) != set(spec.output_dependencies):
        raise FmuBuildError(f"outputs {outputs} differ from the expected {sorted(spec.output_dependencies)}")

    def deps(names: Iterable[str]) -> str:
        missing = [n for n in names if n not in index]
        if missing:
            raise FmuBuildError(f"dependencies on unknown variables {missing}")
        return " ".join(str(i) for i in sorted({index[n] for n in names}))

    out_el = ET.SubElement(ms, "Outputs")
    for name in outputs:
        ET.SubElement(out_el, "Unknown", index=str(index[name]), dependencies=deps(spec.output_dependencies[name]))
    initial = [sv.get("name") for sv in variables
               if (sv.get("causality") == "output" and sv.get("initial") in ("calculated", "approx"))
               or sv.get("causality") == "calculatedParameter"]
    if initial:
        iu = ET.SubElement(ms, "InitialUnknowns")
        for name in initial:
            attrs = {"index": str(index[name])}
            if name in spec.initial_dependencies:
                attrs["dependencies"] = deps(spec.initial_dependencies[name])
            ET.SubElement(iu, "Unknown", attrs)

    children = [c for c in root if c.tag not in ("UnitDefinitions", "DefaultExperiment", "ModelStructure")]
    children += [units_el, de, ms]
    unknown = [c.tag for c in children if c.tag not in _ROOT_ORDER]
    if unknown:
        raise FmuBuildError(f"unexpected elements in modelDescription: {unknown}")
    children.sort(key=lambda c: _ROOT_ORDER.index(c.tag))
    for c in list(root):
        root.remove(c)
    root.extend(children)
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode").encode("utf-8") + b"\n"


# ---- validation -------------------------------------------------------------------------------------
def validate_fmu(path: "str | os.PathLike[str]") -> list[str]:
    """Problems found in an FMU built here (empty list: none). Runs ``fmpy.validation.validate_fmu`` and
    project checks: the expected variables (every K[r,c], s_min/s_max, Q[i,j] for a controller), their
    causality, units and descriptions, Outputs dependencies (plant: none; controller: the four inputs),
    needsExecutionTool="false", DefaultExperiment 0-20 s / 1 ms, the bundled kernel package and support
    module (each named by the hash of its content), the slave module and class the pythonfmu loader will look for, and the binaries.
    """
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu as fmpy_validate

    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    if not zipfile.is_zipfile(path):
        return [f"{path}: not an FMU (not a zip archive)"]
    problems = [f"fmpy: {p}" for p in fmpy_validate(str(path))]
    try:
        md = read_model_description(str(path), validate=False)
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            files = {n: zf.read(n) for n in names if n.startswith("resources/") and not n.endswith("/")}
    except Exception as exc:  # unreadable archive or XML
        return problems + [f"cannot read {path}: {exc}"]
    problems += _project_checks(md, files, names)
    return problems


def _project_checks(md: Any, files: Mapping[str, bytes], names: set[str]) -> list[str]:
    problems: list[str] = []
    mid = md.coSimulation.modelIdentifier if md.coSimulation is not None else None
    if md.coSimulation is None:
        return ["not a co-simulation FMU"]
    if md.coSimulation.needsExecutionTool:
        problems.append('CoSimulation must have needsExecutionTool="false"')
    if not md.description:
        problems.append("the model has no description")
    de = md.defaultExperiment
    expected = DEFAULT_EXPERIMENT
    if de is None or tuple(float(v) if v is not None else None
                           for v in (de.startTime, de.stopTime, de.stepSize)) != expected:
        problems.append(f"DefaultExperiment must be start {expected[0]:g} s, stop {expected[1]:g} s, "
                        f"step {expected[2]:g} s")
    by_name = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"variable {v.name} has no description")
        if v.type == "Real" and v.unit is None and v.name not in UNITLESS_OK:
            problems.append(f"Real variable {v.name} has no unit")

    u_causality = by_name["u"].causality if "u" in by_name else None
    if u_causality not in ("input", "output"):
        return problems + ["neither the plant FMU (input u) nor a controller FMU (output u) of ipoc_cosim"]
    if u_causality == "input":
        kind = "plant"
        want = {**{n: "input" for n in PLANT_INPUTS}, **{n: "output" for n in PLANT_OUTPUTS},
                **{n: "parameter" for n in PLANT_PARAMETERS}}
        inputs: tuple[str, ...] = ()
        if mid != PLANT_MODEL_NAME:
            problems.append(f"plant modelIdentifier is {mid!r}, expected {PLANT_MODEL_NAME!r}")
    else:
        kind = "controller"
        want = {**{n: "input" for n in CONTROLLER_INPUTS}, **{n: "output" for n in CONTROLLER_OUTPUTS},
                **{n: "parameter" for n in CONTROLLER_PARAMETERS + ("region", "theorem", "variant")}}
        inputs = CONTROLLER_INPUTS
        if "in_box" in by_name and by_name["in_box"].type != "Boolean":
            problems.append("in_box must be a Boolean")
        for n in ("theorem", "variant"):
            if n in by_name and by_name[n].type != "String":
                problems.append(f"{n} must be a String parameter")
        for n in K_NAMES + BOUND_NAMES + Q_NAMES:
            if n in by_name and by_name[n].variability != "tunable":
                problems.append(f"{n} must be a tunable parameter")
    missing = [n for n in want if n not in by_name]
    if missing:
        problems.append(f"{kind} FMU lacks the variable{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
    for n, causality in want.items():
        if n in by_name and by_name[n].causality != causality:
            problems.append(f"{n} has causality {by_name[n].causality!r}, expected {causality!r}")
    extra_io = [v.name for v in md.modelVariables if v.causality in ("input", "output") and v.name not in want]
    if extra_io:
        problems.append(f"unexpected inputs/outputs: {extra_io}")
    for unknown in md.outputs:
        got = sorted(d.name for d in (unknown.dependencies or []))
        if unknown.dependencies is None or got != sorted(inputs):
            problems.append(f"Outputs entry of {unknown.variable.name} must declare dependencies on "
                            f"{list(inputs) or 'nothing'}, got {got if unknown.dependencies is not None else 'none'}")

    # resources: the slave module, its class line, the kernel package.
    module = files.get("resources/slavemodule.txt", b"").decode().strip()
    script = files.get(f"resources/{module}.py")
    if not module or script is None:
        problems.append("resources/slavemodule.txt does not name a slave module in resources/")
    else:
        text = script.decode("utf-8")
        m = _CLASS_LINE.search(text)
        if m is None or m.group(1) != mid:
            problems.append(f"the slave module's first Fmi2Slave class is {m.group(1) if m else None!r}, "
                            f"expected {mid!r}")
        km = re.search(r"^KERNELS = '(_ipoc_kernels_[0-9a-f]{8})'$", text, re.M)
        if km is None:
            problems.append("the slave module does not name a bundled kernel package")
        else:
            pkg = km.group(1)
            digest = hashlib.sha256()
            for name in KERNEL_FILES:
                data = files.get(f"resources/{pkg}/{name}")
                if data is None:
                    problems.append(f"resources/{pkg}/{name} is missing")
                    break
                digest.update(name.encode() + b"\0" + data + b"\0")
            else:
                if f"_ipoc_kernels_{digest.hexdigest()[:8]}" != pkg:
                    problems.append(f"the kernel package {pkg} does not match the hash of its content")
            if f"resources/{pkg}/__init__.py" not in files:
                problems.append(f"resources/{pkg}/__init__.py is missing")
        problems += _support_checks(text, files)
    if f"binaries/linux64/{mid}.so" not in names and f"binaries/win64/{mid}.dll" not in names:
        problems.append(f"no binaries/<platform>/{mid} library")
    return problems


def _support_checks(script: str, files: Mapping[str, bytes]) -> list[str]:
    """The slave script names a bundled support module whose name is the hash of its content."""
    m = re.search(rf"^SUPPORT = '({SUPPORT_PREFIX}[0-9a-f]{{8}})'$", script, re.M)
    if m is None:
        return ["the slave module does not name a bundled support module"]
    data = files.get(f"resources/{m.group(1)}.py")
    if data is None:
        return [f"resources/{m.group(1)}.py is missing"]
    if f"{SUPPORT_PREFIX}{hashlib.sha256(data).hexdigest()[:8]}" != m.group(1):
        return [f"the support module {m.group(1)} does not match the hash of its content"]
    return []


def fmutool_check(path: "str | os.PathLike[str]", *, cli: bool = False) -> list[str]:
    """Errors reported by fmu-manipulation-toolbox's checks (``fmutool -input X.fmu -check``); [] if none.

    By default runs the same checkers in-process through its Python API (collecting ERROR log records);
    ``cli=True`` runs the ``fmutool`` console script instead and also reports a non-zero exit code.
    """
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    if cli:
        return _fmutool_cli(path)
    try:
        from fmu_manipulation_toolbox.checker import get_checkers
        from fmu_manipulation_toolbox.operations import FMU, FMUError, OperationError
    except ImportError as exc:
        return [f"fmu-manipulation-toolbox is not installed: {exc}"]

    class _Collect(logging.Handler):
        def __init__(self) -> None:
            super().__init__(level=logging.ERROR)
            self.messages: list[str] = []

        def emit(self, record: logging.LogRecord) -> None:
            self.messages.append(record.getMessage())

    logger = logging.getLogger("fmu_manipulation_toolbox")
    handler = _Collect()
    logger.addHandler(handler)
    old_propagate = logger.propagate
    logger.propagate = False
    try:
        with FMU(str(path)) as fmu:
            for checker in get_checkers():
                fmu.apply_operation(checker(), None)
    except (FMUError, OperationError) as exc:
        handler.messages.append(f"fmutool: {getattr(exc, 'reason', exc)}")
    finally:
        logger.removeHandler(handler)
        logger.propagate = old_propagate
    return [f"fmutool: {m}" if not m.startswith("fmutool: ") else m for m in handler.messages]


def _fmutool_cli(path: Path) -> list[str]:
    exe = Path(sys.executable).with_name("fmutool")
    cmd = [str(exe)] if exe.exists() else ([shutil.which("fmutool")] if shutil.which("fmutool") else None)
    if cmd is None:
        return ["fmutool console script not found"]
    proc = subprocess.run(cmd + ["-input", str(path), "-check"], capture_output=True, text=True, timeout=120)
    strip = re.compile(r"\x1b\[[0-9;]*m")
    lines = [strip.sub("", ln).strip() for ln in (proc.stdout + proc.stderr).splitlines()]
    problems = [f"fmutool: {ln}" for ln in lines if ln.startswith(("ERROR", "CRITICAL", "FATAL"))]
    if proc.returncode != 0:
        problems.append(f"fmutool exited with code {proc.returncode}")
    return problems
