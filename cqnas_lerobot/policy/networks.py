"""Networks of CQN-AS: per-camera conv encoder, random-shift augmentation, and the action-sequence critic.

The CQN baseline's critic (the authors' bigym_src/cqn.py C2FCriticNetwork) is the same stream without
the GRU and without the step input: one MLP over [h, previous-level action, one-hot(level)] (`gru=False`).

The critic's first layer takes [h, previous-level action, one-hot(step k), one-hot(level l)]. It is one
orthogonally initialised Linear, stored split as W_h (applied once per sample), W_a (per step and level)
and two embedding tables (the one-hot columns): the same function, L*K times cheaper on h.
"""

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def orthogonal_init(module: nn.Module) -> None:
    if isinstance(module, nn.Linear | nn.Conv2d):
        nn.init.orthogonal_(module.weight.data)
        if module.bias is not None:
            module.bias.data.zero_()


def random_shift(images: Tensor, pad: int) -> Tensor:
    """DrQ random shift of up to `pad` pixels per sample, [N, C, h, w] -> same shape.

    Equal to replicate-padding by `pad` and bilinear grid_sample at an integer offset (DrQ-v2's
    implementation: its sample points fall on pixel centres), done as a clamped gather: no padded copy.
    """
    n, _, h, w = images.shape
    shift = torch.randint(0, 2 * pad + 1, (n, 2), device=images.device)
    rows = (shift[:, :1] + torch.arange(h, device=images.device) - pad).clamp_(0, h - 1)
    cols = (shift[:, 1:] + torch.arange(w, device=images.device) - pad).clamp_(0, w - 1)
    batch = torch.arange(n, device=images.device)[:, None, None]
    # Advanced indices around a slice put the indexed dims first: [N, h, w, C], a channels-last image.
    return images[batch, :, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)


class ChannelLayerNorm(nn.LayerNorm):
    """LayerNorm over the channels of every pixel of [N, C, H, W] (cheap on channels-last tensors)."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class ConvEncoder(nn.Module):
    """One camera: 4 x [Conv 4x4 stride 2 pad 1, channel LayerNorm, SiLU], channels 32-64-128-256."""

    def __init__(self, in_channels: int, image_size: int, channels=(32, 64, 128, 256)):
        super().__init__()
        layers, c, s = [], in_channels, image_size
        for out in channels:
            layers += [nn.Conv2d(c, out, 4, stride=2, padding=1), ChannelLayerNorm(out), nn.SiLU()]
            c, s = out, s // 2
        self.net = nn.Sequential(*layers)
        self.out_dim = c * s * s
        self.apply(orthogonal_init)

    def forward(self, x: Tensor) -> Tensor:
        """x [N, 3*S, h, w], uint8 0..255 or float 0..1."""
        x = x.float() / 255.0 - 0.5 if x.dtype == torch.uint8 else x.float() - 0.5
        return self.net(x.contiguous(memory_format=torch.channels_last)).flatten(1)


def gru_over_steps(gru: nn.GRU, x: Tensor) -> Tensor:
    """nn.GRU(x) (one layer, batch_first, zero initial state) written out with the module's own weights:
    the input projection of all K steps in one matmul, then the K recurrent steps. Same numbers as the
    fused kernel; torch.compile can trace it (Dynamo does not trace nn.GRU), so it runs under compile only."""
    gi = F.linear(x, gru.weight_ih_l0, gru.bias_ih_l0)  # [N, K, 3H]: r, z, n gates' input parts
    h = x.new_zeros(x.shape[0], gru.hidden_size)
    out = []
    for k in range(x.shape[1]):
        gh = F.linear(h, gru.weight_hh_l0, gru.bias_hh_l0)
        i_r, i_z, i_n = gi[:, k].chunk(3, dim=-1)
        h_r, h_z, h_n = gh.chunk(3, dim=-1)
        r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
        h = (1 - z) * torch.tanh(i_n + r * h_n) + z * h
        out.append(h)
    return torch.stack(out, dim=1)


class CriticStream(nn.Module):
    """One stream (value or advantage): features -> per-(k, l) MLP -> GRU over k -> linear head.

    gru=False: CQN's stream (K = 1): no GRU, no step one-hot, the MLP output goes to the head."""

    def __init__(self, img_dim, state_dim, action_dim, steps, levels, feature_dim, hidden_dim, out_dim,
                 img_mlp_layers=0, gru=True):  # fmt: skip
        super().__init__()
        proj = []
        if img_dim:
            mlp, d = [], img_dim
            for _ in range(img_mlp_layers):
                mlp += [nn.Linear(d, 512), nn.LayerNorm(512), nn.SiLU()]
                d = 512
            self.img_proj = nn.Sequential(
                *mlp, nn.Linear(d, feature_dim, bias=False), nn.LayerNorm(feature_dim), nn.Tanh()
            )
            proj.append(feature_dim)
        if state_dim:
            self.state_proj = nn.Sequential(
                nn.Linear(state_dim, feature_dim, bias=False), nn.LayerNorm(feature_dim), nn.Tanh()
            )
            proj.append(feature_dim)
        h_dim = sum(proj)
        self.fc_h = nn.Linear(h_dim, hidden_dim, bias=False)
        self.fc_a = nn.Linear(action_dim, hidden_dim, bias=False)
        step_inputs = steps if gru else 0
        self.step_emb = nn.Parameter(torch.zeros(steps, hidden_dim)) if gru else None
        self.level_emb = nn.Parameter(torch.zeros(levels, hidden_dim))
        self.ln1 = nn.LayerNorm(hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.ln2 = nn.LayerNorm(hidden_dim)
        self.gru = nn.GRU(hidden_dim, hidden_dim, batch_first=True) if gru else None
        self.head = nn.Linear(hidden_dim, out_dim)
        self.apply(orthogonal_init)
        # The first layer as one orthogonal Linear over [h, a, one-hot k, one-hot l], then split.
        w = torch.empty(hidden_dim, h_dim + action_dim + step_inputs + levels)
        nn.init.orthogonal_(w)
        w_h, w_a, w_k, w_l = w.split([h_dim, action_dim, step_inputs, levels], dim=1)
        self.fc_h.weight.data.copy_(w_h)
        self.fc_a.weight.data.copy_(w_a)
        if gru:
            self.step_emb.data.copy_(w_k.T)
        self.level_emb.data.copy_(w_l.T)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def embed(self, img_feat: Tensor | None, state: Tensor | None) -> Tensor:
        """Observation part of the first layer, W_h h: [N, hidden]."""
        parts = []
        if img_feat is not None:
            parts.append(self.img_proj(img_feat))
        if state is not None:
            parts.append(self.state_proj(state))
        return self.fc_h(torch.cat(parts, dim=-1))

    def forward(self, hw: Tensor, prev: Tensor, levels: Tensor) -> Tensor:
        """hw [N, hidden], prev [N, L', K, D], levels [L'] -> head output [N, L', K, out]."""
        n, nl, k, _ = prev.shape
        x = hw[:, None, None] + self.fc_a(prev) + self.level_emb[levels][:, None]
        if self.gru is not None:
            x = x + self.step_emb[:k]
        x = F.silu(self.ln1(x))
        x = F.silu(self.ln2(self.fc2(x)))
        if self.gru is not None and torch.compiler.is_compiling():  # Dynamo cannot trace nn.GRU
            x = gru_over_steps(self.gru, x.reshape(n * nl, k, -1))
        elif self.gru is not None:  # eager: the fused kernel (faster than the written-out loop here)
            x, _ = self.gru(x.reshape(n * nl, k, -1))
        return self.head(x).view(n, nl, k, -1)


class Critic(nn.Module):
    """Action-sequence critic: logits [N, L', K, D, B, A] (A = 1 for the non-distributional variant)."""

    def __init__(self, img_dim, state_dim, action_dim, steps, levels, bins, atoms, feature_dim, hidden_dim,
                 dueling=True, img_mlp_layers=0, gru=True):  # fmt: skip
        super().__init__()
        self.action_dim, self.bins, self.atoms, self.dueling = action_dim, bins, atoms, dueling
        args = (img_dim, state_dim, action_dim, steps, levels, feature_dim, hidden_dim)
        self.advantage = CriticStream(*args, action_dim * bins * atoms, img_mlp_layers, gru)
        self.value = CriticStream(*args, action_dim * atoms, img_mlp_layers, gru) if dueling else None

    def embed(self, img_feat: Tensor | None, state: Tensor | None) -> list[Tensor]:
        streams = [self.advantage] + ([self.value] if self.dueling else [])
        return [s.embed(img_feat, state) for s in streams]

    def forward(self, hws: list[Tensor], prev: Tensor, levels: Tensor) -> Tensor:
        n, nl, k, d = prev.shape
        adv = self.advantage(hws[0], prev, levels).view(n, nl, k, d, self.bins, self.atoms)
        if not self.dueling:
            return adv
        value = self.value(hws[1], prev, levels).view(n, nl, k, d, 1, self.atoms)
        return value + adv - adv.mean(dim=-2, keepdim=True)
