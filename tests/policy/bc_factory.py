"""A small LeRobot ACT policy folder (config, weights, processors), untrained, as the BC prior of the tests: made
with LeRobot's own classes and processor factory, exactly as lerobot-train writes one."""

from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import make_pre_post_processors

ENV_STATE = "observation.environment_state"


def vector_stats(low, high, dim: int) -> dict:
    low, high = np.full(dim, low, np.float32), np.full(dim, high, np.float32)
    return {"min": low, "max": high, "mean": (low + high) / 2, "std": (high - low) / 4}


def make_act_folder(
    out: Path, state_dim: int, action_dim: int, stats: dict, chunk: int = 8, seed: int = 0
) -> Path:
    """A state-only ACT (it reads the state as observation.state and observation.environment_state, as LeRobot's
    ACT needs an image or an environment state) with chunk `chunk`."""
    cfg = ACTConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
            ENV_STATE: PolicyFeature(FeatureType.ENV, (state_dim,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (action_dim,))},
        chunk_size=chunk, n_action_steps=1, dim_model=32, dim_feedforward=64, n_heads=2, n_encoder_layers=1,
        n_decoder_layers=1, n_vae_encoder_layers=1, pretrained_backbone_weights=None, device="cpu",
    )  # fmt: skip
    torch.manual_seed(seed)
    policy = ACTPolicy(cfg)
    policy.save_pretrained(out)
    pre, post = make_pre_post_processors(cfg, dataset_stats={**stats, ENV_STATE: stats["observation.state"]})
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return Path(out)
