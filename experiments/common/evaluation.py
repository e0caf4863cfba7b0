"""Evaluating an exported CQN-AS policy in this process, with config overrides."""

from __future__ import annotations

import json
import time
from pathlib import Path

from experiments.common.spec import EVAL_SEED


def evaluate_exported(
    policy_dir: Path,
    train_config: Path,
    n_episodes: int,
    overrides: dict,
    n_envs: int = 1,
    eval_seed: int | None = None,
) -> dict:
    """Greedy evaluation of an exported CQN-AS policy with config overrides (e.g. execution mode), on the
    env and held-out seeds its run was evaluated on (cqnas_lerobot.train.evaluate, as lerobot-eval does), with
    n_envs at once (an env whose episode ends takes the next pending one). `eval_seed`: other start states
    (episode i on eval_seed + i; the validation set of spec.VALIDATION_SEED) instead of the run's."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
    from cqnas_lerobot.envs.vector import make_vector_env
    from cqnas_lerobot.policy import CQNASPolicy
    from cqnas_lerobot.train.evaluate import evaluate
    from cqnas_lerobot.train.rollout import Actor

    cfg = PreTrainedConfig.from_pretrained(policy_dir)
    for key, value in overrides.items():
        setattr(cfg, key, value)
    cfg.__post_init__()  # validate the overridden values
    torch.manual_seed(0)
    policy = CQNASPolicy.from_pretrained(policy_dir, config=cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(policy_dir))
    run_cfg = json.loads(Path(train_config).read_text())
    env_keys = ("task", "episode_length", "obs_type", "state_type", "cameras", "image_size", "pixels_as_dict")
    env_cfg = CQNASMetaWorldEnvConfig(**{k: run_cfg["env"][k] for k in env_keys if k in run_cfg["env"]})
    envs = make_vector_env(n_envs, False, **env_cfg.gym_kwargs)
    try:
        t0 = time.perf_counter()
        seed = int(run_cfg.get("eval_seed", EVAL_SEED)) if eval_seed is None else int(eval_seed)
        result = evaluate(Actor(policy, pre, post), envs, n_episodes, seed)
        result["eval_wall_s"] = time.perf_counter() - t0
    finally:
        envs.close()
    return result
