"""gym-aloha's bimanual ViperX tasks (transfer-cube, insertion), rendered once per step, small and cheap.

As shipped, gym-aloha's dm_control task renders three 640x480 cameras inside every `step()` (in
`get_observation`), whatever size the policy asks for: 1.8 steps/s on a CPU (../shared/docs/sim_notes.md).
`AlohaEnv` uses the same physics, XMLs, task classes and reward, but its tasks return only joint state,
and the policy's one camera is rendered once per step by our own `mujoco.Renderer` with shadows,
reflections and multisampling off.

LeRobot's layout is kept, so lerobot-eval and `preprocess_observation` give what LeRobot's aloha datasets
hold: obs `pixels` {"top": HxWx3 uint8} -> observation.images.top, `agent_pos` (14: per arm 6 joint
angles and the normalised gripper, 0 closed .. 1 open) -> observation.state; action 14 absolute joint
targets in the same layout. `reset(seed=s)` places the cube (or peg and socket) exactly as gym-aloha's
`reset(seed=s)` does. Reward is sparse: 1.0 when the task's staged reward reaches its maximum (4: the cube
is held by the left gripper off the table / the peg touches the pin); the episode terminates there
(as in gym-aloha) and truncates at `max_episode_steps`. The staged reward is info["stage_reward"].
"""

from __future__ import annotations

import collections
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from gym_aloha.constants import ASSETS_DIR, DT, JOINTS
from gym_aloha.tasks import sim
from gym_aloha.utils import sample_box_pose, sample_insertion_pose
from gymnasium import spaces

from cqnas_lerobot.envs.rendering import make_rendering_cheap

TASK_ALIASES = {
    "transfer_cube": "transfer_cube",
    "AlohaTransferCube-v0": "transfer_cube",
    "insertion": "insertion",
    "AlohaInsertion-v0": "insertion",
}
TASK_DESCRIPTIONS = {
    "transfer_cube": "Pick up the red cube with the right arm and hand it over to the left arm.",
    "insertion": "Pick up the peg and the socket, one in each hand, and insert the peg into the socket.",
}
OBS_TYPES = ("pixels", "pixels_agent_pos")
MAX_STAGE_REWARD = 4
STATE_DIM = len(JOINTS)  # 14
GRIPPER_DIMS = (6, 13)


def resolve_task(name: str) -> str:
    """Accept 'transfer_cube' / 'insertion' or gym-aloha's ids ('AlohaTransferCube-v0')."""
    if name not in TASK_ALIASES:
        raise ValueError(f"Unknown gym-aloha task '{name}'; valid tasks: {', '.join(TASK_ALIASES)}")
    return TASK_ALIASES[name]


def object_pose(task: str, seed: int | None) -> np.ndarray:
    """The object pose(s) gym-aloha's reset(seed) places: cube (7,) or peg + socket (14,)."""
    if task == "transfer_cube":
        return sample_box_pose(seed)
    return np.concatenate(sample_insertion_pose(seed))


class _JointStateObservation:
    """Mixin for gym-aloha's joint-space tasks: the observation without the three camera renders."""

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        obs["qpos"] = self.get_qpos(physics)
        obs["env_state"] = self.get_env_state(physics)
        return obs


class TransferCubeJointTask(_JointStateObservation, sim.TransferCubeTask):
    pass


class InsertionJointTask(_JointStateObservation, sim.InsertionTask):
    pass


JOINT_TASKS = {
    "transfer_cube": ("bimanual_viperx_transfer_cube.xml", TransferCubeJointTask),
    "insertion": ("bimanual_viperx_insertion.xml", InsertionJointTask),
}


def action_bounds(physics) -> tuple[np.ndarray, np.ndarray]:
    """Joint targets within the position actuators' ctrlrange; grippers normalised to [0, 1]."""
    ctrl = physics.model.actuator_ctrlrange  # 16 actuators: per arm 6 joints + 2 fingers
    arm = np.r_[0:6, 8:14]
    low, high = np.zeros(STATE_DIM, np.float32), np.ones(STATE_DIM, np.float32)
    arm_dims = [d for d in range(STATE_DIM) if d not in GRIPPER_DIMS]
    low[arm_dims], high[arm_dims] = ctrl[arm, 0], ctrl[arm, 1]
    return low, high


class AlohaEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "transfer_cube",
        obs_type: str = "pixels_agent_pos",
        camera: str = "top",
        image_size: int | tuple[int, int] = 84,
        max_episode_steps: int = 400,
        fast_render: bool = True,
        render_mode: str | None = "rgb_array",
    ):
        super().__init__()
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type='{obs_type}' is not one of {OBS_TYPES}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps={max_episode_steps} must be >= 1")
        self.task = resolve_task(task)
        self.task_description = TASK_DESCRIPTIONS[self.task]
        self.obs_type, self.camera = obs_type, camera
        self.height, self.width = (image_size, image_size) if isinstance(image_size, int) else image_size
        self._max_episode_steps = max_episode_steps
        self.fast_render, self.render_mode = fast_render, render_mode
        self.fps = self.metadata["render_fps"]

        xml, task_cls = JOINT_TASKS[self.task]
        # Physics and task are made here (no GL); the renderer is made lazily, in the process that renders.
        self.physics = dm_mujoco.Physics.from_xml_path(str(ASSETS_DIR / xml))
        model = self.physics.model.ptr
        if camera not in [model.camera(i).name for i in range(model.ncam)]:
            raise ValueError(f"camera='{camera}' is not in the gym-aloha scene")
        if fast_render:
            make_rendering_cheap(model)
            model.vis.quality.shadowsize = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._env = control.Environment(
            self.physics, task_cls(), float("inf"), control_timestep=DT, flat_observation=False
        )
        self._renderer: mujoco.Renderer | None = None
        self._steps = 0
        self._started = False

        frame = spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        obs_spaces: dict[str, spaces.Space] = {"pixels": spaces.Dict({camera: frame})}
        if obs_type == "pixels_agent_pos":
            obs_spaces["agent_pos"] = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self.observation_space = spaces.Dict(obs_spaces)
        low, high = action_bounds(self.physics)
        self.action_space = spaces.Box(low, high, (STATE_DIM,), np.float32)

    def _frame(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.physics.model.ptr, self.height, self.width)
        self._renderer.update_scene(self.physics.data.ptr, camera=self.camera)
        return self._renderer.render()

    def _observation(self, raw: dict) -> dict[str, Any]:
        obs: dict[str, Any] = {"pixels": {self.camera: self._frame()}}
        if self.obs_type == "pixels_agent_pos":
            obs["agent_pos"] = raw["qpos"].astype(np.float32)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:  # draw one from our own generator, so that unseeded resets still vary
            seed = int(self.np_random.integers(2**31 - 1))
        # gym-aloha's tasks read the object pose from this module-level slot in initialize_episode.
        sim.BOX_POSE[0] = object_pose(self.task, seed)
        timestep = self._env.reset()
        self._steps, self._started = 0, True
        return self._observation(timestep.observation), {"is_success": False, "task": self.task}

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        action = np.clip(
            np.asarray(action, dtype=np.float64).reshape(STATE_DIM),
            self.action_space.low,
            self.action_space.high,
        )
        timestep = self._env.step(action)
        self._steps += 1
        stage = float(timestep.reward)
        success = stage >= MAX_STAGE_REWARD
        truncated = not success and self._steps >= self._max_episode_steps
        info = {"is_success": success, "task": self.task, "stage_reward": stage}
        return self._observation(timestep.observation), float(success), success, truncated, info

    def object_pose(self) -> np.ndarray:
        """Current pose of the cube (7,) or of peg and socket (14,)."""
        return self.physics.data.qpos[16:].copy()

    def render(self) -> np.ndarray:
        return self._frame()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
