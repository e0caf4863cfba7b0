"""Aggregate scores across runs as rliable does: interquartile mean (IQM) with a stratified bootstrap CI.

Scores are [tasks, seeds] (or [seeds] for one task). The bootstrap resamples seeds with replacement within
each task (stratified), recomputes the IQM over all task x seed scores, and reports the percentile interval.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import trim_mean


def iqm(scores: np.ndarray) -> float:
    """Mean of the middle 50% of all scores (25% trimmed from each end)."""
    return float(trim_mean(np.asarray(scores, float).reshape(-1), proportiontocut=0.25))


def stratified_bootstrap_ci(
    scores: np.ndarray, n_boot: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(IQM, low, high) of the `confidence` percentile interval."""
    scores = np.asarray(scores, float)
    scores = scores[None] if scores.ndim == 1 else scores
    tasks, seeds = scores.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, seeds, size=(n_boot, tasks, seeds))
    resampled = np.take_along_axis(np.broadcast_to(scores, (n_boot, tasks, seeds)), picks, axis=2)
    flat = np.sort(resampled.reshape(n_boot, -1), axis=1)
    n = flat.shape[1]
    # trim_mean on each row, vectorised: drop int(0.25 n) from each end
    cut = int(0.25 * n)
    boots = flat[:, cut : n - cut].mean(axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(boots, [alpha, 1 - alpha])
    return iqm(scores), float(low), float(high)
