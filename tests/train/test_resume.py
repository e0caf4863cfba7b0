"""--resume=true: refused without a checkpoint (unless a fresh start is asked for), a finished run extended to a
larger budget (or refused below what it ran, without rewriting its config), true counters in the log, logs
without repeated rows, only the newest checkpoints kept, metrics.jsonl even when log_freq > steps."""

import json

import pytest
import torch
from small_run import TINY_POLICY, small_config

from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train.cli import train
from cqnas_lerobot.train.run_log import read_jsonl


def test_resume_without_checkpoint_is_refused_before_any_work(reach_state_dataset, tmp_path):
    typo = tmp_path / "rnu"
    with pytest.raises(
        RuntimeError, match=r"--resume=true but .*rnu/checkpoints holds no checkpoint.*--allow_fresh_start"
    ):
        train(small_config(reach_state_dataset, typo, resume=True))
    assert not typo.exists()  # nothing was written


def test_finished_run_is_extended_to_a_larger_budget(reach_state_dataset, tmp_path, capfd):
    out = tmp_path / "run"
    first = train(small_config(reach_state_dataset, out))
    assert first["online_steps"] == 20 and first["updates"] == 26
    assert [m["update"] for m in read_jsonl(out / "metrics.jsonl")] == [6, 26]  # log_freq 1000 > steps
    capfd.readouterr()

    summary = train(small_config(reach_state_dataset, out, resume=True, online_steps=30))
    log = capfd.readouterr().err
    assert "at update 26, env step 20" in log  # the restored counters, not the fresh trainer's zeros
    assert summary["online_steps"] == 30 and summary["updates"] == 36
    evals = read_jsonl(out / "eval.jsonl")
    assert [(e["phase"], e["env_step"], e.get("final", False)) for e in evals] == [
        ("offline", 0, True),
        ("online", 20, False),  # the old final evaluation stays, as an ordinary one
        ("online", 30, True),
    ]
    updates = [m["update"] for m in read_jsonl(out / "metrics.jsonl")]
    assert updates == sorted(set(updates)) and updates[-1] == 36  # no repeated rows
    for config in (out / "train_config.json", out / "policy" / "train_config.json"):
        assert json.loads(config.read_text())["online_steps"] == 30
    checkpoints = sorted(p.name for p in (out / "checkpoints").iterdir() if p.name != "last")
    assert checkpoints == ["0000031_0000025", "0000036_0000030"]  # keep_checkpoints=2

    # a budget below what the run already did is refused, and its config keeps the true budget
    with pytest.raises(RuntimeError, match="--online_steps=10 is below the 30 online env steps"):
        train(small_config(reach_state_dataset, out, resume=True, online_steps=10))
    assert json.loads((out / "train_config.json").read_text())["online_steps"] == 30


def test_resume_keeps_the_hard_target_copy_schedule(reach_state_dataset, tmp_path):
    """Hard target copies every 4 updates: restored at update 7, the next update (8) copies, as it would
    have without the stop (the policy's update counter came back at 0: the copy would wait until update 11)."""
    from cqnas_lerobot.train import checkpoint as ckpt
    from cqnas_lerobot.train.cli import prepare

    policy = dict(TINY_POLICY, critic_target_tau=1.0, critic_target_update_freq=4)
    out = tmp_path / "run"
    cfg = dict(offline_steps=7, online_steps=0, save_freq=7, eval_episodes=0)
    train(small_config(reach_state_dataset, out, policy=CQNASConfig(**policy), **cfg))
    trainer = prepare(
        small_config(reach_state_dataset, out, policy=CQNASConfig(**policy), resume=True, **cfg)
    )
    trainer.restore(ckpt.latest_checkpoint(out))
    assert trainer.state.update == 7

    def target_is_online() -> bool:
        pairs = zip(trainer.policy.critic.parameters(), trainer.policy.critic_target.parameters())
        return all(torch.equal(a, b) for a, b in pairs)

    assert not target_is_online()  # 3 updates since the copy at update 4
    trainer.update()
    assert target_is_online()  # update 8: copied
