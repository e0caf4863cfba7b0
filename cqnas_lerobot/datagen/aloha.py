"""gym-aloha episodes for `cqnas-datagen --suite=aloha`: transfer-cube / insertion demonstrations in the
layout of LeRobot's aloha datasets (observation.images.top, 14-dim observation.state, 14-dim absolute joint
action, 50 fps), plus next.reward / next.done / next.success as in the project's Meta-World datasets.

Per episode (seed s): the scripted expert runs in the end-effector sim with the objects where gym-aloha's
reset(seed=s) puts them (aloha_expert.py); its joint trajectory is then replayed in the joint-space env
(cqnas_lerobot.envs.aloha_env, reset(seed=s): same object poses), through the human-like noise model, and the
replay is what is recorded. The noise model acts on velocity-like commands in [-1, 1] (it was made for
Meta-World's delta actions), so each replay step the expert's command is the step towards its next joint
target from the last executed target, in units of `STEP_SCALE`; the noisy command is integrated back into
an absolute target. Tracking the expert's trajectory this way corrects drift, as Meta-World's closed-loop
experts do; only overshoots, hesitations and jitter remain.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from gym_aloha.constants import JOINTS

from cqnas_lerobot.batch_layout import ACTION, DONE, OBS_IMAGES_PREFIX, OBS_STATE, REWARD, SUCCESS
from cqnas_lerobot.datagen.aloha_expert import EndEffectorSim, run_expert
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.datagen.noise import HumanNoise, action_jerk
from cqnas_lerobot.datagen.writer import Episode
from cqnas_lerobot.envs.aloha_env import AlohaEnv, resolve_task

ARM_DIMS = np.r_[0:6, 7:13]  # the 12 arm joints; dims 6 and 13 are the grippers
ORDER = np.r_[ARM_DIMS, 6, 13]  # arm joints first: HumanNoise treats the leading dims as motion
STEP_SCALE = np.r_[np.full(12, 0.04), 0.04, 0.04]  # rad (arms) / gripper per unit command; expert <= 0.03


class NoisyJointTracker:
    """Turns the expert's joint targets into the (noisy) executed ones; clean noise returns them unchanged."""

    def __init__(self, noise: HumanNoise):
        self.noise = noise
        self.last: np.ndarray | None = None
        self.commands: list[np.ndarray] = []

    def reset(self, start: np.ndarray):
        self.last = np.asarray(start, np.float64).copy()
        self.commands = []

    def __call__(self, expert_target: np.ndarray) -> np.ndarray:
        command = np.clip((expert_target - self.last)[ORDER] / STEP_SCALE[ORDER], -1.0, 1.0)
        noisy = self.noise(command).astype(np.float64)
        self.commands.append(noisy)
        if self.noise.cfg.is_clean or self.noise.intensity <= 0.0:  # read per step: skill is per episode
            target = np.asarray(expert_target, np.float64)
        else:
            target = self.last.copy()
            target[ORDER] += noisy * STEP_SCALE[ORDER]
        self.last = target
        return target.astype(np.float32)


def aloha_features(cfg: GenerateConfig, camera: str) -> dict:
    frame = {
        "dtype": "video" if cfg.use_videos else "image",
        "shape": (cfg.image_size, cfg.image_size, 3),
        "names": ["height", "width", "channels"],
    }
    return {
        OBS_STATE: {"dtype": "float32", "shape": (len(JOINTS),), "names": list(JOINTS)},
        ACTION: {"dtype": "float32", "shape": (len(JOINTS),), "names": list(JOINTS)},
        OBS_IMAGES_PREFIX + camera: frame,
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": None},
    }


class AlohaSource:
    """Episode `seed`: the expert in the end-effector sim, then its noisy replay in the joint env, recorded."""

    def __init__(self, cfg: GenerateConfig):
        self.cfg = cfg
        self.task = resolve_task(cfg.task)
        self.camera = cfg.cameras[0]
        self.noise = HumanNoise(replace(cfg.noise_config(), motion_dims=len(ARM_DIMS)), action_dim=len(ORDER))
        self.tracker = NoisyJointTracker(self.noise)
        self.env = AlohaEnv(
            self.task, camera=self.camera, image_size=cfg.image_size, max_episode_steps=cfg.max_episode_steps
        )
        self.sim = EndEffectorSim(self.task)
        self.fps = self.env.fps
        self.features = aloha_features(cfg, self.camera)

    def episode(self, seed: int) -> Episode:
        cfg, env, tracker = self.cfg, self.env, self.tracker
        expert = run_expert(self.task, seed, self.sim)
        skill = self.noise.reset(np.random.default_rng([cfg.seed, seed]))
        obs, _ = env.reset(seed=seed)
        tracker.reset(obs["agent_pos"])
        success, steps = False, 0
        while steps < cfg.max_episode_steps:
            action = tracker(expert.joint_targets[min(steps, len(expert.joint_targets) - 1)])
            next_obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            success = bool(info["is_success"])
            yield {
                OBS_STATE: obs["agent_pos"],
                ACTION: action,
                OBS_IMAGES_PREFIX + self.camera: obs["pixels"][self.camera],
                REWARD: np.array([reward], np.float32),
                DONE: np.array([terminated or truncated]),
                SUCCESS: np.array([success]),
                "task": env.task_description,
            }
            obs = next_obs
            if terminated or truncated:
                break
        return {
            "skill": skill,
            "success": success,
            "length": steps,
            "expert_success": expert.success,
            "expert_length": expert.success_step,
            "jerk": action_jerk(np.asarray(tracker.commands), motion_dims=len(ARM_DIMS)),
        }

    def summarize(self, episodes: list[dict]) -> dict:
        """How the scripted expert did in the end-effector sim (before the joint-space replay)."""
        expert_lengths = [e["expert_length"] for e in episodes if e["expert_success"]]
        return {
            "expert_success_rate": float(np.mean([e["expert_success"] for e in episodes])),
            "expert_mean_length": float(np.mean(expert_lengths)) if expert_lengths else None,
        }

    def close(self) -> None:
        self.env.close()
