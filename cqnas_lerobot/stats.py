"""Aggregate scores across runs with rliable (Agarwal et al. 2021): IQM, stratified bootstrap CIs, IQM
differences, probability of improvement and performance profiles.

Scores here are [tasks, seeds] (or [seeds] for one task), as the experiment scripts collect them; rliable
wants [runs, tasks], so every function transposes. The bootstrap resamples seeds with replacement within each
task (stratified) and reports the percentile interval; two methods are resampled independently, two
measurements of the same runs (e.g. one policy in two execution modes) jointly.
"""

from __future__ import annotations

import contextlib
import os
import warnings

import numpy as np
from rliable import library as rly
from rliable import metrics

# Bootstrap resamples (rliable's bootstrap is a Python loop: ~2 s per 2000 here); the tests set fewer.
N_BOOT = int(os.environ.get("CQNAS_BOOTSTRAP_REPS", 2000))
warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)


def _runs_by_tasks(scores) -> np.ndarray:
    scores = np.asarray(scores, float)
    return (scores[None] if scores.ndim == 1 else scores).T  # [seeds, tasks]


def iqm(scores) -> float:
    """Mean of the middle 50% of all scores (25% trimmed from each end)."""
    return float(metrics.aggregate_iqm(_runs_by_tasks(scores)))


@contextlib.contextmanager
def _seeded_global_rng(seed: int):
    """rliable 1.2's bootstraps draw their resampling indices from numpy's global RNG (`np.random.choice` in
    StratifiedBootstrap.update_indices), not from the random_state they are given: without this, an interval
    depends on every random draw made before it in the process. Seed it for the call, then put it back."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _interval(
    score_dict: dict, func, n_boot: int, confidence: float, seed: int
) -> tuple[float, float, float]:
    with _seeded_global_rng(seed):
        points, intervals = rly.get_interval_estimates(
            score_dict, func, reps=n_boot or N_BOOT, confidence_interval_size=confidence,
            random_state=np.random.RandomState(seed),
        )  # fmt: skip
    (key,) = score_dict
    return float(points[key][0]), float(intervals[key][0, 0]), float(intervals[key][1, 0])


def stratified_bootstrap_ci(
    scores, n_boot: int | None = None, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(IQM, low, high) of the `confidence` percentile interval."""
    s = _runs_by_tasks(scores)
    return _interval({"x": s}, lambda x: np.array([metrics.aggregate_iqm(x)]), n_boot, confidence, seed)


def iqm_difference_ci(
    scores_a, scores_b, n_boot: int | None = None, seed: int = 0
) -> tuple[float, float, float]:
    """IQM(a) - IQM(b) with a 95% CI (a and b resampled independently, each stratified by task)."""
    pair = [_runs_by_tasks(scores_a), _runs_by_tasks(scores_b)]
    return _interval(
        {"a-b": pair}, lambda x, y: np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)]),
        n_boot, 0.95, seed,
    )  # fmt: skip


def paired_iqm_difference_ci(
    scores_a, scores_b, n_boot: int | None = None, seed: int = 0
) -> tuple[float, float, float]:
    """IQM(a) - IQM(b) with a 95% CI, where a[t, i] and b[t, i] measure the same run (the same policy in two
    execution modes): each resample draws one set of runs per task for both, so what the runs share cancels."""
    a, b = _runs_by_tasks(scores_a), _runs_by_tasks(scores_b)
    if a.shape != b.shape:
        raise ValueError(f"paired scores need the same runs: shapes {a.shape} and {b.shape}")
    with _seeded_global_rng(seed):
        bootstrap = rly.StratifiedBootstrap(a, b, random_state=np.random.RandomState(seed))
        (low,), (high,) = bootstrap.conf_int(
            lambda x, y: np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)]),
            reps=n_boot or N_BOOT, size=0.95, method="percentile",
        )  # fmt: skip
    return float(metrics.aggregate_iqm(a) - metrics.aggregate_iqm(b)), float(low), float(high)


def probability_of_improvement_ci(scores_a, scores_b, n_boot: int | None = None, seed: int = 0):
    """P(a > b): the probability that a run of a scores above a run of b on a random task (ties count
    half), averaged over tasks, with a 95% CI. Needs the same tasks for both."""
    pair = [_runs_by_tasks(scores_a), _runs_by_tasks(scores_b)]
    return _interval(
        {"a>b": pair}, lambda x, y: np.array([metrics.probability_of_improvement(x, y)]), n_boot, 0.95, seed
    )


def performance_profiles(score_dict: dict, taus: np.ndarray, n_boot: int | None = None, seed: int = 0):
    """{method: fraction of runs with score > tau} and its 95% bands, for each tau (rliable's profile)."""
    with _seeded_global_rng(seed):
        return rly.create_performance_profile(
            {k: _runs_by_tasks(v) for k, v in score_dict.items()}, taus, reps=n_boot or N_BOOT
        )
