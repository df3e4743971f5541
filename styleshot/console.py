"""Console progress: one `[styleshot]` line per stage start, reuse and end, with its wall time."""

from __future__ import annotations

import contextlib
import sys
import time
from typing import Callable, Iterator

_NESTED_SECONDS: list[float] = []  # per open run: seconds spent building prerequisites inside it


def say(message: str) -> None:
    """One progress line on stderr (stage starts, reuses and wall times)."""
    print(f"[styleshot] {message}", file=sys.stderr, flush=True)


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s"


@contextlib.contextmanager
def timed(stage: str, run_id: str | None = None) -> Iterator[Callable[[], float]]:
    """Time a run's body; yields a getter of its own seconds (prerequisites built inside excluded)."""
    started, own = time.perf_counter(), [0.0]
    _NESTED_SECONDS.append(0.0)
    try:
        yield lambda: own[0]
    finally:
        wall = time.perf_counter() - started
        own[0] = wall - _NESTED_SECONDS.pop()
        if _NESTED_SECONDS:
            _NESTED_SECONDS[-1] += wall
    where = f" (run {run_id[:8]})" if run_id else ""
    extra = f", {minutes(wall)} with the prerequisites it built" if wall - own[0] > 1 else ""
    say(f"{stage} finished in {minutes(own[0])}{extra}{where}")
