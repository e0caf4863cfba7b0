"""C51 numerics: support, expected Q and the categorical projection of a shifted, scaled distribution."""

import torch
from torch import Tensor


def make_support(v_min: float, v_max: float, atoms: int, device=None) -> Tensor:
    return torch.linspace(v_min, v_max, atoms, device=device)


def expected_q(logits: Tensor, support: Tensor) -> Tensor:
    """logits [..., atoms] -> E[z] [...]."""
    return torch.softmax(logits.float(), dim=-1) @ support


def project(
    probs: Tensor, returns: Tensor, discount: Tensor, support: Tensor, v_min: float, v_max: float
) -> Tensor:
    """Project the distribution of returns + discount * z (z ~ probs on `support`) back onto `support`.

    probs [..., A]; returns, discount broadcastable to probs[..., 0]; [v_min, v_max] the support's ends (as
    Python floats: no host sync). Mass of an atom that lands exactly on a support atom (lower == upper) goes
    wholly to that atom, as in the C51 paper.
    """
    atoms = support.numel()
    delta = (v_max - v_min) / (atoms - 1)
    tz = (returns.unsqueeze(-1) + discount.unsqueeze(-1) * support).clamp(v_min, v_max)
    b = (tz - v_min) / delta
    lower = b.floor().long()
    upper = b.ceil().long()
    # lower == upper: move one end so that the two weights (u - b) and (b - l) give all mass to b.
    lower = torch.where((upper > 0) & (lower == upper), lower - 1, lower)
    upper = torch.where((lower < atoms - 1) & (lower == upper), upper + 1, upper)
    probs, b = torch.broadcast_tensors(probs.float(), b)
    flat = probs.reshape(-1, atoms)
    out = torch.zeros_like(flat)
    out.scatter_add_(
        1, lower.expand_as(probs).reshape(-1, atoms), flat * (upper.float() - b).reshape(-1, atoms)
    )
    out.scatter_add_(
        1, upper.expand_as(probs).reshape(-1, atoms), flat * (b - lower.float()).reshape(-1, atoms)
    )
    return out.view(probs.shape)
