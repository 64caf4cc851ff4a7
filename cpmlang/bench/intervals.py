"""Intervals for the benchmarks: percentile bootstrap over test cases, and the words for them.

Every benchmark of the project reports a 95% percentile bootstrap interval (2000 resamples,
seed 0) of a mean over test cases, and a paired difference between two methods on the same
cases with its interval. The words follow the interval of the difference: *ahead* when it lies
above 0, *behind* when below, *tie* when it contains 0 (:func:`verdict`).

The benchmark tables pool test cases of several strata (held-out categories; seeds), and a cell
is the mean over strata of each stratum's mean: :func:`stratified_interval` resamples cases
within each stratum, so every resample keeps the table's weighting of the strata.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["BOOTSTRAP", "bootstrap_interval", "stratified_interval", "verdict"]

BOOTSTRAP = 2000  # resamples


def bootstrap_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean over the first axis (cases)."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(BOOTSTRAP, len(values)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def stratified_interval(strata: Sequence[np.ndarray], seed: int = 0) -> tuple[float, float, float]:
    """The mean over strata of each stratum's mean, and its 95% bootstrap interval, resampling
    cases within each stratum (each a 1-D array of per-case values; empty strata are skipped).

    Returns:
        ``(estimate, low, high)``.
    """
    strata = [np.asarray(s, dtype=np.float64) for s in strata if len(s)]
    if not strata:
        raise ValueError("no cases to bootstrap")
    rng = np.random.default_rng(seed)
    resampled = np.zeros(BOOTSTRAP)
    for values in strata:
        resampled += values[rng.integers(0, len(values), size=(BOOTSTRAP, len(values)))].mean(axis=1)
    resampled /= len(strata)
    estimate = float(np.mean([values.mean() for values in strata]))
    return estimate, float(np.percentile(resampled, 2.5)), float(np.percentile(resampled, 97.5))


def verdict(interval: tuple[float, float]) -> str:
    """``ahead``, ``behind`` or ``tie``: whether the difference's interval excludes 0, and on
    which side."""
    low, high = interval
    return "ahead" if low > 0 else "behind" if high < 0 else "tie"
