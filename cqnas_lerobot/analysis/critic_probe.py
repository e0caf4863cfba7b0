"""What a trained CQN-AS critic thinks of a demonstration: Q of the demonstrated action sequence per
sequence step k at every time t, and where the greedy action disagrees with the demonstrated one.

    policy, pre = load_policy("outputs/train/run/policy")
    probe = probe_episode(policy, pre, data, episode=0)
    probe.q_demo        # [T, K] expected Q of a_t..a_{t+K-1} (finest level, mean over action dims)

Items are the training layout (cqnas_lerobot.batch_layout) gathered from the loaded dataset and passed
through the policy's own saved preprocessor, so the critic sees exactly what it saw in training: state
z-normalised, actions scaled to [-1, 1] with the policy's action stats.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from cqnas_lerobot.batch_layout import ACTION, PAD_SUFFIX
from cqnas_lerobot.data.loader import OfflineData
from cqnas_lerobot.policy import c51, codec


def load_policy(policy_dir: str | Path, device: str = "cpu"):
    """(CQNASPolicy in eval mode, its saved preprocessor) from a policy folder (e.g. <run>/policy)."""
    from lerobot.policies.factory import make_pre_post_processors

    from cqnas_lerobot.policy import CQNASPolicy

    policy_dir = Path(policy_dir)
    if not (policy_dir / "policy_preprocessor.json").is_file():
        raise FileNotFoundError(
            f"{policy_dir} has no policy_preprocessor.json: pass a policy folder (a run's policy/ or "
            f"checkpoints/last/pretrained_model)"
        )
    policy = CQNASPolicy.from_pretrained(policy_dir).to(device).eval()
    policy.config.device = device
    pre, _ = make_pre_post_processors(
        policy.config,
        pretrained_path=str(policy_dir),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    return policy, pre


@dataclass
class CriticProbe:
    """Along one episode of T frames, sequence length K, L levels, D action dims (normalised units).

    q_demo / q_greedy: [T, K] expected Q of the demonstrated / greedy sequence at the finest level, mean
        over dims; NaN where the demonstrated step lies past the episode end.
    q_demo_levels: [T, L, K] the same for the demonstrated sequence at every level.
    demo_action / greedy_action: [T, K, D] in [-1, 1].
    action_gap: [T, K] mean |greedy - demo| over dims.
    coarse_mismatch: [T, K] share of dims whose level-0 bin differs (the greedy action picks another
        coarse interval than the demonstration).
    coarse_tied: [T, K] share of dims whose level-0 bins are all within TIE_TOL in expected Q: there the
        critic has no preference and the greedy rule picks a bin at random.
    decided_mismatch: [T, K] share of dims that differ at level 0 although the critic is not tied there.
    mc_return: [T] discounted return-to-go of the labelled rewards (what a perfect critic would say at k=0
        for the demonstrated actions, for a sparse success reward).
    """

    episode: int
    q_demo: np.ndarray
    q_greedy: np.ndarray
    q_demo_levels: np.ndarray
    demo_action: np.ndarray
    greedy_action: np.ndarray
    action_gap: np.ndarray
    coarse_mismatch: np.ndarray
    coarse_tied: np.ndarray
    decided_mismatch: np.ndarray
    mc_return: np.ndarray
    gamma: float

    @property
    def disagrees(self) -> np.ndarray:
        """[T] bool: the first greedy action a_t picks another coarse bin than the demo in some dim."""
        return self.coarse_mismatch[:, 0] > 0

    @property
    def tied(self) -> np.ndarray:
        """[T] bool: in some dim the critic's level-0 bins for a_t are tied (the greedy bin is random)."""
        return self.coarse_tied[:, 0] > 0

    @property
    def disagrees_decided(self) -> np.ndarray:
        """[T] bool: in some dim the critic prefers another coarse bin for a_t than the demo's (no tie)."""
        return self.decided_mismatch[:, 0] > 0

    def summary(self) -> dict:
        gap = np.where(np.isnan(self.q_demo), np.nan, self.action_gap)  # NaN past the episode end
        return {
            "episode": self.episode,
            "frames": len(self.q_demo),
            "q_demo_k0_mean": float(np.nanmean(self.q_demo[:, 0])),
            "q_greedy_k0_mean": float(np.nanmean(self.q_greedy[:, 0])),
            "mc_return_mean": float(self.mc_return.mean()),
            "disagree_fraction": float(self.disagrees.mean()),
            "tied_fraction": float(self.tied.mean()),
            "decided_disagree_fraction": float(self.disagrees_decided.mean()),
            # per sequence step k, where the demonstration still has a step (k = 0 always has one; later k are
            # what temporal ensembling mixes in)
            **{f"action_gap_k{k}_mean": float(np.nanmean(gap[:, k])) for k in range(gap.shape[1])},
        }


TIE_TOL = 1e-4  # CQNASPolicy.greedy_bins: bins within this expected Q of each other count as tied


def _expected_q(policy, logits: torch.Tensor) -> torch.Tensor:
    return c51.expected_q(logits, policy.support) if policy.config.use_distributional else logits[..., 0]


def _chosen_q(policy, hws: list[torch.Tensor], idx: torch.Tensor) -> torch.Tensor:
    """Expected Q [N, L, K, D] of bins idx [N, L, K, D], each level conditioned on the coarser choices."""
    bins = policy.config.bins
    prev = codec.previous_level_actions(idx.movedim(1, 0), bins).movedim(0, 1)
    q = _expected_q(policy, policy.critic(hws, prev, policy.level_ids).float())  # [N, L, K, D, B]
    return q.gather(-1, idx[..., None]).squeeze(-1)


@torch.no_grad()
def probe_batch(policy, batch: dict[str, torch.Tensor], seed: int = 0) -> dict[str, torch.Tensor]:
    """Critic read-out for a preprocessed batch_layout batch (normalised): per item, q_demo / q_greedy
    [N, L, K, D], demo / greedy actions [N, K, D], the bins [N, L, K, D] of both, and coarse_spread
    [N, K, D]: max - min over the level-0 bins of their expected Q (below TIE_TOL: a tie)."""
    cfg = policy.config
    action = batch[ACTION].float().clamp(-1.0, 1.0)
    demo_idx = codec.encode(action, cfg.levels, cfg.bins).movedim(0, 1)
    img, state = policy.observation_features(batch, slice(0, cfg.frame_stack), augment=False)
    hws = policy.critic.embed(img, state)
    torch.manual_seed(seed)  # ties between bins (an untrained level) are broken at random, as when acting
    greedy_idx = policy.greedy_bins(policy.critic, hws)
    prev0 = hws[0].new_zeros(len(action), 1, *action.shape[1:], dtype=torch.float32)
    q0 = _expected_q(policy, policy.critic(hws, prev0, policy.level_ids[:1]).float())[:, 0]  # [N, K, D, B]
    return {
        "q_demo": _chosen_q(policy, hws, demo_idx),
        "q_greedy": _chosen_q(policy, hws, greedy_idx),
        "demo_action": action,
        "greedy_action": codec.decode(greedy_idx.movedim(1, 0), cfg.bins),
        "demo_idx": demo_idx,
        "greedy_idx": greedy_idx,
        "coarse_spread": q0.amax(-1) - q0.amin(-1),
    }


def probe_episode(
    policy, preprocessor, data: OfflineData, episode: int, batch_size: int = 256, seed: int = 0
) -> CriticProbe:
    """Probe every frame of the dataset episode with index `episode` (the dataset's episode_index)."""
    cfg = policy.config
    pos = np.flatnonzero(data.episode_index == episode)
    if len(pos) == 0:
        raise ValueError(f"episode {episode} is not loaded; loaded: {data.episode_index[:10].tolist()}...")
    start, length = int(data.episode_starts[pos[0]]), int(data.episode_lengths[pos[0]])
    missing = list(policy.state_keys) if data.states is None else []  # the buffer names any state OBS_STATE
    missing += [k for k in policy.image_keys if k not in data.images]
    if missing:
        raise ValueError(
            f"the policy reads {missing} but dataset {data.repo_id} does not provide them: load a dataset "
            f"with those features (DatasetConfig.state_key / camera_keys)"
        )
    buffer = data.to_buffer(cfg.frame_stack, cfg.action_sequence, cfg.horizon)
    keep = {*policy.state_keys, *policy.image_keys, ACTION}
    keep |= {k + PAD_SUFFIX for k in keep}
    parts: dict[str, list[torch.Tensor]] = {}
    for chunk in np.array_split(np.arange(start, start + length), max(1, -(-length // batch_size))):
        raw = {k: v for k, v in buffer.gather(chunk).items() if k in keep}
        batch = preprocessor(raw)
        out = probe_batch(policy, batch, seed)
        out["pad"] = raw[ACTION + PAD_SUFFIX]
        for k, v in out.items():
            parts.setdefault(k, []).append(v.cpu())
    res = {k: torch.cat(v).numpy() for k, v in parts.items()}
    pad = res["pad"].astype(bool)  # [T, K]
    q_demo_levels = res["q_demo"].mean(-1).astype(np.float64)  # [T, L, K]
    q_demo_levels[np.broadcast_to(pad[:, None], q_demo_levels.shape)] = np.nan
    q_greedy = res["q_greedy"][:, -1].mean(-1).astype(np.float64)
    mismatch = res["greedy_idx"][:, 0] != res["demo_idx"][:, 0]  # [T, K, D]
    tied = res["coarse_spread"] < TIE_TOL
    mc = buffer.returns_to_go(cfg.gamma)[start : start + length].astype(np.float64)
    return CriticProbe(
        episode=int(episode),
        q_demo=q_demo_levels[:, -1],
        q_greedy=q_greedy,
        q_demo_levels=q_demo_levels,
        demo_action=res["demo_action"],
        greedy_action=res["greedy_action"],
        action_gap=np.abs(res["greedy_action"] - res["demo_action"]).mean(-1),
        coarse_mismatch=mismatch.mean(-1),
        coarse_tied=tied.mean(-1),
        decided_mismatch=(mismatch & ~tied).mean(-1),
        mc_return=mc,
        gamma=float(cfg.gamma),
    )


def probe_table(
    policy, preprocessor, data: OfflineData, episodes: list[int] | None = None, seed: int = 0
) -> pd.DataFrame:
    """CriticProbe.summary() of every (or the listed) episode, one row each, with the demo flag."""
    success = dict(zip(data.episode_index.tolist(), data.episode_success.tolist()))
    rows = []
    for ep in data.episode_index.tolist() if episodes is None else episodes:
        row = probe_episode(policy, preprocessor, data, int(ep), seed=seed).summary()
        rows.append({**row, "success": bool(success[int(ep)])})
    return pd.DataFrame(rows)
