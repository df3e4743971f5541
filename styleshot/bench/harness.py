"""The benchmark harness: styleshot and its baseline timed interleaved, one JSON record per benchmark."""

from __future__ import annotations

import statistics

import torch


def interleaved(name: str, ours, baseline, trials: int, unit: str, **extra) -> dict:
    """Median rates of `ours()` and `baseline()` (each returns items/s), alternated trial by trial."""
    a, b = [], []
    for _ in range(trials):
        a.append(ours())
        b.append(baseline())
    value, base = statistics.median(a), statistics.median(b)
    return {"name": name, "value": round(value, 2), "baseline": round(base, 2), "ratio": round(value / base, 3),
            "unit": unit, "trials": trials, "threads": torch.get_num_threads(), **extra}
