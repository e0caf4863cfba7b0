"""CQN-AS losses as pure functions: bootstrap targets, TD cross-entropy, demo margin and dominance losses.

Shapes: N samples, H reward steps, B bins, A atoms; `...` is any stack of (level, step, action dim).
"""

import torch
import torch.nn.functional as F
from torch import Tensor


def bootstrap_targets(
    rewards: Tensor,
    reward_is_pad: Tensor | None,
    next_obs_is_pad: Tensor | None,
    terminal: Tensor,
    gamma: float,
) -> tuple[Tensor, Tensor, Tensor]:
    """(R [N], discount [N], has_target [N] bool) of the backup target R + discount * Q(o_{t+m}).

    rewards / reward_is_pad: [N, H] r_t .. r_{t+H-1}; next_obs_is_pad: [N, H] the observation slots
    t+1 .. t+H (True past the last available observation); terminal: [N] the episode ended by termination.
    m = available observations after t (at most H). Inside the episode (m = H): the n-step sum, gamma^H.
    Past a terminal end: the rewards up to the end, discount 0. Past a time-limit cut (truncated): the
    first m rewards, gamma^m, bootstrapping from o_{t+m}; with m = 0 (no observation after t) no target.
    """
    n, horizon = rewards.shape
    steps = torch.arange(horizon, device=rewards.device)
    m = (
        torch.full((n,), horizon, device=rewards.device)
        if next_obs_is_pad is None
        else (~next_obs_is_pad).sum(1)
    )
    cut = m < horizon
    truncated = cut & ~terminal.bool()
    valid = torch.ones_like(rewards, dtype=torch.bool) if reward_is_pad is None else ~reward_is_pad.bool()
    valid = torch.where(truncated[:, None], steps < m[:, None], valid)
    returns = (rewards * valid) @ (gamma ** steps.to(rewards.dtype))
    discount = (gamma ** m.to(rewards.dtype)).masked_fill(cut & terminal.bool(), 0.0)
    return returns, discount, ~(truncated & (m == 0))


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


def calibration_excess(q: Tensor, mc_return: Tensor) -> Tensor:
    """max(0, max_b Q(b) - G): q [N, ..., B], mc_return [N] -> [N, ...]. Cal-QL's calibrated push-down: its
    gradient pushes the best bin down while its value exceeds the Monte-Carlo return, and not below it."""
    best = q.amax(-1)
    return F.relu(best - mc_return.view(-1, *[1] * (best.dim() - 1)))


def dominance_loss(logits: Tensor, demo_idx: Tensor) -> Tensor:
    """First-order stochastic dominance of the demo bin's return distribution over every other bin.

    For bins b != demo: sum over atoms of max(0, CDF_demo - CDF_b); the mean over all B bins (the demo
    bin's own term is 0), as the authors average. logits [..., B, A], demo_idx [...] -> [...].
    """
    cdf = torch.cumsum(torch.softmax(logits.float(), dim=-1), dim=-1)
    bins, atoms = cdf.shape[-2:]
    cdf_demo = cdf.gather(-2, demo_idx[..., None, None].expand(*demo_idx.shape, 1, atoms))
    per_bin = F.relu(cdf_demo - cdf).sum(-1)
    not_demo = torch.ones_like(per_bin).scatter_(-1, demo_idx.unsqueeze(-1), 0.0)
    return (per_bin * not_demo).sum(-1) / bins


def masked_mean(x: Tensor, weight: Tensor) -> Tensor:
    """sum(x * w) / sum(w), guarded against an all-zero weight (returns 0 then)."""
    weight = weight.to(x.dtype).expand_as(x)
    return (x * weight).sum() / weight.sum().clamp(min=1.0)
