"""Load a LeRobot v3 dataset into flat in-memory arrays, validate it, label rewards, expose its stats.

    cfg = DatasetConfig.from_file("datasets_cfg/metaworld_noisy.yaml", root="outputs/datasets/x")
    data = load_dataset(cfg)                       # validated; video decoded once into a uint8 cache
    buffer = data.to_buffer(frame_stack=4, action_sequence=16, horizon=16)
    stats = policy_stats(data)                     # meta.stats with the action margin: for the processor

The sampler returns RAW values; the policy's processor normalises with `policy_stats`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cqnas_lerobot.action_range import rescale_actions
from cqnas_lerobot.batch_layout import ACTION, OBS_IMAGE, OBS_IMAGES_PREFIX, OBS_STATE
from cqnas_lerobot.data import labels
from cqnas_lerobot.data.dataset_config import DatasetConfig, DatasetValidationError
from cqnas_lerobot.data.partial import UNFINISHED_FIX, read_progress, unfinished_note
from cqnas_lerobot.data.sampler import EpisodeBuffer
from cqnas_lerobot.data.video_frames import (
    available_memory_bytes,
    decode_video_into,
    estimate_cache_bytes,
    resize_frame,
)

logger = logging.getLogger(__name__)

FLOAT_DTYPES = ("float32", "float64", "float16")


@dataclass
class OfflineData:
    """A loaded dataset: per-frame arrays over the selected episodes, back to back in episode order."""

    repo_id: str
    fps: int
    actions: np.ndarray  # [N, A] float32, raw
    rewards: np.ndarray  # [N] float32, labelled by cqnas_lerobot/data/labels.py (DatasetConfig.reward_from)
    dones: np.ndarray  # [N] bool, terminal: the last frame of a successful episode
    episode_index: np.ndarray  # [E] the dataset's episode indices
    episode_lengths: np.ndarray  # [E]
    episode_success: np.ndarray  # [E] bool, the demo flag
    states: np.ndarray | None = None  # [N, D] float32, raw
    images: dict[str, np.ndarray] = field(default_factory=dict)  # key -> uint8 [N, 3, h, w]
    state_key: str | None = None
    action_key: str = "action"
    meta_stats: dict = field(default_factory=dict)
    action_margin: float = 0.0
    tasks: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return len(self.actions)

    @property
    def episode_starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.episode_lengths)[:-1]]).astype(np.int64)

    def to_buffer(self, frame_stack: int, action_sequence: int, horizon: int) -> EpisodeBuffer:
        """An EpisodeBuffer over these arrays (no copy of the frame cache)."""
        return EpisodeBuffer.from_arrays(
            frame_stack,
            action_sequence,
            horizon,
            actions=self.actions,
            rewards=self.rewards,
            dones=self.dones,
            episode_lengths=self.episode_lengths,
            demo=self.episode_success,
            episode_index=self.episode_index,
            states=self.states,
            images=self.images,
            state_key=OBS_STATE,
        )


def resolve_camera_key(name: str) -> str:
    if name == OBS_IMAGE or name.startswith(OBS_IMAGES_PREFIX):
        return name
    return OBS_IMAGES_PREFIX + name


def _column(table, key: str, n: int) -> np.ndarray:
    col = table.column(key).combine_chunks()
    if hasattr(col, "flatten") and str(col.type).startswith(("fixed_size_list", "list")):
        return np.asarray(col.flatten()).reshape(n, -1)
    return np.asarray(col)


def _check_vector_feature(repo: str, key: str, ft: dict, what: str, field_name: str) -> int:
    if ft["dtype"] not in FLOAT_DTYPES:
        raise DatasetValidationError(
            f"{repo}: '{key}' ({what}, DatasetConfig.{field_name}) has dtype {ft['dtype']}; it must be a float "
            f"vector: point {field_name} at a float feature or convert the column"
        )
    if len(ft["shape"]) != 1:
        raise DatasetValidationError(
            f"{repo}: '{key}' ({what}, DatasetConfig.{field_name}) has shape {tuple(ft['shape'])}; it must be 1-D "
            f"[dim]: flatten it in the dataset or choose another {field_name}"
        )
    return int(ft["shape"][0])


def _check_finite(repo: str, key: str, arr: np.ndarray, frame_episode: np.ndarray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(len(arr), -1).any(1))
        eps = np.unique(frame_episode[rows])
        raise DatasetValidationError(
            f"{repo}: '{key}' has {int(bad.sum())} NaN/inf values in {len(rows)} frames (episodes "
            f"{eps[:10].tolist()}{'...' if len(eps) > 10 else ''}): drop those episodes with "
            f"DatasetConfig.episodes or clean the dataset"
        )


def _not_found_message(cfg: DatasetConfig, err: Exception) -> str:
    """Why LeRobot could not open the dataset; a local root is never about the hub."""
    if not cfg.root:
        return (
            f"DatasetConfig.repo_id='{cfg.repo_id}': no LeRobot v3 dataset found at $HF_LEROBOT_HOME/"
            f"{cfg.repo_id} or on the hub ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
            f"; check repo_id (or set root to a local dataset)"
        )
    root = Path(cfg.root)
    if not root.exists():
        return f"DatasetConfig.root='{root}' does not exist: check --dataset.root (or make it with cqnas-datagen)"
    if not (root / "meta" / "info.json").is_file():
        return f"DatasetConfig.root='{root}' is not a LeRobot v3 dataset (no meta/info.json): check --dataset.root"
    if read_progress(root) is not None:  # cqnas-datagen was killed while it wrote an episode
        return f"DatasetConfig.root='{root}' is an unfinished cqnas-datagen dataset: {UNFINISHED_FIX}"
    return (
        f"DatasetConfig.root='{root}' is an unfinished LeRobot v3 dataset (its writer was stopped before "
        f"finalize(), so meta/episodes or a data file cannot be read): write it again into a new root "
        f"(cqnas-datagen keeps the complete episodes of a killed run and continues when rerun)"
    )


def load_dataset(cfg: DatasetConfig, tolerance_s: float = 1e-4) -> OfflineData:
    """Open `cfg`'s dataset with LeRobot, validate it against `cfg`, decode its cameras into memory."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    try:
        meta = LeRobotDatasetMetadata(cfg.repo_id, root=cfg.root)
    except Exception as e:  # noqa: BLE001 - re-raised with the fix
        raise DatasetValidationError(_not_found_message(cfg, e)) from e
    if cfg.root and (note := unfinished_note(Path(cfg.root))):
        logger.warning("%s", note)
    repo = cfg.repo_id
    features = meta.features

    # ── schema checks, before reading any data ──
    if cfg.fps is not None and cfg.fps != meta.fps:
        raise DatasetValidationError(
            f"{repo}: DatasetConfig.fps={cfg.fps} but the dataset is recorded at {meta.fps} fps: set fps={meta.fps} or null"
        )
    if cfg.action_key not in features:
        raise DatasetValidationError(
            f"{repo}: DatasetConfig.action_key='{cfg.action_key}' is not a feature of the dataset; "
            f"features: {sorted(features)}"
        )
    action_dim = _check_vector_feature(repo, cfg.action_key, features[cfg.action_key], "action", "action_key")
    state_dim = None
    if cfg.state_key is not None:
        if cfg.state_key not in features:
            raise DatasetValidationError(
                f"{repo}: DatasetConfig.state_key='{cfg.state_key}' is not a feature of the dataset; set it to "
                f"one of {sorted(k for k in features if k.startswith('observation.') and k not in meta.camera_keys)} "
                f"or null for pixels only"
            )
        state_dim = _check_vector_feature(repo, cfg.state_key, features[cfg.state_key], "state", "state_key")

    if cfg.camera_keys is None:
        cameras = [k for k in meta.camera_keys if k not in meta.depth_keys]
    else:
        cameras = [resolve_camera_key(c) for c in cfg.camera_keys]
        for cam in cameras:
            if cam not in features:
                raise DatasetValidationError(
                    f"{repo}: camera '{cam}' (DatasetConfig.camera_keys) is not in the dataset; its cameras are "
                    f"{meta.camera_keys}: fix camera_keys"
                )
            if features[cam]["dtype"] not in ("video", "image"):
                raise DatasetValidationError(
                    f"{repo}: camera '{cam}' (DatasetConfig.camera_keys) has dtype {features[cam]['dtype']}, not "
                    f"video/image: remove it from camera_keys"
                )
    if state_dim is None and not cameras:
        raise DatasetValidationError(
            f"{repo}: DatasetConfig selects no state (state_key=null) and no camera: set state_key or camera_keys"
        )
    cam_hw = {}
    for cam in cameras:
        shape = tuple(int(s) for s in features[cam]["shape"])
        names = features[cam].get("names") or []
        chw = len(shape) == 3 and names[:1] == ["channels"]
        channels = shape[0] if chw else shape[-1]
        if len(shape) != 3 or channels != 3:
            raise DatasetValidationError(
                f"{repo}: camera '{cam}' has shape {shape}; an RGB camera (h, w, 3) is needed: drop it from "
                f"DatasetConfig.camera_keys"
            )
        cam_hw[cam] = shape[1:] if chw else shape[:2]

    rule = cfg.label_rule
    if (why := rule.missing_column(features, "DatasetConfig.")) is not None:
        raise DatasetValidationError(f"{repo}: {why}")

    # ── episodes ──
    all_eps = list(range(meta.total_episodes))
    episodes = all_eps if cfg.episodes is None else sorted(set(cfg.episodes))
    bad_eps = [e for e in episodes if e not in range(meta.total_episodes)]
    if bad_eps:
        raise DatasetValidationError(
            f"{repo}: DatasetConfig.episodes {bad_eps[:10]} do not exist (the dataset has episodes 0..{meta.total_episodes - 1})"
        )
    if not episodes:
        raise DatasetValidationError(f"{repo}: no episode selected: DatasetConfig.episodes is empty")
    ep_table = meta.episodes.select_columns(["episode_index", "length"])[:]
    lengths_all = dict(zip(ep_table["episode_index"], ep_table["length"], strict=True))
    short = [e for e in episodes if lengths_all[e] < 2]
    if short:
        raise DatasetValidationError(
            f"{repo}: episodes {short[:10]} have fewer than 2 frames; drop them with DatasetConfig.episodes "
            f"(e.g. episodes: {[e for e in episodes if e not in short][:5]}...)"
        )
    if cfg.success_from == "episodes":
        missing = sorted(set(cfg.success_episodes) - set(episodes))
        if missing:
            raise DatasetValidationError(
                f"{repo}: DatasetConfig.success_episodes {missing[:10]} are not among the loaded episodes: fix them"
            )

    # cache estimate before touching pixels
    hw = cfg.image_hw
    image_shapes = {cam: (3, *(hw if hw is not None else cam_hw[cam])) for cam in cameras}
    num_frames = int(sum(lengths_all[e] for e in episodes))
    need = estimate_cache_bytes(num_frames, image_shapes)
    if need:
        avail = available_memory_bytes()
        limit = cfg.max_cache_gb * 2**30
        detail = " + ".join(f"{num_frames} x {s[0]}x{s[1]}x{s[2]} ({k})" for k, s in image_shapes.items())
        if need > limit or (avail is not None and need > 0.9 * avail):
            raise DatasetValidationError(
                f"{repo}: the uint8 frame cache needs {need / 2**30:.2f} GiB ({detail}) > "
                f"{'DatasetConfig.max_cache_gb=' + str(cfg.max_cache_gb) if need > limit else f'available memory {avail / 2**30:.2f} GiB'}"
                f": set a smaller image_size, fewer camera_keys or fewer episodes"
            )
        logger.info("frame cache: %.2f GiB (%s)", need / 2**30, detail)

    # ── read the parquet data through LeRobot ──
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

    actions = _column(table, cfg.action_key, n).astype(np.float32, copy=False)
    if actions.shape != (n, action_dim):
        raise DatasetValidationError(
            f"{repo}: '{cfg.action_key}' holds shape {actions.shape[1:]} but info.json declares ({action_dim},): the dataset is inconsistent"
        )
    _check_finite(repo, cfg.action_key, actions, frame_ep)
    meta_stats = dict(meta.stats or {})
    if cfg.rescale_actions is not None:  # into the env's units: the actions and the stats that normalise them
        actions, meta_stats[cfg.action_key] = rescale_actions(
            actions, meta_stats.get(cfg.action_key), cfg.rescale_actions
        )
    states = None
    if cfg.state_key is not None:
        states = _column(table, cfg.state_key, n).astype(np.float32, copy=False)
        if states.shape != (n, state_dim):
            raise DatasetValidationError(
                f"{repo}: '{cfg.state_key}' holds shape {states.shape[1:]} but info.json declares ({state_dim},): the dataset is inconsistent"
            )
        _check_finite(repo, cfg.state_key, states, frame_ep)

    # ── success and reward labelling: the rule of cqnas_lerobot/data/labels.py ──
    starts = ep_first.astype(np.int64)
    ends = starts + ep_counts
    column_max = {
        key: np.maximum.reduceat(_column(table, key, n).reshape(n, -1).max(1).astype(np.float32), starts)
        for key in rule.columns_read(features)
    }
    success = labels.episode_success(rule, features, ep_ids, column_max)
    if rule.require_demos and not success.any():
        raise DatasetValidationError(f"{repo}: {labels.no_demo_message(rule, features, 'DatasetConfig.')}")
    is_last = np.zeros(n, bool)
    is_last[ends - 1] = True
    rewards, dones = labels.sparse_labels(np.repeat(success, ep_counts), is_last)
    if rule.reward_from == "column":
        rewards = _column(table, cfg.reward_key, n).reshape(n).astype(np.float32)
        _check_finite(repo, cfg.reward_key, rewards, frame_ep)

    # ── pixels: decode each camera once into the uint8 cache ──
    images: dict[str, np.ndarray] = {}
    if cameras:
        timestamps = np.asarray(table.column("timestamp"), dtype=np.float64)
        ep_meta = meta.episodes
        for cam in cameras:
            out = np.empty((n, *image_shapes[cam]), np.uint8)
            if cam in meta.video_keys:
                from_ts = dict(
                    zip(ep_meta["episode_index"], ep_meta[f"videos/{cam}/from_timestamp"], strict=True)
                )
                by_file: dict[Path, list[int]] = {}
                for i, e in enumerate(ep_ids.tolist()):
                    by_file.setdefault(meta.root / meta.get_video_file_path(e, cam), []).append(i)
                for path, ep_pos in by_file.items():
                    rows = np.concatenate([np.arange(starts[i], ends[i]) for i in ep_pos])
                    shift = np.concatenate([np.full(ep_counts[i], from_ts[int(ep_ids[i])]) for i in ep_pos])
                    decode_video_into(out, path, timestamps[rows] + shift, rows, tolerance_s, hw)
            else:  # PNG images stored in the parquet files
                import io

                from PIL import Image

                col = table.column(cam).combine_chunks()
                for i, item in enumerate(col.to_pylist()):
                    img = (
                        Image.open(io.BytesIO(item["bytes"]))
                        if item.get("bytes")
                        else Image.open(item["path"])
                    )
                    out[i] = resize_frame(np.asarray(img.convert("RGB")), hw).transpose(2, 0, 1)
            images[cam] = out

    tasks = list(meta.tasks.index) if meta.tasks is not None else []
    return OfflineData(
        repo_id=repo,
        fps=meta.fps,
        actions=actions,
        rewards=rewards,
        dones=dones,
        episode_index=ep_ids.astype(np.int64),
        episode_lengths=ep_counts.astype(np.int64),
        episode_success=success,
        states=states,
        images=images,
        state_key=cfg.state_key,
        action_key=cfg.action_key,
        meta_stats=meta_stats,
        action_margin=cfg.action_margin,
        tasks=tasks,
    )


def policy_stats(data: OfflineData, action_margin: float | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Normalisation stats for the policy processor, keyed like the batch (observation.state, action,
    camera keys): the dataset's meta.stats, with the action min/max widened by `action_margin` x range on
    each side. Stats missing from meta.stats are computed from the loaded arrays."""
    margin = data.action_margin if action_margin is None else action_margin
    stats: dict[str, dict[str, np.ndarray]] = {}

    def vector_stats(key_in_meta: str | None, arr: np.ndarray) -> dict[str, np.ndarray]:
        s = data.meta_stats.get(key_in_meta) if key_in_meta else None
        if s and all(k in s for k in ("mean", "std", "min", "max")):
            return {k: np.asarray(v, dtype=np.float32).copy() for k, v in s.items()}
        return {
            "mean": arr.mean(0).astype(np.float32),
            "std": arr.std(0).astype(np.float32),
            "min": arr.min(0).astype(np.float32),
            "max": arr.max(0).astype(np.float32),
            "count": np.asarray([len(arr)]),
        }

    a = vector_stats(data.action_key, data.actions)
    span = a["max"] - a["min"]
    a["min"] = (a["min"] - margin * span).astype(np.float32)
    a["max"] = (a["max"] + margin * span).astype(np.float32)
    stats[ACTION] = a
    if data.states is not None:
        stats[OBS_STATE] = vector_stats(data.state_key, data.states)
    for cam in data.images:
        if cam in data.meta_stats:
            stats[cam] = {k: np.asarray(v, dtype=np.float32).copy() for k, v in data.meta_stats[cam].items()}
    return stats


def build_buffer(cfg: DatasetConfig, frame_stack: int, action_sequence: int, horizon: int):
    """Load `cfg`'s dataset and return (EpisodeBuffer, policy stats, OfflineData)."""
    data = load_dataset(cfg)
    return data.to_buffer(frame_stack, action_sequence, horizon), policy_stats(data), data
