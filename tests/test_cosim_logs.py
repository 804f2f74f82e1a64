"""FMU log messages in the co-simulation master: each instance's messages land in its own log, an instance's
log holds its current run only, and a CosimError carries the failing FMU's own reason (not pythonfmu's generic
"Fatal py exception encountered: … unknown error" it logs after it).

On the plant FMU and the Theorem 2 controller built once per session (fmu_fixtures), the way a sweep uses them:
one Master reused for many runs, where a run that the plant stops is followed by one that the controller stops.
"""
from __future__ import annotations

import math

import pytest

from ipoc_cosim.closed_loop import closed_loop_system
from ipoc_cosim.cosim import CosimError, Master

pytestmark = pytest.mark.slow  # builds the paper FMUs

pytest_plugins = ("fmu_fixtures",)  # built_fmus

GENERIC = "Fatal py exception encountered"


@pytest.fixture
def master(built_fmus):
    with Master(closed_loop_system(built_fmus["plant"], built_fmus["theorem2"]), step=1e-3) as m:
        yield m


def run_failing(master: Master, parameters: dict) -> CosimError:
    with pytest.raises(CosimError) as info:
        master.run(0.05, parameters=parameters, progress=False)
    return info.value


def errors(lines: list[str]) -> list[str]:
    return [line for line in lines if line.startswith(("[ERROR]", "[FATAL]"))]


def test_controller_failure_names_its_own_reason_and_stays_in_its_log(master):
    """An exploded state (x_d = 1e306): V = x^T Q x overflows in the controller at t = 0."""
    err = run_failing(master, {"plant": {"x_d0": 1e306}})
    assert err.instance == "controller" and err.status == "fmi2GetReal returned fmi2Fatal"
    assert str(err).startswith("controller failed at t=0 s: fmi2GetReal returned fmi2Fatal — [ERROR] ")
    assert "PdcTheorem2: V is not finite at x = (1e+306" in str(err)
    assert "unknown error" not in str(err) and "\n" not in str(err)
    assert any("PdcTheorem2: V is not finite" in line for line in err.fmu_log)
    assert err.fmu_log == master.fmu_log("controller")
    assert errors(master.fmu_log("plant")) == []


def test_a_failed_run_leaves_no_message_for_the_next_one(master):
    """Sweep order: the plant stops run 1; the controller stops run 2; run 3 completes. The plant's error of
    run 1 is neither in its log during run 2 nor taken for the controller's; each log holds its own run."""
    first = run_failing(master, {"plant": {"x_d0": math.inf}})
    assert first.instance == "plant"
    assert "IpocPlant: parameter x_d0 must be finite, got inf" in str(first)
    assert [line for line in errors(master.fmu_log("plant")) if GENERIC not in line] == [
        "[ERROR] logStatusError: IpocPlant: parameter x_d0 must be finite, got inf"]
    assert errors(master.fmu_log("controller")) == []

    second = run_failing(master, {"controller": {"K[1,1]": math.nan}})
    assert second.instance == "controller"
    assert "PdcTheorem2: parameter K[1,1] must be finite, got nan" in str(second)
    assert errors(master.fmu_log("plant")) == []  # the plant was re-instantiated: its old error is gone
    assert all("IpocPlant" not in line for line in second.fmu_log)
    assert any("K[1,1] must be finite" in line for line in errors(master.fmu_log("controller")))

    result = master.run(0.05, progress=False)
    assert result.status == "completed"
    assert errors(master.fmu_log("plant")) == [] and errors(master.fmu_log("controller")) == []


def test_two_masters_in_one_process_keep_their_messages_apart(built_fmus, master):
    """A failure in one Master's controller shows in no log of another Master's instances."""
    with Master(closed_loop_system(built_fmus["plant"], built_fmus["theorem2"]), step=1e-3) as other:
        err = run_failing(other, {"controller": {"phi_max": 3.0}})
        assert err.instance == "controller" and "phi_max must be in (0, pi/2)" in str(err)
        assert master.run(0.05, progress=False).status == "completed"
        for m in (master, other):
            assert errors(m.fmu_log("plant")) == []
        assert errors(master.fmu_log("controller")) == []
        assert any("phi_max must be in" in line for line in other.fmu_log("controller"))
