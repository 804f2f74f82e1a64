"""``ipoc-cosim sweep`` through the real entry point: a Ctrl-C (SIGINT to the whole process group, as a
terminal sends it) during a local-cluster sweep, bad input (exit code 2, an error on stderr, no traceback),
and ``--random`` with the default axes."""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim.cli import main
from ipoc_cosim.sweep import read_results
from ipoc_cosim.sweep.store import JOURNAL_FILE, SETTINGS_FILE

#: Generous bounds (s) for a loaded 2-CPU machine; nothing here asserts how long anything took.
START_TIMEOUT = 300.0
EXIT_TIMEOUT = 180.0
RERUN_TIMEOUT = 600.0


def _journal_rows(path: Path) -> list[str]:
    if not path.exists():
        return []
    return [line for line in path.read_text(encoding="utf-8").split("\n")[1:] if line]


def _kill_group(proc: subprocess.Popen) -> None:
    """Stop the sweep this test started (its own process group) if it is still running."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=60)


@pytest.mark.slow
def test_ctrl_c_on_a_local_cluster_then_resume(tmp_path):
    out = tmp_path / "sweep"
    # 80 points of 5 s through the FMUs on 2 workers, one point per task: seconds of work left when the
    # first points are in the journal
    cmd = [sys.executable, "-m", "ipoc_cosim.cli", "sweep", "--controllers", "theorem2", "--phi0=-0.6:0.6:10",
           "--dphi0=-3:3:8", "--stop", "5", "--workers", "2", "--batch-size", "1", "--quiet", "--no-figure",
           "--out", str(out)]
    journal = out / JOURNAL_FILE
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # its own process group: the workers get the SIGINT too
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while proc.poll() is None and len(_journal_rows(journal)) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        if proc.poll() is not None:
            out_text, err_text = proc.communicate()
            pytest.fail(f"the sweep ended (exit {proc.returncode}) before it was interrupted:\n{err_text}{out_text}")
        assert len(_journal_rows(journal)) >= 3, "no points were journaled in time"
        os.killpg(proc.pid, signal.SIGINT)
        out_text, err_text = proc.communicate(timeout=EXIT_TIMEOUT)
    finally:
        _kill_group(proc)
    assert proc.returncode == 130, err_text
    assert "Traceback" not in err_text and "KeyboardInterrupt" not in err_text, err_text
    assert "distributed." not in err_text, err_text  # no scheduler / worker log lines
    last = err_text.strip().splitlines()[-1]
    m = re.fullmatch(r"ipoc-cosim sweep: interrupted: (\d+) of 80 point\(s\) saved \((\d+) by this run\) in (.+); "
                     r"rerun the same command to continue", last)
    assert m, err_text
    saved = _journal_rows(journal)
    assert int(m[1]) == int(m[2]) == len(saved) >= 3 and m[3] == str(out)
    assert len(read_results(out / "sweep_results.csv")["point_id"]) == len(saved)
    before = journal.read_text(encoding="utf-8")

    rerun = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=RERUN_TIMEOUT)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{80 - len(saved)} point(s) computed, {len(saved)} already done, 0 remaining of 80" in rerun.stdout
    after = journal.read_text(encoding="utf-8")
    assert after.startswith(before) and len(_journal_rows(journal)) == 80  # appended to, nothing recomputed
    table = read_results(out / "sweep_results.csv")
    assert list(table["point_id"]) == list(range(80)) and set(table["status"]) <= {"ok", "diverged"}


# ---- bad input ----------------------------------------------------------------------------------------
def _run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    """Exit code, stdout, stderr of ``ipoc_cosim.cli.main(argv)`` (argparse errors exit via SystemExit)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, message", [
    (["--workers", "two"], r"argument --workers: invalid int value: 'two'"),
    (["--engine", "gpu"], r"argument --engine: invalid choice: 'gpu'"),
    (["--controllers", "theorem3"], r"--controllers: unknown controller 'theorem3'; allowed: theorem1"),
    (["--phi0", "2"], r"--phi0: 2 is outside the allowed range -pi/2 < phi0 < pi/2 rad"),
    (["--phi0", "pi**2"], r"--phi0: 'pi\*\*2' is not a number"),
    (["--phi0", "0:1"], r"--phi0: a grid range is 'LO:HI:N'"),
    (["--random", "5", "--phi0", "0:1:3"], r"--phi0: a random sample takes a range 'LO:HI'"),
    (["--random", "0"], r"--random: the number of samples must be an integer in \[1, 1000000\]"),
    (["--stop", "1", "--step", "0.3"], r"--step 0.3 s does not divide --stop 1 s"),
    (["--scheduler", "no address"], r"--scheduler: expected tcp://host:port, host:port or a scheduler file"),
    (["--scheduler", "missing/scheduler.json"], r"--scheduler: scheduler file not found"),
    (["--scheduler", "http://localhost:8786"], r"--scheduler: unknown address"),
    (["--wait-workers", "0", "--scheduler", "tcp://localhost:8786"], r"--wait-workers must be an integer >= 1"),
    (["--timeout", "0", "--scheduler", "tcp://localhost:8786"], r"--timeout must be a number of seconds > 0"),
    (["--retries", "-1"], r"--retries must be an integer >= 0"),
    (["--serial", "--workers", "2"], r"--workers sets the size of the local cluster"),
    (["--batch-size", "0"], r"--batch-size must be an integer >= 1"),
    (["--design", "missing.json"], r"--design: file not found"),
    (["--x-d0", "1.5"], r"--x-d0: 1.5 is outside the allowed range \|x_d0\| < track limit 1 m"),
    (["--m0", "0"], r"--m0: 0 is outside the allowed range 0 < m0 <= 1000 kg"),
    (["--random", "4", "--phi0", "0,1"], r"--phi0: a random sample takes one fixed value or a range 'LO:HI'"),
    (["--tol", "-1"], r"--tol must be a finite number > 0"),
    (["--workers", "0"], r"--workers must be an integer >= 1"),
    (["--serial", "--scheduler", "tcp://localhost:8786"], r"--serial and --scheduler exclude each other"),
    (["--limit", "-3"], r"--limit must be an integer >= 1"),
])
def test_bad_input_exits_2_with_one_error(argv, message, tmp_path, capsys):
    out = tmp_path / "bad"
    base = ["sweep", "--engine", "reference", "--controllers", "lqr", "--phi0", "0.1", "--dphi0", "0",
            "--stop", "0.1", "--quiet", "--no-figure", "--out", str(out)]
    code, stdout, err = _run_main(base + argv, capsys)
    assert code == 2, err
    assert err.strip() and "Traceback" not in err
    assert re.search(message, err.strip().splitlines()[-1]), err
    assert "error" in err.strip().splitlines()[-1]
    assert not (out / JOURNAL_FILE).exists()


def test_bad_out_and_changed_settings_exit_2(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    base = ["sweep", "--engine", "reference", "--controllers", "lqr", "--phi0", "0.1,0.2", "--dphi0", "0",
            "--stop", "0.1", "--serial", "--quiet", "--no-figure"]
    code, _, err = _run_main(base + ["--out", str(f)], capsys)
    assert code == 2 and "Traceback" not in err and "exists and is not a folder" in err.strip().splitlines()[-1]
    out = tmp_path / "sw"
    assert _run_main(base + ["--out", str(out)], capsys)[0] == 0
    code, _, err = _run_main(base + ["--out", str(out), "--tol", "0.01"], capsys)
    assert code == 2 and "Traceback" not in err
    assert re.search(r"different settings \(settings\.tol\).*--fresh", err.strip().splitlines()[-1]), err
    assert len(_journal_rows(out / JOURNAL_FILE)) == 2  # the earlier sweep is untouched


def test_random_with_the_default_axes(tmp_path, capsys):
    """``sweep --random N`` with no axis given samples the default grid's ranges (the modelling box)."""
    out = tmp_path / "rnd"
    code, stdout, err = _run_main(["sweep", "--random", "5", "--engine", "reference", "--controllers", "lqr",
                                   "--stop", "0.1", "--serial", "--quiet", "--no-figure", "--out", str(out)], capsys)
    assert code == 0, err
    assert "5 point(s) computed" in stdout
    t = read_results(out / "sweep_results.csv")
    assert len(set(t["phi0"])) == 5 and np.all(np.abs(t["phi0"]) <= math.pi / 3)
    assert np.all(np.abs(t["dphi0"]) <= 6.0) and np.all(t["x_d0"] == 0) and np.all(t["dx_d0"] == 0)
    axes = json.loads((out / SETTINGS_FILE).read_text())["key"]["spec"]["axes"]
    assert axes["phi0"] == {"uniform": [-math.pi / 3, math.pi / 3]} and axes["dphi0"] == {"uniform": [-6.0, 6.0]}
