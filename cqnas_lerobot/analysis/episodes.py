"""Datasets for analysis: name -> DatasetConfig from a short spec, loading through the project's loader,
and a per-episode table (length, success, return, jitter, noise estimate).

    datasets = load_datasets("clean=outputs/nb/datasets/clean,noisy=lerobot/some_repo")
    table = episode_table(datasets["noisy"])  # == through dataset_configs(...) and loader.load_dataset
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from cqnas_lerobot.analysis.signals import action_jerk, high_frequency_energy, noise_std
from cqnas_lerobot.batch_layout import OBS_STATE
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import OfflineData, load_dataset

TABLE_COLUMNS = [
    "episode",
    "length",
    "success",
    "return",
    "discounted_return",
    "jerk",
    "hf_energy",
    "noise_std",
]
METRICS = ["length", "success", "return", "jerk", "hf_energy", "noise_std"]


def dataset_config(source: str, name: str | None = None) -> DatasetConfig:
    """A DatasetConfig for analysis from a local folder (holding meta/info.json), a .yaml/.json dataset
    config or generator preset, or a hub repo id (read from $HF_LEROBOT_HOME or downloaded).

    Every camera is loaded, success comes from the dataset ("auto") and an all-failure dataset is allowed;
    for a local folder without observation.state the state is not read."""
    path = Path(source).expanduser()
    relaxed = dict(require_demos=False)
    if path.suffix in (".yaml", ".yml", ".json") and path.is_file():
        return DatasetConfig.from_file(path, **relaxed)
    info = path / "meta" / "info.json"
    if info.is_file():
        features = json.loads(info.read_text()).get("features", {})
        return DatasetConfig(
            repo_id=f"local/{name or path.name}",
            root=str(path),
            camera_keys=None,
            state_key=OBS_STATE if OBS_STATE in features else None,
            **relaxed,
        )
    if path.exists():
        raise FileNotFoundError(f"{path} is not a LeRobot v3 dataset folder (no meta/info.json inside)")
    return DatasetConfig(repo_id=source, root=None, camera_keys=None, **relaxed)


def dataset_configs(spec: str) -> dict[str, DatasetConfig]:
    """Parse 'name=source,name=source' (or bare sources, named after their last path part)."""
    out: dict[str, DatasetConfig] = {}
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        name, _, source = item.rpartition("=") if "=" in item else ("", "", item)
        name = name or Path(source).name or source
        if name in out:
            raise ValueError(f"dataset name '{name}' appears twice in '{spec}': name them as name=source")
        out[name] = dataset_config(source, name)
    if not out:
        raise ValueError(f"no dataset in '{spec}': give 'name=path_or_repo_id,...'")
    return out


def load_datasets(spec: str) -> dict[str, OfflineData]:
    """name -> OfflineData for 'name=source,...', each loaded with the project's loader."""
    return {name: load_dataset(cfg) for name, cfg in dataset_configs(spec).items()}


def episode_slices(data: OfflineData) -> list[slice]:
    """Frame range of each loaded episode in the flat arrays."""
    return [slice(int(s), int(s + n)) for s, n in zip(data.episode_starts, data.episode_lengths)]


def episode_table(
    data: OfflineData, motion_dims: int = 3, gamma: float = 0.99, hf_cutoff: float = 0.25
) -> pd.DataFrame:
    """One row per episode: length, success (the demo flag), return and discounted return of the labelled
    rewards (what the critic is trained on), action jerk, high-frequency energy and the noise estimate."""
    rows = []
    for ep, sl, success in zip(data.episode_index, episode_slices(data), data.episode_success):
        actions, rewards = data.actions[sl], data.rewards[sl].astype(np.float64)
        rows.append(
            {
                "episode": int(ep),
                "length": sl.stop - sl.start,
                "success": bool(success),
                "return": float(rewards.sum()),
                "discounted_return": float((rewards * gamma ** np.arange(len(rewards))).sum()),
                "jerk": action_jerk(actions, motion_dims),
                "hf_energy": high_frequency_energy(actions, hf_cutoff, motion_dims),
                "noise_std": noise_std(actions, motion_dims),
            }
        )
    return pd.DataFrame(rows, columns=TABLE_COLUMNS)


def preset_summary(tables: dict[str, pd.DataFrame], metrics: list[str] = METRICS) -> pd.DataFrame:
    """Per dataset: episode count and mean / std of each metric (success: the success rate)."""
    rows = []
    for name, t in tables.items():
        row: dict = {"dataset": name, "episodes": len(t)}
        for m in metrics:
            values = t[m].astype(float)
            row[f"{m}_mean"] = values.mean()
            row[f"{m}_std"] = values.std(ddof=0)
        rows.append(row)
    return pd.DataFrame(rows).set_index("dataset")
