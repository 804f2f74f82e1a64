"""Reproducible builds: the same design gives the same FMU bytes (content GUID, fixed zip timestamps and modes,
no build date), whatever the folder or the time of the build; a different start value gives another GUID."""
from __future__ import annotations

import zipfile

import pytest
from fmpy import read_model_description

from ipoc_cosim.fmu.build import build_controller_fmu, build_plant_fmu
from ipoc_cosim.fmu.bundling import ZIP_DATE_TIME
from ipoc_cosim.paper import PAPER

PAPER_PLANT = {"params": PAPER.params, "x0": PAPER.x0}

pytestmark = pytest.mark.slow


def test_two_builds_are_byte_identical(tmp_path, designs):
    first = [build_plant_fmu(tmp_path / "a", params=PAPER.params, x0=PAPER.x0),
             build_controller_fmu(designs["theorem2"], tmp_path / "a")]
    second = [build_plant_fmu(tmp_path / "b" / "deeper", params=PAPER.params, x0=PAPER.x0),
              build_controller_fmu(designs["theorem2"], tmp_path / "b" / "deeper")]
    for p, q in zip(first, second):
        assert p.name == q.name and p.read_bytes() == q.read_bytes()
        with zipfile.ZipFile(p) as zf:
            assert all(i.date_time == ZIP_DATE_TIME for i in zf.infolist())
            assert b"generationDateAndTime" not in zf.read("modelDescription.xml")
            names = zf.namelist()
            assert names == sorted(names)


def test_guid_follows_the_content(tmp_path):
    a = read_model_description(str(build_plant_fmu(tmp_path / "a", h_max=1e-3, **PAPER_PLANT))).guid
    b = read_model_description(str(build_plant_fmu(tmp_path / "b", h_max=5e-4, **PAPER_PLANT))).guid
    c = read_model_description(str(build_plant_fmu(tmp_path / "c", h_max=1e-3, **PAPER_PLANT))).guid
    assert a == c and a != b
