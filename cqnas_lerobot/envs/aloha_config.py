"""`--env.type=cqnas_aloha`: gym-aloha's tasks with one small, cheaply rendered top camera, for lerobot-eval
and cqnas-train. Feature names are those of LeRobot's `--env.type=aloha` (observation.images.top,
observation.state 14, action 14), so a policy trained on LeRobot's aloha datasets runs in either env.

This module imports nothing heavy: dm_control is imported only when envs are made.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

ALOHA_TASKS = ("transfer_cube", "insertion", "AlohaTransferCube-v0", "AlohaInsertion-v0")
ALOHA_DIM = 14


@EnvConfig.register_subclass("cqnas_aloha")
@dataclass
class CQNASAlohaEnvConfig(EnvConfig):
    """gym-aloha transfer-cube or insertion with sparse success reward (stage reward 4 reached).

    Args:
        task: 'transfer_cube' or 'insertion' (gym-aloha's 'AlohaTransferCube-v0' ids work too).
        episode_length: step limit (truncation); LeRobot's aloha env uses 400.
        obs_type: 'pixels_agent_pos' (camera + 14-dim joint state) or 'pixels'.
        camera: the scene camera rendered into observation.images.<camera> (LeRobot's datasets: top).
        image_size: square frame size in pixels.
        fast_render: shadows, reflections and multisampling off (about 10x faster on a CPU).
    """

    task: str = "transfer_cube"
    fps: int = 50
    episode_length: int = 400
    obs_type: str = "pixels_agent_pos"
    camera: str = "top"
    image_size: int = 84
    fast_render: bool = True

    def __post_init__(self):
        if self.task not in ALOHA_TASKS:
            raise ValueError(f"--env.task='{self.task}' is not a gym-aloha task; use one of {ALOHA_TASKS}")
        if self.obs_type not in ("pixels", "pixels_agent_pos"):
            raise ValueError(f"--env.obs_type='{self.obs_type}': use 'pixels_agent_pos' or 'pixels'")
        frame = PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3))
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ALOHA_DIM,)),
            f"pixels/{self.camera}": frame,
        }
        self.features_map = {ACTION: ACTION, f"pixels/{self.camera}": f"{OBS_IMAGES}.{self.camera}"}
        if self.obs_type == "pixels_agent_pos":
            self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(ALOHA_DIM,))
            self.features_map["agent_pos"] = OBS_STATE

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "obs_type": self.obs_type,
            "camera": self.camera,
            "image_size": self.image_size,
            "max_episode_steps": self.episode_length,
            "fast_render": self.fast_render,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        from cqnas_lerobot.envs.aloha_env import AlohaEnv
        from cqnas_lerobot.envs.vector import make_vector_env

        return {self.type: {0: make_vector_env(n_envs, use_async_envs, env_cls=AlohaEnv, **self.gym_kwargs)}}
