"""One labelling rule under both trainers: the rewards, terminal flags and demo flags the policy computes for
lerobot-train batches (LeRobotDataset + LeRobot's preprocessor + dataset_meta) equal the ones cqnas-train's
loader + sampler give for the same dataset and rule, on random episode lengths and random successes."""

import numpy as np
import pytest
import torch
from dataset_factory import write_dataset
from lerobot.configs.types import FeatureType
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.feature_utils import dataset_to_policy_features

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import load_dataset
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy

RULES = [
    {},  # auto: next.success if present, else every episode
    {"success_from": "all"},
    {"success_from": "reward", "success_threshold": 0.5},
    {"success_from": "episodes", "success_episodes": [1, 3]},
    {"success_from": "column", "reward_from": "column"},
]


BACKUPS = {"n_step": 4, "chunked": 3}  # horizon H of the reward window: 4 (n-step, n = 4), K = 3 (chunked)


def policy_config(meta, backup="n_step", **rule) -> CQNASConfig:
    features = dataset_to_policy_features(meta.features)
    return CQNASConfig(
        device="cpu", frame_stack=2, action_sequence=3, backup=backup, n_step=4, hidden_dim=16, feature_dim=8,
        input_features={k: v for k, v in features.items() if v.type is not FeatureType.ACTION},
        output_features={bl.ACTION: features[bl.ACTION]}, **rule,
    )  # fmt: skip


def lerobot_train_batch(root, policy_cfg: CQNASConfig):
    """Every frame of the dataset as lerobot-train feeds the policy: windows, collate, preprocessor."""
    meta = LeRobotDataset("test/ds", root=root).meta
    ds = LeRobotDataset("test/ds", root=root, delta_timestamps=resolve_delta_timestamps(policy_cfg, meta))
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    pre, _ = make_pre_post_processors(policy_cfg, dataset_stats=ds.meta.stats)
    return pre(batch), ds.meta


@pytest.fixture(scope="module", params=[(0, False), (1, True)], ids=["reward-less", "with-rewards"])
def random_dataset(request, tmp_path_factory):
    """8 episodes of random lengths 2..11, a random half successful (next.success / next.reward columns
    for the second), and lerobot-train's batches over all its frames for each backup."""
    seed, rewards = request.param
    rng = np.random.default_rng(seed)
    lengths = rng.integers(2, 12, size=8).tolist()
    success = tuple(int(e) for e in np.flatnonzero(rng.random(8) < 0.5)) or (0,)
    root = tmp_path_factory.mktemp(f"labels{seed}") / "ds"
    write_dataset(
        root, lengths, camera=None, state_dim=3, rewards=rewards, success_episodes=success, seed=seed
    )
    meta = LeRobotDataset("test/ds", root=root).meta
    batches = {backup: lerobot_train_batch(root, policy_config(meta, backup))[0] for backup in BACKUPS}
    return root, rewards, meta, batches


@pytest.mark.parametrize("rule", RULES, ids=lambda r: "-".join(map(str, r.values())) or "auto")
def test_plugin_labels_equal_the_loaders(random_dataset, rule):
    root, has_rewards, meta, batches = random_dataset
    if not has_rewards and rule.get("success_from") in ("reward", "column"):
        pytest.skip("needs the reward / success columns")
    data = load_dataset(DatasetConfig(repo_id="test/ds", root=str(root), camera_keys=[], **rule))
    assert data.rewards.sum() > 0  # the comparison is not over all-zero rewards
    for backup, batch in batches.items():
        cfg = policy_config(meta, backup, **rule)
        labelled = CQNASPolicy(cfg, dataset_meta=meta).label_rewards(batch)

        # the reference: the loader's per-frame labels, windowed as cqnas-train's sampler does
        buffer = data.to_buffer(cfg.frame_stack, cfg.action_sequence, cfg.horizon)
        t = np.arange(data.num_frames)  # all episodes loaded: flat position == dataset index
        idx, pad = buffer.window_indices(t, buffer.reward_offsets)
        sampled = buffer.gather(t)
        assert labelled["index"].tolist() == t.tolist() and idx.shape == (len(t), BACKUPS[backup])
        rewards = labelled[bl.REWARD].view(len(t), -1).numpy()
        np.testing.assert_array_equal(rewards, data.rewards[idx])
        np.testing.assert_array_equal(rewards, sampled[bl.REWARD].numpy())
        np.testing.assert_array_equal(labelled[bl.REWARD + bl.PAD_SUFFIX].numpy(), pad)
        episode_last = np.repeat(data.episode_starts + data.episode_lengths, data.episode_lengths) - 1
        np.testing.assert_array_equal(labelled["terminal"].numpy(), data.dones[episode_last])
        np.testing.assert_array_equal(labelled[bl.DEMO].numpy(), sampled[bl.DEMO].numpy())


def test_plugin_mc_return_equals_the_samplers(random_dataset):
    """Cal-QL's Monte-Carlo return under lerobot-train (from the episode bounds) is the one cqnas-train's
    sampler sums from the loader's rewards, frame by frame (the sparse success reward)."""
    root, _, meta, batches = random_dataset
    data = load_dataset(DatasetConfig(repo_id="test/ds", root=str(root), camera_keys=[]))
    cfg = policy_config(meta, calql_weight=1.0)
    labelled = CQNASPolicy(cfg, dataset_meta=meta).label_rewards(batches["n_step"])
    buffer = data.to_buffer(cfg.frame_stack, cfg.action_sequence, cfg.horizon)
    buffer.return_gamma = cfg.gamma
    expected = buffer.gather(np.arange(data.num_frames))[bl.MC_RETURN]
    assert (expected > 0).any() and (expected < 1).any()  # discounted returns, not all 0 or 1
    torch.testing.assert_close(labelled[bl.MC_RETURN], expected)


def test_plugin_mc_return_refuses_a_reward_column(random_dataset):
    root, has_rewards, meta, _ = random_dataset
    if not has_rewards:
        pytest.skip("needs the reward column")
    with pytest.raises(ValueError, match="calql_weight > 0 with reward_from='column'"):
        CQNASPolicy(policy_config(meta, calql_weight=1.0, reward_from="column"), dataset_meta=meta)


def test_reward_less_dataset_gets_sparse_success_rewards(random_dataset):
    """What a user of a teleoperated dataset relies on: reward 1 exactly at each episode's last frame."""
    root, has_rewards, meta, batches = random_dataset
    if has_rewards:
        pytest.skip("the reward-less dataset only")
    batch = batches["n_step"]
    assert not isinstance(batch[bl.REWARD], torch.Tensor)  # LeRobot's converter fills in 0.0
    labelled = CQNASPolicy(policy_config(meta), dataset_meta=meta).label_rewards(batch)
    ends = np.asarray(meta.episodes["dataset_to_index"]) - 1
    assert np.flatnonzero(labelled[bl.REWARD][:, 0].numpy()).tolist() == ends.tolist()
    assert labelled[bl.DEMO].all() and labelled["terminal"].all()


def test_nan_in_a_batch_is_refused_naming_key_and_episode(random_dataset):
    """Data the stats did not catch (e.g. a dataset without per-episode stats): the step refuses it, in one
    line, instead of LeRobot's cryptic `index -9223372036854775808 is out of bounds`."""
    root, _, meta, batches = random_dataset
    batch = dict(batches["n_step"])
    batch[bl.OBS_STATE] = batch[bl.OBS_STATE].clone()
    batch[bl.OBS_STATE][-1, 0, 1] = float("inf")
    policy = CQNASPolicy(policy_config(meta), dataset_meta=meta)
    last_episode = int(batch["episode_index"][-1])
    with pytest.raises(
        ValueError, match=rf"'observation.state' has NaN/inf values in episodes \[{last_episode}\]"
    ):
        policy.forward(batch)
