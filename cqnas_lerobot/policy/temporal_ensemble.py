"""ACT-style temporal ensemble of action-sequence predictions, batched over environments.

The action run at step t is the weighted mean of every prediction that covers t, weight exp(-m * i) where
i = 0 is the OLDEST of those predictions (ACT's convention: m > 0 favours older predictions, m < 0 newer).
Implemented online like lerobot's ACTTemporalEnsembler: a running weighted mean per future step. The counts
are kept per environment, so one env of a vector env can start a new episode while the others go on.
"""

import torch
from torch import Tensor


class TemporalEnsembler:
    def __init__(self, coeff: float, chunk_size: int):
        self.chunk_size = chunk_size
        self.weights = torch.exp(-coeff * torch.arange(chunk_size, dtype=torch.float64))
        self.weights_cumsum = torch.cumsum(self.weights, dim=0)
        self.reset()

    def reset(self) -> None:
        self.mean: Tensor | None = None  # [B, n, D] running weighted mean for the next n steps
        self.count: Tensor | None = None  # [B, n] number of predictions covering each of those steps
        self.fresh: Tensor | None = None  # [B] envs whose next prediction starts a new episode

    def reset_envs(self, mask: Tensor) -> None:
        """Forget the predictions of the envs where `mask` [B] is True (their episode ended)."""
        if self.mean is not None:
            mask = mask.to(self.mean.device).bool()
            self.fresh = mask if self.fresh is None else self.fresh | mask

    def update(self, actions: Tensor) -> Tensor:
        """actions [B, K, D] predicted now for t..t+K-1 -> the ensembled action for t, [B, D]."""
        b, k = actions.shape[:2]
        first = torch.ones(b, k, dtype=torch.long, device=actions.device)
        if self.mean is None or self.mean.shape[0] != b:
            self.mean, self.count = actions.clone(), first
        else:
            w = self.weights.to(actions.device, actions.dtype)
            cw = self.weights_cumsum.to(actions.device, actions.dtype)
            n, c = self.mean.shape[1], self.count  # n = K - 1: the steps t..t+K-2 already covered
            mean = (self.mean * cw[c - 1][..., None] + actions[:, :n] * w[c][..., None]) / cw[c][..., None]
            mean = torch.cat([mean, actions[:, n:]], dim=1)
            count = torch.cat([(c + 1).clamp(max=self.chunk_size - 1), c.new_ones(b, 1)], dim=1)
            if self.fresh is not None:
                mean = torch.where(self.fresh[:, None, None], actions, mean)
                count = torch.where(self.fresh[:, None], first, count)
            self.mean, self.count = mean, count
        self.fresh = None
        action, self.mean, self.count = self.mean[:, 0], self.mean[:, 1:], self.count[:, 1:]
        return action
