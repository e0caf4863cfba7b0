"""Random-access window sampler over flat in-memory episode arrays, in the batch_layout format.

`EpisodeBuffer` keeps every frame once (states [N, D], actions [N, A], rewards [N], images [N, 3, h, w]
uint8) with per-frame episode bounds and a per-episode demo flag. A batch for frame stack S, action
sequence K and horizon H is gathered with vectorised index arithmetic, exactly as LeRobotDataset with
delta_timestamps from `batch_layout.*_delta_indices` would return it: indices clamped into the episode
(edge padding: first frame repeated before the start, last frame/action after the end) and `*_is_pad`
True where the unclamped index lies outside the episode.

The online replay buffer reuses it: `append_episode(...)` for finished episodes, `set_demo(...)` to
relabel a successful online episode as a demo, `sample(batch_size, rng, demo_only=...)`.

Episode ends. An episode that was cut by a time limit (truncated, not terminated) may carry the observation
after its last action (`final_frame`, online episodes do): it is stored as one extra observation row, so
observation windows reach one frame further than action / reward windows and the critic bootstraps through
the cut (as the authors do: discount = 1 - terminated). Every item says whether its episode ended by
termination (`terminal`, from the episode's last `dones` entry).

Side columns (`side`, e.g. a BC prior's proposals): arrays of one entry per stored row, each handed out under
its own name at the bootstrap observation of each window (slot S-1+H, clamped as the observations are). The
buffer does not know what they hold; whoever fills them reads them (policy/bc_prior.py).

Monte-Carlo returns (`return_gamma`, Cal-QL's calibration): with a discount set, every window also carries
`mc_return`, the discounted sum of its episode's rewards from t to the end, computed once per stored episode.

Sampling (`sampling=`): "frames" draws frames uniformly; "episodes" draws an episode uniformly, then a frame
in it (the authors' replay: short, usually successful, episodes weigh more).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from scipy.signal import lfilter

from cqnas_lerobot.batch_layout import (
    ACTION,
    DEMO,
    MC_RETURN,
    OBS_STATE,
    PAD_SUFFIX,
    REWARD,
    TERMINAL,
    action_delta_indices,
    observation_delta_indices,
    reward_delta_indices,
)

EPISODE_INDEX = "episode_index"
SAMPLINGS = ("frames", "episodes")


def _grow(arr: np.ndarray, capacity: int) -> np.ndarray:
    new = np.zeros((capacity, *arr.shape[1:]), dtype=arr.dtype)
    new[: len(arr)] = arr
    return new


def _with_final_row(final_frame, state_key, actions, rewards, states, images, dones):
    """The episode's arrays with one more row: the final observation (state / images); action, reward and
    done of that row are placeholders that no window reads."""
    length = len(actions)
    if states is not None:
        final_state = np.asarray(final_frame[state_key], np.float32).reshape(1, -1)
        states = np.concatenate([np.asarray(states, np.float32).reshape(length, -1), final_state])
    images = {k: np.concatenate([np.asarray(v), np.asarray(final_frame[k])[None]]) for k, v in images.items()}
    dones = np.zeros(length, bool) if dones is None else np.asarray(dones, bool).reshape(length)
    return (
        np.concatenate([actions, np.zeros_like(actions[:1])]),
        np.append(np.asarray(rewards, np.float32).reshape(length), 0.0),
        states,
        images,
        np.append(dones, False),
    )


class EpisodeBuffer:
    """Episodes stored back to back in flat arrays; samples batch_layout windows.

    Args:
        frame_stack: S, stacked observation frames (t-S+1 .. t).
        action_sequence: K, actions a_t .. a_{t+K-1}.
        horizon: H, bootstrap horizon (observation slots T = S + H, rewards r_t .. r_{t+H-1}).
        action_dim: size of the action vector.
        state_dim: size of the state vector, or None for pixels only.
        image_shapes: {feature key: (3, h, w)} of the uint8 cameras (empty: state only).
        state_key: batch key of the state (observation.state).
        capacity: initial number of frames allocated; storage doubles when it fills up.
    """

    def __init__(
        self,
        frame_stack: int,
        action_sequence: int,
        horizon: int,
        action_dim: int,
        state_dim: int | None = None,
        image_shapes: Mapping[str, tuple[int, int, int]] | None = None,
        state_key: str = OBS_STATE,
        capacity: int = 1024,
    ):
        if frame_stack < 1 or action_sequence < 1 or horizon < 1:
            raise ValueError(
                f"frame_stack={frame_stack}, action_sequence={action_sequence}, horizon={horizon}: all must be >= 1"
            )
        if state_dim is None and not image_shapes:
            raise ValueError("EpisodeBuffer needs a state (state_dim) or at least one camera (image_shapes)")
        self.frame_stack, self.action_sequence, self.horizon = frame_stack, action_sequence, horizon
        self.state_key = state_key
        self.obs_offsets = np.asarray(observation_delta_indices(frame_stack, horizon), dtype=np.int64)
        self.action_offsets = np.asarray(action_delta_indices(action_sequence), dtype=np.int64)
        self.reward_offsets = np.asarray(reward_delta_indices(horizon), dtype=np.int64)

        capacity = max(int(capacity), 1)
        self._n = 0  # rows stored: every frame, plus one final observation per episode that carries one
        self._states = np.zeros((capacity, state_dim), np.float32) if state_dim is not None else None
        self._actions = np.zeros((capacity, action_dim), np.float32)
        self._rewards = np.zeros((capacity,), np.float32)
        self._dones = np.zeros((capacity,), bool)
        self._images = {k: np.zeros((capacity, *s), np.uint8) for k, s in (image_shapes or {}).items()}
        self._frame_episode = np.zeros((capacity,), np.int64)  # internal episode id of each frame
        self._frame_start = np.zeros((capacity,), np.int64)  # first frame of the frame's episode
        self._frame_end = np.zeros((capacity,), np.int64)  # one past its last frame (actions, rewards)
        self._frame_obs_end = np.zeros((capacity,), np.int64)  # one past its last observation
        # per episode (internal id = position in these lists)
        self._ep_start: list[int] = []
        self._ep_length: list[int] = []  # transitions (actions); + 1 observation row when _ep_final
        self._ep_final: list[bool] = []  # a final observation (after the last action) is stored
        self._ep_index: list[int] = []  # the episode_index reported in batches
        self._ep_demo: list[bool] = []
        self._demo_frames: np.ndarray | None = None  # cached flat indices of demo frames
        self._frames: np.ndarray | None = None  # cached flat indices of all frames (not final observations)
        self._side: dict[str, np.ndarray] = {}  # side columns {batch key: [rows, ...]}
        self.return_gamma: float | None = None  # set: windows carry mc_return (discounted by it)
        self._returns = np.zeros(0, np.float32)  # mc_return of the first len(...) rows, for return_gamma
        self._returns_gamma: float | None = None

    # ── construction ──────────────────────────────────────────────────
    @classmethod
    def from_arrays(
        cls,
        frame_stack: int,
        action_sequence: int,
        horizon: int,
        *,
        actions: np.ndarray,
        rewards: np.ndarray,
        episode_lengths: np.ndarray,
        demo: np.ndarray,
        episode_index: np.ndarray | None = None,
        states: np.ndarray | None = None,
        images: Mapping[str, np.ndarray] | None = None,
        dones: np.ndarray | None = None,
        final_frame: np.ndarray | None = None,
        state_key: str = OBS_STATE,
        side: Mapping[str, np.ndarray] | None = None,
    ) -> EpisodeBuffer:
        """Adopt already concatenated arrays without copying them (the decoded frame cache stays one copy).

        final_frame [E] bool: episode e's rows hold one more observation (its final one) after its
        episode_lengths[e] frames; the action / reward / done values of that row are not read.
        """
        lengths = np.asarray(episode_lengths, dtype=np.int64)
        final = np.zeros(len(lengths), bool) if final_frame is None else np.asarray(final_frame, bool)
        rows = lengths + final
        n = int(rows.sum())
        if len(actions) != n or len(rewards) != n or (states is not None and len(states) != n):
            raise ValueError(f"arrays have {len(actions)} rows but the episodes need {n}")
        images = dict(images or {})
        buf = cls(frame_stack, action_sequence, horizon, action_dim=actions.shape[1], state_key=state_key,
                  state_dim=None if states is None else states.shape[1],
                  image_shapes={k: v.shape[1:] for k, v in images.items()}, capacity=1)  # fmt: skip
        buf._states = None if states is None else np.ascontiguousarray(states, dtype=np.float32)
        buf._actions = np.ascontiguousarray(actions, dtype=np.float32)
        buf._rewards = np.ascontiguousarray(rewards, dtype=np.float32)
        buf._dones = np.zeros(n, bool) if dones is None else np.asarray(dones, dtype=bool)
        for k, v in images.items():
            if v.dtype != np.uint8 or v.ndim != 4 or len(v) != n:
                raise ValueError(f"images['{k}'] must be uint8 [{n}, 3, h, w], got {v.dtype} {v.shape}")
        buf._images = {k: np.ascontiguousarray(v) for k, v in images.items()}
        starts = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64)
        buf._frame_episode = np.repeat(np.arange(len(lengths), dtype=np.int64), rows)
        buf._frame_start = np.repeat(starts, rows)
        buf._frame_end = np.repeat(starts + lengths, rows)
        buf._frame_obs_end = np.repeat(starts + rows, rows)
        buf._ep_start = starts.tolist()
        buf._ep_length = lengths.tolist()
        buf._ep_final = final.tolist()
        idx = np.arange(len(lengths)) if episode_index is None else np.asarray(episode_index)
        buf._ep_index = [int(i) for i in idx]
        buf._ep_demo = [bool(d) for d in np.asarray(demo)]
        buf._n = n
        for name, values in (side or {}).items():
            buf.set_side(name, values)
        return buf

    def set_side(self, name: str, values: np.ndarray) -> None:
        """Side column `name` [rows, ...]: one entry per stored row (frames and final observations), in order."""
        values = np.ascontiguousarray(values)
        if len(values) != self._n:
            raise ValueError(
                f"side column {name!r} must have {self._n} rows (one per stored row), got {values.shape}"
            )
        self._side[name] = values

    @property
    def side_columns(self) -> dict[str, np.ndarray]:
        """{name: [rows, ...]} of the stored rows."""
        return {k: v[: self._n] for k, v in self._side.items()}

    def returns_to_go(self, gamma: float) -> np.ndarray:
        """[rows] the discounted return sum_i gamma^i r_{t+i} from each row to its episode's last frame (0 at a
        stored final observation), extended for the episodes appended since the last call."""
        if self._returns_gamma != gamma:
            self._returns, self._returns_gamma = np.zeros(0, np.float32), gamma
        done = len(self._returns)
        if done < self._n:
            parts = [self._returns]
            for e in range(int(self._frame_episode[done]), self.num_episodes):
                start, length = self._ep_start[e], self._ep_length[e]
                out = np.zeros(length + self._ep_final[e], np.float32)
                # G_t = r_t + gamma G_{t+1}, run backwards as a linear filter (no Python loop over frames)
                backwards = self._rewards[start : start + length][::-1]
                out[:length] = lfilter([1.0], [1.0, -gamma], backwards)[::-1]
                parts.append(out)
            self._returns = np.concatenate(parts)
        return self._returns[: self._n]

    def row_frames(self) -> dict[str, np.ndarray]:
        """Every stored row's observation {state key: [rows, D], camera: uint8 [rows, 3, h, w]}."""
        out = {} if self._states is None else {self.state_key: self._states[: self._n]}
        return out | {k: v[: self._n] for k, v in self._images.items()}

    def _ensure_capacity(self, needed: int) -> None:
        cap = len(self._actions)
        if needed <= cap:
            return
        cap = max(needed, 2 * cap)
        for name in ("_actions", "_rewards", "_dones", "_frame_episode", "_frame_start", "_frame_end",
                     "_frame_obs_end"):  # fmt: skip
            setattr(self, name, _grow(getattr(self, name)[: self._n], cap))
        if self._states is not None:
            self._states = _grow(self._states[: self._n], cap)
        self._images = {k: _grow(v[: self._n], cap) for k, v in self._images.items()}
        self._side = {k: _grow(v[: self._n], cap) for k, v in self._side.items()}

    def append_episode(
        self,
        actions: np.ndarray,
        rewards: np.ndarray,
        states: np.ndarray | None = None,
        images: Mapping[str, np.ndarray] | None = None,
        demo: bool = False,
        dones: np.ndarray | None = None,
        episode_index: int | None = None,
        final_frame: Mapping[str, np.ndarray] | None = None,
        side: Mapping[str, np.ndarray] | None = None,
    ) -> int:
        """Append one finished episode of L frames: actions [L, A], rewards [L] (r_t after a_t), states
        [L, D], images {key: uint8 [L, 3, h, w]}, demo flag, dones [L] (True at the last frame when the
        episode terminated). final_frame: the observation after the last action ({state key / camera key:
        one frame}), for an episode cut by a time limit. side: the side columns of its rows (frames, then the
        final observation), every column the buffer holds. Returns the internal episode id."""
        actions = np.asarray(actions, dtype=np.float32)
        length = len(actions)
        if final_frame is not None:  # one more observation row: state / images get it, the rest is unused
            actions, rewards, states, images, dones = _with_final_row(
                final_frame, self.state_key, actions, rewards, states, images or {}, dones
            )
        rows = len(actions)
        if length < 1:
            raise ValueError("append_episode: an episode needs at least one frame")
        rewards = np.asarray(rewards, dtype=np.float32).reshape(rows)
        if (states is None) != (self._states is None):
            raise ValueError(
                f"append_episode: this buffer {'needs' if self._states is not None else 'has no'} states"
            )
        images = images or {}
        if set(images) != set(self._images):
            raise ValueError(
                f"append_episode: images keys {sorted(images)} != buffer cameras {sorted(self._images)}"
            )
        side = {k: np.asarray(v) for k, v in (side or {}).items()}
        if set(side) != set(self._side) and not (self._n == 0 and not self._side):
            raise ValueError(
                f"append_episode: side columns {sorted(side)} != the buffer's {sorted(self._side)}"
            )
        start, end = self._n, self._n + rows
        for name, values in side.items():
            if len(values) != rows:
                raise ValueError(f"append_episode: side column {name!r} for {rows} rows, got {len(values)}")
            if name not in self._side:
                self._side[name] = np.zeros((len(self._actions), *values.shape[1:]), values.dtype)
        self._ensure_capacity(end)
        for name, values in side.items():
            self._side[name][start:end] = values
        self._actions[start:end] = actions
        self._rewards[start:end] = rewards
        self._dones[start:end] = False if dones is None else np.asarray(dones, dtype=bool).reshape(rows)
        if states is not None:
            self._states[start:end] = np.asarray(states, dtype=np.float32).reshape(rows, -1)
        for k, v in images.items():
            v = np.asarray(v)
            if v.dtype != np.uint8 or v.shape[1:] != self._images[k].shape[1:] or len(v) != rows:
                raise ValueError(
                    f"append_episode: images['{k}'] must be uint8 [{rows}, {', '.join(map(str, self._images[k].shape[1:]))}], "
                    f"got {v.dtype} {v.shape}"
                )
            self._images[k][start:end] = v
        ep = len(self._ep_start)
        self._frame_episode[start:end] = ep
        self._frame_start[start:end] = start
        self._frame_end[start:end] = start + length
        self._frame_obs_end[start:end] = end
        self._ep_start.append(start)
        self._ep_length.append(length)
        self._ep_final.append(final_frame is not None)
        self._ep_index.append(ep if episode_index is None else int(episode_index))
        self._ep_demo.append(bool(demo))
        self._n = end
        self._frames = None
        if demo:
            self._demo_frames = None
        return ep

    def set_demo(self, episode: int, demo: bool = True) -> None:
        """Relabel an episode (internal id, as returned by append_episode) as a demo or not."""
        self._ep_demo[episode] = bool(demo)
        self._demo_frames = None

    # ── sizes ─────────────────────────────────────────────────────────
    @property
    def num_frames(self) -> int:
        """Frames (transitions) stored; final observations are not counted."""
        return int(sum(self._ep_length))

    @property
    def num_episodes(self) -> int:
        return len(self._ep_start)

    @property
    def num_demo_episodes(self) -> int:
        return int(sum(self._ep_demo))

    @property
    def demo_frames(self) -> np.ndarray:
        """Flat indices of all frames of demo episodes."""
        if self._demo_frames is None:
            self._demo_frames = self._frame_indices([e for e, d in enumerate(self._ep_demo) if d])
        return self._demo_frames

    @property
    def frames(self) -> np.ndarray:
        """Flat indices of all frames (the rows a sample can start at)."""
        if self._frames is None:
            self._frames = (
                self._frame_indices(range(self.num_episodes)) if any(self._ep_final)
                else np.arange(self._n, dtype=np.int64)
            )  # fmt: skip
        return self._frames

    def _frame_indices(self, episodes) -> np.ndarray:
        parts = [np.arange(self._ep_start[e], self._ep_start[e] + self._ep_length[e]) for e in episodes]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    @property
    def image_keys(self) -> list[str]:
        return list(self._images)

    # ── sampling ──────────────────────────────────────────────────────
    def sample_indices(
        self, batch_size: int, rng: np.random.Generator, demo_only: bool = False, sampling: str = "frames"
    ) -> np.ndarray:
        """Frame indices t over all frames (or the frames of demo episodes): uniform over frames, or over
        episodes then uniform within the episode (`sampling="episodes"`)."""
        if demo_only and self.num_demo_episodes == 0:
            raise RuntimeError("demo_only sampling: the buffer holds no demo (successful) episode")
        if self.num_episodes == 0:
            raise RuntimeError("sampling from an empty EpisodeBuffer")
        if sampling == "episodes":
            pool = np.flatnonzero(self._ep_demo) if demo_only else np.arange(self.num_episodes)
            ep = pool[rng.integers(0, len(pool), size=batch_size)]
            starts, lengths = np.asarray(self._ep_start)[ep], np.asarray(self._ep_length)[ep]
            return starts + (rng.random(batch_size) * lengths).astype(np.int64)
        if sampling != "frames":
            raise ValueError(f"sampling='{sampling}': use one of {SAMPLINGS}")
        pool = self.demo_frames if demo_only else self.frames
        return pool[rng.integers(0, len(pool), size=batch_size)]

    def window_indices(
        self, t: np.ndarray, offsets: np.ndarray, observations: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(clamped flat indices [B, len(offsets)], is_pad [B, len(offsets)]) for frame indices t; an
        observation window also reaches a stored final observation."""
        t = np.asarray(t, dtype=np.int64)
        q = t[:, None] + offsets[None, :]
        start = self._frame_start[t][:, None]
        end = (self._frame_obs_end if observations else self._frame_end)[t][:, None]
        is_pad = (q < start) | (q >= end)
        return np.clip(q, start, end - 1), is_pad

    def gather(self, t: np.ndarray) -> dict[str, torch.Tensor]:
        """The batch_layout items for frame indices t [B]."""
        t = np.asarray(t, dtype=np.int64)
        obs_idx, obs_pad = self.window_indices(t, self.obs_offsets, observations=True)
        act_idx, act_pad = self.window_indices(t, self.action_offsets)
        rew_idx, rew_pad = self.window_indices(t, self.reward_offsets)
        obs_pad_t = torch.from_numpy(obs_pad)
        batch: dict[str, torch.Tensor] = {}
        if self._states is not None:
            batch[self.state_key] = torch.from_numpy(self._states[obs_idx])
            batch[self.state_key + PAD_SUFFIX] = obs_pad_t
        flat = obs_idx.reshape(-1)
        for key, frames in self._images.items():
            # np.take: about 2.5x faster than torch.index_select into a fresh tensor (measured, uint8 84x84)
            gathered = np.take(frames, flat, axis=0)
            batch[key] = torch.from_numpy(gathered.reshape(*obs_idx.shape, *frames.shape[1:]))
            batch[key + PAD_SUFFIX] = obs_pad_t.clone()
        batch[ACTION] = torch.from_numpy(self._actions[act_idx])
        batch[ACTION + PAD_SUFFIX] = torch.from_numpy(act_pad)
        batch[REWARD] = torch.from_numpy(self._rewards[rew_idx])
        batch[REWARD + PAD_SUFFIX] = torch.from_numpy(rew_pad)
        ep = self._frame_episode[t]
        batch[DEMO] = torch.from_numpy(np.asarray(self._ep_demo, dtype=bool)[ep])
        batch[TERMINAL] = torch.from_numpy(self._dones[self._frame_end[t] - 1])
        batch[EPISODE_INDEX] = torch.from_numpy(np.asarray(self._ep_index, dtype=np.int64)[ep])
        for name, values in self._side.items():  # at the bootstrap observation: slot S-1+H of the window
            batch[name] = torch.from_numpy(values[obs_idx[:, self.frame_stack - 1 + self.horizon]])
        if self.return_gamma is not None:
            batch[MC_RETURN] = torch.from_numpy(self.returns_to_go(self.return_gamma)[t])
        return batch

    def sample(
        self, batch_size: int, rng: np.random.Generator, demo_only: bool = False, sampling: str = "frames"
    ) -> dict[str, torch.Tensor]:
        return self.gather(self.sample_indices(batch_size, rng, demo_only, sampling))
