"""Load a LeRobot v3 dataset into flat in-memory arrays, validate it, label rewards, expose its stats.

    cfg = DatasetConfig.from_file("datasets_cfg/metaworld_noisy.yaml", root="outputs/datasets/x")
    data = load_dataset(cfg)                       # validated; video decoded once into a uint8 cache
    buffer = data.to_buffer(frame_stack=4, action_sequence=16, horizon=16)
    stats = policy_stats(data)                     # meta.stats with the action margin: for the processor

The sampler returns RAW values; the policy's processor normalises with `policy_stats`.

`load_dataset` checks all it can from the metadata first (schema, episodes, the frame cache's size), so a bad
config is refused in seconds; then it reads the frames (dataset_frames.py), labels them and decodes the
cameras.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cqnas_lerobot.batch_layout import ACTION, OBS_IMAGE, OBS_IMAGES_PREFIX, OBS_STATE
from cqnas_lerobot.data import labels
from cqnas_lerobot.data.dataset_config import DatasetConfig, DatasetValidationError
from cqnas_lerobot.data.dataset_frames import Frames, check_finite, column, decode_cameras, read_frames
from cqnas_lerobot.data.partial import UNFINISHED_FIX, read_progress, unfinished_note
from cqnas_lerobot.data.sampler import EpisodeBuffer
from cqnas_lerobot.data.video_frames import available_memory_bytes, estimate_cache_bytes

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


def load_dataset(cfg: DatasetConfig, tolerance_s: float = 1e-4) -> OfflineData:
    """Open `cfg`'s dataset with LeRobot, validate it against `cfg`, decode its cameras into memory. Every
    check that needs only the metadata runs before any data is read, and the cache size before any pixel."""
    meta = open_metadata(cfg)
    schema = check_schema(cfg, meta)
    episodes, num_frames = select_episodes(cfg, meta)
    image_shapes = check_frame_cache(cfg, schema, num_frames)
    frames = read_frames(
        cfg, meta, episodes, num_frames, schema.action_dim, schema.state_dim, schema.cameras, tolerance_s
    )
    success, rewards, dones = label_episodes(cfg, meta.features, frames)
    images = decode_cameras(meta, frames, image_shapes, tolerance_s, cfg.image_hw)
    return OfflineData(
        repo_id=cfg.repo_id,
        fps=meta.fps,
        actions=frames.actions,
        rewards=rewards,
        dones=dones,
        episode_index=frames.episode_ids.astype(np.int64),
        episode_lengths=frames.lengths.astype(np.int64),
        episode_success=success,
        states=frames.states,
        images=images,
        state_key=cfg.state_key,
        action_key=cfg.action_key,
        meta_stats=frames.meta_stats,
        action_margin=cfg.action_margin,
        tasks=list(meta.tasks.index) if meta.tasks is not None else [],
    )


def open_metadata(cfg: DatasetConfig):
    """LeRobot's metadata of `cfg`'s dataset; one it cannot open is refused with the reason and the fix."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    try:
        meta = LeRobotDatasetMetadata(cfg.repo_id, root=cfg.root)
    except Exception as e:  # noqa: BLE001 - re-raised with the fix
        raise DatasetValidationError(_not_found_message(cfg, e)) from e
    if cfg.root and (note := unfinished_note(Path(cfg.root))):
        logger.warning("%s", note)
    return meta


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


@dataclass
class Schema:
    """What `cfg` selects from the dataset's features, checked against them."""

    action_dim: int
    state_dim: int | None  # None: pixels only
    cameras: list[str]
    camera_hw: dict[str, tuple[int, int]]  # each camera's stored (h, w)


def check_schema(cfg: DatasetConfig, meta) -> Schema:
    """The action, state, cameras and label columns `cfg` names, checked against the features in
    meta/info.json (no data read)."""
    repo, features = cfg.repo_id, meta.features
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
    cameras = _select_cameras(cfg, meta)
    if state_dim is None and not cameras:
        raise DatasetValidationError(
            f"{repo}: DatasetConfig selects no state (state_key=null) and no camera: set state_key or camera_keys"
        )
    camera_hw = {cam: _rgb_hw(repo, cam, features[cam]) for cam in cameras}
    if (why := cfg.label_rule.missing_column(features, "DatasetConfig.")) is not None:
        raise DatasetValidationError(f"{repo}: {why}")
    return Schema(action_dim, state_dim, cameras, camera_hw)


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


def _select_cameras(cfg: DatasetConfig, meta) -> list[str]:
    """DatasetConfig.camera_keys (each one a camera of the dataset), by default every camera but depth."""
    if cfg.camera_keys is None:
        return [k for k in meta.camera_keys if k not in meta.depth_keys]
    repo, features = cfg.repo_id, meta.features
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
    return cameras


def _rgb_hw(repo: str, cam: str, ft: dict) -> tuple[int, int]:
    """An RGB camera's stored (h, w), whether its feature is (h, w, 3) or (3, h, w) (names say which)."""
    shape = tuple(int(s) for s in ft["shape"])
    names = ft.get("names") or []
    chw = len(shape) == 3 and names[:1] == ["channels"]
    channels = shape[0] if chw else shape[-1]
    if len(shape) != 3 or channels != 3:
        raise DatasetValidationError(
            f"{repo}: camera '{cam}' has shape {shape}; an RGB camera (h, w, 3) is needed: drop it from "
            f"DatasetConfig.camera_keys"
        )
    return shape[1:] if chw else shape[:2]


def select_episodes(cfg: DatasetConfig, meta) -> tuple[list[int], int]:
    """DatasetConfig.episodes (default: all), checked against meta/episodes -> (episodes, their frames)."""
    repo = cfg.repo_id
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
    return episodes, int(sum(lengths_all[e] for e in episodes))


def check_frame_cache(cfg: DatasetConfig, schema: Schema, num_frames: int) -> dict[str, tuple[int, int, int]]:
    """The cached frame shape of each camera (3, h, w), at DatasetConfig.image_size or as stored; a cache
    larger than max_cache_gb or than 90% of the free memory is refused before a pixel is decoded."""
    hw = cfg.image_hw
    image_shapes = {cam: (3, *(hw if hw is not None else schema.camera_hw[cam])) for cam in schema.cameras}
    need = estimate_cache_bytes(num_frames, image_shapes)
    if need:
        avail = available_memory_bytes()
        limit = cfg.max_cache_gb * 2**30
        detail = " + ".join(f"{num_frames} x {s[0]}x{s[1]}x{s[2]} ({k})" for k, s in image_shapes.items())
        if need > limit or (avail is not None and need > 0.9 * avail):
            raise DatasetValidationError(
                f"{cfg.repo_id}: the uint8 frame cache needs {need / 2**30:.2f} GiB ({detail}) > "
                f"{'DatasetConfig.max_cache_gb=' + str(cfg.max_cache_gb) if need > limit else f'available memory {avail / 2**30:.2f} GiB'}"
                f": set a smaller image_size, fewer camera_keys or fewer episodes"
            )
        logger.info("frame cache: %.2f GiB (%s)", need / 2**30, detail)
    return image_shapes


def label_episodes(
    cfg: DatasetConfig, features: dict, frames: Frames
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(success [E], rewards [N], dones [N]) by the rule of cqnas_lerobot/data/labels.py."""
    rule, repo, table, n = cfg.label_rule, cfg.repo_id, frames.table, frames.num_frames
    column_max = {
        key: np.maximum.reduceat(
            column(table, key, n).reshape(n, -1).max(1).astype(np.float32), frames.starts
        )
        for key in rule.columns_read(features)
    }
    success = labels.episode_success(rule, features, frames.episode_ids, column_max)
    if rule.require_demos and not success.any():
        raise DatasetValidationError(f"{repo}: {labels.no_demo_message(rule, features, 'DatasetConfig.')}")
    is_last = np.zeros(n, bool)
    is_last[frames.ends - 1] = True
    rewards, dones = labels.sparse_labels(np.repeat(success, frames.lengths), is_last)
    if rule.reward_from == "column":
        rewards = column(table, cfg.reward_key, n).reshape(n).astype(np.float32)
        check_finite(repo, cfg.reward_key, rewards, frames.frame_episode)
    return success, rewards, dones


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
