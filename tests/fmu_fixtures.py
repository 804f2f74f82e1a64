"""Fixtures of the FMU tests: the plant and the three paper controllers built once per session (pythonfmu, and
native), the two certified controllers of ``run`` (both backends), the pythonfmu paper ones extracted once, and a factory of instantiated FMUs freed after each test. Test modules
load them with ``pytest_plugins = ("fmu_fixtures",)``; the ``designs`` fixture comes from tests/conftest.py.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest
from fmpy import extract

from fmu_helpers import Fmu
from ipoc_cosim.fmu.build import build_all, native_unavailable
from ipoc_cosim.paper import PAPER


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory, designs) -> dict[str, Path]:
    """Plant + the three paper controllers, built once into a session temp dir: key -> .fmu path."""
    return build_all(tmp_path_factory.mktemp("fmus"), designs, x0=PAPER.x0)


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory, designs) -> dict[str, Path]:
    """The same four FMUs with the native C backend (every platform buildable here), built once per session,
    validated, with their cross-check files beside them (as ``build`` writes them): key -> .fmu path (in
    ``native/``). Read them; copy what a test changes into its ``tmp_path``. Skipped without a C compiler."""
    why = native_unavailable()
    if why is not None:
        pytest.skip(f"native FMUs cannot be built here: {why}")
    return build_all(tmp_path_factory.mktemp("native"), designs, backend="native", x0=PAPER.x0, whose="paper's")


@pytest.fixture(scope="session")
def certified_fmus(tmp_path_factory, run_designs) -> dict[str, Path]:
    """The plant and the "certified" and "fuzzy" controllers of ``run`` (tests/conftest.py's ``run_designs``),
    built once per session on both backends (pythonfmu alone without a C compiler), with their cross-check
    files: key -> .fmu path (native ones keyed ``native/<key>``). Read them; copy what a test changes."""
    backend = "both" if native_unavailable() is None else "pythonfmu"
    chosen = {name: run_designs[name] for name in ("certified", "fuzzy")}
    return build_all(tmp_path_factory.mktemp("certified"), chosen, backend=backend, x0=PAPER.x0, whose="paper's")


@pytest.fixture(scope="session")
def unzipped(built_fmus, tmp_path_factory) -> dict[str, Path]:
    """Each built FMU extracted once: key -> directory."""
    root = tmp_path_factory.mktemp("unzipped")
    return {k: Path(extract(str(p), unzipdir=str(root / k))) for k, p in built_fmus.items()}


def fmu_opener(fmus: dict[str, Path], unzipped: dict[str, Path], prefix: str = "") -> Iterator:
    """Factory of instantiated :class:`Fmu` (``_open(key, instance_name)``) over built and extracted FMUs;
    every one opened is freed when the generator is closed (the body of an ``open_*`` fixture)."""
    opened: list[Fmu] = []

    def _open(key: str, name: str | None = None) -> Fmu:
        f = Fmu(fmus[key], unzipped[key], name or f"{prefix}{key}{len(opened)}")
        opened.append(f)
        return f

    yield _open
    for f in opened:
        f.free()


@pytest.fixture
def open_fmu(built_fmus, unzipped) -> Iterator:
    """Factory: open_fmu(key, instance_name) -> instantiated :class:`Fmu`; all are freed after the test."""
    yield from fmu_opener(built_fmus, unzipped)
