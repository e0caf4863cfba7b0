"""Reward, terminal and demo labels of lerobot-train batches, from the dataset metadata LeRobot gives the policy.

lerobot-train builds batches with LeRobotDataset: they carry `index` (the frame's position in the dataset)
and `episode_index`, and `next.reward` only when the dataset has that column (LeRobot's converter fills in
0.0 otherwise). `DatasetLabeller` holds, per episode, where it ends (`dataset_to_index`) and whether it is
successful (the rule of cqnas_lerobot/data/labels.py applied to LeRobot's per-episode stats), and labels
each sample's window t .. t+H-1 exactly as cqnas-train's loader + sampler do:

    next.reward          [N, H]  reward_from="success": 1 on the last frame of a successful episode
                                 (frames past the end repeat the last one, masked by next.reward_is_pad)
    next.reward_is_pad   [N, H]  LeRobot's mask when the dataset has next.reward, else t+i past the end
    terminal             [N]     the sample's episode ended by termination: the last frame of a
                                 successful episode is terminal (labels.py), as cqnas-train's sampler gives it
    demo                 [N]     the sample's episode is successful
    mc_return            [N]     with `return_gamma` (Cal-QL): gamma^(frames to the episode's last) on a successful
                                 episode, 0 elsewhere (the sparse reward's discounted return from t)

At construction it also refuses a dataset with NaN/inf in the action, the state or the reward it trains on
(LeRobot's per-episode stats name the episodes), before lerobot-train takes its first step.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.action_range import warn_without_env
from cqnas_lerobot.data import labels
from cqnas_lerobot.data.finite_scan import nonfinite_episodes

log = logging.getLogger(__name__)

EPISODE_STATS = ("min", "max", "mean")
TERMINAL = "terminal"  # per-sample flag of the batch layout (batch_layout.TERMINAL on main)


def read_episode_stats(dataset_meta, keys: list[str], stat: str) -> dict[str, dict[int, np.ndarray]]:
    """{key: {episode_index: stats/<key>/<stat> as a flat array}} from <root>/meta/episodes/*.parquet
    (LeRobotDatasetMetadata.episodes leaves the stats columns out). Keys without that column are absent."""
    import pyarrow.parquet as pq

    files = sorted((Path(dataset_meta.root) / "meta" / "episodes").glob("*/*.parquet"))
    out: dict[str, dict[int, np.ndarray]] = {}
    for f in files:
        names = set(pq.read_schema(f).names)
        columns = [f"stats/{k}/{stat}" for k in keys if f"stats/{k}/{stat}" in names]
        table = pq.read_table(f, columns=["episode_index", *columns]).to_pydict()
        for key in keys:
            column = table.get(f"stats/{key}/{stat}")
            if column is not None:
                per_episode = out.setdefault(key, {})
                for ep, value in zip(table["episode_index"], column, strict=True):
                    per_episode[int(ep)] = np.asarray(value, dtype=np.float64).reshape(-1)
    return out


def nonfinite_message(repo: str, key: str, episodes: list) -> str:
    more = "..." if len(episodes) > 10 else ""
    return (
        f"{repo}: '{key}' has NaN/inf values in episodes {episodes[:10]}{more}; lerobot-train normalises with "
        f"the dataset's stats, which they spoil, so --dataset.episodes cannot skip them: delete those episodes "
        f"(lerobot-edit-dataset --operation.type=delete_episodes --operation.episode_indices='{episodes[:10]}') "
        f"or clean the dataset"
    )


def check_finite(dataset_meta, keys: list[str]) -> None:
    """One-line ValueError naming the key and the episodes whose per-episode stats hold NaN/inf (without
    per-episode stats: the key, if the dataset's stats do)."""
    repo = getattr(dataset_meta, "repo_id", "dataset")
    # the data itself first: a NaN its stats miss would otherwise surface mid-run, when a batch samples it
    for key, episodes in nonfinite_episodes(dataset_meta.root, keys).items():
        raise ValueError(nonfinite_message(repo, key, episodes))
    per_stat = [read_episode_stats(dataset_meta, keys, stat) for stat in EPISODE_STATS]
    for key in keys:
        episodes = [stats[key] for stats in per_stat if key in stats]
        if episodes:
            bad = sorted({ep for by_ep in episodes for ep, v in by_ep.items() if not np.isfinite(v).all()})
        else:
            stats = (getattr(dataset_meta, "stats", None) or {}).get(key, {})
            finite = all(
                np.isfinite(np.asarray(stats[s], np.float64)).all() for s in EPISODE_STATS if s in stats
            )
            bad = [] if finite else ["unknown"]
        if bad:
            raise ValueError(nonfinite_message(repo, key, bad))


def check_batch_finite(batch: dict[str, Tensor], keys: list[str]) -> None:
    """The same error at a step, for data the construction could not check (no stats): one sync per step."""
    present = [k for k in keys if isinstance(batch.get(k), Tensor)]
    if not present:
        return
    flags = torch.stack(
        [torch.isfinite(batch[k]).reshape(len(batch[k]), -1).all(1) for k in present]
    )  # [keys, N]
    if bool(flags.all()):
        return
    key_i, sample = (~flags).nonzero()[0].tolist()
    episode = batch["episode_index"].view(-1)[sample].item() if "episode_index" in batch else "unknown"
    raise ValueError(nonfinite_message("the dataset", present[key_i], [episode]))


class DatasetLabeller(torch.nn.Module):
    """Labels lerobot-train batches; inactive (an empty table) without dataset metadata, as under
    cqnas-train, whose loader labels the frames itself with the same rule."""

    def __init__(
        self, rule: labels.LabelRule, horizon: int, dataset_meta=None, finite_keys=(), return_gamma=None
    ):
        super().__init__()
        self.rule, self.horizon, self.finite_keys = rule, horizon, list(finite_keys)
        self.return_gamma = return_gamma
        episode_end, episode_success = torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.bool)
        self.reward_column = False
        if dataset_meta is not None and getattr(dataset_meta, "root", None) is not None:
            features = dataset_meta.features
            if (why := rule.missing_column(features, "--policy.")) is not None:
                raise ValueError(f"{dataset_meta.repo_id}: {why}")
            if rule.reward_from == "column" and rule.reward_key != bl.REWARD:
                raise ValueError(
                    f"--policy.reward_key='{rule.reward_key}' with reward_from='column': lerobot-train windows only "
                    f"'{bl.REWARD}'; rename the column to {bl.REWARD} or use --policy.reward_from=success"
                )
            self.reward_column = rule.reward_from == "column"
            if self.reward_column and return_gamma is not None:
                raise ValueError(
                    "--policy.calql_weight > 0 with reward_from='column': lerobot-train windows hold H rewards, not "
                    "the episode's return; use --policy.reward_from=success or train with cqnas-train"
                )
            checked = [k for k in self.finite_keys if k in features]
            check_finite(dataset_meta, checked + ([rule.reward_key] if self.reward_column else []))
            warn_without_env((dataset_meta.stats or {}).get(bl.ACTION), dataset_meta.repo_id)  # no env here
            episodes = dataset_meta.episodes.select_columns(["episode_index", "dataset_to_index"])[:]
            ep_ids = np.asarray(episodes["episode_index"], dtype=np.int64)
            maxima = read_episode_stats(dataset_meta, rule.columns_read(features), "max")
            column_max = {}
            for key in rule.columns_read(features):
                if len(maxima.get(key, {})) != len(ep_ids):
                    raise ValueError(
                        f"{dataset_meta.repo_id}: the per-episode stats of '{key}' (meta/episodes) are missing; "
                        f"success_from='{rule.applied_success_from(features)}' needs them: recompute the dataset's "
                        f"stats or use --policy.success_from=all / episodes"
                    )
                column_max[key] = np.array([maxima[key][int(e)].max() for e in ep_ids])
            success = labels.episode_success(rule, features, ep_ids, column_max)
            if rule.require_demos and not success.any():
                raise ValueError(
                    f"{dataset_meta.repo_id}: {labels.no_demo_message(rule, features, '--policy.')}"
                )
            size = int(ep_ids.max()) + 1
            episode_end = torch.full((size,), -1, dtype=torch.long)
            episode_end[torch.from_numpy(ep_ids)] = torch.as_tensor(
                np.asarray(episodes["dataset_to_index"], dtype=np.int64)
            )
            episode_success = torch.zeros(size, dtype=torch.bool)
            episode_success[torch.from_numpy(ep_ids)] = torch.from_numpy(success)
            log.info(
                "reward labels: %d of %d episodes successful (success_from=%s, reward_from=%s)",
                int(success.sum()), len(success), rule.applied_success_from(features), rule.reward_from,
            )  # fmt: skip
        self.register_buffer("episode_end", episode_end, persistent=False)  # one past the last frame's index
        self.register_buffer("episode_success", episode_success, persistent=False)

    @property
    def active(self) -> bool:
        return self.episode_end.numel() > 0

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        if not self.active or "index" not in batch:
            if not isinstance(batch.get(bl.REWARD), Tensor):
                raise ValueError(
                    f"the batch has no '{bl.REWARD}' window and the policy no dataset metadata to label it: build "
                    f"the policy with dataset_meta= (as lerobot-train does) or give batches rewards (cqnas-train)"
                )
            return batch
        check_batch_finite(batch, self.finite_keys)
        device = self.episode_end.device
        ep = batch["episode_index"].to(device).long().view(-1)
        index = batch["index"].to(device).long().view(-1)
        last = (self.episode_end[ep] - 1)[:, None]  # [N, 1] dataset index of the episode's last frame
        q = index[:, None] + torch.arange(self.horizon, device=device)  # frames t .. t+H-1
        success = self.episode_success[ep][:, None].expand_as(q)
        reward, _ = labels.sparse_labels(success, q.clamp(max=last) == last)  # LeRobot's edge padding
        # the episode ends with its last frame: terminal when the episode is successful (same rule)
        _, terminal = labels.sparse_labels(success[:, 0], torch.ones_like(success[:, 0]))
        out = dict(batch)
        if not self.reward_column:
            out[bl.REWARD] = reward
        if not isinstance(batch.get(bl.REWARD + bl.PAD_SUFFIX), Tensor):
            out[bl.REWARD + bl.PAD_SUFFIX] = q > last  # LeRobot gives it only with a next.reward column
        out[TERMINAL], out[bl.DEMO] = terminal, self.episode_success[ep]
        if self.return_gamma is not None:
            to_end = (last[:, 0] - index).float()
            out[bl.MC_RETURN] = self.episode_success[ep].float() * self.return_gamma**to_end
        return out
