"""Prerequisite builds side by side: a pool of fresh worker processes, one thread each."""

from __future__ import annotations

import contextlib
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

from styleshot.interrupts import catch_interrupts


def map_in_processes(fn, args: list[tuple], jobs: int) -> list:
    """`fn(*a)` for each `a` of `args`, `jobs` at a time in spawned processes (`fn` a module-level
    function). A failed build, Ctrl-C or SIGTERM stops the other workers, so their runs end KILLED."""
    with spawnable():
        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"), initializer=catch_interrupts)
        try:
            return list(pool.map(fn, *zip(*args)))
        except BaseException:
            for process in list(pool._processes.values()):
                process.terminate()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def spawnable():
    """While open, the process's default start method is a standard one. A spawned child re-applies its
    parent's default start method before anything else, and inside a joblib worker (a sweep with
    `hydra/launcher=joblib`) that is 'loky', which the child cannot set up: every worker died
    at birth. The default is put back on exit."""
    previous = multiprocessing.get_start_method(allow_none=True)
    if previous in (None, *multiprocessing.get_all_start_methods()):
        yield
        return
    multiprocessing.set_start_method("spawn", force=True)
    try:
        yield
    finally:
        multiprocessing.set_start_method(previous, force=True)
