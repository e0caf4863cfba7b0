"""Actions the env cannot execute (issue 27 item 3): a dataset whose actions lie in [-3, 3] (a copy of a
[-1, 1] dataset with its action column and stats scaled by 3: the same robot in other units) is refused
against Meta-World's [-1, 1] box before any update, naming both ranges and the fix; with
`--dataset.rescale_actions=[-1,1]` it trains in the env's units; lerobot-train, with no env, warns."""

import logging
from pathlib import Path

import numpy as np
import pytest
from dataset_factory import scaled_copy, write_dataset
from lerobot.configs import FeatureType, PolicyFeature

from cqnas_lerobot.action_range import ActionRangeError
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import load_dataset, policy_stats
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.train.cli import Trainer, train
from cqnas_lerobot.train.config import CQNASTrainConfig

TINY_POLICY = dict(
    frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False
)
REACH = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state")


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> tuple[Path, Path]:
    """(a 39-dim state dataset with actions in [-1, 1], its copy with actions x 3)."""
    base = tmp_path_factory.mktemp("range")
    unit = write_dataset(base / "unit", [6, 5], state_dim=39, action_dim=4, camera=None, action_range=(-1, 1))
    return unit, scaled_copy(unit, base / "x3", 3.0)


def config(root: Path, out: Path, **dataset) -> CQNASTrainConfig:
    return CQNASTrainConfig(
        dataset=DatasetConfig(repo_id="test/ds", root=str(root), success_from="all", **dataset), env=REACH,
        policy=CQNASConfig(**TINY_POLICY), output_dir=out, offline_steps=2, online_steps=0, batch_size=8,
        eval_episodes=1, video_episodes=0, log_freq=1,
    )  # fmt: skip


def test_actions_outside_the_env_box_are_refused_before_training(datasets, tmp_path, monkeypatch):
    _, x3 = datasets

    def no_update(self):
        raise AssertionError("an update ran on actions the env clips")

    monkeypatch.setattr(Trainer, "update", no_update)
    with pytest.raises(ActionRangeError) as err:
        train(config(x3, tmp_path / "run"))
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("action: the dataset's actions span min [")  # per dimension, each near +-3
    assert "(--env.type=cqnas_metaworld --env.task=reach-v3) executes [-1, 1]" in message
    assert "--dataset.rescale_actions=[-1,1]" in message
    lows = [float(v) for v in message.split("min [")[1].split("]")[0].split(", ")]
    assert all(-3.0 <= v < -2.5 for v in lows), lows
    assert not (tmp_path / "run").exists()  # nothing written: the folder made for the lock is gone


def test_rescale_actions_maps_them_into_the_env_box(datasets, tmp_path):
    unit, x3 = datasets
    data = load_dataset(config(x3, tmp_path / "run", rescale_actions=[-1, 1]).dataset)
    assert np.allclose(data.actions.min(0), -1, atol=1e-6) and np.allclose(data.actions.max(0), 1, atol=1e-6)
    original = load_dataset(config(unit, tmp_path / "u").dataset).actions
    lo, hi = original.min(0), original.max(0)
    assert np.allclose(data.actions, -1 + 2 * (original - lo) / (hi - lo), atol=1e-5)  # linear, per dim
    stats = policy_stats(data)["action"]  # what the policy's normaliser gets: the same range
    assert np.allclose(stats["min"], -1, atol=1e-5) and np.allclose(stats["max"], 1, atol=1e-5)
    assert np.allclose(stats["mean"], data.actions.mean(0), atol=1e-4)
    trainer = Trainer(config(x3, tmp_path / "run", rescale_actions=[-1, 1]))  # the env check passes
    assert trainer.data.actions.max() <= 1.0 + 1e-6
    trainer.eval_envs.close()


def test_lerobot_train_warns_with_the_range(datasets, caplog):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    _, x3 = datasets
    cfg = CQNASConfig(
        **TINY_POLICY, input_features={"observation.state": PolicyFeature(FeatureType.STATE, (39,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
    )  # fmt: skip
    with caplog.at_level(logging.WARNING):
        CQNASPolicy(cfg, dataset_meta=LeRobotDatasetMetadata("test/ds", root=x3))
    warning = next(r.getMessage() for r in caplog.records if "outside [-1, 1]" in r.getMessage())
    assert warning.startswith("test/ds: the dataset's actions span min [") and "no env to check" in warning
