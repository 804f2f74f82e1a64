"""The FMI 3.0 options' input checks (no FMU is built): build --fmi, run --fmi, simulate --load-state, the
FMI 3.0 arrays derived from the interface table's names."""
from __future__ import annotations

import json

import pytest

from ipoc_cosim.errors import InputError, SystemSpecError
from ipoc_cosim.cosim.state_file import FORMAT, read_states, write_states
from ipoc_cosim.fmu.build import build_all, fmi_versions
from ipoc_cosim.fmu.interface import K_NAMES, Q_NAMES, controller_interface_from_values
from ipoc_cosim.fmu.model_description3 import array_groups, fmi3_sizes
from ipoc_cosim.paper import PAPER
from test_cli_errors import bad


def test_fmi_versions():
    assert fmi_versions("2") == (2,) and fmi_versions(3) == (3,) and fmi_versions("both") == (2, 3)
    with pytest.raises(InputError, match="one of 2, 3, both"):
        fmi_versions("4")


def test_pythonfmu_is_fmi2_only(capsys, tmp_path):
    assert "pythonfmu backend writes FMI 2.0 FMUs only" in bad(capsys, "build", "--fmi", "3", "--out",
                                                                 str(tmp_path / "b"))
    with pytest.raises(InputError, match="FMI 2.0 FMUs only"):
        build_all(tmp_path / "c", {}, fmi="both", x0=PAPER.x0)  # refused before the designs are looked at
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


def test_load_state_file_checks(tmp_path):
    path = tmp_path / "s.json"
    write_states(path, 0.5, {"plant": ("{g}", "3.0", b"\x00\x01")})
    saved = read_states(path)
    assert saved.time == 0.5 and saved.check(["plant"], ["{g}"], "f") == [b"\x00\x01"]
    with pytest.raises(SystemSpecError, match="another build"):
        saved.check(["plant"], ["{h}"], "f")
    with pytest.raises(SystemSpecError, match="no state of instance 'controller'"):
        saved.check(["controller"], ["{g}"], "f")
    path.write_text(json.dumps({"format": FORMAT + "x", "time": 0, "instances": {}}))
    with pytest.raises(SystemSpecError, match="not a state file"):
        read_states(path)
    with pytest.raises(SystemSpecError, match="no such file"):
        read_states(tmp_path / "none.json")


def test_arrays_follow_the_table():
    iface = controller_interface_from_values(
        "PdcX", "a controller", K=[[float(r + c) for c in range(4)] for r in range(16)],
        bounds=[[-1.0, 1.0]] * 4, Q=[[float(i == j) for j in range(4)] for i in range(4)], m0=1.5, m1=0.3,
        phi_max=1.0, dphi_max=6.0, metadata={})
    groups = {g.name: g for g in array_groups(iface)}
    assert groups["K"].dims == (16, 4) and [m.name for m in groups["K"].members] == list(K_NAMES)
    assert groups["Q"].dims == (4, 4) and [m.name for m in groups["Q"].members] == list(Q_NAMES)
    assert groups["s_min"].dims == (4,) and groups["K"].vr == iface.vr("K[1,1]")
    sizes = fmi3_sizes(iface)
    assert sizes[iface.vr("K[1,1]")] == 64 and sizes[iface.vr("K[1,2]")] == 0 and sizes[iface.vr("u")] == 1
    assert sum(sizes) == len(iface.variables)
