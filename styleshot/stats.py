"""Student-t confidence intervals of a mean over seeds (n − 1 degrees of freedom)."""

from __future__ import annotations

import numpy as np
from scipy import stats


def t_half_width(std, n, confidence: float = 0.95):
    """Half-width of the Student-t interval of a mean: t_{(1+c)/2, n−1} · std / √n, elementwise;
    NaN where n < 2 (one value says nothing about the spread)."""
    n = np.asarray(n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        half = stats.t.ppf((1 + confidence) / 2, n - 1) * np.asarray(std, dtype=float) / np.sqrt(n)
    return np.where(n >= 2, half, np.nan)


def t_interval(values, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the non-NaN `values`: the Student-t interval of their mean (sample
    std, n − 1 degrees of freedom). The bounds are NaN for n < 2, the mean too for n = 0."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[~np.isnan(x)]
    n = len(x)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    mean = float(x.mean())
    half = float(t_half_width(x.std(ddof=1) if n > 1 else np.nan, n, confidence))
    return mean, mean - half, mean + half, n


def paired_t_interval(a, b, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """The t-interval of the paired differences a − b (pairs with a NaN side dropped)."""
    return t_interval(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), confidence)
