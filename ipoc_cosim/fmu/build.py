"""Build the plant FMU ``IpocPlant`` and one PDC controller FMU per design, with the pythonfmu backend, the
native (C) backend or both, validate them and write their cross-check artefacts.

Layout of ``dest_dir`` (``build_all``)::

    IpocPlant.fmu  PdcTheorem1.fmu ...         pythonfmu FMUs (backend "pythonfmu" or "both")
    PdcTheorem1.json ...                       each design beside its controller
    IpocPlant_ref.csv, _in.csv, _ref.opt ...   cross-check artefacts beside each FMU
    native/IpocPlant.fmu native/Pdc... .fmu    native FMUs (backend "native" or "both"), same names, and their
                                               design JSON and cross-check artefacts

The plant's parameters and x0 are arguments (the paper's case is the callers', :mod:`ipoc_cosim.paper`). The
native backend is :func:`ipoc_cosim.fmu.native.build_native_fmu`, imported only when asked for.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Literal, Mapping, Sequence

from ..design import Design
from ..errors import FmuBuildError, InputError
from ..plant import DEFAULT_H_MAX
from ..params import Params
from .interface import Interface, check_model_name, controller_interface, controller_model_name, plant_interface

if TYPE_CHECKING:
    from .response import FigureCase

__all__ = ["BACKENDS", "DEFAULT_BACKEND", "NATIVE_SUBDIR", "Backend", "build_fmu", "build_plant_fmu",
           "build_controller_fmu", "build_all", "native_unavailable", "fmi_versions", "FMI_CHOICES", "FMI3_SUBDIR"]

Backend = Literal["pythonfmu", "native", "both"]
BACKENDS: tuple[str, ...] = ("pythonfmu", "native", "both")
#: What ``ipoc-cosim build`` builds unless told: the backend that needs nothing beyond pip (docs/backends.md).
DEFAULT_BACKEND = "pythonfmu"
#: Sub-folder of dest_dir the native FMUs go to (their names are the pythonfmu FMUs').
NATIVE_SUBDIR = "native"
#: Sub-folder of the native folder the FMI 3.0 FMUs go to (same file names as the FMI 2.0 ones beside it).
FMI3_SUBDIR = "fmi3"
#: ``--fmi`` choices: which FMI versions the native FMUs are written in (the pythonfmu ones are FMI 2.0).
FMI_CHOICES: tuple[str, ...] = ("2", "3", "both")


def fmi_versions(fmi: "str | int") -> tuple[int, ...]:
    """'2' -> (2,), '3' -> (3,), 'both' -> (2, 3); InputError otherwise."""
    text = str(fmi)
    if text not in FMI_CHOICES:
        raise InputError(f"FMI version must be one of {', '.join(FMI_CHOICES)}, got {fmi!r}")
    return (2, 3) if text == "both" else (int(text),)

log = logging.getLogger(__name__)


def _check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def _native_builder():
    try:
        from .native import build_native_fmu
    except ImportError as exc:
        raise FmuBuildError(f"the native FMU backend is not available in this installation ({exc})") from None
    return build_native_fmu


def _check_toolchain() -> None:
    """The native backend's ``find_toolchain`` (NativeBuildError naming a missing C compiler or cmake)."""
    import importlib

    check = getattr(importlib.import_module(".native", __package__), "find_toolchain", None)
    if check is not None:
        check()


def native_unavailable() -> str | None:
    """Why the native backend cannot build here (one line: the module, a C compiler or cmake missing), or
    None when it can."""
    try:
        _native_builder()
        _check_toolchain()
    except (ImportError, RuntimeError) as exc:
        return str(exc)
    return None


def build_fmu(interface: Interface, dest_dir: "str | os.PathLike[str]", *, backend: str = "pythonfmu",
              validate: bool = True, platforms: "str | Sequence[str] | None" = None, fmi: int = 2,
              figure: "FigureCase | None" = None) -> Path:
    """Build ``interface``'s FMU with one backend ("pythonfmu" or "native") into ``dest_dir/<model_name>.fmu``
    (``fmi`` 3: an FMI 3.0 FMU, native backend only). ``figure``: the closed loop a native controller FMU's
    documentation draws (:class:`.response.FigureCase`; None: no figure; the pythonfmu FMUs carry none).

    ``platforms``: the native backend's binaries (:func:`.native.plan_platforms`; None: every platform that can
    be built here). ``validate`` runs :func:`.validate.validate_fmu` against the interface and raises
    :class:`FmuBuildError` on a problem (the pythonfmu backend before the FMU is moved into place).
    """
    from .validate import validate_fmu

    if _check_backend(backend) == "both":
        raise InputError("build_fmu builds with one backend: 'pythonfmu' or 'native'")
    dest_dir = Path(dest_dir)
    if backend == "pythonfmu":
        from .pythonfmu_backend import build_pythonfmu_fmu

        if fmi != 2:
            raise InputError("the pythonfmu backend writes FMI 2.0 FMUs only: FMI 3.0 needs --backend native")
        return build_pythonfmu_fmu(interface, dest_dir, check=validate_fmu if validate else None)
    path = Path(_native_builder()(interface, dest_dir, platforms=platforms, fmi=fmi, figure=figure))
    if validate:
        problems = validate_fmu(path, interface)
        if platforms is not None:  # this machine's binary left out on purpose (--platforms win64): not a problem
            from .native import plan_platforms
            from .platforms import host_platform

            if host_platform() not in plan_platforms(platforms)[0]:
                problems = [p for p in problems if not p.startswith("no binary for this platform")]
        if problems:
            raise FmuBuildError(f"{interface.model_name} (native): the built FMU fails validation:\n  - "
                                + "\n  - ".join(problems))
    return path


def build_plant_fmu(dest_dir: "str | os.PathLike[str]", *, params: Params, x0: Iterable[float],
                    h_max: float = DEFAULT_H_MAX, validate: bool = True, backend: str = "pythonfmu") -> Path:
    """Build ``dest_dir/IpocPlant.fmu``.

    params: start values of m0, m1, l, g; x0: start values of x_d0, dx_d0, phi0, dphi0 (the paper's case:
    ``PAPER.params``, ``PAPER.x0`` of :mod:`ipoc_cosim.paper`); h_max: default of the sub-step bound (s, > 0).
    ``validate`` raises :class:`FmuBuildError` on a problem.
    """
    iface = plant_interface(params, tuple(x0), h_max)
    return build_fmu(iface, dest_dir, backend=backend, validate=validate)


def build_controller_fmu(design: Design, dest_dir: "str | os.PathLike[str]", *, model_name: str | None = None,
                         validate: bool = True, backend: str = "pythonfmu", figure: "FigureCase | None" = None
                         ) -> Path:
    """Build ``dest_dir/<model_name>.fmu``, the PDC controller of ``design`` with its gains baked in.

    model_name defaults to :func:`.interface.controller_model_name` (theorem1 -> PdcTheorem1, theorem2 ->
    PdcTheorem2, lqr -> PdcLqr). ``validate`` raises :class:`FmuBuildError` on a problem. ``figure``: as for
    :func:`build_fmu`.
    """
    return build_fmu(controller_interface(design, model_name), dest_dir, backend=backend, validate=validate,
                     figure=figure)


def _model_names(designs: Mapping[str, Design]) -> dict[str, str]:
    if not isinstance(designs, Mapping) or not all(isinstance(d, Design) for d in designs.values()):
        raise InputError(f"designs must be a mapping name -> Design, e.g. {{'theorem2': design}}, got "
                         f"{type(designs).__name__}")
    if not designs:
        raise InputError("designs must contain at least one Design")
    names: dict[str, str] = {}
    for key, design in designs.items():
        if not isinstance(design, Design):
            raise TypeError(f"designs[{key!r}] must be a Design, got {type(design).__name__}")
        name = check_model_name(controller_model_name(design))
        if name in names.values():
            other = next(k for k, v in names.items() if v == name)
            raise InputError(f"designs {other!r} and {key!r} would both build {name}.fmu: give them distinct "
                             f"names (Design.options['name'])")
        names[key] = name
    return names


def build_all(dest_dir: "str | os.PathLike[str]", designs: Mapping[str, Design], *, x0: Iterable[float],
              params: Params | None = None, h_max: float = DEFAULT_H_MAX, validate: bool = True, crosscheck: bool = True,
              backend: str = "pythonfmu", platforms: "str | Sequence[str] | None" = None,
              fmi: "str | int" = 2, whose: str = "") -> dict[str, Path]:
    """Build the plant FMU and one controller FMU per design; write each design's JSON beside its controller.

    Returns {"plant": .../IpocPlant.fmu, <key>: .../<ModelName>.fmu for each key of ``designs``}; with
    backend "native" the FMUs are in ``dest_dir/native/``; with "both" the pythonfmu ones as above plus the
    native ones under the keys ``"native/plant"``, ``"native/<key>"``. Model names come from
    :func:`.interface.controller_model_name` and must be distinct. The plant's start values: ``params`` (default:
    the first design's plant parameters) and ``x0`` (x_d0, dx_d0, phi0, dphi0); a native controller's
    documentation figure runs its law on that plant from that x0, the page naming the case ``whose`` ("paper's":
    "the paper's plant"; see :class:`.response.FigureCase`). ``crosscheck`` also writes each FMU's cross-check
    artefacts beside it (``<Model>_ref.opt``, ``<Model>_ref.csv``, ``<Model>_in.csv``; see :mod:`.crosscheck`).
    ``platforms``: the native FMUs' binaries (:func:`.native.plan_platforms`; None: every platform that can be
    built here). ``fmi`` ('2', '3', 'both'): the native FMUs' FMI versions; the FMI 3.0 ones are in
    ``<native folder>/fmi3/`` under the keys ``"fmi3/plant"``, ``"fmi3/<key>"`` (``"native/fmi3/..."`` with
    "both" backends); the pythonfmu FMUs are FMI 2.0 whatever ``fmi`` says.
    """
    _check_backend(backend)
    versions = fmi_versions(fmi)
    if backend == "pythonfmu" and versions != (2,):
        raise InputError("the pythonfmu backend writes FMI 2.0 FMUs only: FMI 3.0 needs --backend native or both")
    names = _model_names(designs)
    if params is None:
        params = next(iter(designs.values())).params
    x0 = tuple(float(v) for v in x0)
    plant = plant_interface(params, x0, h_max)
    controllers = {key: controller_interface(design, names[key]) for key, design in designs.items()}
    backends = ("pythonfmu", "native") if backend == "both" else (backend,)
    if "native" in backends:
        _native_builder()  # an unavailable backend (module, C compiler, cmake) fails before anything is built
        _check_toolchain()
    from .response import FigureCase

    figure = FigureCase(params, x0, whose)

    out: dict[str, Path] = {}
    for b, version in [(b, v) for b in backends for v in (versions if b == "native" else (2,))]:
        dest = Path(dest_dir) / (NATIVE_SUBDIR if b == "native" else "") / (FMI3_SUBDIR if version == 3 else "")
        opts = {"platforms": platforms, "fmi": version} if b == "native" else {}
        built = {"plant": build_fmu(plant, dest, backend=b, validate=validate, **opts)}
        for key, design in designs.items():
            built[key] = build_fmu(controllers[key], dest, backend=b, validate=validate,
                                   figure=figure if b == "native" else None, **opts)
            design.save(dest / f"{names[key]}.json")
        if crosscheck and version == 2:  # the cross-check files are FMI 2.0 tools' (docs/fmus-in-other-tools.md)
            from .crosscheck import write_crosscheck

            write_crosscheck(built, designs, params=params, x0=x0, h_max=h_max)
        prefix = f"{NATIVE_SUBDIR}/" if backend == "both" and b == "native" else ""
        prefix += f"{FMI3_SUBDIR}/" if version == 3 else ""
        out.update({prefix + k: p for k, p in built.items()})
    return out
