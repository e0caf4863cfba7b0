"""Open-loop execution of planned action sequences, batched over environments: each env runs the K actions it
planned, then plans again; an env that starts a new episode plans at once (every env on its own clock)."""

from collections.abc import Callable

import torch
from torch import Tensor


class OpenLoopExecutor:
    def __init__(self, chunk_size: int):
        self.chunk_size = chunk_size
        self.chunk: Tensor | None = None  # [B, K, D] each env's plan
        self.step: Tensor | None = None  # [B] the step of its plan each env runs next

    def action(self, plan: Callable[[], Tensor], n_envs: int, new_episode: Tensor | None) -> Tensor:
        """This step's action [B, D]; `plan()` gives fresh sequences [B, K, D] for every env, and is called
        only on the steps where some env needs one."""
        if self.chunk is None or self.chunk.shape[0] != n_envs:
            self.chunk = plan()
            self.step = torch.zeros(n_envs, dtype=torch.long, device=self.chunk.device)
        replan = self.step >= self.chunk_size
        if new_episode is not None:
            replan |= new_episode.to(replan.device)
        if replan.any():
            self.chunk = torch.where(replan[:, None, None], plan(), self.chunk)
            self.step = torch.where(replan, 0, self.step)
        action = self.chunk[torch.arange(n_envs), self.step]
        self.step = self.step + 1
        return action
