"""ipoc_cosim's FMUs: one declared interface per FMU, and the builder, split by job.

- :mod:`.interface`: the variable tables (plant, controllers), read by everything below;
- :mod:`.model_description`: modelDescription.xml from an interface;
- :mod:`.bundling`: reproducible archives, content GUIDs, the shipped ``fmu_src/`` files, the kernels;
- :mod:`.pythonfmu_backend`: the pythonfmu backend; :mod:`.native`: the C backend (imported only when used);
- :mod:`.validate`: the checks of a built FMU (fmpy's validator, the archive, the GUID), with
  :mod:`.interface_check`, :mod:`.validate3`, :mod:`.design_claims`, :mod:`.behaviour`,
  :mod:`.pythonfmu_resources`; :mod:`.fmutool`: fmu-manipulation-toolbox's checker;
- :mod:`.crosscheck`: the FMI cross-check artefacts;
- :mod:`.build`: ``build_plant_fmu``, ``build_controller_fmu``, ``build_all`` for a backend;
- :mod:`.platforms`: the native platforms and where a binary sits in an FMU.

Names are imported on first use (PEP 562), so the master can read :mod:`.platforms` without the builder.
"""
from __future__ import annotations

from .._lazy import lazy_exports
from ..errors import FmuBuildError  # the builder's exception (a leaf module)

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("BACKENDS", "NATIVE_SUBDIR", "build_all", "build_controller_fmu", "build_fmu",
                     "build_plant_fmu"), "build"),
    **dict.fromkeys(("content_guid", "write_zip"), "bundling"),
    **dict.fromkeys(("DEFAULT_EXPERIMENT", "PLANT_MODEL_NAME", "Interface", "Unit", "Variable",
                     "controller_interface", "controller_model_name", "plant_interface"), "interface"),
    "model_description_xml": "model_description",
    "fmutool_check": "fmutool",
    "validate_fmu": "validate",
}
__all__ = sorted([*_EXPORTS, "FmuBuildError"])

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
