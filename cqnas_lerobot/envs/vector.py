"""N envs (Meta-World by default, or e.g. AlohaEnv) in one gymnasium VectorEnv (sync, or async workers)."""

from __future__ import annotations

import functools

import gymnasium as gym
from gymnasium.vector import AutoresetMode

from cqnas_lerobot.envs.metaworld_env import MetaWorldEnv


def make_vector_env(
    n_envs: int = 1, use_async: bool = False, env_cls: type[gym.Env] = MetaWorldEnv, **env_kwargs
) -> gym.vector.VectorEnv:
    """Same-step autoreset (as LeRobot's eval uses): on termination the returned observation is already the
    next episode's first one, and the last observation of the finished episode is in info["final_obs"].

    Async workers start through forkserver: a forked child must not inherit the parent's GL context.
    """
    if n_envs < 1:
        raise ValueError(f"n_envs={n_envs} must be >= 1")
    factory = functools.partial(env_cls, **env_kwargs)
    if use_async and n_envs > 1:
        return gym.vector.AsyncVectorEnv(
            [factory] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP, context="forkserver"
        )
    return gym.vector.SyncVectorEnv([factory] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP)
