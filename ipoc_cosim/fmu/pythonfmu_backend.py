"""The pythonfmu backend: an FMI 2.0 co-simulation FMU whose slave is Python code run by pythonfmu's binary.

For an :class:`~.interface.Interface` the backend

1. takes the kernel package and the support module of :mod:`.bundling` (named by the hash of their content);
2. renders the slave template of ``fmu_src/python/`` (``ipoc_plant_fmu.py`` for the plant,
   ``pdc_controller_fmu.py`` for a controller): class renamed to the model name, the kernel package and support
   module names and the interface table (JSON: names, types, causalities, variabilities, initial, start values,
   descriptions; value reference = row) written into its configuration block with the names of the vectors the
   slave reads (:func:`_vectors`: the slave finds every value reference in the table by name), saved under a
   module name unique to its content (``_fmu_<model>_<8 hex>``; pythonfmu imports a slave module once per
   process);
3. builds with ``pythonfmu.builder.FmuBuilder``, restoring ``sys.path`` and ``sys.modules`` afterwards;
4. replaces pythonfmu's modelDescription.xml by the one :mod:`.model_description` writes from the same
   interface (the table is the single source), with a GUID derived from the FMU's content, and writes the
   archive reproducibly (:func:`.bundling.write_zip`): the same interface gives the same bytes.

The built FMUs need only a Python with numpy at run time (pythonfmu embeds itself in every FMU).
"""
from __future__ import annotations

import hashlib
import json
import logging
import re
import sys
import tempfile
import threading
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping

from .bundling import PLACEHOLDER_GUID, fmu_source, kernel_package, pythonfmu_guid, support_module, write_zip
from ..errors import FmuBuildError
from .interface import (BOUND_NAMES, DEFAULT_EXPERIMENT, G_NAMES, K_NAMES, Q_NAMES, STATE_NAMES, ZA_NAMES, ZB_NAMES,
                        Interface)
from .model_description import model_description_xml
from ..version import package_version

__all__ = ["TEMPLATES", "build_pythonfmu_fmu", "render_slave"]

#: Interface kind -> (template file in fmu_src/python/, the class name it declares).
TEMPLATES: Mapping[str, tuple[str, str]] = {"plant": ("ipoc_plant_fmu.py", "IpocPlant"),
                                            "pdc": ("pdc_controller_fmu.py", "PdcController"),
                                            "fuzzy": ("pdc_controller_fmu.py", "PdcController")}
_CONFIG_BLOCK = re.compile(r"^# --- build-time configuration.*?^# --- end of build-time configuration ---\n",
                           re.S | re.M)
_BUILD_LOCK = threading.RLock()

log = logging.getLogger(__name__)


def _table(interface: Interface) -> list[list[Any]]:
    return [[v.name, v.type, v.causality, v.variability, v.initial, v.start, v.description]
            for v in interface.variables]


def _vectors(interface: Interface) -> dict[str, list[str]]:
    """The names of the vectors and matrices a slave reads, in their mathematical order (state order, row-major):
    the slave finds each element's value reference in the table by its name.

    Plant: ``state``, ``initial`` (the initial-state parameters) and ``derivative`` (the der() variables).
    Controller: ``state`` (its inputs), ``gain`` (K or G, 16x4), ``s_min``, ``s_max`` and ``Q``, or for the
    fuzzy law ``Z_a`` and ``Z_b`` (4x4)."""
    state = list(STATE_NAMES)
    if interface.kind == "plant":
        der = {v.derivative_of: v.name for v in interface.derivatives}
        if set(der) != set(state):
            raise FmuBuildError(f"{interface.model_name}: the plant's der() variables must be those of {state}, "
                                f"got {sorted(der)}")
        return {"state": state, "initial": [f"{n}0" for n in state], "derivative": [der[n] for n in state]}
    matrices = {"Z_a": list(ZA_NAMES), "Z_b": list(ZB_NAMES)} if interface.kind == "fuzzy" else {"Q": list(Q_NAMES)}
    return {"state": state, "gain": list(G_NAMES if interface.kind == "fuzzy" else K_NAMES),
            "s_min": list(BOUND_NAMES[:4]), "s_max": list(BOUND_NAMES[4:]), **matrices}


def render_slave(interface: Interface, kernels: str, support: str) -> str:
    """The slave script of ``interface``: its template with the class renamed and the configuration block
    (kernel package, support module, the interface table and the slave's vectors by name as JSON) replaced."""
    template_name, template_class = TEMPLATES[interface.kind]
    template = fmu_source("python", template_name).decode("utf-8")
    config = {"description": interface.description, "version": package_version(), "kind": interface.kind,
              "variables": _table(interface), "vectors": _vectors(interface)}
    block = ("# --- build-time configuration (written by ipoc_cosim.fmu.pythonfmu_backend) ---\n"
             f"KERNELS = {kernels!r}\n"
             f"SUPPORT = {support!r}\n"
             f"CONFIG = {json.dumps(config, allow_nan=False, sort_keys=True)!r}\n"
             "# --- end of build-time configuration ---\n")
    text, n = _CONFIG_BLOCK.subn(lambda _: block, template)
    if n != 1:
        raise FmuBuildError("slave template: expected exactly one build-time configuration block")
    text, n = re.subn(rf"^class {template_class}\(Fmi2Slave\):", f"class {interface.model_name}(Fmi2Slave):", text,
                      flags=re.M)
    if n != 1:
        raise FmuBuildError(f"slave template: expected exactly one 'class {template_class}(Fmi2Slave):' line")
    return text


def _pythonfmu_files(interface: Interface) -> dict[str, bytes]:
    """Every file of the FMU but modelDescription.xml, as pythonfmu's FmuBuilder assembles them."""
    from pythonfmu.builder import FmuBuilder

    model_name = interface.model_name
    kernels, kernel_files = kernel_package()
    support, support_data = support_module()
    script = render_slave(interface, kernels, support)
    module = f"_fmu_{model_name.lower()}_{hashlib.sha256(script.encode()).hexdigest()[:8]}"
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
            return {info.filename: zf.read(info) for info in zf.infolist()
                    if not info.is_dir() and info.filename != "modelDescription.xml"}


def build_pythonfmu_fmu(interface: Interface, dest_dir: "str | Path", *,
                        default_experiment: tuple[float, float, float] = DEFAULT_EXPERIMENT,
                        check: Callable[[Path, Interface], list[str]] | None = None) -> Path:
    """Build ``dest_dir/<model_name>.fmu`` from ``interface`` with pythonfmu; returns its path.

    ``check(staged_path, interface)`` (e.g. :func:`.validate.validate_fmu`) runs on the finished archive before
    it is moved into place; any problem it returns raises :class:`FmuBuildError`.
    """
    import pythonfmu

    files = _pythonfmu_files(interface)
    tool = f"ipoc_cosim {package_version()} (pythonfmu {pythonfmu.__version__} backend)"

    def description(guid: str) -> bytes:
        return model_description_xml(interface, guid=guid, generation_tool=tool, co_simulation=True,
                                     model_exchange=False, default_experiment=default_experiment,
                                     version=package_version())

    guid = pythonfmu_guid(description(PLACEHOLDER_GUID), files)
    files["modelDescription.xml"] = description(guid)
    dest_dir = Path(dest_dir)
    target = dest_dir / f"{interface.model_name}.fmu"
    if check is not None:
        with tempfile.TemporaryDirectory(prefix="ipoc_fmu_check_") as tmp:
            staged = write_zip(Path(tmp) / target.name, files)
            problems = check(staged, interface)
            if problems:
                raise FmuBuildError(f"{interface.model_name}: the built FMU fails validation:\n  - "
                                    + "\n  - ".join(problems))
    write_zip(target, files)
    log.info("built %s", target)
    return target
