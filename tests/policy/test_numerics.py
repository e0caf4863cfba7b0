"""Codec, C51, losses and temporal ensemble against brute-force references on random inputs."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from cqnas_lerobot.data.sampler import EpisodeBuffer
from cqnas_lerobot.policy import c51, codec, losses
from cqnas_lerobot.policy.networks import random_shift
from cqnas_lerobot.policy.temporal_ensemble import TemporalEnsembler


def _encode_loop(a: float, levels: int, bins: int) -> tuple[list[int], list[float], float]:
    low, high, idx, prev = -1.0, 1.0, [], []
    for _ in range(levels):
        prev.append((low + high) / 2 if idx else 0.0)
        w = (high - low) / bins
        i = min(max(int(math.floor((a - low) / w)), 0), bins - 1)
        idx.append(i)
        low, high = low + i * w, low + (i + 1) * w
    return idx, prev, (low + high) / 2


def test_codec_matches_loop_and_resolution():
    for levels, bins in [(3, 5), (2, 3), (1, 7)]:
        a = torch.rand(200) * 2 - 1
        a[:3] = torch.tensor([-1.0, 1.0, 0.0])
        idx = codec.encode(a, levels, bins)
        prev = codec.previous_level_actions(idx, bins)
        dec = codec.decode(idx, bins)
        for j in range(len(a)):
            ref_idx, ref_prev, ref_dec = _encode_loop(a[j].item(), levels, bins)
            assert idx[:, j].tolist() == ref_idx
            assert torch.allclose(prev[:, j], torch.tensor(ref_prev), atol=1e-6)
            assert abs(dec[j].item() - ref_dec) < 1e-6
        assert (dec - a).abs().max() <= 1.0 / bins**levels + 1e-6  # half of the resolution 2 / B^L
        assert torch.equal(codec.encode(dec, levels, bins), idx)  # round trip of the decoded midpoint


def test_level_midpoint_matches_previous_level_actions():
    idx = codec.encode(torch.rand(4, 6) * 2 - 1, 3, 5)
    prev = codec.previous_level_actions(idx, 5)
    mid = torch.zeros(4, 6)
    for level in range(2):
        mid = codec.level_midpoint(mid, idx[level], level, 5)
        assert torch.allclose(mid, prev[level + 1], atol=1e-6)


def _project_loop(p, r, g, support):
    v_min, v_max, n = support[0].item(), support[-1].item(), len(support)
    dz = (v_max - v_min) / (n - 1)
    out = torch.zeros(n, dtype=torch.float64)
    for i in range(n):
        b = (min(max(r + g * support[i].item(), v_min), v_max) - v_min) / dz
        for j in range(n):  # triangular kernel: all mass on j when b == j
            out[j] += p[i].item() * max(0.0, 1.0 - abs(b - j))
    return out


def test_c51_projection_matches_loop_including_coinciding_atoms():
    support = c51.make_support(-2.0, 2.0, 11)
    probs = torch.softmax(torch.randn(6, 11), -1)
    returns = torch.tensor([0.13, -0.5, 0.4, 5.0, -5.0, 0.0])  # 0.4 with gamma 1 lands on atoms exactly
    discount = torch.tensor([0.99, 0.9, 1.0, 0.99, 0.5, 0.0])
    out = c51.project(probs, returns, discount, support, -2.0, 2.0)
    for j in range(6):
        ref = _project_loop(probs[j], returns[j].item(), discount[j].item(), support)
        assert torch.allclose(out[j].double(), ref, atol=1e-5)
    assert torch.allclose(out.sum(-1), torch.ones(6), atol=1e-5)


def test_margin_and_dominance_losses_match_loops():
    q = torch.randn(5, 4, 5) * 0.02
    logits = torch.randn(5, 4, 5, 7)
    demo = torch.randint(0, 5, (5, 4))
    m = losses.margin_loss(q, demo, 0.01)
    dom = losses.dominance_loss(logits, demo)
    cdf = torch.softmax(logits, -1).cumsum(-1)
    for i in range(5):
        for d in range(4):
            a = demo[i, d].item()
            others = [b for b in range(5) if b != a]
            ref_m = sum(max(0.0, 0.01 - (q[i, d, a] - q[i, d, b]).item()) for b in others) / 5
            ref_d = sum(F.relu(cdf[i, d, a] - cdf[i, d, b]).sum().item() for b in others) / 5  # all B
            assert abs(m[i, d].item() - ref_m) < 1e-6
            assert abs(dom[i, d].item() - ref_d) < 1e-5


def test_masked_mean_guards_empty():
    assert losses.masked_mean(torch.ones(3), torch.zeros(3)).item() == 0.0
    assert losses.masked_mean(torch.tensor([1.0, 3.0]), torch.tensor([1.0, 1.0])).item() == 2.0


def _reference_target(rewards, terminal, final_obs, t, h, gamma):
    """(R, discount, has_target) for frame t of one episode, by a loop over the episode itself."""
    length = len(rewards)
    last_obs = length if final_obs else length - 1  # index of the last stored observation
    if t + h <= last_obs:
        return sum(gamma**i * rewards[t + i] for i in range(h)), gamma**h, True
    if terminal:
        return sum(gamma**i * rewards[t + i] for i in range(h) if t + i < length), 0.0, True
    m = last_obs - t
    return sum(gamma**i * rewards[t + i] for i in range(m)), gamma**m, m > 0


@pytest.mark.parametrize("h", [1, 3, 5])
def test_bootstrap_targets_through_buffer_match_episode_loop(h):
    """Terminated, truncated, and truncated-with-final-observation episodes, sampled by EpisodeBuffer."""
    gamma, rng = 0.9, np.random.default_rng(h)
    buf = EpisodeBuffer(2, 3, h, action_dim=2, state_dim=1)
    episodes = []
    for e in range(9):
        length, terminal, final = int(rng.integers(1, 9)), e % 3 == 0, e % 3 == 2
        rewards = rng.random(length).astype(np.float32)
        buf.append_episode(
            np.zeros((length, 2)), rewards, states=np.zeros((length, 1)),
            dones=np.eye(length, dtype=bool)[-1] & terminal,
            final_frame={"observation.state": np.ones(1)} if final else None,
        )  # fmt: skip
        episodes.append((rewards, terminal, final))
    t = buf.frames
    batch = buf.gather(t)
    ret, disc, has = losses.bootstrap_targets(
        batch["next.reward"], batch["next.reward_is_pad"], batch["observation.state_is_pad"][:, 2:],
        batch["terminal"], gamma,
    )  # fmt: skip
    row = 0
    for rewards, terminal, final in episodes:
        for step in range(len(rewards)):
            ref_r, ref_d, ref_has = _reference_target(rewards, terminal, final, step, h, gamma)
            assert bool(has[row]) == ref_has, (row, step, terminal, final)
            if ref_has:
                assert abs(ret[row].item() - ref_r) < 1e-5 and abs(disc[row].item() - ref_d) < 1e-6
            row += 1


def test_temporal_ensemble_oldest_first_matches_loop():
    k, m, steps = 4, 0.3, 9
    preds = torch.randn(steps, 2, k, 3)
    ens = TemporalEnsembler(m, k)
    for t in range(steps):
        out = ens.update(preds[t])
        covering = [s for s in range(max(0, t - k + 1), t + 1)]  # oldest first
        w = torch.tensor([math.exp(-m * i) for i in range(len(covering))])
        ref = sum(w[i] * preds[s, :, t - s] for i, s in enumerate(covering)) / w.sum()
        assert torch.allclose(out, ref, atol=1e-5)


def test_temporal_ensemble_resets_one_env_of_a_batch():
    """Env 0 starts a new episode at step 3 while env 1 goes on: each matches its own single-env ensembler."""
    k, m, steps, reset_at = 4, 0.1, 8, 3
    preds = torch.randn(steps, 2, k, 3)
    batched = TemporalEnsembler(m, k)
    singles = [TemporalEnsembler(m, k), TemporalEnsembler(m, k)]
    for t in range(steps):
        if t == reset_at:
            batched.reset_envs(torch.tensor([True, False]))
            singles[0].reset()
        out = batched.update(preds[t])
        for env, single in enumerate(singles):
            assert torch.allclose(out[env], single.update(preds[t, env : env + 1])[0], atol=1e-6)


def test_random_shift_equals_drq_grid_sample():
    x = torch.rand(6, 3, 12, 12)
    pad = 2
    torch.manual_seed(1)
    out = random_shift(x, pad)
    torch.manual_seed(1)
    shift = torch.randint(0, 2 * pad + 1, (6, 2)).float()
    # DrQ-v2's RandomShiftsAug, with its (x, y) shift ordered as ours (rows, cols) -> grid (cols, rows).
    n, _, h, w = x.shape
    padded = F.pad(x, (pad,) * 4, mode="replicate")
    eps = 1.0 / (h + 2 * pad)
    arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * pad)[:h]
    base = torch.stack([arange.unsqueeze(0).repeat(h, 1), arange.unsqueeze(1).repeat(1, h)], dim=2)
    grid = base.unsqueeze(0).repeat(n, 1, 1, 1) + (shift[:, [1, 0]] * 2.0 / (h + 2 * pad))[:, None, None]
    ref = F.grid_sample(padded, grid, padding_mode="zeros", align_corners=False)
    assert torch.allclose(out, ref, atol=1e-5)


def test_gru_over_steps_equals_torch_gru():
    from cqnas_lerobot.policy.networks import gru_over_steps

    gru = torch.nn.GRU(6, 5, batch_first=True)
    x = torch.randn(7, 4, 6, requires_grad=True)
    ref, _ = gru(x)
    out = gru_over_steps(gru, x)
    assert torch.allclose(out, ref, atol=1e-6)
    (g_ref,) = torch.autograd.grad(ref.square().sum(), x)
    (g_out,) = torch.autograd.grad(gru_over_steps(gru, x).square().sum(), x)
    assert torch.allclose(g_out, g_ref, atol=1e-5)


@pytest.mark.parametrize("distributional", [False, True])
def test_calibration_term_matches_a_loop_over_demo_samples(distributional):
    """calql_weight w adds w * mean over demo samples of the mean over (level, step, dim) of
    max(0, max_bin Q - G), Q the critic's values given the demo's coarser bins (no-demo samples add nothing)."""
    from policy_factory import make_batch, make_config

    from cqnas_lerobot import batch_layout as bl
    from cqnas_lerobot.policy import CQNASPolicy

    torch.manual_seed(0)
    policy = CQNASPolicy(make_config(image=False, use_distributional=distributional, calql_weight=0.7)).eval()
    for p in policy.critic.parameters():  # a random critic (its output layer starts at zero)
        p.data.normal_(0.0, 0.3)
    batch = make_batch(policy.config, n=6, seed=1)
    batch[bl.DEMO] = torch.tensor([1, 0, 1, 1, 0, 1], dtype=torch.bool)
    cfg = policy.config
    with torch.no_grad():  # the critic's values at the demo's coarser bins, as the loss computes them
        logits = policy.critic(policy.critic.embed(*policy.observation_features(batch, slice(0, 2), False)),
                               codec.previous_level_actions(codec.encode(batch[bl.ACTION], cfg.levels, cfg.bins),
                                                            cfg.bins).movedim(0, 1), policy.level_ids)  # fmt: skip
        q = c51.expected_q(logits, policy.support) if distributional else logits[..., 0]
    best = q.amax(-1)  # [N, L, K, D]
    batch[bl.MC_RETURN] = best.flatten(1).median(1).values  # some entries above G, some below
    ref, demos = 0.0, 0
    for i in range(6):
        if batch[bl.DEMO][i]:
            excess = [max(0.0, v - batch[bl.MC_RETURN][i].item()) for v in best[i].flatten().tolist()]
            assert 0 < sum(e > 0 for e in excess) < len(excess)
            ref, demos = ref + sum(excess) / len(excess), demos + 1
    with torch.no_grad():
        loss, info = policy.compute_losses(batch)
        policy.config.calql_weight = 0.0
        plain, _ = policy.compute_losses(batch)
    assert info["calibration_loss"].item() == pytest.approx(ref / demos, rel=1e-4)
    assert (loss - plain).item() == pytest.approx(0.7 * ref / demos, rel=1e-4)
