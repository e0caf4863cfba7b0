"""The critic's value of a given continuous action sequence, and the choice between two sequences by it.

A sequence is valued exactly as the TD loss values a taken action: encoded to one bin per level, each level
fed the previous levels' midpoints, the chosen bins' outputs gathered ([N, L, K, D, A]). To compare two
sequences with one number each (IBRL's choice between the BC proposal and the critic's own), the score is
the expected Q of the finest level averaged over the K steps and D dimensions: the finest level is the one
that values the sequence as executed, and every (step, dimension) head is an equal part of it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cqnas_lerobot.policy import c51, codec


def gather_bins(logits: Tensor, idx: Tensor) -> Tensor:
    """logits [N, L, K, D, B, A], idx [N, L, K, D] -> [N, L, K, D, A]."""
    return logits.gather(-2, idx[..., None, None].expand(*idx.shape, 1, logits.shape[-1])).squeeze(-2)


def encode_sequence(actions: Tensor, levels: int, bins: int) -> tuple[Tensor, Tensor]:
    """actions [N, K, D] in [-1, 1] -> (bins [N, L, K, D], previous-level midpoints [N, L, K, D])."""
    idx = codec.encode(actions.clamp(-1.0, 1.0), levels, bins).movedim(0, 1)
    prev = codec.previous_level_actions(idx.movedim(1, 0), bins).movedim(0, 1)
    return idx, prev


def sequence_logits(critic, hws: list[Tensor], actions: Tensor, level_ids: Tensor, bins: int) -> Tensor:
    """The critic's outputs at the bins of `actions` [N, K, D]: [N, L, K, D, A] (as the TD loss reads them)."""
    idx, prev = encode_sequence(actions, len(level_ids), bins)
    return gather_bins(critic(hws, prev, level_ids).float(), idx)


def expected(chosen: Tensor, support: Tensor, distributional: bool) -> Tensor:
    """[..., A] outputs -> expected Q [...]."""
    return c51.expected_q(chosen, support) if distributional else chosen[..., 0]


def sequence_score(chosen: Tensor, support: Tensor, distributional: bool) -> Tensor:
    """[N, L, K, D, A] -> one score per sequence [N]: the finest level's expected Q, mean over K and D."""
    return expected(chosen[:, -1], support, distributional).mean((1, 2))


def choose_proposal(
    own: Tensor, proposal: Tensor, selection: str, beta: float, preference: float = 0.0
) -> Tensor:
    """[N] True where the proposal is taken: the higher score, the proposal's raised by `preference`
    ("argmax", ties to the critic's own), or a draw from softmax(beta * [own, proposal + preference])
    ("softmax", IBRL's soft variant)."""
    proposal = proposal + preference
    if selection == "argmax":
        return proposal > own
    probs = torch.softmax(beta * torch.stack([own, proposal], dim=-1).float(), dim=-1)
    return torch.rand_like(probs[:, 1]) < probs[:, 1]
