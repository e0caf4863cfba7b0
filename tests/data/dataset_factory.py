"""Small LeRobot v3 datasets written with LeRobot's own writer, for the data-layer tests."""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402


def write_dataset(
    root: Path,
    lengths: list[int],
    *,
    state_dim: int | None = 7,
    state_dtype: str = "float32",
    state_shape: tuple[int, ...] | None = None,
    action_dim: int = 4,
    action_dtype: str = "float32",
    camera: str | None = "wrist",
    image_hw: tuple[int, int] = (32, 32),
    use_videos: bool = True,
    rewards: bool = False,
    success_episodes: tuple[int, ...] = (),
    nan_action_at: tuple[int, int] | None = None,
    action_range: tuple[float, float] | None = None,
    fps: int = 10,
    seed: int = 0,
) -> Path:
    """Episodes with the given lengths. State/action values encode (episode, frame) so windows are checkable:
    state[..., 0] = 100 * episode + frame. With rewards=True, writes next.reward/next.done/next.success with
    success on the last frame of `success_episodes`. With `action_range` (low, high), actions are uniform in it
    (e.g. joint targets in [-3, 3]) instead."""
    rng = np.random.default_rng(seed)
    features: dict = {"action": {"dtype": action_dtype, "shape": (action_dim,), "names": None}}
    if state_dim is not None:
        shape = state_shape or (state_dim,)
        features["observation.state"] = {"dtype": state_dtype, "shape": shape, "names": None}
    if camera is not None:
        features[f"observation.images.{camera}"] = {
            "dtype": "video" if use_videos else "image",
            "shape": (*image_hw, 3),
            "names": ["height", "width", "channels"],
        }
    if rewards:
        features["next.reward"] = {"dtype": "float32", "shape": (1,), "names": None}
        features["next.done"] = {"dtype": "bool", "shape": (1,), "names": None}
        features["next.success"] = {"dtype": "bool", "shape": (1,), "names": None}
    ds = LeRobotDataset.create("test/ds", fps=fps, features=features, root=root, use_videos=use_videos)
    for ep, length in enumerate(lengths):
        for i in range(length):
            frame: dict = {"task": "open the thing"}
            act = np.full(action_dim, 100 * ep + i, dtype=np.float64) + rng.normal(size=action_dim) * 0.01
            if action_range is not None:
                act = rng.uniform(*action_range, size=action_dim)
            if nan_action_at == (ep, i):
                act[0] = np.nan
            frame["action"] = act.astype(action_dtype)
            if state_dim is not None:
                st = np.zeros(state_shape or (state_dim,), dtype=np.float64)
                st.reshape(-1)[0] = 100 * ep + i
                st.reshape(-1)[1:] = rng.normal(size=st.size - 1)
                frame["observation.state"] = st.astype(state_dtype)
            if camera is not None:
                img = rng.integers(0, 255, (*image_hw, 3), dtype=np.uint8)
                img[: image_hw[0] // 2] = (40 * i) % 256  # large flat area: survives lossy video well
                frame[f"observation.images.{camera}"] = img
            if rewards:
                last_success = ep in success_episodes and i == length - 1
                frame["next.reward"] = np.array([float(last_success)], np.float32)
                frame["next.done"] = np.array([i == length - 1])
                frame["next.success"] = np.array([last_success])
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


def scaled_copy(src: Path, dst: Path, factor: float, key: str = "action") -> Path:
    """A copy of the dataset at `src` whose `key` column, and every stat of it (meta/stats.json and the
    per-episode stats in meta/episodes), is multiplied by `factor` > 0: the same robot in other units."""
    import json
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    shutil.copytree(src, dst)

    def scaled(column: pa.ChunkedArray) -> pa.Array:
        col = column.combine_chunks()
        values = np.asarray(col.flatten()) * factor if pa.types.is_fixed_size_list(col.type) else None
        if values is None:
            values = np.asarray(col.to_pylist(), dtype=np.float64) * factor
            return pa.array(values.tolist(), type=col.type)
        return pa.FixedSizeListArray.from_arrays(
            pa.array(values, type=col.type.value_type), col.type.list_size
        )

    for path in sorted((dst / "data").glob("*/*.parquet")):
        table = pq.read_table(path)
        table = table.set_column(table.schema.get_field_index(key), key, scaled(table.column(key)))
        pq.write_table(table, path)
    for path in sorted((dst / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path)
        for name in table.column_names:
            if name.startswith(f"stats/{key}/") and not name.endswith("/count"):
                table = table.set_column(table.schema.get_field_index(name), name, scaled(table.column(name)))
        pq.write_table(table, path)
    stats_path = dst / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text())
    stats[key] = {k: v if k == "count" else (np.asarray(v) * factor).tolist() for k, v in stats[key].items()}
    stats_path.write_text(json.dumps(stats, indent=4))
    return dst
