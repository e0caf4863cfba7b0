"""Which LeRobot dataset to train on and how to read it: one draccus dataclass.

A user's own LeRobot v3 dataset (other camera names, another state size, no reward columns) is described
here and needs no code change: see datasets_cfg/template_own_dataset.yaml.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import draccus

from cqnas_lerobot.batch_layout import ACTION, OBS_STATE, REWARD, SUCCESS
from cqnas_lerobot.data.labels import LabelRule


class DatasetValidationError(ValueError):
    """A dataset does not fit the DatasetConfig; the message names the field and the fix."""


@dataclass
class DatasetConfig:
    """Where a LeRobot v3 dataset lives and which of its features the critic reads.

    Args:
        repo_id: Hub id or local name (``user/name``). With `root` unset, LeRobot looks under
            ``$HF_LEROBOT_HOME/<repo_id>`` and downloads from the hub if it is missing (needs network).
        root: Local dataset folder (the one holding ``meta/info.json``). Most likely set by a user.
        camera_keys: Image features to use, full names (``observation.images.wrist``) or the bare camera
            name (``wrist``). None: every camera of the dataset; []: state only. Most likely changed.
        state_key: The proprioceptive state feature; None for pixels only.
        action_key: The action feature.
        reward_key / success_key: Columns read when `reward_from` / `success_from` ask for them.
        fps: If set, must equal the dataset's fps (guards against training on the wrong data).
        episodes: Load only these episode indices (None: all).
        success_from: Which episodes are successful (the demo flag; the sparse reward lands on their last
            frame). "auto": `success_key` if the dataset has it, else `reward_key` (any reward >
            `success_threshold`), else "all". "column": any True in `success_key`. "reward": any reward >
            `success_threshold`. "all": every episode (typical for teleoperated demos without labels).
            "episodes": exactly `success_episodes`. The rule is cqnas_lerobot/data/labels.py; under
            lerobot-train the policy applies the same one (`--policy.success_from` etc., same names).
        success_episodes: Episode indices for success_from="episodes".
        success_threshold: Reward above which an episode counts as successful for success_from="reward".
        reward_from: "success": sparse reward 1 on the last frame of successful episodes, 0 elsewhere
            (CQN-AS's labelling). "column": use `reward_key` as stored. Either way the last frame of a
            successful episode is terminal.
        require_demos: Raise if no episode is successful (the demo sampler would be empty).
        action_margin: Fraction of the demo action range added on each side of [min, max] before the
            policy scales actions to [-1, 1] (RLBench used 0.2).
        rescale_actions: [low, high]: map every action dimension linearly from the dataset's [min, max]
            (meta/stats.json) onto this range at load, for a dataset recorded in other units than the env's
            action box (cqnas-train refuses actions outside the box and names this fix). None: as stored.
        image_size: Resize frames to this size at load (int or [h, w]); None keeps the stored size.
        max_cache_gb: Refuse to decode more than this into the in-memory uint8 frame cache.
        video_backend: Passed to LeRobotDataset (None: LeRobot's default).
    """

    repo_id: str = "local/cqnas_dataset"
    root: str | None = None
    camera_keys: list[str] | None = None
    state_key: str | None = OBS_STATE
    action_key: str = ACTION
    reward_key: str = REWARD
    success_key: str = SUCCESS
    fps: int | None = None
    episodes: list[int] | None = None
    success_from: str = "auto"
    success_episodes: list[int] = field(default_factory=list)
    success_threshold: float = 0.0
    reward_from: str = "success"
    require_demos: bool = True
    action_margin: float = 0.0
    rescale_actions: list[float] | None = None
    image_size: list[int] | int | None = None
    max_cache_gb: float = 8.0
    video_backend: str | None = None

    def __post_init__(self):
        self.label_rule.check("DatasetConfig.")
        if self.action_margin < 0:
            raise ValueError(f"DatasetConfig.action_margin={self.action_margin} must be >= 0 (e.g. 0.2)")
        if self.max_cache_gb <= 0:
            raise ValueError(f"DatasetConfig.max_cache_gb={self.max_cache_gb} must be > 0")
        if self.fps is not None and self.fps < 1:
            raise ValueError(f"DatasetConfig.fps={self.fps} must be >= 1 (or null: the dataset's own)")
        if self.image_hw is not None and min(self.image_hw) < 1:
            raise ValueError(f"DatasetConfig.image_size={self.image_size} must be >= 1 (or null: as stored)")
        if (r := self.rescale_actions) is not None and (
            len(r) != 2 or not all(math.isfinite(v) for v in r) or r[0] >= r[1]
        ):
            raise ValueError(
                f"DatasetConfig.rescale_actions={r}: give [low, high] with low < high (e.g. [-1,1], the "
                f"env's action box)"
            )

    @property
    def label_rule(self) -> LabelRule:
        return LabelRule.of(self)

    @property
    def image_hw(self) -> tuple[int, int] | None:
        if self.image_size is None:
            return None
        if isinstance(self.image_size, int):
            return (self.image_size, self.image_size)
        if len(self.image_size) != 2:
            raise ValueError(f"DatasetConfig.image_size={self.image_size}: give one int or [height, width]")
        return (int(self.image_size[0]), int(self.image_size[1]))

    @classmethod
    def from_file(cls, path: str | Path, **overrides) -> DatasetConfig:
        """Load from a .yaml/.json file; a file with a top-level `dataset:` section (a generator preset)
        is read from that section. Keyword overrides win over the file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"dataset config file {path} does not exist")
        text = path.read_text()
        if path.suffix == ".json":
            raw = json.loads(text)
        else:
            import yaml

            raw = yaml.safe_load(text) or {}
        if isinstance(raw.get("dataset"), dict):
            raw = raw["dataset"]
        known = {f.name for f in fields(cls)}
        unknown = set(raw) - known
        if unknown:
            raise ValueError(
                f"{path}: unknown DatasetConfig field(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        raw.update(overrides)
        return draccus.decode(cls, raw)
