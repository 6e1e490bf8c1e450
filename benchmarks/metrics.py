"""Summaries of many episodes: the mean with a bootstrap confidence interval and the
finite mean. The per-episode trace and its metrics are the library's
(:mod:`policies.trace`)."""

from __future__ import annotations

import math

import numpy as np


def mean_ci(
    values, confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> dict[str, float]:
    """Mean and percentile-bootstrap confidence interval of the finite values.

    Returns:
        ``{"mean", "lo", "hi", "n", "median"}``; NaN entries when no value is finite.
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    nan = float("nan")
    if x.size == 0:
        return {"mean": nan, "lo": nan, "hi": nan, "median": nan, "n": 0}
    if x.size == 1 or np.all(x == x[0]):
        v = float(x[0]) if x.size == 1 else float(x.mean())
        return {"mean": v, "lo": v, "hi": v, "median": v, "n": int(x.size)}
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0 * 100.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return {
        "mean": float(x.mean()),
        "lo": float(lo),
        "hi": float(hi),
        "median": float(np.median(x)),
        "n": int(x.size),
    }


def finite_mean(values) -> float:
    """Mean of the finite values (NaN if none)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan
