"""Cal-QL's calibration in a whole cqnas-train run: the Monte-Carlo return reaches the loss through LeRobot's
preprocessor, in the offline phase and online (where successful online episodes join the demos)."""

import dataclasses

from small_run import small_config

from cqnas_lerobot.train.cli import train
from cqnas_lerobot.train.run_log import read_jsonl


def test_calibration_loss_is_logged_in_both_phases(reach_state_dataset, tmp_path):
    cfg = small_config(reach_state_dataset, tmp_path / "run", log_freq=2, save_freq=100)
    # the support [0.5, 1.5]: the untrained critic's values (the support's mean) lie above every return (<= 1)
    cfg.policy = dataclasses.replace(cfg.policy, calql_weight=1.0, v_min=0.5, v_max=1.5)
    train(cfg)
    rows = [r for r in read_jsonl(tmp_path / "run" / "metrics.jsonl") if "update" in r and "loss" in r]
    assert {r["phase"] for r in rows} == {"offline", "online"}
    # the term acts wherever the best bin is above its return: here at every logged update
    assert all(r["calibration_loss"] > 0 for r in rows)
