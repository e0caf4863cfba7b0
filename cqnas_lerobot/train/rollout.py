"""The acting path: env observation -> LeRobot batch -> env preprocessor -> preprocessor -> policy ->
postprocessor -> env postprocessor -> env; and the online phase's `Collector`, which steps the training envs
along it and hands back the episodes that finished.

The same steps lerobot-eval's rollout takes (lerobot.envs.utils.preprocess_observation, the task string, the
env's processors from make_env_pre_post_processors), so a policy that acts well here acts the same under
lerobot-eval, whatever `--env.type`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import ACTION

from cqnas_lerobot.batch_layout import OBS_STATE, is_image_key
from cqnas_lerobot.data.video_frames import resize_frame  # the loader's: online frames match the dataset's
from cqnas_lerobot.envs.lerobot_envs import step_success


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


def observe(obs: dict, tasks: list[str] | None, env_preprocessor) -> dict:
    """lerobot-eval's steps before the policy's own processor: LeRobot keys, float images in [0, 1], the
    task strings, the env's preprocessor."""
    batch = preprocess_observation(obs)
    n = len(next(iter(batch.values()))) if batch else 1
    batch["task"] = (list(tasks) if len(tasks) == n else [tasks[0]] * n) if tasks else [""] * n
    return env_preprocessor(batch)


class Actor:
    """Runs the policy on a batch of env observations and returns env actions [N, action_dim].

    frame_shapes: the replay's frame shapes (the dataset's: observation.state (D,), cameras (3, h, w));
    `frames()` turns what the policy sees into frames of those shapes (an env that renders 480x480 is
    resized to the dataset's size, as the loader resizes).
    """

    def __init__(
        self,
        policy,
        preprocessor,
        postprocessor,
        env_preprocessor=None,
        env_postprocessor=None,
        frame_shapes: dict[str, tuple[int, ...]] | None = None,
    ):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.env_preprocessor = env_preprocessor or PolicyProcessorPipeline(steps=[])
        self.env_postprocessor = env_postprocessor or PolicyProcessorPipeline(steps=[])
        self.frame_shapes = frame_shapes

    def observe(self, obs: dict, tasks: list[str] | None = None) -> dict:
        return observe(obs, tasks, self.env_preprocessor)

    @torch.no_grad()
    def act(self, batch: dict, explore: bool) -> np.ndarray:
        action = self.policy.select_action(self.preprocessor(batch), explore=explore)
        action = self.env_postprocessor({ACTION: self.postprocessor(action)})[ACTION]
        return action.cpu().numpy().astype(np.float32)

    def __call__(self, obs: dict, explore: bool, tasks: list[str] | None = None) -> np.ndarray:
        return self.act(self.observe(obs, tasks), explore)

    def frames(self, batch: dict) -> dict[str, np.ndarray]:
        """Replay frames of an observed batch: observation.state float32 [N, D], cameras uint8 [N, 3, h, w]
        at the dataset's size."""
        out = {}
        for key, shape in (self.frame_shapes or {}).items():
            value = batch[key].detach().cpu()
            if not is_image_key(key):
                out[key] = value.numpy().astype(np.float32)
                continue
            frames = (value * 255).round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
            out[key] = np.stack([resize_frame(f, tuple(shape[-2:])).transpose(2, 0, 1) for f in frames])
        return out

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
    terminated: bool = False  # ended by the env's termination (a success, or a failure the env ends on)

    def add(self, frames: dict[str, np.ndarray], action: np.ndarray, reward: float) -> None:
        for key, value in frames.items():
            self.frames.setdefault(key, []).append(value)
        self.actions.append(action)
        self.rewards.append(reward)

    def __len__(self) -> int:
        return len(self.actions)


def _single_frame(obs: dict, to_frames=flatten_frames) -> dict[str, np.ndarray]:
    """to_frames of ONE env's observation (a vector env's info["final_obs"][i])."""

    def batched(x):
        return {k: batched(v) for k, v in x.items()} if isinstance(x, dict) else np.asarray(x)[None]

    return {k: v[0] for k, v in to_frames(batched(obs)).items()}


def rollout_step(
    envs, obs: dict, actions: np.ndarray, records: list[EpisodeRecord], to_frames=flatten_frames, frames=None
):
    """Step every env once, record (o_t, a_t, r_t) and return (next obs, finished [(record, success)]).

    `to_frames`: env observations -> replay frames (cqnas-train: Actor.frames of Actor.observe, at the
    dataset's size, for any LeRobot env); `frames`: to_frames(obs) when the caller has it already. With
    same-step autoreset the returned obs of a finished env is already its next episode's first one; the
    finished episode's last observation is in info["final_obs"]: a time-limited (truncated) episode keeps it,
    so the critic can bootstrap through the cut.
    """
    frames = to_frames(obs) if frames is None else frames
    next_obs, reward, terminated, truncated, info = envs.step(actions)
    successes = step_success(info, len(records))  # lerobot-eval's reading (OnlineEnvs gives it directly)
    finished = []
    for i, record in enumerate(records):
        record.add({k: v[i] for k, v in frames.items()}, actions[i], float(reward[i]))
        if terminated[i] or truncated[i]:
            record.terminated = bool(terminated[i])
            final = info.get("final_obs")
            if truncated[i] and not terminated[i] and final is not None and final[i] is not None:
                record.final_frame = _single_frame(final[i], to_frames)
            finished.append((i, record, bool(successes[i])))
            records[i] = EpisodeRecord()
    return next_obs, finished, terminated | truncated


class Collector:
    """The env-facing half of the online phase: one `step()` acts in every training env (uniform random
    actions within `action_bounds` during the warm-up, else the actor with exploration noise) and returns the
    episodes that finished, as (record, success). Storing them is the caller's.

    rng: the run's Generator (RunState.rng), which draws the warm-up's actions."""

    def __init__(
        self, envs, actor: Actor, action_bounds: tuple[np.ndarray, np.ndarray], rng: np.random.Generator
    ):
        self.envs, self.actor, self.action_bounds, self.rng = envs, actor, action_bounds, rng
        self.obs: dict | None = None
        self.records: list[EpisodeRecord] = []

    def reset(self, seed: int) -> None:
        """Every env's new episode (an unfinished one is dropped), the actor's history cleared."""
        self.obs, _ = self.envs.reset(seed=seed)
        self.actor.reset()
        self.records = [EpisodeRecord() for _ in range(self.envs.num_envs)]

    def step(self, random_actions: bool) -> list[tuple[EpisodeRecord, bool]]:
        batch = self.actor.observe(self.obs, self.envs.tasks)
        if random_actions:
            low, high = self.action_bounds
            actions = self.rng.uniform(low, high, (len(self.records), len(low))).astype(np.float32)
        else:
            actions = self.actor.act(batch, explore=True)
        actions = np.clip(actions, *self.action_bounds)  # store what the env executes
        # the batch the policy acted on gives the replay frames (one observe per step, not two)
        self.obs, finished, done = rollout_step(
            self.envs, self.obs, actions, self.records, self.to_frames, self.actor.frames(batch)
        )
        if done.any():
            self.actor.reset(done)
        return [(record, success) for _, record, success in finished]

    def to_frames(self, obs: dict) -> dict[str, np.ndarray]:
        """Replay frames of env observations: what the policy sees, at the dataset's size."""
        return self.actor.frames(self.actor.observe(obs, self.envs.tasks))
