"""Coarse-to-fine action codec (CQN): a continuous action in [-1, 1] <-> one bin index per level.

At level 0 the interval [-1, 1] is split into `bins` bins; the chosen bin becomes the interval of the next
level, which is split again. After `levels` levels the resolution is 2 / bins**levels; an action decodes
to the midpoint of its last interval. Level indices are stacked on a new dimension 0.
"""

import torch
from torch import Tensor


def encode(action: Tensor, levels: int, bins: int) -> Tensor:
    """action [...] in [-1, 1] -> bin indices [levels, ...] (int64)."""
    low = torch.full_like(action, -1.0)
    width = torch.full_like(action, 2.0)
    out = []
    for _ in range(levels):
        width = width / bins
        idx = torch.floor((action - low) / width).clamp_(0, bins - 1)
        low = low + idx * width
        out.append(idx.long())
    return torch.stack(out)


def interval_lows(idx: Tensor, bins: int) -> tuple[Tensor, Tensor]:
    """Lower ends and widths of the intervals after each level: idx [L, ...] -> ([L, ...], [L]) ."""
    levels = idx.shape[0]
    widths = 2.0 / bins ** torch.arange(1, levels + 1, device=idx.device, dtype=torch.float32)
    shape = (levels,) + (1,) * (idx.dim() - 1)
    lows = -1.0 + torch.cumsum(idx.float() * widths.view(shape), dim=0)
    return lows, widths


def decode(idx: Tensor, bins: int) -> Tensor:
    """bin indices [L, ...] -> the midpoint of the last interval [...]."""
    lows, widths = interval_lows(idx, bins)
    return lows[-1] + widths[-1] / 2


def previous_level_actions(idx: Tensor, bins: int) -> Tensor:
    """Critic input for every level: the midpoint of the interval that level l refines, [L, ...].

    Level 0 gets zeros (the midpoint of [-1, 1]); level l > 0 gets the midpoint after levels 0..l-1.
    """
    zeros = torch.zeros_like(idx[:1], dtype=torch.float32)
    if idx.shape[0] == 1:
        return zeros
    lows, widths = interval_lows(idx[:-1], bins)
    mids = lows + widths.view((-1,) + (1,) * (idx.dim() - 1)) / 2
    return torch.cat([zeros, mids])


def level_midpoint(prev_mid: Tensor, idx: Tensor, level: int, bins: int) -> Tensor:
    """Midpoint after choosing bin `idx` at `level`, given the midpoint of the interval being refined."""
    width = 2.0 / bins**level
    low = prev_mid - width / 2
    return low + (idx.float() + 0.5) * width / bins
