"""Shared fixtures: the paper's designs are solved once per test session; the real ``ipoc-cosim run`` outputs are
made once, in the background (tests/shared_runs.py)."""
from __future__ import annotations

import pytest

from ipoc_cosim.paper import PAPER, certified_designs, paper_designs, paper_model
from shared_runs import RUNS, BackgroundRuns, FinishedRun


@pytest.fixture(scope="session")
def model():
    return paper_model("exact")


@pytest.fixture(scope="session")
def designs():
    """Theorem 1, Theorem 2 (alpha 0.9, lambda 7) and LQR on the exact model, g = 9.81."""
    return paper_designs("exact")


@pytest.fixture(scope="session")
def run_designs(model, designs):
    """What ``ipoc-cosim run`` designs (``ipoc_cosim.paper.run_designs("exact")``): the session's three and the
    certified and fuzzy designs, for tests that patch the run's design step (they test its files, not the LMIs)."""
    return {**designs, **certified_designs(model, PAPER.x0)}


@pytest.fixture(scope="session")
def paper_variant_designs():
    return paper_designs("paper")


# Fixtures that build FMUs (several seconds per session): a test that uses one is slow whether or not its
# module says so, so `pytest -m "not slow"` never pays for a build.
FMU_BUILDING_FIXTURES = frozenset({"built_fmus", "native_fmus", "certified_fmus", "sweep_fmus", *RUNS})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if FMU_BUILDING_FIXTURES & set(getattr(item, "fixturenames", ())) and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.slow)


_RUNS = pytest.StashKey[BackgroundRuns]()


def _runs(config) -> BackgroundRuns:
    if _RUNS not in config.stash:
        config.stash[_RUNS] = BackgroundRuns()
    return config.stash[_RUNS]


def pytest_collection_finish(session):
    """Start the shared real runs the collected tests need, so they run while the other tests do."""
    wanted = [name for name in RUNS if any(name in getattr(item, "fixturenames", ()) for item in session.items)]
    if not session.config.option.collectonly:
        for name in wanted:
            _runs(session.config).start(name)


def pytest_sessionfinish(session):
    if _RUNS in session.config.stash:
        session.config.stash[_RUNS].close()


def _finished(config, name: str) -> FinishedRun:
    run = _runs(config).result(name)
    assert run.returncode == 0, run.stderr[-2000:]
    return run


@pytest.fixture(scope="session")
def real_run(pytestconfig) -> FinishedRun:
    """The default ``ipoc-cosim run --out <folder>`` (not patched, not quiet), finished: read it, never modify it."""
    return _finished(pytestconfig, "real_run")


@pytest.fixture(scope="session")
def real_run_paper(pytestconfig) -> FinishedRun:
    """``ipoc-cosim run --quiet --model paper``, finished: read it, never modify it."""
    return _finished(pytestconfig, "real_run_paper")
