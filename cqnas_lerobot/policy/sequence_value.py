"""The critic's value of a given continuous action sequence, and the choice among candidate sequences by it.

A sequence is valued exactly as the TD loss values a taken action: encoded to one bin per level, each level
fed the previous levels' midpoints, the chosen bins' outputs gathered ([N, L, K, D, A]). To compare
candidates with one number each (IBRL's choice between the BC proposal and the critic's own, or among several
proposals), the score is the expected Q of the finest level averaged over the K steps and D dimensions: the
finest level is the one that values the sequence as executed, and every (step, dimension) head is an equal
part of it.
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


def choose(scores: Tensor, selection: str, beta: float, preference: float = 0.0) -> Tensor:
    """Which candidate to take [N] (long) of scores [N, C]: column 0 is the critic's own sequence, columns 1..
    the proposals, each raised by `preference`. "argmax": the best proposal if it beats the critic's own
    (ties to the critic's own), else 0; "softmax": a draw from softmax(beta * scores), IBRL's soft variant."""
    own, offered = scores[:, 0], scores[:, 1:] + preference
    if selection == "argmax":
        best, where = offered.max(dim=1)
        return torch.where(best > own, where + 1, torch.zeros_like(where))
    probs = torch.softmax(beta * torch.cat([own[:, None], offered], dim=1).float(), dim=1)
    # inverse CDF over the columns in the order 1, 2, .., C-1, 0 (with two columns: u < p_1 takes the proposal)
    order = torch.cat([torch.arange(1, probs.shape[1]), torch.zeros(1, dtype=torch.long)]).to(probs.device)
    u = torch.rand_like(probs[:, 0])
    position = (u[:, None] >= probs[:, order].cumsum(1)).sum(1).clamp(max=probs.shape[1] - 1)
    return order[position]


def score_candidates(critic, hws: list[Tensor], candidates: Tensor, level_ids: Tensor, bins: int, support: Tensor,
                     distributional: bool) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Candidates [N, C, K, D] -> (their outputs [C, N, L, K, D, A], scores [N, C]) in one batched critic call
    (candidate-major rows)."""
    n, c = candidates.shape[:2]
    logits = sequence_logits(critic, [torch.cat([h] * c) for h in hws], candidates.transpose(0, 1).flatten(0, 1),
                             level_ids, bins)  # fmt: skip
    return logits.view(c, n, *logits.shape[1:]), sequence_score(logits, support, distributional).view(c, n).T


def lowest_scores(members, img: Tensor | None, state: Tensor | None, candidates: Tensor, scores: Tensor,
                  level_ids: Tensor, bins: int, support: Tensor, distributional: bool) -> Tensor:  # fmt: skip
    """The ensemble minimum (IBRL): scores [N, C] of candidates [N, C, K, D] lowered to each further critic's
    score of the same candidate where that is lower (the features [N, ...] are embedded by each critic)."""
    for member in members:
        hws = member.embed(img, state)
        scores = torch.minimum(scores, score_candidates(member, hws, candidates, level_ids, bins, support,
                                                        distributional)[1])  # fmt: skip
    return scores
