"""`cqnas-datagen --suite=aloha`: gym-aloha transfer-cube / insertion demonstrations as a LeRobot v3 dataset in the layout
of LeRobot's aloha datasets (observation.images.top, 14-dim observation.state, 14-dim absolute joint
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

import json
import shutil
import signal
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from cqnas_lerobot.batch_layout import ACTION, DONE, OBS_IMAGES_PREFIX, OBS_STATE, REWARD, SUCCESS
from cqnas_lerobot.data.noise import HumanNoise, action_jerk, get_preset
from cqnas_lerobot.envs.aloha_env import TASK_ALIASES, resolve_task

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


def aloha_features(cfg, camera: str) -> dict:
    from gym_aloha.constants import JOINTS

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


def check_aloha_config(cfg) -> None:
    """One-line errors for settings that have no meaning for the aloha suite (raised before any work)."""
    if cfg.task not in TASK_ALIASES:
        raise ValueError(f"--task='{cfg.task}' is not a gym-aloha task: use transfer_cube or insertion")
    if len(cfg.cameras) != 1:
        raise ValueError(f"--cameras={cfg.cameras}: the aloha suite renders exactly one camera (e.g. [top])")
    if cfg.obs_type != "pixels_agent_pos" or cfg.lerobot_format:
        raise ValueError(
            "the aloha suite writes LeRobot's aloha layout: use obs_type=pixels_agent_pos, lerobot_format=false"
        )


def replay_episode(env, episode, tracker: NoisyJointTracker, ds, stop, camera: str, max_steps: int):
    """Replay one expert episode in the joint env, adding its frames to `ds`. Returns (success, length)."""
    obs, _ = env.reset(seed=episode.seed)
    tracker.reset(obs["agent_pos"])
    success, steps = False, 0
    while stop.signum is None and steps < max_steps:
        expert_target = episode.joint_targets[min(steps, len(episode.joint_targets) - 1)]
        action = tracker(expert_target)
        next_obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        success = bool(info["is_success"])
        ds.add_frame(
            {
                OBS_STATE: obs["agent_pos"],
                ACTION: action,
                OBS_IMAGES_PREFIX + camera: obs["pixels"][camera],
                REWARD: np.array([reward], np.float32),
                DONE: np.array([terminated or truncated]),
                SUCCESS: np.array([success]),
                "task": env.task_description,
            }
        )
        obs = next_obs
        if terminated or truncated:
            break
    return success, steps


def generate_aloha(cfg) -> dict:
    """Write the dataset described by a GenerateConfig (suite='aloha'); returns the summary."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.constants import HF_LEROBOT_HOME
    from tqdm import tqdm

    from cqnas_lerobot.data.aloha_expert import EndEffectorSim, run_expert
    from cqnas_lerobot.data.generate import _StopFlag
    from cqnas_lerobot.envs.aloha_env import AlohaEnv

    check_aloha_config(cfg)
    task = resolve_task(cfg.task)
    camera = cfg.cameras[0]
    root = Path(cfg.dataset.root) if cfg.dataset.root else HF_LEROBOT_HOME / cfg.dataset.repo_id
    if root.exists():
        raise FileExistsError(
            f"output root {root} already exists; LeRobot only writes a new dataset folder: choose another "
            f"--dataset.root (or --dataset.repo_id) or delete it"
        )
    noise_cfg = get_preset(cfg.noise, cfg.noise_scale)
    if cfg.skill_range is not None:
        noise_cfg.skill_range = list(cfg.skill_range)
        noise_cfg.__post_init__()
    noise = HumanNoise(replace(noise_cfg, motion_dims=len(ARM_DIMS)), action_dim=len(ORDER))
    tracker = NoisyJointTracker(noise)

    env = AlohaEnv(task, camera=camera, image_size=cfg.image_size, max_episode_steps=cfg.max_episode_steps)
    sim = EndEffectorSim(task)
    ds = LeRobotDataset.create(
        cfg.dataset.repo_id,
        fps=env.fps,
        features=aloha_features(cfg, camera),
        root=root,
        robot_type=cfg.robot_type,
        use_videos=cfg.use_videos,
    )
    max_attempts = cfg.max_attempts or (cfg.num_episodes if cfg.keep_failed else 5 * cfg.num_episodes)
    episodes: list[dict] = []
    attempts = 0
    t0 = time.time()
    with _StopFlag() as stop:
        bar = tqdm(total=cfg.num_episodes, desc=f"{task} [{cfg.noise}]", unit="ep", dynamic_ncols=True)
        try:
            while len(episodes) < cfg.num_episodes and attempts < max_attempts and stop.signum is None:
                ep_seed = cfg.seed + attempts
                attempts += 1
                expert = run_expert(task, ep_seed, sim)
                skill = noise.reset(np.random.default_rng([cfg.seed, ep_seed]))
                success, length = replay_episode(
                    env, expert, tracker, ds, stop, camera, cfg.max_episode_steps
                )
                if stop.signum is not None or (not success and not cfg.keep_failed):
                    ds.clear_episode_buffer()
                    continue
                ds.save_episode()
                episodes.append(
                    {
                        "seed": ep_seed,
                        "skill": skill,
                        "success": success,
                        "length": length,
                        "expert_success": expert.success,
                        "expert_length": expert.success_step,
                        "jerk": action_jerk(np.asarray(tracker.commands), motion_dims=len(ARM_DIMS)),
                    }
                )
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.2f}")
        finally:
            bar.close()
            interrupted = stop.signum
            if ds.has_pending_frames():
                ds.clear_episode_buffer()
            ds.finalize()
            env.close()

    if not episodes:
        shutil.rmtree(root, ignore_errors=True)
        raise RuntimeError(
            f"no episode was finished{' before the interrupt' if interrupted else ''}; removed the empty {root}"
        )
    expert_lengths = [e["expert_length"] for e in episodes if e["expert_success"]]
    summary = {
        "task": task,
        "suite": "aloha",
        "noise": cfg.noise,
        "noise_scale": cfg.noise_scale,
        "root": str(root),
        "episodes": len(episodes),
        "attempts": attempts,
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "mean_length": float(np.mean([e["length"] for e in episodes])),
        "expert_success_rate": float(np.mean([e["expert_success"] for e in episodes])),
        "expert_mean_length": float(np.mean(expert_lengths)) if expert_lengths else None,
        "mean_jerk": float(np.mean([e["jerk"] for e in episodes])),
        "seconds": round(time.time() - t0, 1),
        "interrupted": signal.Signals(interrupted).name if interrupted else None,
        "per_episode": episodes,
    }
    print(
        f"wrote {len(episodes)} episodes to {root}: success {summary['success_rate']:.2f} (scripted expert in "
        f"the end-effector sim: {summary['expert_success_rate']:.2f}), mean length {summary['mean_length']:.1f}, "
        f"command jerk {summary['mean_jerk']:.3f}, {summary['seconds']} s"
        + (f" (stopped by {summary['interrupted']})" if interrupted else "")
    )
    if cfg.summary_path:
        Path(cfg.summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(cfg.summary_path).write_text(
            json.dumps({**summary, "config": asdict(cfg)}, indent=2, default=str)
        )
    return summary
