"""CQN-AS losses as pure functions: bootstrap targets, TD cross-entropy, demo margin and dominance losses.

Shapes: N samples, H reward steps, B bins, A atoms; `...` is any stack of (level, step, action dim).
"""

import torch
import torch.nn.functional as F
from torch import Tensor


def nstep_returns(rewards: Tensor, reward_is_pad: Tensor | None, gamma: float) -> Tensor:
    """sum_i gamma^i r_{t+i} over the H rewards of the window, padded rewards (past the end) count 0. [N]."""
    horizon = rewards.shape[-1]
    weights = gamma ** torch.arange(horizon, device=rewards.device, dtype=rewards.dtype)
    if reward_is_pad is not None:
        rewards = rewards.masked_fill(reward_is_pad, 0.0)
    return rewards @ weights


def bootstrap_discount(next_obs_is_pad: Tensor | None, gamma: float, horizon: int, like: Tensor) -> Tensor:
    """gamma^H, or 0 where the observation at t+H lies past the episode end (terminal / cut). [N]."""
    disc = torch.full_like(like, gamma**horizon)
    if next_obs_is_pad is not None:
        disc = disc.masked_fill(next_obs_is_pad, 0.0)
    return disc


def td_cross_entropy(logits: Tensor, target_probs: Tensor) -> Tensor:
    """-sum_atoms target * log softmax(logits): [..., A] -> [...]."""
    return -(target_probs * F.log_softmax(logits.float(), dim=-1)).sum(-1)


def margin_loss(q: Tensor, demo_idx: Tensor, margin: float) -> Tensor:
    """mean over bins b != demo of max(0, margin - (Q(demo) - Q(b))): q [..., B], demo_idx [...] -> [...].

    The demo bin's own term is the constant `margin` (no gradient) and is left out so the loss can reach 0;
    the divisor stays B.
    """
    q_demo = q.gather(-1, demo_idx.unsqueeze(-1))
    hinge = F.relu(margin - (q_demo - q))
    not_demo = torch.ones_like(hinge).scatter_(-1, demo_idx.unsqueeze(-1), 0.0)
    return (hinge * not_demo).sum(-1) / q.shape[-1]


def dominance_loss(logits: Tensor, demo_idx: Tensor) -> Tensor:
    """First-order stochastic dominance of the demo bin's return distribution over every other bin.

    For bins b != demo: sum over atoms of max(0, CDF_demo - CDF_b), averaged over those B - 1 bins.
    logits [..., B, A], demo_idx [...] -> [...].
    """
    cdf = torch.cumsum(torch.softmax(logits.float(), dim=-1), dim=-1)
    bins, atoms = cdf.shape[-2:]
    cdf_demo = cdf.gather(-2, demo_idx[..., None, None].expand(*demo_idx.shape, 1, atoms))
    per_bin = F.relu(cdf_demo - cdf).sum(-1)
    not_demo = torch.ones_like(per_bin).scatter_(-1, demo_idx.unsqueeze(-1), 0.0)
    return (per_bin * not_demo).sum(-1) / max(bins - 1, 1)


def masked_mean(x: Tensor, weight: Tensor) -> Tensor:
    """sum(x * w) / sum(w), guarded against an all-zero weight (returns 0 then)."""
    weight = weight.to(x.dtype).expand_as(x)
    return (x * weight).sum() / weight.sum().clamp(min=1.0)
