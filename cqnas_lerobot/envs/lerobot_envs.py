"""Any env of LeRobot's registry for cqnas-train, built the way lerobot-eval builds it.

`--env.type=cqnas_metaworld` (the default), LeRobot's own `--env.type=metaworld` / `aloha` / ..., or a
user's plugin (a `lerobot_env_*` package found by `register_third_party_plugins`, or
`--env.discover_packages_path=<module>`): `make_env` gives the vector env and `make_env_pre_post_processors`
its processors, exactly as under lerobot-eval.

LeRobot's envs differ in how an episode ends (same-step or next-step autoreset, `final_info` or
`is_success`, dense or sparse reward). `OnlineEnvs` gives the online loop and the evaluation one set of
rules whatever the env: same-step resets (a finished env's returned observation is already its next
episode's first, its last one is in `info["final_obs"]`), success read as lerobot-eval reads it, an
episode ends at its first success, and an optional step cap.
"""

from __future__ import annotations

import draccus
import numpy as np
from gymnasium.vector import AutoresetMode
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.envs.utils import NEW_ROLLOUT_OPTION

DEFAULT_ENV_TYPE = "cqnas_metaworld"


class AnyEnvConfig(EnvConfig, draccus.ChoiceRegistry):
    """The type of cqnas-train's `--env`: any registered EnvConfig (`--env.type=...`), shared with
    LeRobot's registry. An `env` section without `type` (every preset in policies/) is `cqnas_metaworld`.

    Listing ChoiceRegistry again makes draccus treat this class as a choice type; it registers nothing.
    """

    @classmethod
    def default_choice_name(cls) -> str:
        return DEFAULT_ENV_TYPE


def build_vector_env(env_cfg: EnvConfig, n_envs: int, use_async: bool):
    """lerobot-eval's `make_env`, for one task: cqnas-train fine-tunes on a single task."""
    suites = make_env(env_cfg, n_envs=n_envs, use_async_envs=use_async)
    envs = [env for tasks in suites.values() for env in tasks.values()]
    if len(envs) != 1:
        for env in envs:
            env.close()
        raise ValueError(
            f"--env.task={env_cfg.task} gives {len(envs)} tasks ({', '.join(suites)}): cqnas-train "
            f"fine-tunes one task online, name a single one"
        )
    return envs[0]


def env_processors(env_cfg: EnvConfig, policy_cfg):
    """The env's own observation/action processors (identity for most envs), as lerobot-eval makes them."""
    return make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)


def step_success(info: dict, n: int) -> np.ndarray:
    """Per-env success of this step, read as lerobot-eval reads it: `final_info["is_success"]` for the envs
    that just finished (gymnasium's same-step autoreset, or an env's own final_info), else `is_success`."""
    success = np.zeros(n, bool)
    if "is_success" in info:
        mask = np.asarray(info.get("_is_success", np.ones(n, bool)), bool)
        success[mask] = np.asarray(info["is_success"], bool).reshape(n)[mask]
    final = info.get("final_info")
    if isinstance(final, dict) and "is_success" in final:
        mask = np.asarray(final.get("_is_success", np.ones(n, bool)), bool)
        mask &= np.asarray(info.get("_final_info", np.ones(n, bool)), bool)
        success[mask] = np.asarray(final["is_success"], bool).reshape(n)[mask]
    elif final is not None and not isinstance(final, dict):  # per-env sequence (older gymnasium)
        for i, item in enumerate(final):
            if isinstance(item, dict) and "is_success" in item:
                success[i] = bool(item["is_success"])
    return success


def _env_call(envs, name: str):
    try:
        return list(envs.call(name))
    except (AttributeError, NotImplementedError):
        return None


class OnlineEnvs:
    """A LeRobot vector env with the episode rules of the online loop (see the module docstring).

    reward: with `sparse_success_reward` (the dataset's labelling, DatasetConfig.reward_from="success"),
    1 on the step where the episode succeeds and 0 elsewhere; else the env's own reward. The env's own
    reward is in `info["env_reward"]`.
    """

    def __init__(self, envs, max_episode_steps: int = 0, sparse_success_reward: bool = True):
        self.envs = envs
        self.num_envs = envs.num_envs
        self.single_action_space = getattr(envs, "single_action_space", None) or envs.action_space
        own_limit = (_env_call(envs, "_max_episode_steps") or [None])[0]  # what lerobot-eval runs to
        limits = [int(x) for x in (max_episode_steps, own_limit) if x]
        self.max_episode_steps = min(limits) if limits else None
        self.sparse_success_reward = sparse_success_reward
        self.tasks = _env_call(envs, "task_description") or _env_call(envs, "task") or [""] * self.num_envs
        self.steps = np.zeros(self.num_envs, int)
        self.autoreset_mode = None

    def _mode(self):
        inner = getattr(self.envs, "_env", None) or self.envs  # LeRobot's lazy async wrapper
        mode = getattr(inner, "metadata", {}).get("autoreset_mode")
        return AutoresetMode(mode) if mode is not None else AutoresetMode.NEXT_STEP

    def reset(self, seed=None, options: dict | None = None):
        """As a gymnasium VectorEnv's: `options={"reset_mask": mask}` with `seed=[...]` (one per env) starts
        new episodes on the masked envs only, the others go on."""
        # NEW_ROLLOUT_OPTION thaws LeRobot's FreezeAfterEpisodeEnd (its async envs), as lerobot-eval does.
        options = {**(options or {}), NEW_ROLLOUT_OPTION: True}
        mask = options.get("reset_mask")
        obs, info = self.envs.reset(seed=seed, options=options)
        self.steps[slice(None) if mask is None else mask] = 0
        self.autoreset_mode = self._mode()
        return obs, info

    def step(self, actions: np.ndarray):
        obs, env_reward, env_terminated, env_truncated, info = self.envs.step(actions)
        n = self.num_envs
        self.steps += 1
        success = step_success(info, n)
        terminated = np.asarray(env_terminated, bool) | success
        truncated = np.asarray(env_truncated, bool) & ~terminated
        if self.max_episode_steps is not None:
            truncated |= (self.steps >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        final_obs = np.full(n, None, dtype=object)
        if done.any():
            env_done = np.asarray(env_terminated, bool) | np.asarray(env_truncated, bool)
            # Same-step envs already reset the ones they ended themselves; every other finished env is reset
            # here, so that its next observation is the next episode's first (the online loop's rule).
            already = env_done & done if self.autoreset_mode is AutoresetMode.SAME_STEP else np.zeros(n, bool)
            for i in np.flatnonzero(already):
                final_obs[i] = info["final_obs"][i]
            if (reset := done & ~already).any():
                for i in np.flatnonzero(reset):
                    final_obs[i] = _index(obs, i)
                obs, _ = self.envs.reset(options={"reset_mask": reset, NEW_ROLLOUT_OPTION: True})
            self.steps[done] = 0
        reward = (
            success.astype(np.float32) if self.sparse_success_reward else np.asarray(env_reward, np.float32)
        )
        out = {"is_success": success, "final_obs": final_obs, "_final_obs": done, "env_reward": env_reward}
        return obs, reward, terminated, truncated, out

    def call(self, name: str, *args, **kwargs):
        return self.envs.call(name, *args, **kwargs)

    def close(self) -> None:
        self.envs.close()


def _index(obs, i: int):
    """Env i's observation out of a batched (possibly nested) dict of arrays, copied."""
    if isinstance(obs, dict):
        return {k: _index(v, i) for k, v in obs.items()}
    return np.array(obs[i])


def action_bounds(space, dataset_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where online actions are clipped (and warm-up actions drawn): the env's action box, widened to the
    demonstrations' range where they go beyond it (gym-aloha declares [-1, 1] but executes the joint targets
    its datasets hold, as lerobot-eval does unclipped); an unbounded dim gets the demonstrations' range."""
    lo, hi = dataset_actions.min(0), dataset_actions.max(0)
    low = np.broadcast_to(np.asarray(getattr(space, "low", -np.inf), np.float32), space.shape)
    high = np.broadcast_to(np.asarray(getattr(space, "high", np.inf), np.float32), space.shape)
    low = np.where(np.isfinite(low), np.minimum(low, lo), lo).astype(np.float32)
    high = np.where(np.isfinite(high), np.maximum(high, hi), hi).astype(np.float32)
    return low, high


def make_online_envs(
    env_cfg: EnvConfig,
    n_envs: int,
    use_async: bool = False,
    max_episode_steps: int = 0,
    sparse_success_reward: bool = True,
) -> OnlineEnvs:
    return OnlineEnvs(build_vector_env(env_cfg, n_envs, use_async), max_episode_steps, sparse_success_reward)
