"""IQM with stratified bootstrap CIs over run records (rliable through cqnas_lerobot.stats)."""

from __future__ import annotations

import math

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
    from cqnas_lerobot.stats import stratified_bootstrap_ci

    scores = score_matrix(records, key)
    if scores.size == 0:
        return (math.nan, math.nan, math.nan)
    return stratified_bootstrap_ci(scores)


def iqm_gap_ci(a: list[dict], b: list[dict], key: str = "final_success", seed: int = 0):
    """IQM(a) - IQM(b) with a 95% CI: seeds resampled within tasks, independently for a and b (rliable)."""
    from cqnas_lerobot.stats import iqm_difference_ci

    sa, sb = score_matrix(a, key), score_matrix(b, key)
    if sa.size == 0 or sb.size == 0:
        return (math.nan, math.nan, math.nan)
    return iqm_difference_ci(sa, sb, seed=seed)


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
