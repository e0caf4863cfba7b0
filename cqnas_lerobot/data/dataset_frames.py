"""The selected episodes' frames read into arrays (loader.py's reading half): the parquet columns through
LeRobot, checked against the metadata, and each camera decoded once into the uint8 frame cache."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cqnas_lerobot.action_range import rescale_actions
from cqnas_lerobot.data.dataset_config import DatasetConfig, DatasetValidationError
from cqnas_lerobot.data.video_frames import decode_video_into, resize_frame


def column(table, key: str, n: int) -> np.ndarray:
    col = table.column(key).combine_chunks()
    if hasattr(col, "flatten") and str(col.type).startswith(("fixed_size_list", "list")):
        return np.asarray(col.flatten()).reshape(n, -1)
    return np.asarray(col)


def check_finite(repo: str, key: str, arr: np.ndarray, frame_episode: np.ndarray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(len(arr), -1).any(1))
        eps = np.unique(frame_episode[rows])
        raise DatasetValidationError(
            f"{repo}: '{key}' has {int(bad.sum())} NaN/inf values in {len(rows)} frames (episodes "
            f"{eps[:10].tolist()}{'...' if len(eps) > 10 else ''}): drop those episodes with "
            f"DatasetConfig.episodes or clean the dataset"
        )


@dataclass
class Frames:
    """The parquet rows of the selected episodes, in frame order, and the vectors read from them."""

    table: object  # the pyarrow table, sorted by the dataset's frame index
    frame_episode: np.ndarray  # [N] each frame's episode index
    episode_ids: np.ndarray  # [E] the episodes, in order
    starts: np.ndarray  # [E] int64: each episode's first row
    lengths: np.ndarray  # [E]
    actions: np.ndarray  # [N, A] float32, raw (rescaled to the env's units where cfg asks)
    states: np.ndarray | None  # [N, D] float32, raw
    meta_stats: dict  # meta.stats, with the action stats rescaled as the actions

    @property
    def num_frames(self) -> int:
        return self.table.num_rows

    @property
    def ends(self) -> np.ndarray:
        return self.starts + self.lengths


def read_frames(
    cfg: DatasetConfig, meta, episodes: list[int], num_frames: int, action_dim: int, state_dim: int | None,
    cameras: list[str], tolerance_s: float,
) -> Frames:  # fmt: skip
    """Read the selected episodes' parquet data through LeRobot; refuse data that disagrees with the
    metadata or holds NaN / inf."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo = cfg.repo_id
    ds = LeRobotDataset(
        cfg.repo_id,
        root=cfg.root,
        episodes=None if cfg.episodes is None else episodes,
        video_backend=cfg.video_backend,
        download_videos=bool(cameras),
        tolerance_s=tolerance_s,
    )
    table = ds.hf_dataset.data
    n = table.num_rows
    frame_ep = np.asarray(table.column("episode_index"))
    order = np.argsort(np.asarray(table.column("index")), kind="stable")
    if not np.all(order == np.arange(n)):
        table = table.take(order)
        frame_ep = frame_ep[order]
    ep_ids, ep_first, ep_counts = np.unique(frame_ep, return_index=True, return_counts=True)
    if n != num_frames or ep_ids.tolist() != episodes:
        raise DatasetValidationError(
            f"{repo}: the parquet data ({n} frames, episodes {ep_ids[:5].tolist()}...) disagrees with meta/episodes "
            f"({num_frames} frames): the dataset is incomplete; re-download or re-create it"
        )

    actions = _vector_column(repo, table, cfg.action_key, action_dim, frame_ep)
    meta_stats = dict(meta.stats or {})
    if cfg.rescale_actions is not None:  # into the env's units: the actions and the stats that normalise them
        actions, meta_stats[cfg.action_key] = rescale_actions(
            actions, meta_stats.get(cfg.action_key), cfg.rescale_actions
        )
    states = None
    if cfg.state_key is not None:
        states = _vector_column(repo, table, cfg.state_key, state_dim, frame_ep)
    return Frames(table, frame_ep, ep_ids, ep_first.astype(np.int64), ep_counts, actions, states, meta_stats)


def _vector_column(repo: str, table, key: str, dim: int, frame_episode: np.ndarray) -> np.ndarray:
    """A float vector column [N, dim] (float32), refused if its rows disagree with info.json's shape or hold
    NaN / inf."""
    n = table.num_rows
    values = column(table, key, n).astype(np.float32, copy=False)
    if values.shape != (n, dim):
        raise DatasetValidationError(
            f"{repo}: '{key}' holds shape {values.shape[1:]} but info.json declares ({dim},): the dataset is inconsistent"
        )
    check_finite(repo, key, values, frame_episode)
    return values


def decode_cameras(
    meta, frames: Frames, image_shapes: dict[str, tuple[int, int, int]], tolerance_s: float, hw
) -> dict[str, np.ndarray]:
    """Each camera decoded once into the uint8 cache [N, 3, h, w] (resized to `hw` where given)."""
    images: dict[str, np.ndarray] = {}
    for cam, shape in image_shapes.items():
        out = np.empty((frames.num_frames, *shape), np.uint8)
        if cam in meta.video_keys:
            _decode_video(out, meta, cam, frames, tolerance_s, hw)
        else:  # PNG images stored in the parquet files
            _decode_images(out, frames.table.column(cam).combine_chunks(), hw)
        images[cam] = out
    return images


def _decode_video(out: np.ndarray, meta, cam: str, frames: Frames, tolerance_s: float, hw) -> None:
    """One decode per video file; a file holds several episodes, each from its own start timestamp."""
    timestamps = np.asarray(frames.table.column("timestamp"), dtype=np.float64)
    ep_meta = meta.episodes
    from_ts = dict(zip(ep_meta["episode_index"], ep_meta[f"videos/{cam}/from_timestamp"], strict=True))
    ep_ids, starts, ends, counts = frames.episode_ids, frames.starts, frames.ends, frames.lengths
    by_file: dict[Path, list[int]] = {}
    for i, e in enumerate(ep_ids.tolist()):
        by_file.setdefault(meta.root / meta.get_video_file_path(e, cam), []).append(i)
    for path, ep_pos in by_file.items():
        rows = np.concatenate([np.arange(starts[i], ends[i]) for i in ep_pos])
        shift = np.concatenate([np.full(counts[i], from_ts[int(ep_ids[i])]) for i in ep_pos])
        decode_video_into(out, path, timestamps[rows] + shift, rows, tolerance_s, hw)


def _decode_images(out: np.ndarray, col, hw) -> None:
    from PIL import Image

    for i, item in enumerate(col.to_pylist()):
        img = Image.open(io.BytesIO(item["bytes"])) if item.get("bytes") else Image.open(item["path"])
        out[i] = resize_frame(np.asarray(img.convert("RGB")), hw).transpose(2, 0, 1)
