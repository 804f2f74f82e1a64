"""Helpers of the FMU tests: a small fmpy wrapper that captures log messages, and error expectations.

The fixtures (FMUs built once per session) are in :mod:`fmu_fixtures`.
"""
from __future__ import annotations

import math
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

CONTROLLERS = ("theorem1", "theorem2", "lqr")
ALL_FMUS = ("plant",) + CONTROLLERS
STATES = ("x_d", "dx_d", "phi", "dphi")


@dataclass
class Fmu:
    """An fmpy FMU2Slave with name-based access and every log message kept in ``logs`` as (status, text)."""

    fmu_path: Path
    unzip_dir: Path
    instance_name: str = "inst"
    logs: list[tuple[int, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.md = read_model_description(str(self.fmu_path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.unzip_dir),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=self.instance_name)
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        addLoggerProxy(byref(self._callbacks))
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.freed = False

    def _log(self, env, instance, status, category, message) -> None:
        self.logs.append((int(status), message.decode("utf-8", "replace") if message else ""))

    def log_text(self) -> str:
        return "\n".join(m for _, m in self.logs)

    def vr(self, names: Sequence[str]) -> list[int]:
        return [self.vars[n].valueReference for n in names]

    def init(self, **params: float) -> "Fmu":
        """setupExperiment, enter initialization, set Real parameters by name, exit initialization."""
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        if params:
            self.set(**params)
        self.slave.exitInitializationMode()
        return self

    def set(self, **values: float) -> None:
        names = list(values)
        self.slave.setReal(self.vr(names), [float(values[n]) for n in names])

    def get(self, *names: str) -> list[float]:
        return self.slave.getReal(self.vr(names))

    def free(self) -> None:
        if not self.freed:
            try:
                self.slave.terminate()
            except FMICallException:  # an instance in error refuses terminate: free it all the same
                pass
            self.slave.freeInstance()
            self.freed = True


def expect_error(call, *args) -> FMICallException:
    """Run an fmpy call that must fail with an FMI error status (fmi2Error or fmi2Fatal); return the exception."""
    with pytest.raises(FMICallException) as info:
        call(*args)
    if info.value.status not in (3, 4):
        pytest.fail(f"expected fmi2Error/fmi2Fatal, got status {info.value.status}")
    return info.value


def finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)
