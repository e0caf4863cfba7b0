"""Success and reward labels of demonstrations: the one rule that cqnas-train and lerobot-train both apply.

Datasets recorded by people usually have no reward or success column. CQN-AS needs, per episode, whether
it is a successful demonstration (the demo flag of the margin / dominance losses and of the demo sampler)
and, per frame, a reward r_t and a terminal flag. The rule is set by the same fields on `DatasetConfig`
(cqnas-train: `--dataset.success_from=...`) and on `CQNASConfig` (lerobot-train: `--policy.success_from=...`):

    success_from    which episodes are successful
        "auto"      `success_key` if the dataset has that column, else `reward_key` if it has that one
                    (as "reward"), else "all"
        "column"    any value of `success_key` > 0 (any True)
        "reward"    any value of `reward_key` > `success_threshold`
        "all"       every episode (teleoperated demonstrations without labels)
        "episodes"  exactly the episode indices `success_episodes`
    reward_from     "success": reward 1 at the last frame of a successful episode, 0 elsewhere (CQN-AS's
                    sparse reward); "column": `reward_key` as stored
    terminal flag   the last frame of a successful episode (whatever reward_from says)

Each trainer finds the per-episode column maxima its own way (cqnas-train's loader from the frames it
loads, the policy under lerobot-train from LeRobot's per-episode stats in meta/episodes); the functions
here turn them into the labels, so both trainers label every frame the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cqnas_lerobot.batch_layout import REWARD, SUCCESS

SUCCESS_FROM = ("auto", "column", "reward", "all", "episodes")
REWARD_FROM = ("success", "column")


@dataclass(frozen=True)
class LabelRule:
    """The labelling fields of DatasetConfig / CQNASConfig (see the module docstring)."""

    success_from: str = "auto"
    success_episodes: tuple[int, ...] = ()
    success_threshold: float = 0.0
    reward_from: str = "success"
    success_key: str = SUCCESS
    reward_key: str = REWARD
    require_demos: bool = True

    @classmethod
    def of(cls, cfg: Any) -> LabelRule:
        """The rule held by a config with these fields (DatasetConfig or CQNASConfig)."""
        return cls(
            success_from=cfg.success_from,
            success_episodes=tuple(int(e) for e in cfg.success_episodes),
            success_threshold=float(cfg.success_threshold),
            reward_from=cfg.reward_from,
            success_key=cfg.success_key,
            reward_key=cfg.reward_key,
            require_demos=bool(cfg.require_demos),
        )

    def check(self, prefix: str) -> None:
        """One-line ValueError for a bad value; `prefix` names the fields (e.g. 'DatasetConfig.')."""
        if self.success_from not in SUCCESS_FROM:
            raise ValueError(f"{prefix}success_from='{self.success_from}': use one of {SUCCESS_FROM}")
        if self.success_from == "episodes" and not self.success_episodes:
            raise ValueError(
                f"{prefix}success_episodes is empty: give the successful episode indices with "
                f"success_from='episodes'"
            )
        if self.reward_from not in REWARD_FROM:
            raise ValueError(f"{prefix}reward_from='{self.reward_from}': use one of {REWARD_FROM}")

    def applied_success_from(self, features) -> str:
        """success_from with "auto" resolved against the dataset's features."""
        if self.success_from != "auto":
            return self.success_from
        return (
            "column" if self.success_key in features else "reward" if self.reward_key in features else "all"
        )

    def missing_column(self, features, prefix: str) -> str | None:
        """Why the dataset cannot be labelled by this rule (a column it asks for is missing), or None."""
        if self.success_from == "column" and self.success_key not in features:
            return (
                f"{prefix}success_from='column' but the dataset has no '{self.success_key}' column: use "
                f"success_from='all' or 'episodes' (or set success_key)"
            )
        if self.reward_from == "column" and self.reward_key not in features:
            return (
                f"{prefix}reward_from='column' but the dataset has no '{self.reward_key}' column: use "
                f"reward_from='success' (sparse success reward)"
            )
        if self.success_from == "reward" and self.reward_key not in features:
            return (
                f"{prefix}success_from='reward' but the dataset has no '{self.reward_key}' column: use "
                f"success_from='all' or 'episodes'"
            )
        return None

    def columns_read(self, features) -> list[str]:
        """The dataset columns whose per-episode maxima episode_success() needs."""
        applied = self.applied_success_from(features)
        return {"column": [self.success_key], "reward": [self.reward_key]}.get(applied, [])


def episode_success(
    rule: LabelRule,
    features,
    episode_index: np.ndarray,
    column_max: dict[str, np.ndarray],
) -> np.ndarray:
    """[E] bool: which of the episodes `episode_index` are successful demonstrations.

    column_max: per-episode maximum [E] of each column in `rule.columns_read(features)`.
    """
    applied = rule.applied_success_from(features)
    episode_index = np.asarray(episode_index, dtype=np.int64)
    if applied == "column":
        return np.asarray(column_max[rule.success_key], dtype=np.float64) > 0
    if applied == "reward":
        return np.asarray(column_max[rule.reward_key], dtype=np.float64) > rule.success_threshold
    if applied == "all":
        return np.ones(len(episode_index), bool)
    return np.isin(episode_index, np.asarray(rule.success_episodes, dtype=np.int64))


def no_demo_message(rule: LabelRule, features, prefix: str) -> str:
    return (
        f"no successful episode (success_from='{rule.applied_success_from(features)}') but demos are required: "
        f"use {prefix}success_from='all' or 'episodes', or {prefix}require_demos=false"
    )


def sparse_labels(success_of_frame, is_last_frame):
    """(reward, terminal) of frames, numpy arrays or torch tensors of one shape: a frame is terminal when
    it is the last frame of a successful episode, and its reward (reward_from="success") is 1 there."""
    done = success_of_frame & is_last_frame
    reward = done.astype(np.float32) if isinstance(done, np.ndarray) else done.float()
    return reward, done
