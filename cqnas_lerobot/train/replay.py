"""Replay for the online phase: the demonstrations and the online episodes, sampled as the paper does.

Each update draws `batch_size` samples from ALL data (demos, failed demos, online episodes) and `batch_size`
more from the demo/success pool (successful demos and online episodes relabelled as demos on success).
`sampling="frames"`: uniform over the frames of the pool; "episodes" (the authors'): uniform over its
episodes, then over the frames of the episode. Both buffers store every frame once (uint8 images) and hand out
batch_layout windows (cqnas_lerobot.data.sampler.EpisodeBuffer).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch

from cqnas_lerobot.batch_layout import OBS_STATE
from cqnas_lerobot.data.sampler import EpisodeBuffer

if TYPE_CHECKING:
    from cqnas_lerobot.train.rollout import EpisodeRecord

ONLINE_EPISODE_INDEX = 100_000_000  # online episodes are numbered from here (the dataset's from 0)


class ReplayMixer:
    """return_gamma: both buffers' windows carry their Monte-Carlo return, discounted by it (Cal-QL)."""

    def __init__(
        self,
        offline: EpisodeBuffer,
        online: EpisodeBuffer,
        sampling: str = "frames",
        return_gamma: float | None = None,
    ):
        self.offline, self.online, self.sampling = offline, online, sampling
        self.return_gamma = return_gamma
        self.buffers = (offline, online)
        for buffer in self.buffers:
            buffer.return_gamma = return_gamma

    def _pool_size(self, buffer: EpisodeBuffer, demo_only: bool) -> int:
        if self.sampling == "episodes":
            return buffer.num_demo_episodes if demo_only else buffer.num_episodes
        return len(buffer.demo_frames) if demo_only else buffer.num_frames

    def _sample_pooled(self, batch_size: int, rng: np.random.Generator, demo_only: bool) -> dict:
        sizes = np.array([self._pool_size(b, demo_only) for b in self.buffers], float)
        if sizes.sum() == 0:
            raise RuntimeError("no demo (successful) episode anywhere: the demo half of the batch is empty")
        counts = rng.multinomial(batch_size, sizes / sizes.sum())
        parts = [
            b.sample(int(n), rng, demo_only, self.sampling) for b, n in zip(self.buffers, counts) if n > 0
        ]
        return parts[0] if len(parts) == 1 else {k: torch.cat([p[k] for p in parts]) for k in parts[0]}

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """2 x batch_size items: the first half from all data, the second from the demo/success pool."""
        everything = self._sample_pooled(batch_size, rng, demo_only=False)
        demos = self._sample_pooled(batch_size, rng, demo_only=True)
        return {k: torch.cat([everything[k], demos[k]]) for k in everything}

    def load_online(self, arrays: dict[str, np.ndarray]) -> None:
        """The online replay of a checkpoint (buffer_arrays) in place of the current one."""
        self.online = buffer_from_arrays(self.offline, arrays)
        self.online.return_gamma = self.return_gamma
        self.buffers = (self.offline, self.online)


def append_online_episode(
    online: EpisodeBuffer,
    record: EpisodeRecord,
    success: bool,
    episode_number: int,
    side_columns: Callable[[dict], dict[str, np.ndarray]] | None = None,
) -> None:
    """A finished online episode (the `episode_number`-th) joins the online replay; on success it is relabelled
    as a demo. `side_columns`: stored rows {key: [N, ...]} -> per-row side columns (a proposer's cached
    proposals), computed once per stored row (the frames, then the final observation)."""
    frames = {k: np.stack(v) for k, v in record.frames.items()}
    images = {k: v for k, v in frames.items() if k != OBS_STATE}
    side = None
    if side_columns is not None:
        rows = frames if record.final_frame is None else {
            k: np.concatenate([v, np.asarray(record.final_frame[k])[None]]) for k, v in frames.items()
        }  # fmt: skip
        side = side_columns(rows)
    online.append_episode(
        actions=np.stack(record.actions),
        rewards=np.asarray(record.rewards, np.float32),
        states=frames.get(OBS_STATE),
        images=images,
        demo=success,
        # no bootstrap past a termination, a failure's included (a success always ends the episode's task)
        dones=np.eye(len(record), dtype=bool)[-1] & (record.terminated or success),
        episode_index=ONLINE_EPISODE_INDEX + episode_number,
        final_frame=record.final_frame,  # truncated episodes: bootstrap through the time limit
        side=side,
    )


def empty_like(buffer: EpisodeBuffer, capacity: int = 4096) -> EpisodeBuffer:
    """An empty buffer with the same window layout, keys and shapes (for the online episodes)."""
    return EpisodeBuffer(
        buffer.frame_stack,
        buffer.action_sequence,
        buffer.horizon,
        action_dim=buffer._actions.shape[1],
        state_dim=None if buffer._states is None else buffer._states.shape[1],
        image_shapes={k: v.shape[1:] for k, v in buffer._images.items()},
        state_key=buffer.state_key,
        capacity=capacity,
    )


def buffer_arrays(buffer: EpisodeBuffer) -> dict[str, np.ndarray]:
    """Everything needed to rebuild the buffer (for checkpoints), as plain arrays."""
    n = buffer._n  # rows: frames and stored final observations
    arrays = {
        "actions": buffer._actions[:n],
        "rewards": buffer._rewards[:n],
        "dones": buffer._dones[:n],
        "episode_lengths": np.asarray(buffer._ep_length, np.int64),
        "demo": np.asarray(buffer._ep_demo, bool),
        "episode_index": np.asarray(buffer._ep_index, np.int64),
        "final_frame": np.asarray(buffer._ep_final, bool),
    }
    if buffer._states is not None:
        arrays["states"] = buffer._states[:n]
    for key, frames in buffer._images.items():
        arrays[f"image:{key}"] = frames[:n]
    for name, values in buffer.side_columns.items():
        arrays[f"side:{name}"] = values
    return arrays


def buffer_from_arrays(template: EpisodeBuffer, arrays: dict[str, np.ndarray]) -> EpisodeBuffer:
    if len(arrays["episode_lengths"]) == 0:
        return empty_like(template)
    images = {k.removeprefix("image:"): v for k, v in arrays.items() if k.startswith("image:")}
    return EpisodeBuffer.from_arrays(
        template.frame_stack,
        template.action_sequence,
        template.horizon,
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        dones=arrays["dones"],
        episode_lengths=arrays["episode_lengths"],
        demo=arrays["demo"],
        episode_index=arrays["episode_index"],
        final_frame=arrays.get("final_frame"),  # absent in checkpoints written before final observations
        states=arrays.get("states"),
        images=images,
        state_key=template.state_key,
        side={k.removeprefix("side:"): v for k, v in arrays.items() if k.startswith("side:")},
    )
