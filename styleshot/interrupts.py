"""Ctrl-C and SIGTERM as exceptions, raised where a run can end KILLED.

`catch_interrupts()` turns SIGTERM (`kill`, a cluster scheduler) into `Terminated`, so every `finally`
runs. Inside `interrupts_held()` both signals wait for the block's end: one that lands inside
torch.func's vmap over tensordict's parameter swap (SACLoss, PPO's losses) would surface as that
context's cleanup error, a RuntimeError, and the run would end FAILED, not KILLED.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so runs end KILLED and their `finally` blocks run."""


_held = {"depth": 0, "signal": None}  # open interrupts_held() blocks; the signal that waits for their end


def catch_interrupts() -> None:
    """Raise `Terminated` on SIGTERM and KeyboardInterrupt on Ctrl-C in this process, at once or at the
    end of an `interrupts_held()` block (main thread only; elsewhere a no-op). An ignored SIGINT (a
    shell's background job) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGTERM, _on_signal)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_signal)


def _on_signal(signum, frame):
    if signum == signal.SIGTERM:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM kills at once
    if _held["depth"]:
        _held["signal"] = signum
        return
    _raise(signum)


def _raise(signum):
    if signum == signal.SIGTERM:
        raise Terminated(f"signal {signum}")
    raise KeyboardInterrupt


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """Within: Ctrl-C and SIGTERM wait; they are raised when the outermost block ends normally."""
    _held["depth"] += 1
    try:
        yield
    finally:
        _held["depth"] -= 1
    if not _held["depth"] and _held["signal"] is not None:
        signum, _held["signal"] = _held["signal"], None
        _raise(signum)


FAILPOINT_ENV = "STYLESHOT_FAILPOINT"


def failpoint(name: str) -> None:
    """The fault-injection test's kill at a moment no outside observer can hit on purpose (`upload`: a checkpoint
    uploaded, not yet named by its tag): `STYLESHOT_FAILPOINT=NAME[:SIGNAL]` makes this process send itself SIGNAL
    (SIGKILL unless named) the first time it gets here (the variable is cleared first). Unset: one look-up."""
    import os

    spec = os.environ.get(FAILPOINT_ENV)
    if not spec or spec.partition(":")[0] != name:
        return
    del os.environ[FAILPOINT_ENV]
    os.kill(os.getpid(), getattr(signal, spec.partition(":")[2] or "SIGKILL"))
