"""Loading any LeRobot v3 dataset through a DatasetConfig: labelling, stats, and the validation errors."""

import numpy as np
import pytest
from dataset_factory import write_dataset

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import DatasetValidationError, load_dataset, policy_stats


def test_own_dataset_loads_from_yaml_without_code_change(wrist_video_dataset, tmp_path):
    cfg_file = tmp_path / "own.yaml"
    cfg_file.write_text(
        f"repo_id: test/ds\nroot: {wrist_video_dataset}\ncamera_keys: [wrist]\nstate_key: observation.state\n"
        "success_from: auto\naction_margin: 0.2\nimage_size: 16\n"
    )
    cfg = DatasetConfig.from_file(cfg_file)
    data = load_dataset(cfg)
    assert data.states.shape == (22, 7) and data.actions.shape == (22, 4)
    assert data.images["observation.images.wrist"].shape == (22, 3, 16, 16)
    assert data.episode_lengths.tolist() == [6, 2, 9, 5]
    assert data.episode_success.all()  # no reward/success columns: every episode is a demo
    np.testing.assert_array_equal(np.flatnonzero(data.rewards), [5, 7, 16, 21])  # last frames
    np.testing.assert_array_equal(data.dones, data.rewards > 0)
    # state[:, 0] encodes 100 * episode + frame: frames are in episode order
    assert data.states[6:8, 0].tolist() == [100, 101]
    batch = data.to_buffer(4, 16, 16).sample(8, np.random.default_rng(0))
    assert batch["observation.images.wrist"].shape == (8, 20, 3, 16, 16)


def test_json_config_and_generator_section(tmp_path):
    (tmp_path / "a.json").write_text('{"repo_id": "x/y", "camera_keys": [], "success_from": "all"}')
    assert DatasetConfig.from_file(tmp_path / "a.json").camera_keys == []
    (tmp_path / "b.yaml").write_text("task: push-v3\ndataset:\n  repo_id: x/z\n  action_margin: 0.1\n")
    assert DatasetConfig.from_file(tmp_path / "b.yaml").action_margin == 0.1
    (tmp_path / "c.yaml").write_text("repo_id: x/z\ncamera: wrist\n")
    with pytest.raises(ValueError, match="unknown DatasetConfig field"):
        DatasetConfig.from_file(tmp_path / "c.yaml")
    with pytest.raises(ValueError, match="success_from"):
        DatasetConfig(success_from="sometimes")


def test_reward_labelling(reward_dataset):
    base = dict(repo_id="test/ds", root=str(reward_dataset), camera_keys=[])
    data = load_dataset(DatasetConfig(**base))  # auto -> next.success column
    assert data.episode_success.tolist() == [True, False, True]
    np.testing.assert_array_equal(np.flatnonzero(data.rewards), [6, 17])  # last frames of episodes 0 and 2
    np.testing.assert_array_equal(np.flatnonzero(data.dones), [6, 17])
    data = load_dataset(DatasetConfig(**base, success_from="episodes", success_episodes=[1]))
    assert data.episode_success.tolist() == [False, True, False]
    np.testing.assert_array_equal(np.flatnonzero(data.rewards), [9])
    data = load_dataset(DatasetConfig(**base, success_from="reward"))
    assert data.episode_success.tolist() == [True, False, True]
    data = load_dataset(DatasetConfig(**base, success_from="all"))
    np.testing.assert_array_equal(np.flatnonzero(data.rewards), [6, 9, 17])


def test_policy_stats_margin(reward_dataset):
    data = load_dataset(DatasetConfig(repo_id="test/ds", root=str(reward_dataset), action_margin=0.2))
    stats = policy_stats(data)
    raw = data.meta_stats["action"]
    span = raw["max"] - raw["min"]
    np.testing.assert_allclose(stats["action"]["min"], raw["min"] - 0.2 * span, rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["max"], raw["max"] + 0.2 * span, rtol=1e-6)
    np.testing.assert_allclose(stats["observation.state"]["mean"], data.states.mean(0), rtol=1e-4, atol=1e-4)
    assert "observation.images.wrist" in stats
    assert np.all(stats["action"]["max"] >= data.actions.max(0))


@pytest.mark.parametrize(
    "write_kwargs,cfg_kwargs,match",
    [
        ({}, {"state_key": "observation.joints"}, r"state_key='observation.joints' is not a feature"),
        ({}, {"action_key": "act"}, r"action_key='act' is not a feature"),
        ({"action_dtype": "int64"}, {}, r"'action' .* has dtype int64"),
        ({"state_shape": (2, 3), "state_dim": 6}, {}, r"'observation.state' .* has shape \(2, 3\)"),
        ({"nan_action_at": (1, 2)}, {}, r"'action' has 1 NaN/inf values in 1 frames \(episodes \[1\]"),
        ({"lengths": [4, 1, 3]}, {}, r"episodes \[1\] have fewer than 2 frames"),
        ({"rewards": True}, {"success_from": "column"}, r"no successful episode"),
        ({}, {"success_from": "column"}, r"no 'next.success' column"),
        ({}, {"camera_keys": ["wrist"]}, r"camera 'observation.images.wrist' .* is not in the dataset"),
        ({}, {"fps": 30}, r"fps=30 but the dataset is recorded at 10 fps"),
        ({}, {"episodes": [0, 7]}, r"episodes \[7\] do not exist"),
    ],
)
def test_validation_errors(tmp_path, write_kwargs, cfg_kwargs, match):
    kwargs = {"camera": None, "lengths": [4, 3, 3], **write_kwargs}
    root = write_dataset(tmp_path / "ds", kwargs.pop("lengths"), **kwargs)
    cfg = DatasetConfig(repo_id="test/ds", root=str(root), **cfg_kwargs)
    with pytest.raises(DatasetValidationError, match=match) as err:
        load_dataset(cfg)
    assert "\n" not in str(err.value)  # one line


def test_cache_too_big(wrist_video_dataset):
    cfg = DatasetConfig(repo_id="test/ds", root=str(wrist_video_dataset), max_cache_gb=1e-6)
    with pytest.raises(DatasetValidationError, match=r"frame cache needs .* GiB \(22 x 3x32x32"):
        load_dataset(cfg)


def test_missing_root(tmp_path):
    with pytest.raises(
        DatasetValidationError, match=r"root='.*nothing' does not exist: check --dataset.root"
    ) as err:
        load_dataset(DatasetConfig(repo_id="test/none", root=str(tmp_path / "nothing")))
    assert "hub" not in str(err.value) and "offline" not in str(err.value).lower()  # a local root


def test_episode_subset_decodes_the_same_frames(wrist_video_dataset):
    full = load_dataset(DatasetConfig(repo_id="test/ds", root=str(wrist_video_dataset)))
    sub = load_dataset(DatasetConfig(repo_id="test/ds", root=str(wrist_video_dataset), episodes=[2, 0]))
    assert sub.episode_index.tolist() == [0, 2] and sub.episode_lengths.tolist() == [6, 9]
    cam = "observation.images.wrist"
    np.testing.assert_array_equal(sub.images[cam][:6], full.images[cam][:6])
    np.testing.assert_array_equal(sub.images[cam][6:], full.images[cam][8:17])
    np.testing.assert_array_equal(sub.states, np.concatenate([full.states[:6], full.states[8:17]]))
