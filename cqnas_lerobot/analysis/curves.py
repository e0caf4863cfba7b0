"""Learning curves of cqnas-train run folders (eval.jsonl), aggregated across seeds with bootstrap bands.

A run's x axis is the one of its own learning_curve.png: offline updates, then the number of offline
updates plus online environment steps.

    runs = [load_run(d) for d in find_runs("outputs/nb/runs")]
    curve = aggregate_curves([run_curve(r.evals) for r in runs], ci=0.95)     # evaluation success
    loss = aggregate_curves([metric_curve(r.metrics, "td_loss") for r in runs])  # training metrics
    final_scores(runs), score_summary(runs)   # per run; IQM + stratified bootstrap CI (cqnas_lerobot.stats)
"""

from __future__ import annotations

import contextlib
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cqnas_lerobot.stats import stratified_bootstrap_ci
from cqnas_lerobot.train.run_log import read_jsonl


@dataclass
class Run:
    name: str
    path: Path
    evals: list[dict]
    metrics: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)

    @property
    def seed(self) -> int | None:
        return self.config.get("seed")


@dataclass
class Curve:
    """One run's curve: x (sorted, unique), y, and the x where the online phase starts."""

    x: np.ndarray
    y: np.ndarray
    offline_end: float


@dataclass
class AggregateCurve:
    """Across runs on the union of their x: mean, [lo, hi] band, number of runs n and the per-run values."""

    x: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n: np.ndarray
    values: np.ndarray  # [runs, x], NaN outside a run's range
    offline_end: float


def load_run(run_dir: str | Path) -> Run:
    """A cqnas-train run folder: eval.jsonl (required); metrics.jsonl, summary.json and train_config.json
    if present (summary.json is written when a run finishes)."""
    path = Path(run_dir)
    evals = read_jsonl(path / "eval.jsonl")
    if not evals:
        raise FileNotFoundError(
            f"{path}: no eval.jsonl rows; is this a cqnas-train run folder (--output_dir)?"
        )

    def read(name: str) -> dict:
        f = path / name
        return json.loads(f.read_text()) if f.is_file() else {}

    return Run(
        path.name,
        path,
        evals,
        read_jsonl(path / "metrics.jsonl"),
        read("summary.json"),
        read("train_config.json"),
    )


def find_runs(spec: str) -> list[Path]:
    """Run folders from 'dir,dir,...'; a folder that is not itself a run contributes its run subfolders."""
    out: list[Path] = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        p = Path(item).expanduser()
        if (p / "eval.jsonl").is_file():
            out.append(p)
        elif p.is_dir():
            out += sorted(d for d in p.iterdir() if (d / "eval.jsonl").is_file())
    return out


def run_curve(evals: list[dict], metric: str = "success_rate") -> Curve:
    """x: offline rows at their update, online rows at (last offline update + env_step); rows at the same x
    (a periodic evaluation and the phase-end one) keep the last."""
    offline = [e for e in evals if e["phase"] == "offline"]
    n_off = max((e["update"] for e in offline), default=0)
    points: dict[float, float] = {}
    for e in evals:
        x = e["update"] if e["phase"] == "offline" else n_off + e["env_step"]
        points[float(x)] = float(e[metric])
    xs = np.array(sorted(points))
    return Curve(xs, np.array([points[x] for x in xs]), float(n_off))


def metric_curve(metrics: list[dict], key: str, offline_end: float | None = None) -> Curve:
    """A training metric of metrics.jsonl (td_loss, q_mean, ...) against the update count; rows without
    `key` are skipped. offline_end: the last offline update (default: from the rows' phases)."""
    rows = [m for m in metrics if key in m and m[key] is not None]
    if not rows:
        raise ValueError(f"no metrics row has '{key}'; keys: {sorted({k for m in metrics for k in m})}")
    points = {float(m["update"]): float(m[key]) for m in rows}
    xs = np.array(sorted(points))
    if offline_end is None:
        offline_end = max((m["update"] for m in metrics if m.get("phase") == "offline"), default=0)
    return Curve(xs, np.array([points[x] for x in xs]), float(offline_end))


def final_scores(runs: list[Run]) -> pd.DataFrame:
    """Per run: seed, the final evaluation success of each phase and the online episodes / successes."""
    rows = []
    for r in runs:
        final = {e["phase"]: e for e in r.evals if e.get("final")}
        rows.append(
            {
                "run": r.name,
                "seed": r.seed,
                "offline_success": final.get("offline", {}).get("success_rate", np.nan),
                "online_success": final.get("online", {}).get("success_rate", np.nan),
                "online_episodes": r.summary.get("online_episodes"),
                "online_successes": r.summary.get("online_successes"),
            }
        )
    return pd.DataFrame(rows)


def score_summary(runs: list[Run], confidence: float = 0.95, n_boot: int = 2000) -> pd.DataFrame:
    """Per phase: runs, mean, IQM and the stratified bootstrap CI of the IQM (rliable's aggregate, one
    task) of the final evaluation success over runs."""
    scores = final_scores(runs)
    rows = []
    for phase in ("offline", "online"):
        values = scores[f"{phase}_success"].dropna().to_numpy(float)
        if not len(values):
            continue
        mid, lo, hi = stratified_bootstrap_ci(values, n_boot=n_boot, confidence=confidence)
        rows.append(
            {
                "phase": phase,
                "runs": len(values),
                "mean": values.mean(),
                "iqm": mid,
                "ci_low": lo,
                "ci_high": hi,
            }
        )
    return pd.DataFrame(rows).set_index("phase") if rows else pd.DataFrame()


def bootstrap_mean_band(
    values: np.ndarray, ci: float = 0.95, n_boot: int = 2000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap band of the mean over runs, values [R, X] (NaN: missing). Whole runs are
    resampled with replacement (the same draw for every x, so the band follows the curves). [lo, hi] [X]."""
    if not 0.0 < ci < 1.0:
        raise ValueError(f"ci={ci} must be in (0, 1), e.g. 0.95")
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(values), size=(n_boot, len(values)))
    with _quiet_nan_warnings():
        means = np.nanmean(values[draws], axis=1)  # [n_boot, X]
        lo, hi = np.nanpercentile(means, [100 * (1 - ci) / 2, 100 * (1 + ci) / 2], axis=0)
    return lo, hi


def aggregate_curves(
    curves: list[Curve], ci: float = 0.95, n_boot: int = 2000, seed: int = 0
) -> AggregateCurve:
    """Mean and bootstrap band across runs. Each run is linearly interpolated onto the union of the x
    values inside its own range (runs evaluated at the same points are used as they are)."""
    if not curves:
        raise ValueError("aggregate_curves needs at least one run")
    x = np.unique(np.concatenate([c.x for c in curves]))
    values = np.full((len(curves), len(x)), np.nan)
    for i, c in enumerate(curves):
        inside = (x >= c.x[0]) & (x <= c.x[-1])
        values[i, inside] = np.interp(x[inside], c.x, c.y)
    n = np.sum(~np.isnan(values), axis=0)
    with _quiet_nan_warnings():
        mean = np.nanmean(values, axis=0)
    lo, hi = bootstrap_mean_band(values, ci, n_boot, seed)
    offline_end = float(np.median([c.offline_end for c in curves]))
    return AggregateCurve(x, mean, lo, hi, n, values, offline_end)


@contextlib.contextmanager
def _quiet_nan_warnings():
    """All-NaN columns (x outside every resampled run) give NaN without 'Mean of empty slice' warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield
