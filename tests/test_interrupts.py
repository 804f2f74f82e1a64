"""Ctrl-C while an FMU's Python code runs: pythonfmu catches the KeyboardInterrupt and reports fmi2Fatal; the
master must report an interrupt (CosimInterrupted, the CLI's exit 130), not an FMU failure."""
import signal
import sys

import pytest
from pythonfmu import Fmi2Slave

from ipoc_cosim.closed_loop import closed_loop_system, x0_parameters
from ipoc_cosim.cosim import CosimInterrupted, Master
from ipoc_cosim.signals import sigint_watch
from ipoc_cosim.paper import PAPER

pytest_plugins = ("fmu_fixtures",)  # built_fmus


def _slave_class(prefix: str) -> type:
    """The controller FMU's slave class, as the FMU's own module defines it in this process."""
    for name, module in list(sys.modules.items()):
        if name.startswith(prefix):
            for obj in vars(module).values():
                if isinstance(obj, type) and issubclass(obj, Fmi2Slave) and obj.__module__ == name:
                    return obj
    raise LookupError(prefix)


@pytest.mark.slow
def test_ctrl_c_inside_an_fmu_is_an_interrupt(built_fmus, monkeypatch):
    system = closed_loop_system(built_fmus["plant"], built_fmus["theorem2"], x0_parameters(PAPER.x0))
    with Master(system, step=1e-3) as master:
        master.run(0.01, progress=False)                      # loads the slave module
        cls = _slave_class("_fmu_pdctheorem2_")
        original, calls = cls._compute_u, []

        def compute_u(self):                                  # called inside the slave's fmi2GetReal
            calls.append(1)
            if len(calls) == 50:
                signal.raise_signal(signal.SIGINT)            # KeyboardInterrupt at the next bytecode: here
            return original(self)

        monkeypatch.setattr(cls, "_compute_u", compute_u)
        with pytest.raises(CosimInterrupted) as info:
            master.run(1.0, progress=False)
        err = info.value
        assert err.instance == "controller" and err.status == "KeyboardInterrupt"
        assert str(err).startswith("interrupted (Ctrl-C) at t=") and "fmi2Fatal" in str(err)
        assert err.result.status == "stopped" and 45 <= len(err.result.data) <= 51   # rows before the press
        monkeypatch.undo()
        again = master.run(0.2, progress=False)               # the failed instance is replaced
        assert again.status == "completed" and len(again.data) == 201


def test_sigint_watch_records_and_passes_on():
    with pytest.raises(KeyboardInterrupt):
        with sigint_watch() as pressed:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                assert pressed == [signal.SIGINT]
                raise
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# ---- the other SIGINT helpers of ipoc_cosim.signals (one policy module) ----------------------------------

def test_sigint_deferred_delivers_a_held_ctrl_c_after_the_block():
    import os

    from ipoc_cosim.signals import sigint_deferred

    seen: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        with sigint_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            seen.append("block finished")  # the interrupt waits for the block
    assert seen == ["block finished"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_sigint_ignored_ignores_inside_and_restores():
    import os

    from ipoc_cosim.signals import sigint_ignored

    with sigint_ignored() as ignoring:
        assert ignoring and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGINT)  # ignored: no KeyboardInterrupt
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_helpers_are_plain_blocks_outside_the_main_thread():
    import threading

    from ipoc_cosim.signals import ignore_sigint, sigint_ignored

    out: list[object] = []

    def body():
        with sigint_ignored() as ignoring:
            out.append(ignoring)
        out.append(ignore_sigint())

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert out == [False, False]
