"""The native backend: FMI 2.0 and FMI 3.0 FMUs (Co-Simulation and Model Exchange) compiled from C99 sources.

An FMI 2.0 FMU is ``fmu_src/c/fmi2_glue.c`` (every fmi2* function, shared; FMI 3.0: ``fmi3_glue.c``),
``fmu_src/c/<kind>/model.c`` (the model's equations), ``model.h``/``fp_strict.h``, and a ``config.h`` generated
here from the :class:`~.interface.Interface` (GUID, model identifier, the variable table with the baked-in start
values, one ``VR_<name>`` per variable, the Model Exchange state vector; the plant's also ``MAX_SUBSTEPS``, :data:`ipoc_cosim.plant.MAX_SUBSTEPS`). The FMU ships those sources (with ``buildDescription.xml`` and the FMI 2.0 type
headers from fmpy) and one binary per platform (:mod:`.platforms`: linux64, win64, aarch64-linux): this machine's
built by ``fmpy.build.build_platform_binary`` (CMake), the others by their cross compiler from the same sources.
Same interface, same bytes: the GUID is derived from the content and the archive is written reproducibly.

Needs a C compiler and cmake for this machine's binary (the ``cmake`` package from pip will do); without them
:class:`NativeBuildError` says, in one line, which is missing. A platform whose cross compiler is missing is
left out (by default) or an error (when asked for by name), naming the Debian package that brings it.
"""
from __future__ import annotations

import contextlib
import importlib.resources
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterator, Mapping, Sequence

from ..errors import FmuBuildError, InputError
from ..plant import MAX_SUBSTEPS
from ..version import package_version
from .bundling import PLACEHOLDER_GUID, native_guid, write_zip
from .documentation import DOCUMENTATION_FILE, documentation_html
from .response import FIGURE_FILE, FigureCase, response, response_svg
from .interface import BOUND_NAMES, DEFAULT_EXPERIMENT, G_NAMES, K_NAMES, Q_NAMES, STATE_NAMES, ZA_NAMES, ZB_NAMES, \
    Interface, Variable
from .model_description import model_description_xml
from .platforms import PLATFORMS, Platform, available_platforms, binary_name, cross_compile, fmpy_binary, \
    host_platform, parse_platforms

__all__ = ["NativeBuildError", "build_native_fmu", "native_sources", "config_header", "find_toolchain",
           "plan_platforms", "platforms_line", "SOURCE_FILES", "SOURCE_FILES3", "FMI_HEADERS", "FMI_VERSIONS"]

#: Files compiled into the binary (relative to the FMU's ``sources/``), in the order given to the compiler.
SOURCE_FILES: tuple[str, ...] = ("fmi2_glue.c", "model.c")
#: Shared headers copied from ``fmu_src/c`` into ``sources/``.
SHARED_HEADERS: tuple[str, ...] = ("model.h", "fp_strict.h", "fmi2_api.h")
#: An FMI 3.0 FMU's compiled files: ``fmi3_glue.c`` includes ``fmi2_glue.c`` (shipped, not compiled on its own).
SOURCE_FILES3: tuple[str, ...] = ("fmi3_glue.c", "model.c")
#: What an FMI 3.0 FMU's ``sources/`` holds besides config.h, model.c and the FMI 2.0 type headers.
SHARED_FILES3: tuple[str, ...] = SHARED_HEADERS + ("fmi3_api.h", "fmi2_glue.c", "fmi3_glue.c")
#: FMI versions the native backend writes.
FMI_VERSIONS: tuple[int, ...] = (2, 3)
#: The FMI 2.0 standard's type headers, copied unmodified from fmpy's installation (``fmpy/c-code``) into
#: ``sources/`` at build time. fmpy's ``fmi2Functions.h`` is *not* shipped: it is modified (it ignores
#: ``FMI2_FUNCTION_PREFIX``); the function declarations are ``fmi2_api.h``'s.
FMI_HEADERS: tuple[str, ...] = ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

_CONTROLLER_REQUIRED = (*STATE_NAMES, "u", "V", "m0", "m1", "phi_max", "dphi_max", "c_star", "in_box", "in_region")
#: Variables each model.c reads by name (it fails to compile without their VR_ constants).
_REQUIRED: Mapping[str, tuple[str, ...]] = {
    "plant": ("u", *STATE_NAMES, "m0", "m1", "l", "g", *(f"{n}0" for n in STATE_NAMES), "h_max",
              *(f"der({n})" for n in STATE_NAMES)),
    "pdc": _CONTROLLER_REQUIRED,
    "fuzzy": _CONTROLLER_REQUIRED,
}
#: The model folder of fmu_src/c each interface kind compiles (the fuzzy law is pdc/model.c with MODEL_KIND_FUZZY).
MODEL_DIRS: Mapping[str, str] = {"plant": "plant", "pdc": "pdc", "fuzzy": "pdc"}
#: Blocks model.c indexes from their first element: name pattern, count (row-major).
_BLOCKS: Mapping[str, tuple[tuple[str, Sequence[str]], ...]] = {
    "plant": (("der(x_d)..der(dphi)", ("der(x_d)", "der(dx_d)", "der(phi)", "der(dphi)")),),
    "pdc": (("K", K_NAMES), ("s_min", BOUND_NAMES[:4]), ("s_max", BOUND_NAMES[4:]), ("Q", Q_NAMES)),
    "fuzzy": (("G", G_NAMES), ("s_min", BOUND_NAMES[:4]), ("s_max", BOUND_NAMES[4:]), ("Z_a", ZA_NAMES),
              ("Z_b", ZB_NAMES)),
}
#: The native FMUs' log categories (declared in the modelDescription, numbered LOG_<name> in config.h; the glue
#: refuses any other in fmi2SetDebugLogging). Errors are always logged, whatever fmi2SetDebugLogging says.
LOG_CATEGORIES: tuple[tuple[str, str], ...] = (
    ("logEvents", "Mode changes: initialization, terminate, reset, event and continuous-time mode."),
    ("logStatusWarning", "Messages with status fmi2Warning."),
    ("logStatusDiscard", "Messages with status fmi2Discard (the asynchronous step status, never available)."),
    ("logStatusError", "Messages with status fmi2Error (always logged)."),
    ("logStatusFatal", "Messages with status fmi2Fatal."),
    ("logAll", "Everything: parameters set, each step's inputs and outputs, the controller's u and the premises "
               "clipped to their bounds, FMU states saved and restored, and the above. Off after "
               "fmi2Instantiate(loggingOn), which switches the others on; fmi2SetDebugLogging switches it."),
)
#: What the documentation inside each FMU says it supports.
CAPABILITIES: tuple[str, ...] = (
    "FMI 2.0 Co-Simulation and Model Exchange, compiled from the C99 sources in sources/",
    "FMU state: get, set and serialize (canGetAndSetFMUstate, canSerializeFMUstate)",
    "directional derivatives, analytic (providesDirectionalDerivative)",
    "log categories: " + ", ".join(name for name, _ in LOG_CATEGORIES),
)
CAPABILITIES3: tuple[str, ...] = (
    "FMI 3.0 Co-Simulation and Model Exchange, compiled from the C99 sources in sources/ (the FMI 3.0 layer "
    "fmi3_glue.c over the FMI 2.0 one); the gains, bounds and Q are FMI 3.0 arrays",
    "FMU state: get, set and serialize (canGetAndSetFMUState, canSerializeFMUState)",
    "directional derivatives, analytic (providesDirectionalDerivatives)",
    "log categories: " + ", ".join(name for name, _ in LOG_CATEGORIES),
)
_CAUSALITY = {"parameter": "CAUSALITY_PARAMETER", "calculatedParameter": "CAUSALITY_CALCULATED_PARAMETER",
              "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT", "local": "CAUSALITY_LOCAL"}
_VARIABILITY = {"constant": "VARIABILITY_CONSTANT", "fixed": "VARIABILITY_FIXED", "tunable": "VARIABILITY_TUNABLE",
                "discrete": "VARIABILITY_DISCRETE", "continuous": "VARIABILITY_CONTINUOUS"}
_TYPE = {"Real": "TYPE_REAL", "Boolean": "TYPE_BOOLEAN", "String": "TYPE_STRING"}
_BUILD_LOCK = threading.Lock()  # the build redirects the process's stdout/stderr and may extend PATH


class NativeBuildError(FmuBuildError):
    """A native FMU cannot be built here (no C compiler, no cmake, or the build failed); one-line message."""


# ---- the C sources ------------------------------------------------------------------------------------
def _c_source_dir() -> Path:
    """``fmu_src/c``: from the installed package (``ipoc_cosim._fmu_src``) or the source checkout."""
    with contextlib.suppress(ModuleNotFoundError, TypeError, FileNotFoundError):
        res = importlib.resources.files("ipoc_cosim._fmu_src") / "c"
        if res.is_dir():
            return Path(str(res))
    here = Path(__file__).resolve().parents[2] / "fmu_src" / "c"
    if here.is_dir():
        return here
    raise NativeBuildError("the native FMU sources (fmu_src/c) are not installed with ipoc_cosim")


def _fmi_header_dir() -> Path:
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (folder / h).is_file()]
    if missing:
        raise NativeBuildError(f"fmpy's FMI 2.0 headers {', '.join(missing)} are missing from {folder}")
    return folder


def c_identifier(name: str) -> str:
    """``VR_<name>`` with every non-identifier character as '_' (K[3,2] -> VR_K_3_2, der(phi) -> VR_der_phi)."""
    return "VR_" + re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", name)).strip("_")


def _c_string(text: str) -> str:
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= byte < 127 and ch != "?":  # '?' escaped: no trigraphs
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _c_double(value: float) -> str:
    """An exact C99 hexadecimal literal of ``value`` (with its repr as a comment)."""
    return f"{float(value).hex()} /* {float(value)!r} */"


def _check_interface(interface: Interface) -> None:
    """The variables model.c reads exist, with the right types, and its blocks are contiguous."""
    kind = interface.kind
    missing = [n for n in _REQUIRED[kind] if n not in interface]
    if missing:
        raise InputError(f"{interface.model_name}: the native {kind} model needs the variables {missing}")
    if interface.variable(_REQUIRED[kind][-1]).type != ("Real" if kind == "plant" else "Boolean"):
        raise InputError(f"{interface.model_name}: {_REQUIRED[kind][-1]} has the wrong type for the native model")
    for label, names in _BLOCKS[kind]:
        vrs = [interface.vr(n) for n in names]
        if vrs != list(range(vrs[0], vrs[0] + len(vrs))):
            raise InputError(f"{interface.model_name}: the native model needs {label} at consecutive value "
                             f"references (row-major), got {vrs}")


def _table_row(v: Variable) -> str:
    real = _c_double(v.start) if v.type == "Real" and v.start is not None else "0.0"
    boolean = "1" if v.type == "Boolean" and v.start else "0"
    string = _c_string(v.start) if v.type == "String" and v.start is not None else '""'
    return (f"    {{{_c_string(v.name)}, {_TYPE[v.type]}, {_CAUSALITY[v.causality]}, {_VARIABILITY[v.variability]}, "
            f"{real}, {boolean}, {string}}}")


def config_header(interface: Interface, guid: str, fmi: int = 2) -> bytes:
    """The generated ``config.h`` of ``interface`` with ``guid`` (see the module docstring); for ``fmi`` = 3 also
    ``FMI3_SIZES`` (per value reference: the FMI 3.0 variable's number of values starting there, 0 inside an
    array)."""
    _check_interface(interface)
    variables = interface.variables
    idents = [c_identifier(v.name) for v in variables]
    if len(set(idents)) != len(idents):
        dup = next(i for i in idents if idents.count(i) > 1)
        raise InputError(f"{interface.model_name}: two variables map to the C name {dup}")
    counts = {t: len(interface.of_type(t)) for t in ("Real", "Boolean", "String")}  # type: ignore[arg-type]
    states = interface.states
    lines = [
        f"/* config.h of {interface.model_name}: generated by ipoc_cosim.fmu.native from the FMU's interface. */",
        "/* Do not edit: rebuild the FMU instead. */",
        "#ifndef IPOC_CONFIG_H",
        "#define IPOC_CONFIG_H",
        "",
        f"#define MODEL_IDENTIFIER {interface.model_name}",
        f"#define MODEL_IDENTIFIER_STRING {_c_string(interface.model_name)}",
        f"#define MODEL_GUID {_c_string(guid)}",
        f"#define MODEL_KIND_{interface.kind.upper()} 1",
        "",
        f"#define N_REALS {counts['Real']}",
        f"#define N_BOOLEANS {counts['Boolean']}",
        f"#define N_STRINGS {counts['String']}",
        f"#define N_STATES {len(states)}",
        f"#define STATE_VR_LIST {', '.join(str(interface.vr(s)) for s in states) or '0'}",
        f"#define DERIVATIVE_VR_LIST {', '.join(str(interface.vr(v.name)) for v in interface.derivatives) or '0'}",
        *([f"#define MAX_SUBSTEPS {MAX_SUBSTEPS} /* RK4 sub-steps per step at most: ipoc_cosim/plant.py */"]
          if interface.kind == "plant" else []),
        "",
        "/* log categories (bit numbers of Instance.log_mask), as the modelDescription declares them */",
        f"#define N_LOG_CATEGORIES {len(LOG_CATEGORIES)}",
        *(f"#define LOG_{name} {k}" for k, (name, _) in enumerate(LOG_CATEGORIES)),
        f"#define LOG_CATEGORY_NAMES {', '.join(_c_string(name) for name, _ in LOG_CATEGORIES)}",
        f"#define LOG_CATEGORY_LIST {_c_string(', '.join(name for name, _ in LOG_CATEGORIES))}",
        "",
        "/* value references (index in the variable table) */",
    ]
    lines += [f"#define {ident} {vr}u /* {v.type} {v.causality} {v.variability} */"
              for vr, (ident, v) in enumerate(zip(idents, variables))]
    if fmi == 3:
        from .model_description3 import fmi3_sizes

        lines += ["", "/* FMI 3.0: values of the variable at each value reference (arrays: n at the first, 0 inside) */",
                  f"#define FMI3_SIZES {', '.join(map(str, fmi3_sizes(interface)))}"]
    lines += ["", "/* name, type, causality, variability, Real start, Boolean start, String start */",
              "#define VARIABLE_TABLE \\"]
    lines.append(", \\\n".join(_table_row(v) for v in variables))
    lines += ["", "#endif", ""]
    return "\n".join(lines).encode("utf-8")


def build_description_xml(model_identifier: str, fmi: int = 2) -> bytes:
    """``sources/buildDescription.xml``: the FMI 3.0 schema, which FMI 2.0.4 adopts for source FMUs, with
    ``fmiVersion="2.0"`` (tools such as fmi-bd2cmake choose the FMI 2.0 platform folders, ``binaries/linux64``,
    from it; with "3.0" they install into ``binaries/x86_64-linux``, where no FMI 2.0 importer looks). An FMI 3.0
    FMU's (``fmi`` = 3) says "3.0" and compiles fmi3_glue.c and model.c."""
    files = "\n".join(f'      <SourceFile name="{name}"/>' for name in (SOURCE_FILES3 if fmi == 3 else SOURCE_FILES))
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<fmiBuildDescription fmiVersion="{fmi}.0">\n'
        f'  <BuildConfiguration modelIdentifier="{model_identifier}" description="Compile the C99 files below '
        f'with sources/ as include directory into a shared library; link the C math library (libm) where it is '
        f'separate.">\n'
        '    <SourceFileSet language="C99">\n'
        f'{files}\n'
        '    </SourceFileSet>\n'
        '    <Library name="m" external="true" description="C math library (sin, cos, ceil); part of libc on '
        'some platforms"/>\n'
        '  </BuildConfiguration>\n'
        '</fmiBuildDescription>\n'
    ).encode("utf-8")


def native_sources(interface: Interface, guid: str, fmi: int = 2) -> dict[str, bytes]:
    """Everything under ``sources/`` (name relative to it -> content) for ``interface`` with ``guid`` (the
    instantiation token for ``fmi`` = 3)."""
    c_dir = _c_source_dir()
    fmi_dir = _fmi_header_dir()
    files = {"fmi2_glue.c": (c_dir / "fmi2_glue.c").read_bytes(),
             "model.c": (c_dir / MODEL_DIRS[interface.kind] / "model.c").read_bytes(),
             "config.h": config_header(interface, guid, fmi),
             "buildDescription.xml": build_description_xml(interface.model_name, fmi)}
    files.update({name: (c_dir / name).read_bytes() for name in (SHARED_FILES3 if fmi == 3 else SHARED_HEADERS)})
    files.update({name: (fmi_dir / name).read_bytes() for name in FMI_HEADERS})
    return files


# ---- toolchain -------------------------------------------------------------------------------------------
def _cmake_dir() -> str | None:
    """Folder of the cmake executable: on PATH, else the pip ``cmake`` package's."""
    found = shutil.which("cmake")
    if found:
        return str(Path(found).parent)
    with contextlib.suppress(ImportError):
        import cmake  # the pip package

        exe = Path(cmake.CMAKE_BIN_DIR) / ("cmake.exe" if sys.platform == "win32" else "cmake")
        if exe.is_file():
            return str(exe.parent)
    return None


def find_toolchain() -> tuple[str, str | None]:
    """(folder of cmake, C compiler or None on Windows where CMake finds Visual Studio itself).

    Raises :class:`NativeBuildError` naming what is missing.
    """
    cmake_dir = _cmake_dir()
    if cmake_dir is None:
        raise NativeBuildError("native FMU build needs cmake: not found on PATH and the 'cmake' package is not "
                               "installed (pip install cmake)")
    if sys.platform == "win32":
        return cmake_dir, None
    cc = os.environ.get("CC")
    if cc:
        found = shutil.which(cc.split()[0]) if cc.split() else None
        if found is None:
            raise NativeBuildError(f"native FMU build needs a C compiler: CC={cc!r} is not an executable")
        return cmake_dir, found
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return cmake_dir, found
    raise NativeBuildError("native FMU build needs a C compiler: CC is unset and none of cc, gcc, clang is on PATH")


@contextlib.contextmanager
def _build_environment(cmake_dir: str, log: Path) -> Iterator[None]:
    """cmake on PATH, and this process's stdout/stderr (CMake's and the compiler's output) sent to ``log``."""
    old_path = os.environ.get("PATH")
    os.environ["PATH"] = cmake_dir + os.pathsep + (old_path or "")
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = []
    try:
        with open(log, "wb") as fh:
            for fd in (1, 2):
                try:
                    saved.append((fd, os.dup(fd)))
                    os.dup2(fh.fileno(), fd)
                except OSError:
                    pass
            try:
                yield
            finally:
                for fd, copy in saved:
                    os.dup2(copy, fd)
                    os.close(copy)
    finally:
        if old_path is None:
            os.environ.pop("PATH", None)
        else:
            os.environ["PATH"] = old_path


def _cmake_options(unzipdir: Path) -> dict[str, str]:
    options = {"CMAKE_C_STANDARD:STRING": "99", "CMAKE_C_EXTENSIONS:BOOL": "OFF"}
    if sys.platform != "win32":
        # fmpy's CMakeLists links no libm: the binary must name it (NEEDED), a host need not carry it.
        # The prefix map keeps the temporary build folder out of the binary (same sources, same bytes).
        options["CMAKE_C_STANDARD_LIBRARIES:STRING"] = "-lm"
        options["CMAKE_C_FLAGS:STRING"] = f"-ffile-prefix-map={unzipdir.as_posix()}=."
    return options


def _last_error_line(log: Path) -> str:
    lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return (errors or lines or ["(no output)"])[0][:300]


def build_binary(unzipdir: Path, build_dir: Path, model_identifier: str, fmi: int = 2) -> Path:
    """Compile the extracted FMU at ``unzipdir`` (its ``sources/``) with fmpy's CMake project for this machine;
    the binary's path (in ``binaries/<host platform>``, the folder :mod:`.platforms` names)."""
    from fmpy.build import build_platform_binary

    cmake_dir, _ = find_toolchain()
    log = build_dir.parent / f"{build_dir.name}.log"
    build_dir.mkdir(parents=True, exist_ok=True)
    with _BUILD_LOCK:
        try:
            with _build_environment(cmake_dir, log):
                build_platform_binary(unzipdir, build_dir, cmake_options=_cmake_options(unzipdir))
        except subprocess.CalledProcessError as exc:
            raise NativeBuildError(f"building {model_identifier}'s binary failed (cmake exit {exc.returncode}): "
                                   f"{_last_error_line(log)}") from None
    binary = unzipdir / fmpy_binary(model_identifier, fmi)
    fmpy_folder = binary.parent.name
    if not binary.is_file():
        raise NativeBuildError(f"building {model_identifier}'s binary produced no {binary.name}: "
                               f"{_last_error_line(log)}")
    host = host_platform()
    if host is not None and host.folder(fmi) != fmpy_folder:  # fmpy says linux64 on ARM Linux (FMI 2.0 has no name)
        target = unzipdir / binary_name(host, model_identifier, fmi)
        target.parent.mkdir(parents=True, exist_ok=True)
        binary = Path(shutil.move(str(binary), target))
        with contextlib.suppress(OSError):
            binary.parent.parent.joinpath(fmpy_folder).rmdir()
    return binary


def plan_platforms(platforms: "str | Sequence[str] | None" = None) -> tuple[tuple[Platform, ...],
                                                                           tuple[Platform, ...]]:
    """(platforms to build, platforms left out) for ``platforms`` ('linux64,win64', a sequence, or None for
    every platform). Named platforms must all be buildable here: NativeBuildError naming the cross compiler and
    its Debian package otherwise; with None the unbuildable ones are left out."""
    wanted = PLATFORMS if platforms is None else parse_platforms(platforms)
    found, missing = available_platforms(wanted)
    if platforms is not None and missing:
        raise NativeBuildError("cannot build for " + "; ".join(p.describe_missing() for p in missing))
    if not found:
        raise NativeBuildError("no platform can be built here: " + "; ".join(p.describe_missing() for p in missing))
    return found, missing


def platforms_line(found: Sequence[Platform], missing: Sequence[Platform]) -> str:
    """'native binaries: linux64, win64; left out: aarch64-linux (no aarch64-linux-gnu-gcc: Debian package
    gcc-aarch64-linux-gnu)'."""
    line = "native binaries: " + ", ".join(p.name for p in found)
    if missing:
        line += "; left out: " + "; ".join(p.describe_missing() for p in missing)
    return line


def _build_binaries(unzipdir: Path, tmp: Path, model_identifier: str,
                    targets: Sequence[Platform], fmi: int = 2) -> dict[str, bytes]:
    """{path in the FMU: bytes} of the binary of each target platform, built from ``unzipdir/sources``."""
    out = {}
    host = host_platform()
    for p in targets:
        if p == host:
            binary = build_binary(unzipdir, tmp / "build", model_identifier, fmi)
        else:
            try:
                binary = cross_compile(p, unzipdir, SOURCE_FILES3 if fmi == 3 else SOURCE_FILES, model_identifier,
                                       tmp / f"build-{p.name}.log", fmi)
            except FmuBuildError as exc:
                raise NativeBuildError(str(exc)) from None
        out[binary.relative_to(unzipdir).as_posix()] = binary.read_bytes()
    return out


def _generation_tool() -> str:
    return f"ipoc_cosim {package_version()} (native C99 backend)"


def _model_description(interface: Interface, guid: str, default_experiment: tuple[float, float, float],
                       fmi: int = 2) -> bytes:
    if fmi == 3:
        from .model_description3 import model_description3_xml

        return model_description3_xml(interface, token=guid, generation_tool=_generation_tool(),
                                      default_experiment=default_experiment, log_categories=LOG_CATEGORIES)
    return model_description_xml(interface, guid=guid, generation_tool=_generation_tool(), co_simulation=True,
                                 model_exchange=True, source_files=SOURCE_FILES,
                                 default_experiment=default_experiment, can_get_and_set_fmu_state=True,
                                 can_serialize_fmu_state=True, provides_directional_derivative=True,
                                 log_categories=LOG_CATEGORIES)


# ---- the FMU ---------------------------------------------------------------------------------------------
def build_native_fmu(interface: Interface, dest_dir: "str | os.PathLike[str]", *,
                     default_experiment: tuple[float, float, float] = DEFAULT_EXPERIMENT,
                     platforms: "str | Sequence[str] | None" = None, fmi: int = 2,
                     figure: FigureCase | None = None) -> Path:
    """Write ``<dest_dir>/<model_name>.fmu`` (FMI ``fmi``: 2 or 3; the FMI 3.0 FMU's instantiationToken is derived
    from its content as the FMI 2.0 one's GUID): Co-Simulation and Model Exchange, ``sources/`` and a binary per
    platform (``platforms``: names from :data:`.platforms.PLATFORM_NAMES`; None: every one that can be built
    here, see :func:`plan_platforms`); the start values are the interface's (the baked-in gains, bounds, Q and
    parameters). ``figure``: a controller's documentation figure, its law on that plant from that x0 (None: no
    figure).

    Raises :class:`NativeBuildError` when no C compiler or no cmake is found, a named platform's cross compiler
    is missing, or a build fails.
    """
    if fmi not in FMI_VERSIONS:
        raise InputError(f"FMI version must be one of {', '.join(map(str, FMI_VERSIONS))}, got {fmi!r}")
    targets, _ = plan_platforms(platforms)
    if host_platform() in targets:
        find_toolchain()  # fail early, before any work
    default_experiment = tuple(float(v) for v in default_experiment)  # type: ignore[assignment]
    # The GUID hashes what the binary is built from: the sources (with a placeholder GUID) and the description.
    draft = native_sources(interface, PLACEHOLDER_GUID, fmi)
    guid = native_guid(_model_description(interface, PLACEHOLDER_GUID, default_experiment, fmi), draft)
    files = {f"sources/{name}": data for name, data in native_sources(interface, guid, fmi).items()}
    files["modelDescription.xml"] = _model_description(interface, guid, default_experiment, fmi)

    dest = Path(dest_dir)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"native-{interface.model_name}-") as tmp:
        unzipdir = Path(tmp) / "fmu"
        for name, data in files.items():
            target = unzipdir / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        files.update(_build_binaries(unzipdir, Path(tmp), interface.model_name, targets, fmi))
    traj = response(interface, figure) if figure is not None else None
    if traj is not None:
        files[FIGURE_FILE] = response_svg(traj, f"{interface.model_name}: closed-loop response (reference ODE)")
    files[DOCUMENTATION_FILE] = documentation_html(
        interface, capabilities=CAPABILITIES3 if fmi == 3 else CAPABILITIES, binaries=[p.folder(fmi) for p in targets],
        figure=FIGURE_FILE.removeprefix("documentation/") if traj is not None else None,
        caption=figure.caption() if traj is not None and figure is not None else "")
    path = write_zip(dest / f"{interface.model_name}.fmu", files)
    _validate(path)
    return path


def _validate(path: Path) -> None:
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        raise NativeBuildError(f"{path.name} fails fmpy's validation: {problems[0]}")
