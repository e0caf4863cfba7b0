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
    """`n_episodes` held-out episodes on the envs.num_envs envs at once, one batched forward per step; episode
    k runs on seed + k whatever the number of envs. An env whose episode ends starts the next pending one
    (lerobot-eval instead waits for the whole batch, its finished envs stepping idle), so no env idles until
    the last episodes are under way.
    `envs`: an OnlineEnvs (its success reading, step cap and task strings) or a plain same-step VectorEnv.
    The video shows episodes 0 .. video_episodes - 1, side by side by env, each env's in order.

    Returns success rate, mean return and length, and the per-episode lists (indexed by episode).
    """
    n = envs.num_envs
    successes, returns = np.zeros(n_episodes, bool), np.zeros(n_episodes)
    lengths = np.zeros(n_episodes, int)
    obs, _ = envs.reset(seed=seed)  # env i: episode i on seed + i
    actor.reset()
    episode = np.arange(n)  # the episode each env runs; >= n_episodes: none left, the env idles
    pending = n
    panels, video = min(n, video_episodes), []
    while (episode < n_episodes).any():
        live = episode < n_episodes
        if video_path is not None and (episode[:panels] < video_episodes).any():
            video.append(_video_frame(envs, episode[:panels] < video_episodes))
        tasks = getattr(envs, "tasks", None)
        obs, reward, terminated, truncated, info = envs.step(actor(obs, explore=False, tasks=tasks))
        k = episode[live]
        returns[k] += reward[live]
        lengths[k] += 1
        successes[k] |= step_success(info, n)[live]
        done = (terminated | truncated) & live
        if not done.any():
            continue
        starts = np.flatnonzero(done)[: max(n_episodes - pending, 0)]  # envs that take a pending episode
        episode[done] = n_episodes
        if len(starts):
            episode[starts] = np.arange(pending, pending + len(starts))
            mask = np.isin(np.arange(n), starts)
            seeds = [int(seed + episode[i]) if mask[i] else None for i in range(n)]
            obs, _ = envs.reset(seed=seeds, options={"reset_mask": mask})
            pending += len(starts)
        actor.reset(done)
    if video:
        video_path.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(video_path, np.stack(video), plugin="pyav", codec="libx264", fps=fps)
    return {
        "success_rate": float(np.mean(successes)),
        "return_mean": float(np.mean(returns)),
        "length_mean": float(np.mean(lengths)),
        "episodes": n_episodes,
        "successes": successes.tolist(),
        "returns": returns.tolist(),
        "lengths": lengths.tolist(),
    }


def _video_frame(envs, shown: np.ndarray) -> np.ndarray:
    """The first len(shown) envs' renders side by side; an env past its shown episodes is black."""
    frames = envs.call("render")[: len(shown)]
    return np.concatenate([f if s else np.zeros_like(f) for f, s in zip(frames, shown, strict=True)], axis=1)
