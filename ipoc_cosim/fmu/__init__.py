"""ipoc_cosim's FMUs: one declared interface per FMU, and the builder, split by job.

- :mod:`.interface`: the variable tables (plant, controllers), read by everything below;
- :mod:`.model_description`: modelDescription.xml from an interface;
- :mod:`.bundling`: reproducible archives, content GUIDs, the shipped ``fmu_src/`` files, the kernels;
- :mod:`.pythonfmu`: the pythonfmu backend; :mod:`.native`: the C backend (imported only when used);
- :mod:`.validate`: the checks of a built FMU (fmpy's validator, the archive, the GUID), with
  :mod:`.interface_check`, :mod:`.validate3`, :mod:`.design_claims`, :mod:`.behaviour`,
  :mod:`.pythonfmu_resources`; :mod:`.fmutool`: fmu-manipulation-toolbox's checker;
- :mod:`.crosscheck`: the FMI cross-check artefacts;
- :mod:`.build`: ``build_plant_fmu``, ``build_controller_fmu``, ``build_all`` for a backend.
"""
from .build import BACKENDS, NATIVE_SUBDIR, build_all, build_controller_fmu, build_fmu, build_plant_fmu
from .bundling import content_guid, write_zip
from .errors import FmuBuildError
from .interface import (DEFAULT_EXPERIMENT, PLANT_MODEL_NAME, Interface, Unit, Variable, controller_interface,
                        controller_model_name, plant_interface)
from .model_description import model_description_xml
from .fmutool import fmutool_check
from .validate import validate_fmu

__all__ = [
    "BACKENDS", "NATIVE_SUBDIR", "DEFAULT_EXPERIMENT", "PLANT_MODEL_NAME", "FmuBuildError", "Interface", "Unit",
    "Variable", "build_all", "build_controller_fmu", "build_fmu", "build_plant_fmu", "content_guid",
    "controller_interface", "controller_model_name", "fmutool_check", "model_description_xml", "plant_interface",
    "validate_fmu", "write_zip",
]
