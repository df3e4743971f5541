"""Ctrl-C and SIGTERM inside an optimiser step wait for its end (styleshot.interrupts)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from styleshot.interrupts import Terminated, catch_interrupts, interrupts_held


@pytest.fixture
def handlers():
    """`catch_interrupts()` installed for the test; the process's own handlers put back after."""
    assert threading.current_thread() is threading.main_thread()
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    catch_interrupts()
    yield
    signal.signal(signal.SIGINT, saved[0])
    signal.signal(signal.SIGTERM, saved[1])


@pytest.mark.parametrize("signum,raised", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)])
def test_a_signal_inside_a_held_block_is_raised_at_its_end(handlers, signum, raised):
    steps = []
    with pytest.raises(raised):
        with interrupts_held():
            with interrupts_held():  # nested: only the outermost end raises
                os.kill(os.getpid(), signum)
                steps.append("inner")
            steps.append("outer")
    assert steps == ["inner", "outer"]  # the block ran to its end
    with interrupts_held():  # the signal was raised once, not again
        steps.append("next")
    assert steps[-1] == "next"


def test_outside_a_held_block_a_signal_is_raised_at_once(handlers):
    with pytest.raises(Terminated):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10 ** 6):  # the handler runs at the next bytecode
            pass
        pytest.fail("SIGTERM was not raised")
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # a second SIGTERM kills at once


def test_an_error_inside_a_held_block_wins_over_the_held_signal(handlers):
    with pytest.raises(ValueError):
        with interrupts_held():
            os.kill(os.getpid(), signal.SIGINT)
            raise ValueError("the step's own error")
    with pytest.raises(KeyboardInterrupt):  # still pending: raised at the next block's end
        with interrupts_held():
            pass


def test_an_ignored_ctrl_c_stays_ignored():
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a shell's background job
        catch_interrupts()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])


def test_a_failpoint_signals_its_process_once_where_the_environment_names_it(monkeypatch):
    """`STYLESHOT_FAILPOINT=NAME:SIGNAL` (the fault-injection test's kill): elsewhere, or unset, nothing happens;
    at NAME the process gets SIGNAL once, and the variable is gone."""
    import os
    import signal

    from styleshot.interrupts import FAILPOINT_ENV, failpoint

    seen = []
    previous = signal.signal(signal.SIGUSR1, lambda signum, frame: seen.append(signum))
    try:
        monkeypatch.delenv(FAILPOINT_ENV, raising=False)
        failpoint("upload")
        monkeypatch.setenv(FAILPOINT_ENV, "upload:SIGUSR1")
        failpoint("elsewhere")
        assert seen == [] and os.environ[FAILPOINT_ENV] == "upload:SIGUSR1"
        failpoint("upload")
        failpoint("upload")
        assert seen == [signal.SIGUSR1] and FAILPOINT_ENV not in os.environ
    finally:
        signal.signal(signal.SIGUSR1, previous)
