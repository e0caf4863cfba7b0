"""Hand-made OfflineData and a small saved CQN-AS policy, shared by the analysis tests (a module of its own:
every test folder has a conftest.py, so `from conftest import` picks whichever was imported first)."""

from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.data.loader import OfflineData
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy, make_cqnas_pre_post_processors


def make_data(
    lengths, action_dim=4, state_dim=5, seed=0, success=None, rewards=None, actions=None
) -> OfflineData:
    """OfflineData with the given episode lengths (random or given actions in [-1, 1], random states);
    episode indices 10, 11, ...; success defaults to every other episode, rewards to the sparse label."""
    rng = np.random.default_rng(seed)
    n = int(sum(lengths))
    success = np.arange(len(lengths)) % 2 == 0 if success is None else np.asarray(success, bool)
    ends = np.cumsum(lengths)
    dones = np.zeros(n, bool)
    dones[ends[success] - 1] = True
    return OfflineData(
        repo_id="local/hand_made",
        fps=10,
        actions=(rng.uniform(-1, 1, (n, action_dim)) if actions is None else actions).astype(np.float32),
        rewards=(dones.astype(np.float32) if rewards is None else np.asarray(rewards, np.float32)),
        dones=dones,
        episode_index=np.arange(10, 10 + len(lengths)),
        episode_lengths=np.asarray(lengths, np.int64),
        episode_success=success,
        states=None if state_dim is None else rng.normal(size=(n, state_dim)).astype(np.float32),
        state_key=None if state_dim is None else bl.OBS_STATE,
    )


def save_policy(
    path: Path, state_dim=5, action_dim=4, action_sequence=3, seed=0, random_head=True, **kw
) -> Path:
    """A randomly initialised state-only CQN-AS policy with its processors, saved as a run's policy/ is.
    Action stats [-1, 1] (the normaliser leaves actions as they are). The critic's output head starts at
    zero (every bin tied, broken at random when acting): with random_head it gets random weights, so that the
    bins differ."""
    torch.manual_seed(seed)
    cfg = CQNASConfig(
        device="cpu",
        input_features={bl.OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))},
        output_features={bl.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))},
        frame_stack=1,
        action_sequence=action_sequence,
        levels=2,
        bins=3,
        atoms=11,
        hidden_dim=32,
        feature_dim=16,
        push_to_hub=False,
        **kw,
    )
    stats = {
        bl.OBS_STATE: {
            "mean": torch.zeros(state_dim),
            "std": torch.ones(state_dim),
            "min": -torch.ones(state_dim),
            "max": torch.ones(state_dim),
        },  # fmt: skip
        bl.ACTION: {
            "mean": torch.zeros(action_dim),
            "std": torch.ones(action_dim),
            "min": -torch.ones(action_dim),
            "max": torch.ones(action_dim),
        },  # fmt: skip
    }
    policy = CQNASPolicy(cfg, dataset_stats=stats)
    with torch.no_grad():
        for p in policy.critic.parameters() if random_head else []:
            if not p.any():
                p.normal_(0.0, 0.5)
        policy.critic_target.load_state_dict(policy.critic.state_dict())
    pre, post = make_cqnas_pre_post_processors(cfg, dataset_stats=stats)
    path.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path
