"""Greedy (noise-free) evaluation on held-out seeds, optionally recorded to an mp4."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np

from cqnas_lerobot.envs.lerobot_envs import step_success
from cqnas_lerobot.train.rollout import Actor


def evaluate(
    actor: Actor,
    envs,
    n_episodes: int,
    seed: int,
    video_path: Path | None = None,
    video_episodes: int = 0,
    fps: int = 30,
) -> dict:
    """Episodes run in lockstep batches of envs.num_envs (as lerobot-eval does); episode i uses seed + i.
    `envs`: an OnlineEnvs (its success reading, step cap and task strings) or a plain same-step VectorEnv.

    Returns success rate, mean return and length, and the per-episode lists.
    """
    n = envs.num_envs
    successes, returns, lengths, video = [], [], [], []
    for first in range(0, n_episodes, n):
        count = min(n, n_episodes - first)
        obs, _ = envs.reset(seed=seed + first)
        actor.reset()
        done = np.zeros(n, bool)
        ret, length, success = np.zeros(n), np.zeros(n, int), np.zeros(n, bool)
        record = video_path is not None and first < video_episodes
        while not done[:count].all():
            if record:
                video.append(
                    np.concatenate(envs.call("render")[: min(count, video_episodes - first)], axis=1)
                )
            tasks = getattr(envs, "tasks", None)
            obs, reward, terminated, truncated, info = envs.step(actor(obs, explore=False, tasks=tasks))
            live = ~done
            ret += reward * live
            length += live
            success |= step_success(info, n) & live
            done |= terminated | truncated
        successes += success[:count].tolist()
        returns += ret[:count].tolist()
        lengths += length[:count].tolist()
    if video:
        video_path.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(video_path, np.stack(video), plugin="pyav", codec="libx264", fps=fps)
    return {
        "success_rate": float(np.mean(successes)),
        "return_mean": float(np.mean(returns)),
        "length_mean": float(np.mean(lengths)),
        "episodes": n_episodes,
        "successes": successes,
        "returns": returns,
        "lengths": lengths,
    }
