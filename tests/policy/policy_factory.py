"""Small CQN-AS configs and random batches in the batch_layout format, shared by the policy tests (a module of
its own: every test folder has a conftest.py, so `from conftest import` picks whichever was imported first)."""

import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy import CQNASConfig

CAM = "observation.images.corner2"


def make_config(state_dim=4, action_dim=3, image=True, image_size=16, **kw) -> CQNASConfig:
    inputs = {bl.OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(state_dim,))}
    if image:
        inputs[CAM] = PolicyFeature(type=FeatureType.VISUAL, shape=(3, image_size, image_size))
    defaults = dict(
        frame_stack=2, action_sequence=3, levels=2, bins=3, atoms=11, hidden_dim=32, feature_dim=16
    )
    defaults.update(kw)
    return CQNASConfig(
        device="cpu",
        image_size=image_size,
        input_features=inputs,
        output_features={bl.ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))},
        **defaults,
    )


def make_batch(config: CQNASConfig, n=8, seed=0) -> dict[str, torch.Tensor]:
    """A preprocessed batch: state z-scored, actions in [-1, 1], images float in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    s, h, k = config.frame_stack, config.horizon, config.action_sequence
    t = s + h
    d_s = config.input_features[bl.OBS_STATE].shape[0]
    d_a = config.action_feature.shape[0]
    batch = {
        bl.OBS_STATE: torch.randn(n, t, d_s, generator=g),
        bl.OBS_STATE + bl.PAD_SUFFIX: torch.zeros(n, t, dtype=torch.bool),
        bl.ACTION: torch.rand(n, k, d_a, generator=g) * 2 - 1,
        bl.ACTION + bl.PAD_SUFFIX: torch.zeros(n, k, dtype=torch.bool),
        bl.REWARD: (torch.rand(n, h, generator=g) > 0.7).float(),
        bl.REWARD + bl.PAD_SUFFIX: torch.zeros(n, h, dtype=torch.bool),
        bl.DEMO: torch.arange(n) % 2 == 0,
        "episode_index": torch.arange(n),
    }
    batch[bl.ACTION + bl.PAD_SUFFIX][0, -1] = True
    batch[bl.OBS_STATE + bl.PAD_SUFFIX][1, -1] = True
    batch[bl.REWARD + bl.PAD_SUFFIX][1, -1] = h > 1
    for key, ft in config.image_features.items():
        batch[key] = torch.rand(n, t, *ft.shape, generator=g)
        batch[key + bl.PAD_SUFFIX] = batch[bl.OBS_STATE + bl.PAD_SUFFIX].clone()
    return batch
