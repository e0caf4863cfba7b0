"""Meta-World episodes for cqnas-datagen: the task's scripted expert, each action passed through the
human-like noise model (noise.py), recorded step by step.

Each frame t holds observation.state / observation.images.<camera> (or observation.image with
`lerobot_format`), the executed action a_t, next.reward (the env's sparse success reward after a_t),
next.done and next.success.
"""

from __future__ import annotations

import numpy as np

from cqnas_lerobot.batch_layout import ACTION, DONE, OBS_STATE, REWARD, SUCCESS
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.datagen.noise import HumanNoise, action_jerk
from cqnas_lerobot.datagen.writer import Episode
from cqnas_lerobot.envs import MetaWorldEnv, resolve_task


def dataset_features(cfg: GenerateConfig, state_dim: int) -> dict:
    vis = "video" if cfg.use_videos else "image"
    state_names = ["x", "y", "z", "gripper"] if state_dim == 4 else None
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (state_dim,), "names": state_names},
        ACTION: {"dtype": "float32", "shape": (4,), "names": ["dx", "dy", "dz", "grip"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": None},
    }
    if cfg.pixels:
        for cam in cfg.cameras:
            features[cfg.image_key(cam)] = {
                "dtype": vis,
                "shape": (cfg.image_size, cfg.image_size, 3),
                "names": ["height", "width", "channels"],
            }
    return features


class MetaWorldSource:
    """Episode `seed`: env.reset(seed), noise seeded with (cfg.seed, seed), expert + noise until done."""

    def __init__(self, cfg: GenerateConfig):
        self.cfg = cfg
        self.task = resolve_task(cfg.task)
        self.env = MetaWorldEnv(
            task=self.task,
            obs_type=cfg.obs_type,
            state_type=cfg.state_type,
            cameras=tuple(cfg.cameras) if cfg.pixels else (),
            image_size=cfg.image_size,
            max_episode_steps=cfg.max_episode_steps,
            pixels_as_dict=not cfg.lerobot_format,
            fast_render=not cfg.lerobot_format,
            render_mode="rgb_array" if cfg.pixels else None,
        )
        self.fps = self.env.fps
        self.features = dataset_features(cfg, self.env.observation_space["agent_pos"].shape[0])
        self.noise = HumanNoise(cfg.noise_config(), action_dim=4)

    def episode(self, seed: int) -> Episode:
        cfg, env = self.cfg, self.env
        obs, _ = env.reset(seed=seed)
        skill = self.noise.reset(np.random.default_rng([cfg.seed, seed]))
        actions, success = [], False
        while True:
            action = self.noise(env.expert_action())
            next_obs, reward, terminated, truncated, info = env.step(action)
            success = bool(info["is_success"])
            frame = {
                OBS_STATE: obs["agent_pos"],
                ACTION: action,
                REWARD: np.array([reward], np.float32),
                DONE: np.array([terminated or truncated]),
                SUCCESS: np.array([success]),
                "task": env.task_description,
            }
            if cfg.pixels:
                pix = obs["pixels"]
                for cam in cfg.cameras:
                    frame[cfg.image_key(cam)] = pix[cam] if isinstance(pix, dict) else pix
            yield frame
            actions.append(action)
            obs = next_obs
            if terminated or truncated:
                break
        return {
            "skill": skill,
            "success": success,
            "length": len(actions),
            "jerk": action_jerk(np.asarray(actions)),
        }

    def summarize(self, episodes: list[dict]) -> dict:
        return {}

    def close(self) -> None:
        self.env.close()
