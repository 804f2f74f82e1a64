"""Closed loop through the FMUs and the master vs the references; the `run` job end to end."""
import json

import numpy as np
import pytest

from ipoc_cosim import reference as R
from ipoc_cosim.cosim import Master, simulate
from ipoc_cosim.closed_loop import closed_loop_system, trajectory_columns, x0_parameters
from ipoc_cosim.experiment import run_paper
from ipoc_cosim.paper import PAPER
from ipoc_cosim.params import STATE_NAMES

pytestmark = pytest.mark.slow  # builds the paper FMUs, 20 s co-simulations

pytest_plugins = ("fmu_fixtures",)  # built_fmus


def _states(cols):
    return np.column_stack([cols[n] for n in STATE_NAMES])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fmus_match_sampled_reference_over_20s(built_fmus, designs, algorithm):
    d = designs["theorem2"]
    system = closed_loop_system(built_fmus["plant"], built_fmus["theorem2"], x0_parameters(PAPER.x0))
    res = simulate(system, stop_time=20.0, step=1e-3, algorithm=algorithm, progress=False)
    assert res.status == "completed" and res.steps == 20_000
    cols = trajectory_columns(res.data)
    # independent integrator (solve_ivp per step) with the same hold semantics: tolerance 1e-8
    ref = R.sampled(PAPER.params, d, PAPER.x0, 20.0, 1e-3, semantics=algorithm, integrator="solve_ivp")
    assert np.max(np.abs(_states(cols) - ref.x)) <= 1e-8
    assert np.max(np.abs(cols["u"] - ref.u)) <= 1e-6
    # same RK4 sub-steps as the plant FMU: agreement to rounding
    rk = R.sampled(PAPER.params, d, PAPER.x0, 20.0, 1e-3, semantics=algorithm)
    assert np.max(np.abs(_states(cols) - rk.x)) <= 1e-12


def test_error_vs_continuous_shrinks_linearly_with_step(built_fmus, designs):
    d = designs["theorem2"]
    cont = R.continuous(PAPER.params, d, PAPER.x0, 2.0, dt_out=1e-3)
    system = closed_loop_system(built_fmus["plant"], built_fmus["theorem2"], x0_parameters(PAPER.x0))
    errs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        with Master(system, step=h) as master:
            cols = trajectory_columns(master.run(2.0, progress=False).data)
        k = round(1e-3 / h)
        errs.append(np.max(np.abs(cols["phi"][::k] - cont.x[:, 2])))
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    assert 1.7 < r1 < 2.3 and 1.7 < r2 < 2.3, errs


def test_run_writes_every_file(tmp_path, designs):
    # the API's own run of given designs; the native part is test_backends.py's (the session's real run)
    s = run_paper(tmp_path, stop_time=4.0, designs=designs, progress=False, native=False)
    for name in ("theorem1.csv", "theorem2.csv", "lqr.csv", "summary.json", "fig2_cart_position.png",
                 "fig3_cart_velocity.png", "fig4_pendulum_angle.png", "fig5_angular_velocity.png",
                 "fig6_control_signal.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["designs"]["theorem2"]["metrics"]["peak_xd"] < on_disk["designs"]["theorem1"]["metrics"]["peak_xd"]
    for d in on_disk["designs"].values():
        assert d["max_deviation_from_reference"]["sampled_rk4"]["states"] <= 1e-12
        assert d["max_deviation_from_reference"]["sampled_solve_ivp"]["states"] <= 1e-8
    assert s["designs"].keys() == on_disk["designs"].keys() == designs.keys()
    assert on_disk["native"] == {"status": "skipped", "reason": "not asked for (native=False)"}
    header = (tmp_path / "theorem2.csv").read_text().splitlines()[0]
    assert header.startswith('"time","') and '"plant.phi"' in header and '"controller.u"' in header
