"""`--env.type=cqnas_metaworld`: this project's Meta-World envs, for lerobot-eval and cqnas-train."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_IMAGES, OBS_STATE

from cqnas_lerobot.envs.metaworld_env import STATE_TYPES, resolve_task


@EnvConfig.register_subclass("cqnas_metaworld")
@dataclass
class CQNASMetaWorldEnvConfig(EnvConfig):
    """Meta-World v3 MT1 task with sparse success reward.

    Args:
        task: Meta-World task ('drawer-open-v3', 'drawer-open' or 'metaworld-drawer-open-v3').
        episode_length: step limit (truncation); Meta-World's own limit is 500.
        obs_type: 'state', 'pixels' or 'pixels_agent_pos'.
        state_type: 'full' (39-dim Meta-World observation) or 'hand' (4-dim, as LeRobot's metaworld env).
        cameras: camera names rendered into observation.images.<camera>.
        image_size: square frame size in pixels.
        pixels_as_dict: False gives one camera as observation.image (LeRobot's metaworld key).
        fast_render: shadows, reflections and multisampling off (about 10x faster on a CPU).
    """

    task: str = "drawer-open-v3"
    fps: int = 80
    episode_length: int = 200
    obs_type: str = "pixels_agent_pos"
    state_type: str = "full"
    cameras: list[str] = field(default_factory=lambda: ["corner2"])
    image_size: int = 84
    pixels_as_dict: bool = True
    fast_render: bool = True

    def __post_init__(self):
        self.task = resolve_task(self.task)
        self.features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))}
        self.features_map = {ACTION: ACTION}
        if self.obs_type != "pixels":
            self.features["agent_pos"] = PolicyFeature(
                type=FeatureType.STATE, shape=(STATE_TYPES[self.state_type],)
            )
            self.features_map["agent_pos"] = OBS_STATE
        if self.obs_type != "state":
            frame = PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3))
            if self.pixels_as_dict:
                for cam in self.cameras:
                    self.features[f"pixels/{cam}"] = frame
                    self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"
            else:
                self.features["pixels"] = frame
                self.features_map["pixels"] = OBS_IMAGE

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "obs_type": self.obs_type,
            "state_type": self.state_type,
            "cameras": tuple(self.cameras),
            "image_size": self.image_size,
            "max_episode_steps": self.episode_length,
            "pixels_as_dict": self.pixels_as_dict,
            "fast_render": self.fast_render,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        from cqnas_lerobot.envs.vector import make_vector_env

        return {self.type: {0: make_vector_env(n_envs, use_async_envs, **self.gym_kwargs)}}
