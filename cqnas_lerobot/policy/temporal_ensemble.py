"""ACT-style temporal ensemble of action-sequence predictions, batched over environments.

The action run at step t is the weighted mean of every prediction that covers t, weight exp(-m * i) where
i = 0 is the OLDEST of those predictions (ACT's convention: m > 0 favours older predictions, m < 0 newer).
Implemented online like lerobot's ACTTemporalEnsembler: a running weighted mean per future step.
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
        self.count: Tensor | None = None  # [n] number of predictions covering each of those steps

    def update(self, actions: Tensor) -> Tensor:
        """actions [B, K, D] predicted now for t..t+K-1 -> the ensembled action for t, [B, D]."""
        w = self.weights.to(actions.device, actions.dtype)
        cw = self.weights_cumsum.to(actions.device, actions.dtype)
        if self.mean is None or self.mean.shape[0] != actions.shape[0]:
            self.mean = actions.clone()
            self.count = torch.ones(self.chunk_size, dtype=torch.long, device=actions.device)
        else:
            n = self.mean.shape[1]  # = K - 1: the steps t..t+K-2 already covered
            c = self.count
            mean = self.mean * cw[c - 1].view(1, -1, 1) + actions[:, :n] * w[c].view(1, -1, 1)
            self.mean = torch.cat([mean / cw[c].view(1, -1, 1), actions[:, n:]], dim=1)
            self.count = torch.cat([(c + 1).clamp(max=self.chunk_size - 1), c.new_ones(1)])
        action, self.mean, self.count = self.mean[:, 0], self.mean[:, 1:], self.count[1:]
        return action
