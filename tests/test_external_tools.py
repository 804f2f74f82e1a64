"""Two external FMI tools run the native FMUs (the plant and the Theorem 2 controller), as shipped and as rebuilt
from their sources by fmi-bd2cmake + cmake and re-zipped: Reference-FMUs' ``fmusim`` (Co-Simulation; Model
Exchange with its Euler and CVODE solvers) and the FMU Compliance Checker ``fmuCheck`` (XML, CS and ME).

Neither tool is on PyPI or in Debian: build them yourself (docs/native-fmus.md, "Checked with fmusim and the
Compliance Checker") and name the executables in IPOC_COSIM_FMUSIM / IPOC_COSIM_FMUCHECK; without them these
tests skip saying so (before building anything). A test fails when the tool exits non-zero, reports a warning or
an error (from the FMU or of its own), or its numbers differ. Each FMU runs alone, on the inputs our master logged
in the closed loop (paper x0, Theorem 2, h = 1 ms, 3 s): the plant on u, the controller on the states.

- Co-Simulation: the tool's result must equal fmpy stepping the same FMU on the tool's own communication points
  (fmusim: k h, whose steps are an ulp off h now and then; fmuCheck: t += h), recording as the tools do (after
  each step, so the controller's feedthrough u lags one row), to |difference| <= 1e-12 (1 + |value|) at every
  point; and that fmpy run with h = 1 ms gives the master's closed loop bit for bit.
- Model Exchange: the tool's result must equal fmpy's ``simulate_fmu`` on the same inputs with the same solver:
  forward Euler, h = 1 ms (fmusim and fmuCheck), <= 1e-9 (1 + |value|); fmusim's CVODE (Debian's SUNDIALS)
  against fmpy's CVode (its own build), both relative tolerance 1e-6, <= 1e-4 (1 + |value|): two CVODE builds may
  choose other steps, and the plant runs open loop here (u as logged, the states its own), unstable, growing any
  difference. (Here they agree to 5e-16: the tests print the largest difference.)

The FMI 3.0 FMUs (build --fmi 3, as shipped) go through fmusim the same way, CS and ME (Euler, CVODE), against
fmpy's FMU3Slave and ``simulate_fmu`` on the same inputs (the FMI 2.0 loop's: the FMI 3.0 FMUs give it bit for bit,
test_native_fmi3.py). The Compliance Checker reads FMI 1.0 and 2.0 only (FMI Library 2.0.3), so it checks no
FMI 3.0 FMU; fmi-bd2cmake writes FMI 2.0 build descriptions' CMake only, so FMI 3.0 FMUs are not rebuilt here.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fmu_helpers import Fmu
from fmu_rebuild import rebuild_from_sources, zip_fmu
from ipoc_cosim.closed_loop import closed_loop_system
from ipoc_cosim.cosim import simulate
from ipoc_cosim.fmu.build import build_all
from ipoc_cosim.fmu.interface import STATE_NAMES
from ipoc_cosim.paper import PAPER

pytestmark = pytest.mark.slow        # builds and rebuilds FMUs; each tool run itself takes well under a second
pytest_plugins = ("fmu_fixtures",)   # native_fmus: the paper designs' native FMUs

H, STOP = 1e-3, 3.0
KEYS = ("plant", "theorem2")
HOW = ("shipped", "rebuilt")
CS_TOL, EULER_TOL, CVODE_TOL = 1e-12, 1e-9, 1e-4     # times (1 + |value|)
TOOLS = {"fmusim": ("IPOC_COSIM_FMUSIM", "Reference-FMUs' fmusim"),
         "fmucheck": ("IPOC_COSIM_FMUCHECK", "the FMU Compliance Checker (fmuCheck.linux64)")}


def _tool(name: str) -> str:
    var, what = TOOLS[name]
    path = os.environ.get(var)
    if not path:
        pytest.skip(f"{var} is not set: name your build of {what} in it to run this test "
                    "(docs/native-fmus.md, 'Checked with fmusim and the Compliance Checker')")
    if not (Path(path).is_file() and os.access(path, os.X_OK)):
        pytest.fail(f"{var}={path} is not an executable file")
    return path


@pytest.fixture(scope="module")
def fmusim() -> str:
    """The fmusim executable; requested first, so that without it nothing is built."""
    return _tool("fmusim")


@pytest.fixture(scope="module")
def fmucheck() -> str:
    """The fmuCheck executable; requested first, so that without it nothing is built."""
    return _tool("fmucheck")


@pytest.fixture(scope="module")
def fmus(native_fmus, tmp_path_factory) -> dict[tuple[str, str], Path]:
    """(how, key) -> .fmu: the shipped native plant and Theorem 2 controller, and the same rebuilt from sources."""
    dest = tmp_path_factory.mktemp("rebuilt")
    found = {("shipped", k): native_fmus[k] for k in KEYS}
    for k in KEYS:
        folder = rebuild_from_sources(native_fmus[k], dest / k)
        found["rebuilt", k] = zip_fmu(folder, dest / native_fmus[k].name)
    return found


@pytest.fixture(scope="module")
def fmus3(designs, tmp_path_factory) -> dict[str, Path]:
    """key -> .fmu: the native FMI 3.0 plant and Theorem 2 controller (this machine's platform)."""
    built = build_all(tmp_path_factory.mktemp("fmi3"), {"theorem2": designs["theorem2"]}, backend="native",
                      platforms="linux64", crosscheck=False, fmi=3, x0=PAPER.x0)
    return {k: built[f"fmi3/{k}"] for k in KEYS}


@pytest.fixture(scope="module")
def loop(native_fmus) -> dict[str, np.ndarray]:
    """Our master's closed loop (shipped FMUs, plant defaults: paper x0, Gauss-Seidel, h = 1 ms, 3 s): time, the
    plant's input u and outputs, the controller's inputs and output u, one row per communication point."""
    res = simulate(closed_loop_system(native_fmus["plant"], native_fmus["theorem2"]), STOP, step=H, progress=False,
                   log_inputs=("plant.u", *(f"controller.{n}" for n in STATE_NAMES)))
    assert res.status == "completed"
    return {c: np.asarray(res[c]) for c in res.columns} | {"time": np.asarray(res["time"])}


def _io(key: str) -> tuple[list[str], list[str], str]:
    """The inputs and outputs compared for ``key``, and the instance whose logged values they are."""
    return (["u"], list(STATE_NAMES), "plant") if key == "plant" else (list(STATE_NAMES), ["u"], "controller")


def _fmusim_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """fmusim's communication points k h and steps t_(k+1) - t_k (an ulp off h now and then)."""
    t = np.arange(n) * H
    return t, np.diff(t)


def _fmucheck_grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """fmuCheck's communication points (t += h, summed) and steps (h itself)."""
    t = np.zeros(n)
    for k in range(1, n):
        t[k] = t[k - 1] + H
    return t, np.full(n - 1, H)


def _input_file(path: Path, key: str, loop: dict[str, np.ndarray], times: np.ndarray) -> Path:
    """The logged inputs of ``key`` at the tool's own communication points ``times``: a time an ulp off a row's
    would interpolate between rows, and the open-loop plant (unstable) grows that 1e-16 into 1e-7 in 3 s."""
    inputs, _, inst = _io(key)
    table = np.column_stack([times, *(loop[f"{inst}.{n}"] for n in inputs)])
    np.savetxt(path, table, delimiter=",", header=",".join(["time", *inputs]), comments="", fmt="%.17g")
    return path


def _fmpy_cs(fmu: Path, tmp_path: Path, key: str, loop, times: np.ndarray, steps: np.ndarray) -> dict:
    """fmpy drives the same FMU as the tools record it: inputs of row 0 set, initialised, outputs logged; then per
    step the inputs of row k set, doStep(t_k, steps[k]), outputs logged (a feedthrough output so lags one row)."""
    from fmpy import extract

    from fmpy import read_model_description

    inputs, outputs, inst = _io(key)
    folder = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmpy")))
    first = {n: loop[f"{inst}.{n}"][0] for n in inputs}
    if read_model_description(str(fmu)).fmiVersion.startswith("3"):
        from test_native_fmi3 import Fmu3

        f = Fmu3(fmu, folder, "fmpy")
        f.set(**first)  # FMI 3.0: inputs set while instantiated, then initialised
        f.init()
    else:
        f = Fmu(fmu, folder)
        f.init(**first)
    try:
        rows = [np.zeros(len(outputs)) for _ in times]
        rows[0] = f.get(*outputs)
        for k, h in enumerate(steps):
            f.set(**{n: loop[f"{inst}.{n}"][k] for n in inputs})
            f.slave.doStep(currentCommunicationPoint=times[k], communicationStepSize=h)
            rows[k + 1] = f.get(*outputs)
        assert all(log[0] <= 1 for log in f.logs), f.logs[-5:]
    finally:
        f.free()
    table = np.array(rows)
    return {"time": times} | {n: table[:, i] for i, n in enumerate(outputs)}


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, deletechars="")
    return {n.strip('"'): data[n] for n in data.dtype.names}


def _assert_close(what: str, got: dict[str, np.ndarray], want: dict[str, np.ndarray], names: list[str],
                  tol: float) -> None:
    n = len(want["time"])
    assert np.allclose(got["time"][:n], want["time"], rtol=0, atol=1e-12), (what, got["time"][:3], want["time"][:3])
    worst = max(float(np.max(np.abs(got[c][:n] - want[c]) / (1 + np.abs(want[c])))) for c in names)
    print(f"\n{what}: largest |difference| / (1 + |value|) {worst:.3g} over {n} points")
    assert worst <= tol, (what, worst)


def _run(cmd: list[str], cwd: Path) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, (cmd, out[-3000:])
    return out


def _cs_reference(fmu: Path, tmp_path: Path, key: str, loop, grid) -> dict[str, np.ndarray]:
    return _fmpy_cs(fmu, tmp_path, key, loop, *grid(len(loop["time"])))


def test_fmpy_in_the_tools_way_reproduces_the_closed_loop(native_fmus, loop, tmp_path):
    """The reference of the Co-Simulation tests: fmpy stepping the plant (controller) alone with h = 1 ms on the
    master's logged inputs gives the master's states (its u one row later), bit for bit."""
    plant = _cs_reference(native_fmus["plant"], tmp_path / "p", "plant", loop, _fmucheck_grid)
    controller = _cs_reference(native_fmus["theorem2"], tmp_path / "c", "theorem2", loop, _fmucheck_grid)
    for n in STATE_NAMES:
        assert np.array_equal(plant[n], loop[f"plant.{n}"]), n
    assert controller["u"][0] == loop["controller.u"][0]
    assert np.array_equal(controller["u"][1:], loop["controller.u"][:-1])


# ---- fmusim ------------------------------------------------------------------------------------------------
def _fmusim(exe: str, fmu: Path, tmp_path: Path, key: str, loop, *args: str) -> dict[str, np.ndarray]:
    """fmusim with FMU logging on at level OK: every line it prints must be an [OK] message."""
    times, _ = _fmusim_grid(len(loop["time"]))
    out = _run([exe, *args, "--stop-time", str(STOP), "--output-interval", str(H), "--input-file",
                str(_input_file(tmp_path / "in.csv", key, loop, times)), "--output-file", "out.csv",
                "--logging-on", "--log-level", "ok", str(fmu)], tmp_path)
    noise = [ln for ln in out.splitlines() if ln.strip() and not ln.startswith("[OK] ")]
    assert noise == [], noise
    return _read_csv(tmp_path / "out.csv")


def _fmpy_me(fmu: Path, key: str, loop, times: np.ndarray, solver: str) -> dict[str, np.ndarray]:
    from fmpy import simulate_fmu

    inputs, outputs, inst = _io(key)
    signals = np.zeros(len(times), dtype=[("time", float), *((n, float) for n in inputs)])
    signals["time"] = times
    for n in inputs:
        signals[n] = loop[f"{inst}.{n}"]
    res = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver=solver, step_size=H, output_interval=H,
                       relative_tolerance=1e-6, stop_time=STOP, input=signals, output=outputs)
    return {n: res[n] for n in res.dtype.names}


@pytest.mark.parametrize("solver", ["euler", "cvode"])
@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("key", KEYS)
def test_fmusim_model_exchange_matches_fmpy(fmusim, fmus, loop, tmp_path, how, key, solver):
    _, outputs, _ = _io(key)
    got = _fmusim(fmusim, fmus[how, key], tmp_path, key, loop, "--interface-type", "me", "--solver", solver,
                  "--tolerance", "1e-6")
    want = _fmpy_me(fmus[how, key], key, loop, _fmusim_grid(len(loop["time"]))[0],
                    {"euler": "Euler", "cvode": "CVode"}[solver])
    _assert_close(f"fmusim ME {solver} {how} {key} vs fmpy", got, want, outputs,
                  EULER_TOL if solver == "euler" else CVODE_TOL)


@pytest.mark.parametrize("key", KEYS)
def test_fmusim_fmi3_co_simulation_matches_fmpy(fmusim, fmus3, loop, tmp_path, key):
    got = _fmusim(fmusim, fmus3[key], tmp_path, key, loop, "--interface-type", "cs")
    want = _cs_reference(fmus3[key], tmp_path, key, loop, _fmusim_grid)
    _assert_close(f"fmusim FMI 3.0 CS {key} vs fmpy", got, want, _io(key)[1], CS_TOL)


@pytest.mark.parametrize("solver", ["euler", "cvode"])
@pytest.mark.parametrize("key", KEYS)
def test_fmusim_fmi3_model_exchange_matches_fmpy(fmusim, fmus3, loop, tmp_path, key, solver):
    _, outputs, _ = _io(key)
    got = _fmusim(fmusim, fmus3[key], tmp_path, key, loop, "--interface-type", "me", "--solver", solver,
                  "--tolerance", "1e-6")
    want = _fmpy_me(fmus3[key], key, loop, _fmusim_grid(len(loop["time"]))[0],
                    {"euler": "Euler", "cvode": "CVode"}[solver])
    _assert_close(f"fmusim FMI 3.0 ME {solver} {key} vs fmpy", got, want, outputs,
                  EULER_TOL if solver == "euler" else CVODE_TOL)


# ---- the Compliance Checker ----------------------------------------------------------------------------------
SUMMARY = "FMU reported:\n\t0 warning(s) and error(s)\nChecker reported:\n\t0 Warning(s)\n\t0 Error(s)"


def _fmucheck(exe: str, fmu: Path, tmp_path: Path, key: str, loop, kind: str) -> dict[str, np.ndarray]:
    """fmuCheck -k xml -k <kind> at log level 3 (warnings): no warning or error in its log or summary."""
    times, _ = _fmucheck_grid(len(loop["time"]))
    out = _run([exe, "-k", "xml", "-k", kind, "-h", str(H), "-n", "0", "-s", str(STOP), "-l", "3",
                "-i", str(_input_file(tmp_path / "in.csv", key, loop, times)), "-e", "check.log", "-o", "out.csv",
                "-t", str(tmp_path), str(fmu)], tmp_path)
    log = (tmp_path / "check.log").read_text()
    assert SUMMARY in log, (out + log)[-3000:]
    flagged = [ln for ln in log.splitlines() if ln.startswith(("[WARNING]", "[ERROR]", "[FATAL]"))]
    assert flagged == [], flagged
    return _read_csv(tmp_path / "out.csv")


# ---- Co-Simulation, both tools ------------------------------------------------------------------------------
CS_RUNS = {"fmusim": (lambda exe, *a: _fmusim(exe, *a, "--interface-type", "cs"), _fmusim_grid),
           "fmucheck": (lambda exe, *a: _fmucheck(exe, *a, "cs"), _fmucheck_grid)}


@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("key", KEYS)
@pytest.mark.parametrize("tool", list(CS_RUNS))
def test_co_simulation_passes_and_matches_fmpy(request, tool, how, key):
    exe = request.getfixturevalue(tool)          # first: without the tool nothing is built
    fmus, loop, tmp_path = (request.getfixturevalue(n) for n in ("fmus", "loop", "tmp_path"))
    run, grid = CS_RUNS[tool]
    got = run(exe, fmus[how, key], tmp_path, key, loop)
    want = _cs_reference(fmus[how, key], tmp_path, key, loop, grid)
    _assert_close(f"{tool} CS {how} {key} vs fmpy", got, want, _io(key)[1], CS_TOL)


@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("key", KEYS)
def test_fmucheck_model_exchange_passes_and_matches_fmpy_euler(fmucheck, fmus, loop, tmp_path, how, key):
    _, outputs, _ = _io(key)
    got = _fmucheck(fmucheck, fmus[how, key], tmp_path, key, loop, "me")
    want = _fmpy_me(fmus[how, key], key, loop, _fmucheck_grid(len(loop["time"]))[0], "Euler")
    _assert_close(f"fmuCheck ME Euler {how} {key} vs fmpy", got, want, outputs, EULER_TOL)
