"""Small LeRobot ACT and Diffusion policy folders (config, weights, processors), untrained, as the BC priors of the
tests: made with LeRobot's own classes and processor factory, exactly as lerobot-train writes one."""

from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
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
    return _save(ACTPolicy, cfg, out, stats, seed)


def make_diffusion_folder(
    out: Path, state_dim: int, action_dim: int, stats: dict, n_action_steps: int = 4, n_obs_steps: int = 1,
    seed: int = 0,
) -> Path:  # fmt: skip
    """A state-only Diffusion Policy (the same two state inputs as the ACT above), 2 DDIM denoising steps."""
    cfg = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
            ENV_STATE: PolicyFeature(FeatureType.ENV, (state_dim,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (action_dim,))},
        n_obs_steps=n_obs_steps, horizon=8, n_action_steps=n_action_steps, drop_n_last_frames=1,
        down_dims=(16, 32), diffusion_step_embed_dim=16, n_groups=4, kernel_size=3,
        noise_scheduler_type="DDIM", num_train_timesteps=10, num_inference_steps=2,
        pretrained_backbone_weights=None, device="cpu",
    )  # fmt: skip
    return _save(DiffusionPolicy, cfg, out, stats, seed)


def _save(policy_class, cfg, out: Path, stats: dict, seed: int) -> Path:
    torch.manual_seed(seed)
    policy = policy_class(cfg)
    policy.save_pretrained(out)
    pre, post = make_pre_post_processors(cfg, dataset_stats={**stats, ENV_STATE: stats["observation.state"]})
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return Path(out)
