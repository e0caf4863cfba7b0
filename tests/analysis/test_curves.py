"""Run folders, curves and their aggregation across seeds, against hand-computed references."""

import json

import numpy as np
import pytest

from cqnas_lerobot.analysis.curves import (
    Curve,
    aggregate_curves,
    bootstrap_mean_band,
    final_scores,
    find_runs,
    load_run,
    metric_curve,
    run_curve,
    score_summary,
)
from cqnas_lerobot.stats import iqm


def _evals(offline, online, n_off):
    """eval.jsonl rows: offline (update, success), then online (env_step, success); the last of each
    phase is also written again as the final row, as cqnas-train does."""
    rows = [{"phase": "offline", "update": u, "env_step": 0, "success_rate": s} for u, s in offline]
    rows.append({**rows[-1], "final": True})
    rows += [{"phase": "online", "update": n_off + e, "env_step": e, "success_rate": s} for e, s in online]
    rows.append({**rows[-1], "final": True})
    return rows


def _write_run(path, evals, metrics=(), seed=0, summary=None):
    path.mkdir(parents=True)
    (path / "eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in evals))
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in metrics))
    (path / "train_config.json").write_text(json.dumps({"seed": seed}))
    if summary is not None:
        (path / "summary.json").write_text(json.dumps(summary))
    return path


def test_run_curve_x_axis_and_duplicates():
    c = run_curve(_evals([(50, 0.1), (100, 0.2)], [(50, 0.5), (100, 0.75)], 100))
    np.testing.assert_array_equal(c.x, [50, 100, 150, 200])
    np.testing.assert_array_equal(c.y, [0.1, 0.2, 0.5, 0.75])
    assert c.offline_end == 100
    dup = _evals([(100, 0.2)], [(100, 0.5)], 100)
    dup[-1]["success_rate"] = 0.6  # the final evaluation at the same x wins
    assert run_curve(dup).y.tolist() == [0.2, 0.6]
    assert run_curve(dup, metric="update").y.tolist() == [100.0, 200.0]


def test_aggregate_same_grid_is_the_plain_mean():
    a = Curve(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 1.0]), 1.0)
    b = Curve(np.array([0.0, 1.0, 2.0]), np.array([1.0, 0.5, 0.0]), 1.0)
    agg = aggregate_curves([a, b], n_boot=4000)
    np.testing.assert_array_equal(agg.x, [0, 1, 2])
    np.testing.assert_allclose(agg.mean, [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(agg.n, [2, 2, 2])
    # two runs: a resampled mean is a, (a+b)/2 or b with probabilities 1/4, 1/2, 1/4 -> the 95% band spans both
    np.testing.assert_allclose(agg.lo, [0.0, 0.5, 0.0])
    np.testing.assert_allclose(agg.hi, [1.0, 0.5, 1.0])
    one = aggregate_curves([a])
    np.testing.assert_allclose(one.lo, a.y)
    np.testing.assert_allclose(one.hi, a.y)


def test_aggregate_interpolates_inside_each_run_only():
    a = Curve(np.array([0.0, 10.0]), np.array([0.0, 1.0]), 0.0)
    b = Curve(np.array([0.0, 4.0]), np.array([1.0, 1.0]), 4.0)
    agg = aggregate_curves([a, b])
    np.testing.assert_array_equal(agg.x, [0, 4, 10])
    np.testing.assert_allclose(agg.values[0], [0.0, 0.4, 1.0])
    assert np.isnan(agg.values[1, 2]) and agg.n.tolist() == [2, 2, 1]
    np.testing.assert_allclose(agg.mean, [0.5, 0.7, 1.0])
    assert agg.offline_end == 2.0  # median of the runs' boundaries
    with pytest.raises(ValueError):
        aggregate_curves([])


def test_bootstrap_band_against_brute_force():
    values = np.array([[0.0, 0.2], [0.4, 0.6], [1.0, 1.0]])
    lo, hi = bootstrap_mean_band(values, ci=0.9, n_boot=20000, seed=1)
    # exact distribution of the mean of 3 draws with replacement from 3 runs (27 equally likely draws)
    draws = np.array(np.meshgrid(*[range(3)] * 3)).reshape(3, -1).T
    means = values[draws].mean(1)  # [27, X]
    for j in range(2):
        order = np.sort(means[:, j])
        cdf = np.arange(1, 28) / 27
        assert lo[j] == pytest.approx(order[np.searchsorted(cdf, 0.05)], abs=0.05)
        assert hi[j] == pytest.approx(order[np.searchsorted(cdf, 0.95)], abs=0.05)
    with pytest.raises(ValueError, match="ci"):
        bootstrap_mean_band(values, ci=95)


def test_metric_curve():
    rows = [
        {"phase": "offline", "update": 10, "td_loss": 2.0},
        {"phase": "offline", "update": 20, "td_loss": 1.0, "q_mean": 0.1},
        {"phase": "online", "update": 30, "env_step": 10, "td_loss": 0.5},
    ]
    c = metric_curve(rows, "td_loss")
    assert c.x.tolist() == [10, 20, 30] and c.y.tolist() == [2.0, 1.0, 0.5] and c.offline_end == 20
    assert metric_curve(rows, "q_mean").x.tolist() == [20]
    with pytest.raises(ValueError, match="td_loss"):
        metric_curve(rows, "nope")


def test_runs_from_folders_final_scores_and_iqm(tmp_path):
    finals = [0.0, 0.25, 0.5, 1.0]
    for seed, s in enumerate(finals):
        _write_run(tmp_path / "group" / f"seed{seed}", _evals([(10, 0.1 * seed)], [(20, s)], 10),
                   metrics=[{"phase": "offline", "update": 5, "td_loss": 1.0}], seed=seed,
                   summary={"online_episodes": 3, "online_successes": seed})  # fmt: skip
    (tmp_path / "group" / "not_a_run").mkdir()
    lone = _write_run(tmp_path / "lone", _evals([(10, 0.3)], [(20, 0.4)], 10), seed=9)
    dirs = find_runs(f"{tmp_path / 'group'}, {lone},")
    assert [d.name for d in dirs] == ["seed0", "seed1", "seed2", "seed3", "lone"]
    runs = [load_run(d) for d in dirs[:4]]
    assert [r.seed for r in runs] == [0, 1, 2, 3] and runs[1].metrics[0]["td_loss"] == 1.0
    scores = final_scores(runs)
    assert scores["online_success"].tolist() == finals
    assert scores["offline_success"].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert scores["online_successes"].tolist() == [0, 1, 2, 3]
    summary = score_summary(runs)
    assert summary.loc["online", "runs"] == 4
    assert summary.loc["online", "mean"] == pytest.approx(np.mean(finals))
    assert summary.loc["online", "iqm"] == pytest.approx(iqm(np.array(finals)))  # mean of 0.25 and 0.5
    assert summary.loc["online", "ci_low"] <= summary.loc["online", "iqm"] <= summary.loc["online", "ci_high"]
    with pytest.raises(FileNotFoundError, match="eval.jsonl"):
        load_run(tmp_path / "group" / "not_a_run")
