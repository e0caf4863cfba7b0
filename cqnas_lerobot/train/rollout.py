"""The acting path: env observation -> LeRobot batch -> preprocessor -> policy -> postprocessor -> env.

The same conversion lerobot-eval uses (lerobot.envs.utils.preprocess_observation), so a policy that acts
well here acts the same under lerobot-eval.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation

from cqnas_lerobot.batch_layout import OBS_STATE


def flatten_frames(obs: dict) -> dict[str, np.ndarray]:
    """Raw per-env frames keyed as in the dataset: observation.state float32 [N, D],
    observation.images.<cam> (or observation.image) uint8 [N, 3, h, w]."""
    out = {}
    if "agent_pos" in obs:
        out[OBS_STATE] = np.asarray(obs["agent_pos"], np.float32)
    pixels = obs.get("pixels")
    if isinstance(pixels, dict):
        for cam, img in pixels.items():
            out[f"observation.images.{cam}"] = np.ascontiguousarray(np.moveaxis(img, -1, 1))
    elif pixels is not None:
        out["observation.image"] = np.ascontiguousarray(np.moveaxis(pixels, -1, 1))
    return out


class Actor:
    """Runs the policy on a batch of env observations and returns env actions [N, 4]."""

    def __init__(self, policy, preprocessor, postprocessor):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor

    @torch.no_grad()
    def __call__(self, obs: dict, explore: bool) -> np.ndarray:
        batch = self.preprocessor(preprocess_observation(obs))
        action = self.policy.select_action(batch, explore=explore)
        return self.postprocessor(action).cpu().numpy().astype(np.float32)

    def reset(self, done: np.ndarray | None = None) -> None:
        """Clear the frame history and temporal ensemble of the envs whose episode ended (all if None)."""
        if done is None or bool(np.all(done)):
            self.policy.reset()
        else:
            self.policy.reset_envs(torch.as_tensor(done))


@dataclass
class EpisodeRecord:
    frames: dict[str, list] = field(default_factory=dict)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    final_frame: dict[str, np.ndarray] | None = None  # the observation after the last action (time limit)

    def add(self, frames: dict[str, np.ndarray], action: np.ndarray, reward: float) -> None:
        for key, value in frames.items():
            self.frames.setdefault(key, []).append(value)
        self.actions.append(action)
        self.rewards.append(reward)

    def __len__(self) -> int:
        return len(self.actions)


def _single_frame(obs: dict) -> dict[str, np.ndarray]:
    """flatten_frames of ONE env's observation (a vector env's info["final_obs"][i])."""

    def batched(x):
        return {k: batched(v) for k, v in x.items()} if isinstance(x, dict) else np.asarray(x)[None]

    return {k: v[0] for k, v in flatten_frames(batched(obs)).items()}


def rollout_step(envs, obs: dict, actions: np.ndarray, records: list[EpisodeRecord]):
    """Step every env once, record (o_t, a_t, r_t) and return (next obs, finished [(record, success)]).

    With same-step autoreset the returned obs of a finished env is already its next episode's first one;
    the finished episode's last observation is in info["final_obs"]: a time-limited (truncated) episode
    keeps it, so the critic can bootstrap through the cut.
    """
    frames = flatten_frames(obs)
    next_obs, reward, terminated, truncated, info = envs.step(actions)
    finished = []
    for i, record in enumerate(records):
        record.add({k: v[i] for k, v in frames.items()}, actions[i], float(reward[i]))
        if terminated[i] or truncated[i]:
            final = info.get("final_obs")
            if truncated[i] and not terminated[i] and final is not None and final[i] is not None:
                record.final_frame = _single_frame(final[i])
            finished.append((i, record, bool(terminated[i])))
            records[i] = EpisodeRecord()
    return next_obs, finished, terminated | truncated
