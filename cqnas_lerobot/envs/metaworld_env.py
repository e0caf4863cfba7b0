"""Meta-World v3 (MT1) tasks as gymnasium environments in LeRobot's observation conventions.

- reward is sparse: 1.0 on the step where `info["success"]` turns true; the episode terminates there and
  truncates at `max_episode_steps`;
- observation: `agent_pos` (the full 39-dim Meta-World state, or the 4-dim hand xyz + gripper that
  LeRobot's own metaworld env gives) and `pixels`, a dict of named cameras (uint8 HWC), or a single
  array (LeRobot's `observation.image`) with `pixels_as_dict=False`;
- the task's scripted expert is `env.expert_action()`.

The MT1 construction, corner2 camera pose and its flip follow lerobot/envs/metaworld.py, so frames of the
same size and render settings match LeRobot's `--env.type=metaworld` pixel for pixel.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import metaworld
import mujoco
import numpy as np
from gymnasium import spaces
from lerobot.envs.metaworld import TASK_DESCRIPTIONS, TASK_POLICY_MAPPING

from cqnas_lerobot.envs.rendering import make_rendering_cheap

TASKS: tuple[str, ...] = tuple(sorted(TASK_POLICY_MAPPING))
OBS_TYPES = ("state", "pixels", "pixels_agent_pos")
STATE_TYPES = {"full": 39, "hand": 4}
# LeRobot moves corner2 (camera id 2) closer to the table and flips its image on both axes.
CORNER2_POS = (0.75, 0.075, 0.7)
MT1_SEED = 42
META_WORLD_STEP_LIMIT = 500  # metaworld raises if stepped past max_path_length


def resolve_task(name: str) -> str:
    """Accept 'drawer-open', 'drawer-open-v3' or LeRobot's 'metaworld-drawer-open-v3'."""
    task = name.removeprefix("metaworld-")
    if not task.endswith("-v3"):
        task = f"{task}-v3"
    if task not in TASK_POLICY_MAPPING:
        raise ValueError(f"Unknown Meta-World task '{name}'; valid tasks: {', '.join(TASKS)}")
    return task


class MetaWorldEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(
        self,
        task: str = "drawer-open-v3",
        obs_type: str = "pixels_agent_pos",
        state_type: str = "full",
        cameras: tuple[str, ...] | list[str] = ("corner2",),
        image_size: int | tuple[int, int] = 84,
        max_episode_steps: int = 200,
        pixels_as_dict: bool = True,
        fast_render: bool = True,
        render_mode: str | None = "rgb_array",
    ):
        super().__init__()
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type='{obs_type}' is not one of {OBS_TYPES}")
        if state_type not in STATE_TYPES:
            raise ValueError(f"state_type='{state_type}' is not one of {tuple(STATE_TYPES)}")
        if not 1 <= max_episode_steps <= META_WORLD_STEP_LIMIT:
            raise ValueError(f"max_episode_steps={max_episode_steps} must be in [1, {META_WORLD_STEP_LIMIT}]")
        if not pixels_as_dict and len(cameras) != 1:
            raise ValueError("pixels_as_dict=False needs exactly one camera (it becomes observation.image)")
        self.task = resolve_task(task)
        self.task_description = TASK_DESCRIPTIONS[self.task]
        self.obs_type, self.state_type = obs_type, state_type
        self.cameras = tuple(cameras)
        self.height, self.width = (image_size, image_size) if isinstance(image_size, int) else image_size
        self._max_episode_steps = max_episode_steps
        self.pixels_as_dict, self.fast_render, self.render_mode = pixels_as_dict, fast_render, render_mode
        self.fps = self.metadata["render_fps"]
        self.expert = TASK_POLICY_MAPPING[self.task]()

        self._env = None  # built lazily, so AsyncVectorEnv workers create their own GL context
        self._renderer: mujoco.Renderer | None = None
        self._raw_obs: np.ndarray | None = None
        self._steps = 0

        obs_spaces: dict[str, spaces.Space] = {}
        if obs_type != "pixels":
            dim = STATE_TYPES[state_type]
            obs_spaces["agent_pos"] = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        if obs_type != "state":
            frame = spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
            obs_spaces["pixels"] = (
                spaces.Dict({cam: frame for cam in self.cameras}) if pixels_as_dict else frame
            )
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def _ensure_env(self):
        if self._env is not None:
            return self._env
        mt1 = metaworld.MT1(self.task, seed=MT1_SEED)
        env = mt1.train_classes[self.task](render_mode=None)
        env.set_task(mt1.train_tasks[0])
        env.max_path_length = META_WORLD_STEP_LIMIT
        env._freeze_rand_vec = False  # randomise object positions at each reset ...
        env.seeded_rand_vec = True  # ... from env.np_random, so reset(seed) reproduces the layout
        model = env.model
        if "corner2" in self.cameras:
            model.cam_pos[model.camera("corner2").id] = CORNER2_POS
        if self.obs_type != "state" or self.render_mode == "rgb_array":
            if self.fast_render:
                make_rendering_cheap(model)
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._env = env
        return env

    def _frame(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self._env.model, self.height, self.width)
        self._renderer.update_scene(self._env.data, camera=camera)
        frame = self._renderer.render()
        # Meta-World's corner2 renders upside down and mirrored (LeRobot flips both axes as well).
        return np.ascontiguousarray(frame[::-1, ::-1]) if camera == "corner2" else frame

    def _observation(self, raw_obs: np.ndarray) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.obs_type != "pixels":
            obs["agent_pos"] = raw_obs[: STATE_TYPES[self.state_type]].astype(np.float32)
        if self.obs_type != "state":
            frames = {cam: self._frame(cam) for cam in self.cameras}
            obs["pixels"] = frames if self.pixels_as_dict else frames[self.cameras[0]]
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        env = self._ensure_env()
        super().reset(seed=seed)
        if seed is None:  # draw one from our own generator, so that unseeded resets still vary
            seed = int(self.np_random.integers(2**31 - 1))
        env.seed(seed)
        raw_obs, _ = env.reset()
        self._raw_obs, self._steps = raw_obs, 0
        return self._observation(raw_obs), {"is_success": False, "task": self.task}

    def step(self, action):
        env = self._ensure_env()
        if self._raw_obs is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(np.asarray(action, dtype=np.float32).reshape(4), -1.0, 1.0)
        raw_obs, _dense_reward, _, _, info = env.step(action)
        self._raw_obs = raw_obs
        self._steps += 1
        success = bool(info["success"])
        truncated = not success and self._steps >= self._max_episode_steps
        info = {"is_success": success, "task": self.task, "dense_reward": float(_dense_reward)}
        return self._observation(raw_obs), float(success), success, truncated, info

    def expert_action(self) -> np.ndarray:
        """The Meta-World scripted expert's action for the current state (clipped to the action box)."""
        if self._raw_obs is None:
            raise RuntimeError("call reset() before expert_action()")
        return np.clip(self.expert.get_action(self._raw_obs), -1.0, 1.0).astype(np.float32)

    def render(self) -> np.ndarray:
        self._ensure_env()
        return self._frame(self.cameras[0] if self.cameras else "corner2")

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._env is not None:
            self._env.close()
            self._env = None
