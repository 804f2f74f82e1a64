"""The real ``ipoc-cosim run`` of the session, shared: the default run (exact T–S model, 20 s at 1 ms, the five
designs solved by the run itself, both backends) and the ``--model paper`` run docs/design.md quotes. Each is a
subprocess started in the background as soon as the collected tests show one is needed (tests/conftest.py's
``pytest_collection_finish``), so it runs on the second core while the other tests run; the fixture that needs it
waits for it. A test that only reads a run's files must not modify them: copy what it changes into ``tmp_path``.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: fixture name -> the arguments of its ``ipoc-cosim run`` after ``--out``. The default run is not ``--quiet``
#: (tests check its progress lines); the paper one is what ``docs/generate.py``'s ``run_table`` runs.
RUNS: dict[str, tuple[str, ...]] = {"real_run": (), "real_run_paper": ("--quiet", "--model", "paper")}
TIMEOUT = 1800.0  # s; a loaded 2-core machine takes ~5 min for one


@dataclass(frozen=True)
class FinishedRun:
    """A finished ``ipoc-cosim run``: its ``--out`` folder, exit code, stdout and stderr."""
    out: Path
    returncode: int
    stdout: str
    stderr: str


class BackgroundRuns:
    """``ipoc-cosim run`` subprocesses started at once, each waited for by name; every file in one temp folder,
    removed (and any run still going ended, by its pid) at :meth:`close`."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="ipoc-cosim-test-runs-"))
        self._procs: dict[str, subprocess.Popen] = {}
        self._done: dict[str, FinishedRun] = {}

    def start(self, name: str) -> None:
        if name in self._procs:
            return
        here = self.root / name
        here.mkdir()
        with (here / "stdout").open("wb") as out, (here / "stderr").open("wb") as err:
            self._procs[name] = subprocess.Popen(
                [sys.executable, "-m", "ipoc_cosim.cli", "run", "--out", str(here / "results"), *RUNS[name]],
                cwd=ROOT, stdin=subprocess.DEVNULL, stdout=out, stderr=err)

    def result(self, name: str) -> FinishedRun:
        """The finished run ``name`` (started now if it was not)."""
        if name not in self._done:
            self.start(name)
            proc, here = self._procs[name], self.root / name
            proc.wait(timeout=TIMEOUT)
            self._done[name] = FinishedRun(here / "results", proc.returncode,
                                           (here / "stdout").read_text(encoding="utf-8"),
                                           (here / "stderr").read_text(encoding="utf-8"))
        return self._done[name]

    def close(self) -> None:
        for proc in self._procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        shutil.rmtree(self.root, ignore_errors=True)
