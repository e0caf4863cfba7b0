"""A user's own dataset trains under both trainers unchanged: no reward or success columns, a camera named
'front' at 64x64 (no preset has it), a 7-dim state, 5-dim joint targets in [-3, 3]; NaN actions are refused
with a one-line error naming the key and the episode, before any training step."""

import json
import sys
from pathlib import Path

import pytest
from dataset_factory import write_dataset

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import DatasetValidationError
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.train.cli import train
from cqnas_lerobot.train.config import CQNASTrainConfig

OWN = dict(camera="front", image_hw=(64, 64), state_dim=7, action_dim=5, action_range=(-3.0, 3.0))
TINY = dict(frame_stack=2, action_sequence=3, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False)


@pytest.fixture(scope="module")
def own_dataset(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("own") / "ds", [9, 6, 11, 7], **OWN)


@pytest.fixture(scope="module")
def nan_dataset(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("nan") / "ds", [5, 6, 4], nan_action_at=(1, 2), **OWN)


def run_lerobot_train(root: Path, out: Path, steps: int) -> None:
    """lerobot-train itself (its main(), in this process: no second interpreter start-up)."""
    from lerobot.scripts import lerobot_train

    args = [
        "lerobot-train", "--policy.type=cqnas", "--dataset.repo_id=test/ds", f"--dataset.root={root}",
        *[f"--policy.{k}={v}" for k, v in TINY.items()], "--policy.backup=n_step", "--policy.n_step=2",
        f"--steps={steps}", "--batch_size=4", "--num_workers=0", f"--save_freq={steps}", "--log_freq=1",
        f"--output_dir={out}",
    ]  # fmt: skip
    saved, sys.argv = sys.argv, args
    try:
        lerobot_train.main()
    finally:
        sys.argv = saved


def test_cqnas_train_offline_only_without_env(own_dataset, tmp_path):
    """--online_steps=0 --eval_episodes=0: no env is built or checked (the default Meta-World env would not
    match this dataset), the offline phase runs, the policy is exported with the labelling it used."""
    cfg = CQNASTrainConfig(
        dataset=DatasetConfig(repo_id="test/ds", root=str(own_dataset)),
        policy=CQNASConfig(**TINY),
        output_dir=tmp_path / "run", offline_steps=4, online_steps=0, eval_episodes=0, batch_size=4, log_freq=1,
    )  # fmt: skip
    summary = train(cfg)
    assert summary["updates"] == 4 and summary["demos"] == 4 and summary["offline_success"] is None
    policy = CQNASPolicy.from_pretrained(summary["policy_dir"])
    assert policy.config.input_features["observation.images.front"].shape == (3, 64, 64)
    assert policy.config.input_features["observation.state"].shape == (7,)
    assert policy.config.success_from == "auto" and policy.config.reward_from == "success"
    metrics = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(metrics) == 4 and all(m["loss"] == m["loss"] for m in metrics)  # finite losses


def test_cqnas_train_refuses_online_steps_without_env(own_dataset, tmp_path):
    cfg = CQNASTrainConfig(
        dataset=DatasetConfig(repo_id="test/ds", root=str(own_dataset)), policy=CQNASConfig(**TINY),
        output_dir=tmp_path / "run", online_steps=10, eval_episodes=0,
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"--eval_episodes=0 \(no env\) but --online_steps=10"):
        train(cfg)


def test_lerobot_train_on_reward_less_dataset(own_dataset, tmp_path):
    out = tmp_path / "lerobot"
    run_lerobot_train(own_dataset, out, steps=3)
    folder = out / "checkpoints" / "last" / "pretrained_model"
    policy = CQNASPolicy.from_pretrained(folder)
    assert policy.config.input_features["observation.images.front"].shape == (3, 64, 64)
    stats = json.loads((folder / "train_config.json").read_text())
    assert stats["steps"] == 3


def test_nan_action_is_refused_by_both_trainers_in_one_line(nan_dataset, tmp_path):
    cfg = CQNASTrainConfig(
        dataset=DatasetConfig(repo_id="test/ds", root=str(nan_dataset)), policy=CQNASConfig(**TINY),
        output_dir=tmp_path / "cqnas", offline_steps=4, online_steps=0, eval_episodes=0,
    )  # fmt: skip
    with pytest.raises(
        DatasetValidationError, match=r"'action' has 1 NaN/inf values .*episodes \[1\]"
    ) as err:
        train(cfg)
    assert "\n" not in str(err.value)

    with pytest.raises(ValueError, match=r"'action' has NaN/inf values in episodes \[1\]") as err:
        run_lerobot_train(nan_dataset, tmp_path / "lerobot", steps=3)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "lerobot" / "checkpoints").exists()  # refused before any step
