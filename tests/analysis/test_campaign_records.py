"""The campaign's committed records (results/campaign/...) read back as tables for the notebook."""

import json

import numpy as np

from cqnas_lerobot.analysis.campaign_records import load_records, record_curves, record_modes


def _write(root, noise, method, seed, **record):
    path = root / noise / "runs" / "state" / method / "push-v3" / f"seed{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"noise": noise, "task": "push-v3", "method": method, "seed": seed, **record}))


def test_records_become_one_row_per_run_and_one_per_evaluation(tmp_path):
    curve = [{"phase": "offline", "update": 3, "env_step": 0, "success_rate": 0.25},
             {"phase": "online", "update": 8, "env_step": 10, "success_rate": 0.5}]  # fmt: skip
    # an offline phase evaluated twice (eval_freq < offline_steps): only its end is the curve's step 0
    longer = [{"phase": "offline", "update": 2, "env_step": 0, "success_rate": 0.9}, *curve]
    _write(tmp_path, "noisy", "cqnas_k4", 1, label="CQN-AS K=4", final_success=0.5, online_episodes=4,
           online_successes=3, curve=longer)  # fmt: skip
    modes = {
        "ensemble16": {"success": 0.75, "successes": []},
        "open_loop4": {"success": 0.8, "successes": []},
    }
    _write(
        tmp_path, "noisy", "act", 0, label="ACT", final_success=0.75, env_steps=0, modes=modes
    )  # offline only
    _write(tmp_path, "very_noisy", "cqnas_k4", 0, label="CQN-AS K=4", final_success=0.0, online_episodes=0,
           online_successes=0, curve=curve[:1])  # fmt: skip
    (tmp_path / "summary.json").write_text("{}")  # the report, not a run

    runs = load_records(tmp_path)
    assert list(zip(runs.noise, runs.method, runs.seed)) == [
        ("noisy", "act", 0), ("noisy", "cqnas_k4", 1), ("very_noisy", "cqnas_k4", 0)]  # fmt: skip
    assert runs.online_solved.iloc[1] == 0.75
    assert np.isnan(runs.online_solved.iloc[0]) and np.isnan(
        runs.online_solved.iloc[2]
    )  # none run / none online
    curves = record_curves(runs)
    assert list(zip(curves.label, curves.env_step, curves.success)) == [
        ("CQN-AS K=4", 0, 0.25), ("CQN-AS K=4", 10, 0.5), ("CQN-AS K=4", 0, 0.25)]  # fmt: skip
    assert "ACT" not in set(curves.label)  # offline only: plotted as its level
    assert list(zip(*(record_modes(runs)[c] for c in ("label", "mode", "success")))) == [
        ("ACT", "ensemble16", 0.75), ("ACT", "open_loop4", 0.8)]  # fmt: skip
