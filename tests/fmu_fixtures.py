"""Fixtures of the FMU tests: the plant and the three paper controllers built once per session, extracted once,
and a factory of instantiated FMUs freed after each test. Test modules load them with
``pytest_plugins = ("fmu_fixtures",)``; the ``designs`` fixture comes from tests/conftest.py.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest
from fmpy import extract

from fmu_helpers import Fmu
from ipoc_cosim.fmu.build import build_all


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory, designs) -> dict[str, Path]:
    """Plant + the three paper controllers, built once into a session temp dir: key -> .fmu path."""
    return build_all(tmp_path_factory.mktemp("fmus"), designs)


@pytest.fixture(scope="session")
def unzipped(built_fmus, tmp_path_factory) -> dict[str, Path]:
    """Each built FMU extracted once: key -> directory."""
    root = tmp_path_factory.mktemp("unzipped")
    return {k: Path(extract(str(p), unzipdir=str(root / k))) for k, p in built_fmus.items()}


@pytest.fixture
def open_fmu(built_fmus, unzipped) -> Iterator:
    """Factory: open_fmu(key, instance_name) -> instantiated :class:`Fmu`; all are freed after the test."""
    opened: list[Fmu] = []

    def _open(key: str, name: str | None = None) -> Fmu:
        f = Fmu(built_fmus[key], unzipped[key], name or f"{key}{len(opened)}")
        opened.append(f)
        return f

    yield _open
    for f in opened:
        f.free()
