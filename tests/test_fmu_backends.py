"""build_all's backend dispatch: "native" and "both" call ipoc_cosim.fmu.native.build_native_fmu(interface,
dest_dir) per FMU, into dest_dir/native/, and validate what it returns against the interface. A stand-in
native module (it builds with the pythonfmu backend) checks the dispatch and the layout; the real C backend
has its own tests."""
from __future__ import annotations

import sys
import types
import zipfile

import pytest

from ipoc_cosim.design import Design
from ipoc_cosim.fmu.build import build_all
from ipoc_cosim.errors import FmuBuildError
from ipoc_cosim.fmu.interface import Interface
from ipoc_cosim.fmu.pythonfmu_backend import build_pythonfmu_fmu
from ipoc_cosim.paper import PAPER


def _stand_in(calls: list) -> types.ModuleType:
    module = types.ModuleType("ipoc_cosim.fmu.native")

    def build_native_fmu(interface, dest_dir, *, default_experiment=(0.0, 20.0, 1e-3), platforms=None, fmi=2,
                         figure=None):
        assert isinstance(interface, Interface)
        assert platforms is None and fmi == 2  # build_all passes its own defaults through
        calls.append((interface.model_name, dest_dir))
        return build_pythonfmu_fmu(interface, dest_dir, default_experiment=default_experiment)

    module.build_native_fmu = build_native_fmu
    return module


def test_unavailable_native_backend_fails_before_building(tmp_path, monkeypatch, designs):
    monkeypatch.setitem(sys.modules, "ipoc_cosim.fmu.native", None)  # import fails
    with pytest.raises(FmuBuildError, match="native FMU backend is not available"):
        build_all(tmp_path, {"lqr": designs["lqr"]}, backend="both", x0=PAPER.x0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_both_backends_layout(tmp_path, monkeypatch, designs):
    calls: list = []
    monkeypatch.setitem(sys.modules, "ipoc_cosim.fmu.native", _stand_in(calls))
    out = build_all(tmp_path, {"lqr": designs["lqr"]}, backend="both", x0=PAPER.x0)
    assert out == {"plant": tmp_path / "IpocPlant.fmu", "lqr": tmp_path / "PdcLqr.fmu",
                   "native/plant": tmp_path / "native" / "IpocPlant.fmu",
                   "native/lqr": tmp_path / "native" / "PdcLqr.fmu"}
    assert calls == [("IpocPlant", tmp_path / "native"), ("PdcLqr", tmp_path / "native")]
    for folder in (tmp_path, tmp_path / "native"):
        names = {p.name for p in folder.iterdir() if p.is_file()}
        assert {"IpocPlant.fmu", "PdcLqr.fmu", "PdcLqr.json", "IpocPlant_ref.csv", "IpocPlant_in.csv",
                "PdcLqr_ref.csv", "PdcLqr_ref.opt"} <= names
        assert Design.load(folder / "PdcLqr.json").theorem == "lqr"
    native = build_all(tmp_path / "n", {"lqr": designs["lqr"]}, backend="native", crosscheck=False, x0=PAPER.x0)
    assert native == {"plant": tmp_path / "n" / "native" / "IpocPlant.fmu",
                      "lqr": tmp_path / "n" / "native" / "PdcLqr.fmu"}
    assert native["lqr"].read_bytes() == out["lqr"].read_bytes()  # the stand-in is the pythonfmu backend


@pytest.mark.slow
def test_native_output_is_validated(tmp_path, monkeypatch, designs):
    """What the native backend returns is checked against the interface: an FMU without the binary fails."""
    def broken(interface, dest_dir, **kw):
        path = build_pythonfmu_fmu(interface, dest_dir)
        with zipfile.ZipFile(path) as zf:
            files = {n: zf.read(n) for n in zf.namelist() if not n.startswith("binaries/linux64/")}
        with zipfile.ZipFile(path, "w") as zf:
            for n, data in files.items():
                zf.writestr(n, data)
        return path

    module = types.ModuleType("ipoc_cosim.fmu.native")
    module.build_native_fmu = broken
    monkeypatch.setitem(sys.modules, "ipoc_cosim.fmu.native", module)
    with pytest.raises(FmuBuildError, match=r"IpocPlant \(native\): the built FMU fails validation"):
        build_all(tmp_path, {"lqr": designs["lqr"]}, backend="native", x0=PAPER.x0)
