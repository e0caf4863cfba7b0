"""IQM with stratified bootstrap CIs over run records (rliable through cqnas_lerobot.stats)."""

from __future__ import annotations

import itertools
import math
import os

import numpy as np


def score_matrix(records: list[dict], key: str) -> np.ndarray:
    """[tasks, seeds] of `key` (tasks stratify the bootstrap); ragged (partial) results: one stratum."""
    by_task: dict[str, list[float]] = {}
    for r in records:
        if r.get(key) is not None:
            by_task.setdefault(r["task"], []).append(float(r[key]))
    if not by_task:
        return np.zeros((0, 0))
    sizes = {len(v) for v in by_task.values()}
    if len(sizes) == 1:
        return np.array(list(by_task.values()))
    return np.array([x for v in by_task.values() for x in v])[None]


def iqm_ci(records: list[dict], key: str) -> tuple[float, float, float]:
    """IQM [95% CI] of `key` over the records (iqm_interval: exact for <= 5 seeds of one task)."""
    scores = score_matrix(records, key)
    if scores.size == 0:
        return (math.nan, math.nan, math.nan)
    return iqm_interval(scores)


def iqm_gap_ci(a: list[dict], b: list[dict], key: str = "final_success", seed: int = 0):
    """IQM(a) - IQM(b) with a 95% CI: seeds resampled within tasks, independently for a and b (rliable)."""
    from cqnas_lerobot.stats import iqm_difference_ci

    sa, sb = score_matrix(a, key), score_matrix(b, key)
    if sa.size == 0 or sb.size == 0:
        return (math.nan, math.nan, math.nan)
    if _exact(_one_task(sa), _one_task(sb)):
        return iqm_difference_interval(sa, sb)
    return iqm_difference_ci(sa, sb, n_boot=N_DRAWS, seed=seed)


def summarize(results: list[dict], group_keys=("setting", "method")) -> list[dict]:
    """One row per group (in first-seen order): IQM final / offline success with 95% CIs, cost."""
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault(tuple(r[k] for k in group_keys), []).append(r)
    rows = []
    for key, recs in groups.items():
        final, offline = iqm_ci(recs, "final_success"), iqm_ci(recs, "offline_success")
        walls = [r["wall_s"] for r in recs if r.get("wall_s") is not None]
        ups = [r["updates_per_s"] for r in recs if r.get("updates_per_s") is not None]
        sps = [r["online_env_steps_per_s"] for r in recs if r.get("online_env_steps_per_s") is not None]
        rows.append({
            **dict(zip(group_keys, key)), "label": recs[0].get("label", recs[0]["method"]),
            "tasks": sorted({r["task"] for r in recs}), "n_seeds": len({r["seed"] for r in recs}),
            "n_runs": len(recs), "iqm_final": final[0], "final_ci": [final[1], final[2]],
            "iqm_offline": offline[0], "offline_ci": [offline[1], offline[2]],
            "mean_final": float(np.mean([r["final_success"] for r in recs])),
            "wall_s_per_run": float(np.mean(walls)) if walls else None,
            "updates_per_s": float(np.mean(ups)) if ups else None,
            "online_env_steps_per_s": float(np.mean(sps)) if sps else None,
            "command": recs[0].get("command"),
        })  # fmt: skip
    return rows


# ------------------------------------------------------------------------------------- intervals in the write-ups
EXACT_MAX_SEEDS = 5  # up to this many runs per group the bootstrap is enumerated: all n^n resamples
# otherwise rliable's stratified bootstrap with this many draws (the tests set fewer)
N_DRAWS = int(os.environ.get("CQNAS_BOOTSTRAP_REPS", 10_000))


def _one_task(scores) -> np.ndarray | None:
    """The runs of one task as a vector, or None (several tasks: stratified, left to rliable)."""
    s = np.asarray(scores, float)
    if s.ndim == 2 and s.shape[0] == 1:
        s = s[0]
    return s if s.ndim == 1 else None


def _resamples(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every bootstrap resample of n runs as (counts [m, n], weight [m]): the distinct multisets of run
    indices, each weighted by how many of the n^n ordered resamples give it (n! / prod(counts!))."""
    counts = np.array(
        [np.bincount(c, minlength=n) for c in itertools.combinations_with_replacement(range(n), n)]
    )
    fact = np.array([math.factorial(k) for k in range(n + 1)], dtype=np.int64)
    return counts, math.factorial(n) // np.prod(fact[counts], axis=1)


def _iqm_of_resamples(x: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """IQM (rliable's 25% trimmed mean) of each resample."""
    from scipy.stats import trim_mean

    return trim_mean(np.sort(np.repeat(x[None], len(counts), 0)[_expand(counts)], axis=1), 0.25, axis=1)


def _expand(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fancy index picking each resample's runs ([m, n] of indices) from a [m, n] tiling of the runs."""
    m, n = counts.shape
    idx = np.array([np.repeat(np.arange(n), c) for c in counts])
    return np.arange(m)[:, None], idx


def _percentiles(values: np.ndarray, weights: np.ndarray, qs=(2.5, 97.5)) -> list[float]:
    """np.percentile (linear) of the array that repeats values[i] weights[i] times, without building it."""
    order = np.argsort(values, kind="stable")
    v, cum = values[order], np.cumsum(weights[order])
    total = int(cum[-1])
    out = []
    for q in qs:
        h = (total - 1) * q / 100.0
        lo = int(math.floor(h))
        at = lambda k: v[np.searchsorted(cum, k, side="right")]  # noqa: E731
        vlo, vhi = at(lo), at(min(lo + 1, total - 1))
        out.append(float(vlo + (h - lo) * (vhi - vlo)))
    return out


def _exact(*groups) -> bool:
    return all(g is not None and 1 <= len(g) <= EXACT_MAX_SEEDS for g in groups)


def iqm_interval(scores) -> tuple[float, float, float]:
    """(IQM, 95% percentile interval): exact over all n^n resamples for <= 5 runs of one task, else rliable's
    stratified bootstrap with N_DRAWS draws."""
    from cqnas_lerobot.stats import iqm, stratified_bootstrap_ci

    x = _one_task(scores)
    if not _exact(x):
        return stratified_bootstrap_ci(scores, n_boot=N_DRAWS)
    counts, w = _resamples(len(x))
    return (iqm(x), *_percentiles(_iqm_of_resamples(x, counts), w))


def iqm_difference_interval(a, b) -> tuple[float, float, float]:
    """IQM(a) - IQM(b), the two groups resampled independently (exact for <= 5 runs each, one task)."""
    from cqnas_lerobot.stats import iqm, iqm_difference_ci

    x, y = _one_task(a), _one_task(b)
    if not _exact(x, y):
        return iqm_difference_ci(a, b, n_boot=N_DRAWS)
    (ca, wa), (cb, wb) = _resamples(len(x)), _resamples(len(y))
    diff = _iqm_of_resamples(x, ca)[:, None] - _iqm_of_resamples(y, cb)[None]
    return (iqm(x) - iqm(y), *_percentiles(diff.ravel(), np.outer(wa, wb).ravel()))


def paired_difference_interval(a, b) -> tuple[float, float, float]:
    """IQM(a) - IQM(b) where a[i] and b[i] measure one run (one policy in two modes, a hybrid and the ACT it
    started from): the runs are resampled together (exact for <= 5 runs, one task)."""
    from cqnas_lerobot.stats import iqm, paired_iqm_difference_ci

    x, y = _one_task(a), _one_task(b)
    if not _exact(x, y) or len(x) != len(y):
        return paired_iqm_difference_ci(a, b, n_boot=N_DRAWS)
    counts, w = _resamples(len(x))
    diff = _iqm_of_resamples(x, counts) - _iqm_of_resamples(y, counts)
    return (iqm(x) - iqm(y), *_percentiles(diff, w))


def improvement_interval(a, b) -> tuple[float, float, float]:
    """P(a run of a scores above a run of b), ties half (rliable's probability of improvement), 95% interval
    with the groups resampled independently (exact for <= 5 runs each, one task)."""
    from cqnas_lerobot.stats import probability_of_improvement_ci

    x, y = _one_task(a), _one_task(b)
    if not _exact(x, y):
        return probability_of_improvement_ci(a, b, n_boot=N_DRAWS)
    g = (x[:, None] > y[None]) + 0.5 * (x[:, None] == y[None])
    (ca, wa), (cb, wb) = _resamples(len(x)), _resamples(len(y))
    p = ca @ g @ cb.T / (len(x) * len(y))
    return (float(g.mean()), *_percentiles(p.ravel(), np.outer(wa, wb).ravel()))
