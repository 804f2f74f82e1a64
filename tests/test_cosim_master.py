"""Tests of the FMI 2.0 co-simulation master (ipoc_cosim.cosim) on toy pythonfmu FMUs.

The toy FMUs (tests/fixtures/toy_fmus) are built once per session:
  linear      dx/dt = a x + b u, exact ZOH step; outputs x, count (Integer), positive
              (Boolean), declared without direct feedthrough (dependencies="").
  linear_raw  the same, with pythonfmu's XML as built (no dependencies -> all inputs).
  gain        y = -k x, direct feedthrough (no dependencies attribute).
  fault       fails in do_step at t >= fail_time (mode 0: fmi2Discard, 1: fmi2Fatal).
"""

from __future__ import annotations

import importlib.util
import io
import json
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.cosim import (
    Connection,
    CosimError,
    CosimInterrupted,
    CosimResult,
    Instance,
    Master,
    System,
    SystemSpecError,
    read_csv,
    simulate,
)
from ipoc_cosim.cosim import master as master_module


def _load_toy_helpers():
    path = Path(__file__).resolve().parent / "fixtures" / "toy_fmus" / "__init__.py"
    spec = importlib.util.spec_from_file_location("ipoc_cosim_test_toy_fmus", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Paths of the toy FMUs, built once per test session."""
    return _load_toy_helpers().build_toy_fmus(tmp_path_factory.mktemp("toy_fmus"))


A, B, K, X0 = -0.5, 2.0, 3.0, 1.0


def closed_loop(fmus, a=A, b=B, k=K, x0=X0, **system_kw) -> System:
    """Plant (no feedthrough) + static gain controller (feedthrough) in a loop."""
    return System(
        instances=(
            Instance("plant", fmus["linear"], {"a": a, "b": b, "x0": x0}),
            Instance("ctrl", fmus["gain"], {"k": k}),
        ),
        connections=(Connection.parse("plant.x -> ctrl.x"), Connection("ctrl", "y", "plant", "u")),
        **system_kw,
    )


def reference(n: int, h: float, jacobi: bool, a=A, b=B, k=K, x0=X0) -> tuple[np.ndarray, np.ndarray]:
    """Exact discrete recurrence: x (n+1,) and the controller output logged at each t_k (n+1,)."""
    e = math.exp(a * h)
    g = (e - 1.0) / a * b
    x = np.empty(n + 1)
    y = np.empty(n + 1)
    x[0] = x0
    for j in range(n):
        y[j] = -k * x[max(j - 1, 0)] if jacobi else -k * x[j]
        x[j + 1] = e * x[j] + g * y[j]
    y[n] = -k * x[n - 1] if jacobi else -k * x[n]
    return x, y


# ----------------------------------------------------------------------------------
# algorithms


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_closed_loop_matches_exact_recurrence(fmus, algorithm):
    h, n = 0.01, 100
    result = simulate(closed_loop(fmus), stop_time=n * h, step=h, algorithm=algorithm, log_inputs=("plant.u",))
    x_ref, y_ref = reference(n, h, jacobi=algorithm == "jacobi")
    assert result.status == "completed" and result.message is None
    assert result.steps == n and len(result) == n + 1
    np.testing.assert_allclose(result["time"], np.arange(n + 1) * h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["plant.x"], x_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["ctrl.y"], y_ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result["plant.u"], result["ctrl.y"])


def test_gauss_seidel_and_jacobi_really_differ(fmus):
    kw = {"stop_time": 1.0, "step": 0.01}
    gs = simulate(closed_loop(fmus), algorithm="gauss-seidel", **kw)
    jac = simulate(closed_loop(fmus), algorithm="jacobi", **kw)
    assert np.max(np.abs(gs["plant.x"] - jac["plant.x"])) > 1e-3
    assert gs["ctrl.y"][1] == pytest.approx(-K * gs["plant.x"][1])
    assert jac["ctrl.y"][1] == pytest.approx(-K * X0)


def test_columns_and_integer_boolean_outputs_as_float(fmus):
    result = simulate(closed_loop(fmus), stop_time=0.1, step=0.01)
    assert result.columns == ("time", "plant.x", "plant.count", "plant.positive", "ctrl.y")
    assert all(result.data.dtype[name] == np.float64 for name in result.columns)
    np.testing.assert_array_equal(result["plant.count"], np.arange(11.0))
    np.testing.assert_array_equal(result["plant.positive"], np.ones(11))


def test_start_time_offset(fmus):
    result = simulate(closed_loop(fmus), start_time=2.0, stop_time=3.0, step=0.01)
    x_ref, _ = reference(100, 0.01, jacobi=False)
    np.testing.assert_allclose(result["time"], 2.0 + np.arange(101) * 0.01, atol=1e-12)
    np.testing.assert_allclose(result["plant.x"], x_ref, atol=1e-12)


def test_integer_parameter_and_string_boolean_parameters(fmus):
    system = System(
        instances=(Instance("plant", fmus["linear"], {"count0": 5}),
                   Instance("ctrl", fmus["gain"], {"enabled": False, "label": "off"})),
        connections=("plant.x -> ctrl.x", "ctrl.y -> plant.u"),
    )
    result = simulate(system, stop_time=0.05, step=0.01)
    np.testing.assert_array_equal(result["plant.count"], 5.0 + np.arange(6))
    np.testing.assert_array_equal(result["ctrl.y"], np.zeros(6))  # gain disabled


def test_two_instances_of_one_fmu(fmus):
    """plant -> g1 -> g2 -> plant: u = (-k1)(-k2) x with one extracted gain FMU."""
    system = System(
        instances=(Instance("plant", fmus["linear"], {"a": A, "b": B}),
                   Instance("g1", fmus["gain"], {"k": 1.5}), Instance("g2", fmus["gain"], {"k": -2.0})),
        connections=("plant.x -> g1.x", "g1.y -> g2.x", "g2.y -> plant.u"),
    )
    with Master(system, step=0.01) as master:
        assert len(master.unzip_dirs) == 2
        result = master.run(1.0)
    x_ref, _ = reference(100, 0.01, jacobi=False, k=3.0)
    np.testing.assert_allclose(result["plant.x"], x_ref, atol=1e-12)
    np.testing.assert_allclose(result["g2.y"], -3.0 * x_ref, atol=1e-12)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_crossed_fan_out_and_integer_boolean_connections(fmus, algorithm):
    """Two plants feed one mixer crosswise (copied inputs), the mixer feeds both plants (fan-out),
    and Integer/Boolean signals are passed on."""
    (a1, x10), (a2, x20), (c1, c2) = (-0.5, 1.0), (-1.0, -1.0), (2.0, -1.0)
    system = System(
        instances=(Instance("p1", fmus["linear"], {"a": a1, "b": 1.0, "x0": x10}),
                   Instance("p2", fmus["linear"], {"a": a2, "b": 1.0, "x0": x20, "count0": 7}),
                   Instance("mix", fmus["mix"], {"c1": c1, "c2": c2})),
        connections=("p1.x -> mix.u2", "p2.x -> mix.u1", "p2.count -> mix.n", "p1.positive -> mix.on",
                     "mix.y -> p1.u", "mix.y -> p2.u"),
    )
    h, n = 0.05, 60
    result = simulate(system, stop_time=n * h, step=h, algorithm=algorithm, log_inputs=("mix.u1", "mix.u2", "mix.n"))
    jacobi = algorithm == "jacobi"
    e1, e2 = math.exp(a1 * h), math.exp(a2 * h)
    x1, x2, y = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    x1[0], x2[0] = x10, x20
    for k in range(n + 1):
        j = max(k - 1, 0) if jacobi else k
        y[k] = c1 * x2[j] + c2 * x1[j] if x1[j] > 0 else 0.0
        if k < n:
            x1[k + 1] = e1 * x1[k] + (e1 - 1.0) / a1 * y[k]
            x2[k + 1] = e2 * x2[k] + (e2 - 1.0) / a2 * y[k]
    assert (x1 < 0).any() and (x1 > 0).any()  # the Boolean really switches
    np.testing.assert_allclose(result["p1.x"], x1, atol=1e-12)
    np.testing.assert_allclose(result["p2.x"], x2, atol=1e-12)
    np.testing.assert_allclose(result["mix.y"], y, atol=1e-12)
    lag = np.concatenate([[0], np.arange(n)]) if jacobi else np.arange(n + 1)
    np.testing.assert_array_equal(result["mix.n_out"], 7.0 + lag)
    np.testing.assert_array_equal(result["mix.on_out"], (x1[lag] > 0).astype(float))
    # a logged input holds the value set at t_k (applied over [t_k, t_k+1]) for both algorithms
    np.testing.assert_array_equal(result["mix.u1"], x2)
    np.testing.assert_array_equal(result["mix.u2"], x1)
    np.testing.assert_array_equal(result["mix.n"], result["p2.count"])


# ----------------------------------------------------------------------------------
# logging options


def test_log_every_keeps_grid_points_and_the_last(fmus):
    full = simulate(closed_loop(fmus), stop_time=1.0, step=0.01)
    sparse = simulate(closed_loop(fmus), stop_time=1.0, step=0.01, log_every=7)
    expected = list(range(0, 101, 7)) + [100]
    assert len(sparse) == len(expected)
    np.testing.assert_array_equal(sparse.data, full.data[expected])
    assert sparse.steps == 100


def test_log_inputs_connected_and_unconnected(fmus):
    open_loop = System(instances=(Instance("plant", fmus["linear"], {"a": 0.0, "b": 1.0, "x0": 0.0, "u": 0.5}),))
    result = simulate(open_loop, stop_time=1.0, step=0.1, log_inputs=["plant.u"])
    assert result.columns[-1] == "plant.u"
    np.testing.assert_array_equal(result["plant.u"], np.full(11, 0.5))
    np.testing.assert_allclose(result["plant.x"], 0.5 * np.arange(11) * 0.1, atol=1e-12)


# ----------------------------------------------------------------------------------
# files


def test_csv_header_values_and_round_trip(fmus, tmp_path):
    csv_path = tmp_path / "out" / "run.csv"
    result = simulate(closed_loop(fmus), stop_time=0.2, step=0.01, csv=csv_path, log_inputs=("plant.u",))
    lines = csv_path.read_text().splitlines()
    assert lines[0] == '"time","plant.x","plant.count","plant.positive","ctrl.y","plant.u"'
    assert len(lines) == 1 + len(result)
    assert lines[2].split(",")[1] == f"{result['plant.x'][1]:.17g}"
    matrix = np.loadtxt(csv_path, delimiter=",", skiprows=1)
    assert matrix.shape == (21, 6)
    back = read_csv(csv_path)
    assert back.dtype.names == result.data.dtype.names
    np.testing.assert_array_equal(back, result.data)


def test_npz_round_trip_with_metadata(fmus, tmp_path):
    npz_path = tmp_path / "run.npz"
    result = simulate(closed_loop(fmus), stop_time=0.2, step=0.01, algorithm="jacobi", npz=npz_path)
    back = CosimResult.from_npz(npz_path)
    np.testing.assert_array_equal(back.data, result.data)
    assert (back.status, back.message, back.algorithm, back.step, back.steps) == ("completed", None, "jacobi", 0.01, 20)
    with np.load(npz_path) as archive:
        assert archive["meta_status"].item() == "completed"
        assert archive["data"].dtype.names[0] == "time"


def test_files_are_replaced_atomically(fmus, tmp_path):
    csv_path, npz_path = tmp_path / "run.csv", tmp_path / "run.npz"
    csv_path.write_text("old content\n")
    npz_path.write_bytes(b"old")
    simulate(closed_loop(fmus), stop_time=0.05, step=0.01, csv=csv_path, npz=npz_path)
    assert csv_path.read_text().startswith('"time"')
    assert CosimResult.from_npz(npz_path).steps == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.npz"]


# ----------------------------------------------------------------------------------
# faults


def fault_system(fmus, mode: int, fail_time: float = 0.5) -> System:
    return System(
        instances=(Instance("plant", fmus["linear"]),
                   Instance("fault", fmus["fault"], {"mode": mode, "fail_time": fail_time})),
        connections=("plant.x -> fault.u",),
    )


def test_discard_stops_with_partial_result_and_files(fmus, tmp_path):
    csv_path, npz_path = tmp_path / "f.partial.csv", tmp_path / "f.partial.npz"  # where a stopped run's rows go
    with pytest.raises(CosimError) as info:
        simulate(fault_system(fmus, mode=0), stop_time=1.0, step=0.1, csv=tmp_path / "f.csv", npz=tmp_path / "f.npz")
    err = info.value
    assert err.instance == "fault"
    assert err.time == pytest.approx(0.5)
    assert str(err).startswith("fault failed at t=0.5 s: fmi2DoStep returned fmi2Discard — ")
    assert "toy fault: giving up at t=0.5" in str(err)
    assert "\n" not in str(err)
    assert any("giving up" in line for line in err.fmu_log)
    assert err.result.status == "stopped" and err.result.message == str(err)
    assert err.result.steps == 5
    times = read_csv(csv_path)["time"]
    np.testing.assert_allclose(times[times < 0.5], np.arange(5) * 0.1, atol=1e-12)  # every row before t = 0.5
    assert times.max() <= 0.5 + 1e-12
    np.testing.assert_array_equal(CosimResult.from_npz(npz_path).data, err.result.data)
    assert CosimResult.from_npz(npz_path).status == "stopped"


def test_failure_off_the_log_grid_still_logs_the_last_valid_point(fmus):
    with pytest.raises(CosimError) as info:
        simulate(fault_system(fmus, mode=0), stop_time=1.0, step=0.1, log_every=4)
    np.testing.assert_allclose(info.value.result["time"], [0.0, 0.4, 0.5], atol=1e-12)


def test_fatal_then_master_recovers_on_next_run(fmus):
    with Master(fault_system(fmus, mode=1), step=0.1) as master:
        with pytest.raises(CosimError) as info:
            master.run(1.0)
        assert "fmi2Fatal" in str(info.value) and "RuntimeError" in str(info.value)
        assert info.value.instance == "fault"
        result = master.run(1.0, parameters={"fault": {"fail_time": 5.0}})
    assert result.status == "completed" and len(result) == 11
    np.testing.assert_allclose(result["fault.y"][1:], np.arange(1, 11) * 0.1, atol=1e-12)


def test_failure_during_initialization_then_reset(fmus, tmp_path, monkeypatch):
    from ipoc_cosim.cosim import binding as fmu_module

    original = fmu_module.Slave.exit_initialization_mode

    def failing(self):
        if self.name == "ctrl":
            self.check("fmi2ExitInitializationMode", 3)
        original(self)

    csv_path = tmp_path / "init.partial.csv"
    with Master(closed_loop(fmus), step=0.01) as master:
        monkeypatch.setattr(fmu_module.Slave, "exit_initialization_mode", failing)
        with pytest.raises(CosimError, match=r"^ctrl failed at t=0 s: fmi2ExitInitializationMode returned fmi2Error"):
            master.run(0.1, csv=tmp_path / "init.csv")
        assert csv_path.read_text().splitlines() == ['"time","plant.x","plant.count","plant.positive","ctrl.y"']
        monkeypatch.setattr(fmu_module.Slave, "exit_initialization_mode", original)
        np.testing.assert_array_equal(master.run(0.1).data, simulate(closed_loop(fmus), 0.1, step=0.01).data)


def test_keyboard_interrupt_keeps_rows(fmus, tmp_path, monkeypatch):
    class InterruptingBar:
        def update(self, n):
            raise KeyboardInterrupt

        def close(self):
            pass

    monkeypatch.setattr(master_module.Progress, "choose", classmethod(lambda cls, *a, **kw: InterruptingBar()))
    csv_path = tmp_path / "i.partial.csv"  # a stopped run's rows never replace the requested file
    with pytest.raises(CosimInterrupted) as info:
        simulate(closed_loop(fmus), stop_time=3.0, step=1e-3, csv=tmp_path / "i.csv")
    assert not (tmp_path / "i.csv").exists()
    assert info.value.saved == {str(csv_path): master_module.PROGRESS_EVERY}
    assert isinstance(info.value, KeyboardInterrupt) and isinstance(info.value, CosimError)
    assert info.value.result.status == "stopped"
    assert info.value.result.steps == master_module.PROGRESS_EVERY
    assert len(read_csv(csv_path)) == master_module.PROGRESS_EVERY


# ----------------------------------------------------------------------------------
# feedthrough and algebraic loops


def test_algebraic_loop_names_the_variables(fmus):
    system = System(
        instances=(Instance("g1", fmus["gain"]), Instance("g2", fmus["gain"])),
        connections=("g1.y -> g2.x", "g2.y -> g1.x"),
    )
    with pytest.raises(ValueError, match="algebraic loop") as info:
        Master(system, step=0.1)
    assert "g1.y -> g2.x" in str(info.value) and "g2.y -> g1.x" in str(info.value)


def test_missing_dependencies_mean_all_inputs(fmus):
    """pythonfmu's XML as built gives no dependencies: the plant's x then counts as feedthrough."""
    system = System(
        instances=(Instance("plant", fmus["linear_raw"]), Instance("ctrl", fmus["gain"])),
        connections=("plant.x -> ctrl.x", "ctrl.y -> plant.u"),
    )
    with pytest.raises(SystemSpecError, match=r"algebraic loop: .*plant\.x"):
        Master(system, step=0.1)
    open_loop = System(instances=(Instance("plant", fmus["linear_raw"]), Instance("ctrl", fmus["gain"])),
                       connections=("plant.x -> ctrl.x",))
    result = simulate(open_loop, stop_time=0.1, step=0.01)
    np.testing.assert_allclose(result["ctrl.y"], -2.0 * result["plant.x"], atol=1e-12)


# ----------------------------------------------------------------------------------
# reuse, system files, bytes


def test_master_reuse_equals_fresh_runs(fmus):
    system = closed_loop(fmus)
    first, second = {"plant": {"x0": 0.3}, "ctrl": {"k": 1.0}}, {"plant": {"a": 0.2}}
    with Master(system, step=0.01, algorithm="gauss-seidel") as master:
        r1 = master.run(0.5, parameters=first)
        r2 = master.run(0.5, parameters=second)
        r3 = master.run(0.5)
    np.testing.assert_array_equal(r1.data, simulate(system, 0.5, step=0.01, parameters=first).data)
    np.testing.assert_array_equal(r2.data, simulate(system, 0.5, step=0.01, parameters=second).data)
    np.testing.assert_array_equal(r3.data, simulate(system, 0.5, step=0.01).data)
    assert r1["plant.x"][0] == 0.3 and r2["plant.x"][0] == X0


def test_close_removes_extracted_folders(fmus):
    master = Master(closed_loop(fmus), step=0.01)
    folders = master.unzip_dirs
    assert all(folder.is_dir() for folder in folders)
    master.close()
    assert not any(folder.exists() for folder in folders)
    with pytest.raises(ValueError, match="closed"):
        master.run(1.0)
    master.close()


def test_system_json_round_trip_with_relative_paths(fmus, tmp_path):
    fmu_dir, sys_dir = tmp_path / "fmus", tmp_path / "systems"
    fmu_dir.mkdir()
    for name in ("linear", "gain"):
        shutil.copy(fmus[name], fmu_dir / f"{name}.fmu")
    system = System(
        instances=(Instance("plant", fmu_dir / "linear.fmu", {"a": A, "b": B}), Instance("ctrl", fmu_dir / "gain.fmu")),
        connections=("plant.x -> ctrl.x", "ctrl.y -> plant.u"),
        step=0.01, stop_time=0.5, algorithm="jacobi",
    )
    path = system.to_json(sys_dir / "loop.json")
    spec = json.loads(path.read_text())
    assert spec["instances"][0]["fmu"] == "../fmus/linear.fmu"
    assert spec["connections"] == ["plant.x -> ctrl.x", "ctrl.y -> plant.u"]
    assert (spec["step"], spec["stop_time"], spec["algorithm"]) == (0.01, 0.5, "jacobi")
    loaded = System.from_json(path)
    assert loaded == system
    result = simulate(loaded)
    assert (result.algorithm, result.steps) == ("jacobi", 50)
    x_ref, _ = reference(50, 0.01, jacobi=True, k=2.0)
    np.testing.assert_allclose(result["plant.x"], x_ref, atol=1e-12)


def test_system_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"instances": [{"name": "p", "fmu": "p.fmu"}], "stepsize": 1}))
    with pytest.raises(ValueError, match="unknown system key.*stepsize"):
        System.from_json(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        System.from_json(bad)
    with pytest.raises(ValueError, match="does not exist"):
        System.from_json(tmp_path / "missing.json")


def test_fmu_given_as_bytes(fmus):
    as_bytes = System(
        instances=(Instance("plant", fmus["linear"].read_bytes(), {"a": A, "b": B}),
                   Instance("ctrl", fmus["gain"].read_bytes(), {"k": K})),
        connections=("plant.x -> ctrl.x", "ctrl.y -> plant.u"),
    )
    np.testing.assert_array_equal(simulate(as_bytes, 0.3, step=0.01).data,
                                  simulate(closed_loop(fmus), 0.3, step=0.01).data)
    with pytest.raises(ValueError, match="bytes cannot be written"):
        as_bytes.to_json("never.json")


def test_progress_bar_on(fmus, capsys):
    result = simulate(closed_loop(fmus), stop_time=2.5, step=1e-3, progress=True, log_every=100)
    assert result.steps == 2500


# ----------------------------------------------------------------------------------
# validation


def test_connection_parse_and_format():
    conn = Connection.parse("  plant.body.x ->ctrl.in.x ")
    assert (conn.source_instance, conn.source_variable) == ("plant", "body.x")
    assert (conn.target_instance, conn.target_variable) == ("ctrl", "in.x")
    assert str(conn) == "plant.body.x -> ctrl.in.x" and Connection.parse(str(conn)) == conn
    for text in ("plant.x ctrl.u", "plant -> ctrl.u", "plant.x -> -> ctrl.u", "pl ant.x -> ctrl.u"):
        with pytest.raises(ValueError, match="invalid connection"):
            Connection.parse(text)


def test_system_structure_errors(fmus):
    plant, ctrl = Instance("plant", fmus["linear"]), Instance("ctrl", fmus["gain"])
    with pytest.raises(ValueError, match="unknown instance 'nope'; instances: plant, ctrl"):
        System(instances=(plant, ctrl), connections=("nope.x -> ctrl.x",))
    with pytest.raises(ValueError, match="input ctrl.x is fed twice"):
        System(instances=(plant, Instance("p2", fmus["linear"]), ctrl),
               connections=("plant.x -> ctrl.x", "p2.x -> ctrl.x"))
    with pytest.raises(ValueError, match="duplicate instance name 'plant'"):
        System(instances=(plant, plant))
    with pytest.raises(ValueError, match="invalid instance name"):
        Instance("a.b", fmus["linear"])
    with pytest.raises(ValueError, match="at least one instance"):
        System(instances=())
    with pytest.raises(ValueError, match="unknown algorithm"):
        System(instances=(plant,), algorithm="newton")


@pytest.mark.parametrize(
    "connection, message",
    [
        ("plant.nope -> ctrl.x", "plant has no variable 'nope'; outputs: x, count, positive"),
        ("plant.x -> ctrl.nope", "ctrl has no variable 'nope'; inputs: x"),
        ("plant.x -> ctrl.y", "ctrl.y is an output, not an input; inputs: x"),
        ("plant.u -> ctrl.x", "plant.u is an input, not an output; outputs: x, count, positive"),
        ("plant.a -> ctrl.x", "plant.a is a parameter, not an output"),
        ("plant.positive -> ctrl.x", "type mismatch, plant.positive is Boolean but ctrl.x is Real"),
    ],
)
def test_connection_errors_name_the_problem(fmus, connection, message):
    system = System(instances=(Instance("plant", fmus["linear"]), Instance("ctrl", fmus["gain"])),
                    connections=(connection,))
    with pytest.raises(ValueError) as info:
        Master(system, step=0.1)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_parameter_errors(fmus):
    with pytest.raises(ValueError, match=r"plant: unknown parameter 'nope'; settable: a, b, x0, count0, u"):
        Master(System(instances=(Instance("plant", fmus["linear"], {"nope": 1.0}),)), step=0.1)
    with Master(closed_loop(fmus), step=0.1) as master:
        with pytest.raises(ValueError, match="ctrl: unknown parameter 'gain'"):
            master.run(1.0, parameters={"ctrl": {"gain": 1.0}})
        with pytest.raises(ValueError, match="unknown instance 'ctl'; instances: plant, ctrl"):
            master.run(1.0, parameters={"ctl": {"k": 1.0}})
        with pytest.raises(ValueError, match="plant.count0 is Integer; cannot set it to 1.5"):
            master.run(1.0, parameters={"plant": {"count0": 1.5}})
        with pytest.raises(ValueError, match="plant: input 'u' is connected and cannot be set"):
            master.run(1.0, parameters={"plant": {"u": 1.0}})
        with pytest.raises(ValueError, match=r"plant: 'x' is an output \(continuous\) and cannot be set"):
            master.run(1.0, parameters={"plant": {"x": 1.0}})
        assert master.run(1.0, parameters={"plant": {"x0": 2}}).status == "completed"


def test_time_and_option_errors(fmus):
    system = closed_loop(fmus)
    with pytest.raises(ValueError, match="step must be a finite number > 0"):
        Master(system, step=0.0)
    with pytest.raises(ValueError, match="step must be a finite number > 0"):
        Master(system, step=-1e-3)
    with pytest.raises(ValueError, match="no communication step"):
        Master(system)
    with pytest.raises(ValueError, match="unknown algorithm 'gs'; allowed: gauss-seidel, jacobi"):
        Master(system, step=0.1, algorithm="gs")
    with Master(system, step=0.3) as master:
        with pytest.raises(ValueError, match="step 0.3 s does not divide the horizon"):
            master.run(1.0)
        with pytest.raises(ValueError, match="must be greater than start_time"):
            master.run(0.0)
        with pytest.raises(ValueError, match="no stop_time"):
            master.run()
        with pytest.raises(ValueError, match="log_every must be an integer >= 1"):
            master.run(0.9, log_every=0)
        with pytest.raises(ValueError, match="plant.x is an output, not an input"):
            master.run(0.9, log_inputs=("plant.x",))
        with pytest.raises(ValueError, match="not 'instance.input'"):
            master.run(0.9, log_inputs=("u",))
        assert master.run(0.9).steps == 3  # 0.9 / 0.3 within the 1e-9 tolerance


def _rezip(source: Path, target: Path, edit) -> Path:
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    edit(entries)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    target.write_bytes(buffer.getvalue())
    return target


def test_fmu_file_errors(fmus, tmp_path):
    def master_for(fmu):
        return Master(System(instances=(Instance("p", fmu),)), step=0.1)

    with pytest.raises(ValueError, match="does not exist"):
        master_for(tmp_path / "missing.fmu")
    (tmp_path / "text.fmu").write_text("not a zip")
    with pytest.raises(ValueError, match="is not an FMU: not a zip archive"):
        master_for(tmp_path / "text.fmu")
    with pytest.raises(ValueError, match="is not an FMU: not a zip archive"):
        master_for(b"garbage bytes")
    no_md = _rezip(fmus["gain"], tmp_path / "nomd.fmu", lambda e: e.pop("modelDescription.xml"))
    with pytest.raises(ValueError, match="no modelDescription.xml"):
        master_for(no_md)

    def to_model_exchange(entries):
        xml = entries["modelDescription.xml"].decode()
        start = xml.index("<CoSimulation")
        end = xml.index("/>", start) + 2
        entries["modelDescription.xml"] = (xml[:start] + '<ModelExchange modelIdentifier="CosimToyGain"/>'
                                           + xml[end:]).encode()

    me_only = _rezip(fmus["gain"], tmp_path / "me.fmu", to_model_exchange)
    with pytest.raises(ValueError, match="no CoSimulation interface"):
        master_for(me_only)
