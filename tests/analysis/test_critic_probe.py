"""The critic probe against references: the policy's own greedy actions, the C51 expectation of its
critic, the codec, and a plain loop for the return-to-go."""

import numpy as np
import pytest
import torch
from analysis_factory import make_data, save_policy

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.analysis.critic_probe import load_policy, probe_batch, probe_episode, probe_table
from cqnas_lerobot.policy import c51, codec


def _greedy_actions(policy, pre, states: np.ndarray, seed=0) -> np.ndarray:
    """The acting path: preprocessor -> predict_action_chunk, first action of the chunk [T, D]."""
    batch = pre({bl.OBS_STATE: torch.from_numpy(states)})
    torch.manual_seed(seed)
    return policy.predict_action_chunk(batch)[:, 0].numpy()


def test_load_policy_needs_a_policy_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy_preprocessor.json"):
        load_policy(tmp_path)


def test_shapes_padding_and_return_to_go(policy_dir):
    policy, pre = load_policy(policy_dir)
    k = policy.config.action_sequence
    rewards = np.zeros(7 + 6)
    rewards[[2, 6, 9]] = [0.5, 1.0, 2.0]  # episode 10: frames 0..6, episode 11: frames 7..12
    data = make_data([7, 6], rewards=rewards)
    probe = probe_episode(policy, pre, data, episode=11)
    t_len, levels, dims = 6, policy.config.levels, data.actions.shape[1]
    assert probe.q_demo.shape == probe.q_greedy.shape == probe.action_gap.shape == (t_len, k)
    assert probe.q_demo_levels.shape == (t_len, levels, k)
    assert probe.demo_action.shape == probe.greedy_action.shape == (t_len, k, dims)
    # the demonstrated step t+k exists only inside the episode
    inside = np.arange(t_len)[:, None] + np.arange(k)[None] < t_len
    np.testing.assert_array_equal(~np.isnan(probe.q_demo), inside)
    np.testing.assert_array_equal(
        ~np.isnan(probe.q_demo_levels), np.broadcast_to(inside[:, None], (t_len, levels, k))
    )
    assert not np.isnan(probe.q_greedy).any()
    # demonstrated actions: this episode's own a_t..a_{t+k}, never the neighbour's
    for t in range(t_len):
        for j in range(k):
            np.testing.assert_allclose(
                probe.demo_action[t, j], data.actions[7 + min(t + j, t_len - 1)], atol=1e-6
            )
    # discounted return-to-go of this episode's rewards only
    gamma, r = policy.config.gamma, rewards[7:]
    expected = [sum(gamma**i * r[t + i] for i in range(t_len - t)) for t in range(t_len)]
    np.testing.assert_allclose(probe.mc_return, expected, rtol=1e-6)  # the replay's float32 returns
    assert probe.summary()["frames"] == t_len and probe.episode == 11
    # the gap at later sequence steps counts only the steps where the demonstration still has one
    for j in range(1, k):
        gaps = [np.abs(probe.greedy_action[t, j] - probe.demo_action[t, j]).mean() for t in range(t_len - j)]
        assert probe.summary()[f"action_gap_k{j}_mean"] == pytest.approx(np.mean(gaps), rel=1e-5)


def test_greedy_matches_the_acting_policy_and_dominates_at_level_0(policy_dir):
    policy, pre = load_policy(policy_dir)
    data = make_data([9])
    probe = probe_episode(policy, pre, data, episode=10, seed=0)
    np.testing.assert_allclose(
        probe.greedy_action[:, 0], _greedy_actions(policy, pre, data.states), atol=1e-6
    )
    # level 0 is chosen with the same (zero) conditioning for both: greedy is the max over the bins there
    batch = {k: v for k, v in data.to_buffer(1, policy.config.action_sequence, policy.config.horizon)
             .gather(np.arange(9)).items() if k.startswith((bl.OBS_STATE, bl.ACTION))}  # fmt: skip
    out = probe_batch(policy, pre(batch))
    assert torch.all(out["q_greedy"][:, 0] >= out["q_demo"][:, 0] - 1e-6)
    assert (out["q_greedy"][:, 0] > out["q_demo"][:, 0] + 1e-6).any()  # random actions are not all greedy


def test_q_is_the_critic_expectation_of_the_demonstrated_bins(policy_dir):
    """Reference for one frame: the critic's logits with the demo's coarser levels as conditioning, softmax
    over atoms, times the support, at the demo's bin."""
    policy, pre = load_policy(policy_dir)
    cfg = policy.config
    data = make_data([5])
    probe = probe_episode(policy, pre, data, episode=10)
    t = 1
    action = torch.from_numpy(data.actions[t : t + cfg.action_sequence])[None]  # [1, K, D]
    idx = codec.encode(action, cfg.levels, cfg.bins)  # [L, 1, K, D]
    prev = codec.previous_level_actions(idx, cfg.bins).movedim(0, 1)  # [1, L, K, D]
    state = pre({bl.OBS_STATE: torch.from_numpy(data.states[t : t + 1])})[bl.OBS_STATE]
    with torch.no_grad():
        logits = policy.critic(policy.critic.embed(None, state), prev, policy.level_ids)  # [1, L, K, D, B, A]
    probs = torch.softmax(logits.double(), -1)
    q = (probs * policy.support.double()).sum(-1)  # [1, L, K, D, B]
    chosen = q.gather(-1, idx.movedim(0, 1)[..., None]).squeeze(-1)[0]  # [L, K, D]
    np.testing.assert_allclose(probe.q_demo_levels[t], chosen.mean(-1).numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(probe.q_demo[t], chosen[-1].mean(-1).numpy(), rtol=1e-5, atol=1e-6)
    # level 0 is conditioned on nothing (zeros) whatever the action: its spread over the bins
    batch = {k: v for k, v in data.to_buffer(1, cfg.action_sequence, cfg.horizon).gather(np.array([t])).items()
             if k.startswith((bl.OBS_STATE, bl.ACTION))}  # fmt: skip
    spread = probe_batch(policy, pre(batch))["coarse_spread"][0]  # [K, D]
    np.testing.assert_allclose(spread.numpy(), (q[0, 0].amax(-1) - q[0, 0].amin(-1)).numpy(), atol=1e-6)
    assert torch.allclose(c51.expected_q(logits, policy.support), q.float(), atol=1e-5)


def test_demonstrating_the_greedy_actions_gives_no_disagreement(tmp_path):
    """With K=1 and every a_t set to the policy's own greedy action, the demo and the greedy sequence are
    the same bins: equal Q, zero gap, no disagreement. One perturbed step disagrees."""
    policy, pre = load_policy(save_policy(tmp_path / "k1", action_sequence=1, seed=1))
    data = make_data([8], seed=3)
    data.actions[:] = _greedy_actions(policy, pre, data.states)
    probe = probe_episode(policy, pre, data, episode=10)
    np.testing.assert_allclose(probe.q_demo, probe.q_greedy, atol=1e-6)
    np.testing.assert_allclose(probe.action_gap, 0.0, atol=1e-6)
    assert not probe.disagrees.any() and probe.summary()["disagree_fraction"] == 0.0

    # step 2: another fine bin inside the same coarse bin (no disagreement); step 4: another coarse bin
    bins = policy.config.bins
    coarse, fine = 2 / bins, 2 / bins**2
    a = float(data.actions[2, 0])
    low = -1 + np.floor((a + 1) / coarse) * coarse
    other = 0 if np.floor((a - low) / fine) == 1 else 1  # a neighbouring fine bin
    data.actions[2, 0] = low + (other + 0.5) * fine
    data.actions[4, 0] = -data.actions[4, 0] if abs(data.actions[4, 0]) > 0.5 else data.actions[4, 0] + 0.9
    probe = probe_episode(policy, pre, data, episode=10)
    assert probe.disagrees.tolist() == [t == 4 for t in range(8)]
    assert probe.coarse_mismatch[4, 0] == pytest.approx(1 / data.actions.shape[1])
    assert probe.action_gap[2, 0] == pytest.approx(fine / data.actions.shape[1], rel=1e-4)
    assert probe.q_demo[2, 0] != pytest.approx(probe.q_greedy[2, 0])


def test_ties_are_told_apart_from_preferences(tmp_path, policy_dir):
    """A fresh critic (zero output head) is tied everywhere: every disagreement is a random draw. The random
    head of policy_dir has no ties, so every disagreement is a preference."""
    data = make_data([7], seed=2)
    fresh, pre = load_policy(save_policy(tmp_path / "fresh", random_head=False))
    probe = probe_episode(fresh, pre, data, episode=10)
    assert probe.tied.all() and probe.coarse_tied.min() == 1.0
    assert probe.disagrees.any() and not probe.disagrees_decided.any()
    assert probe.summary()["tied_fraction"] == 1.0 and probe.summary()["decided_disagree_fraction"] == 0.0

    policy, pre = load_policy(policy_dir)
    probe = probe_episode(policy, pre, data, episode=10)
    assert not probe.tied.any()
    np.testing.assert_array_equal(probe.decided_mismatch, probe.coarse_mismatch)
    assert probe.disagrees_decided.tolist() == probe.disagrees.tolist()


def test_missing_features_and_episodes_are_named(policy_dir):
    policy, pre = load_policy(policy_dir)
    with pytest.raises(ValueError, match="observation.state"):
        probe_episode(policy, pre, make_data([5], state_dim=None), episode=10)
    with pytest.raises(ValueError, match="episode 3 is not loaded"):
        probe_episode(policy, pre, make_data([5]), episode=3)


def test_probe_table_one_row_per_episode(policy_dir):
    policy, pre = load_policy(policy_dir)
    data = make_data([5, 4, 6])
    table = probe_table(policy, pre, data)
    assert table["episode"].tolist() == [10, 11, 12]
    assert table["frames"].tolist() == [5, 4, 6]
    assert table["success"].tolist() == [True, False, True]
    assert table["disagree_fraction"].between(0, 1).all()
    only = probe_table(policy, pre, data, episodes=[12])
    assert only.drop(columns="success").iloc[0].to_dict() == pytest.approx(
        probe_episode(policy, pre, data, 12).summary()
    )
