"""The BC prior (IBRL-style): the value of a given sequence, the choice among the critic's sequence and the BC
prior's candidates when acting and in the TD target, the box search, the mapping into the critic's action space,
and the refusals."""

import pytest
import torch
from bc_factory import make_act_folder, make_diffusion_folder, vector_stats
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from policy_factory import make_batch, make_config
from torch import Tensor

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy import CQNASPolicy, codec, make_cqnas_pre_post_processors
from cqnas_lerobot.policy.bc_prior import raw_key
from cqnas_lerobot.policy.sequence_value import sequence_logits, sequence_score

STATE_DIM, ACTION_DIM = 4, 3
ALIASES = ["observation.environment_state=observation.state"]


@pytest.fixture(scope="module")
def stats():
    return {bl.ACTION: vector_stats(-2.0, 2.0, ACTION_DIM), bl.OBS_STATE: vector_stats(-1.0, 1.0, STATE_DIM)}


@pytest.fixture(scope="module")
def act_dir(tmp_path_factory, stats):
    return make_act_folder(tmp_path_factory.mktemp("act"), STATE_DIM, ACTION_DIM, stats)


def prior_policy(act_dir, stats, **kw) -> CQNASPolicy:
    cfg = make_config(STATE_DIM, ACTION_DIM, image=False, frame_stack=1, bc_policy_path=str(act_dir),
                      bc_input_aliases=ALIASES, **kw)  # fmt: skip
    return CQNASPolicy(cfg, dataset_stats=stats).eval()


class SteeredCritic(torch.nn.Module):
    """A critic whose preferences are set by hand: at the coarse levels Q(bin) = -|bin centre - toward| (the
    greedy sequence heads for `toward`); at the finest level Q = -|input midpoint - rated| for every bin, so a
    sequence scores by how close its coarse part lies to `rated`."""

    def __init__(self, levels: int, bins: int, toward, rated):
        super().__init__()
        self.levels, self.bins, self.toward, self.rated = levels, bins, toward, rated

    def embed(self, img, state):
        return [state.new_zeros(len(state), 1)]

    def forward(self, hws, prev, levels):
        out = []
        reps = len(prev) // len(self.toward)  # acting scores both candidates in one batch of 2N
        toward, rated = self.toward.repeat(reps, 1, 1), self.rated.repeat(reps, 1, 1)
        for j, level in enumerate(levels.tolist()):
            p = prev[:, j]  # [N, K, D]
            if level < self.levels - 1:
                centres = torch.stack(
                    [
                        codec.level_midpoint(p, torch.full_like(p, b), level, self.bins)
                        for b in range(self.bins)
                    ],
                    -1,
                )
                out.append(-(centres - toward[..., None]).abs())
            else:
                out.append((-(p - rated).abs())[..., None].expand(*p.shape, self.bins))
        return torch.stack(out, dim=1)[..., None]  # [N, L', K, D, B, 1]


def test_sequence_value_is_what_the_td_loss_gives_the_taken_sequence():
    cfg = make_config(STATE_DIM, ACTION_DIM, image=False, frame_stack=1, levels=3, bins=4, use_distributional=False,
                      use_dueling=True, use_margin_loss=False, padded_steps="train")  # fmt: skip
    policy = CQNASPolicy(cfg)
    for p in policy.critic.parameters():  # a critic with non-zero outputs (its heads start at zero)
        torch.nn.init.normal_(p, std=0.5)
    batch = make_batch(cfg, n=6, seed=1)
    for key in [k for k in batch if k.endswith(bl.PAD_SUFFIX)]:
        batch[key] = torch.zeros_like(batch[key])
    _, state = policy.observation_features(batch, slice(0, 1), augment=False)
    hws = policy.critic.embed(None, state)
    actions = batch[bl.ACTION]
    fast = sequence_logits(policy.critic, hws, actions, policy.level_ids, cfg.bins)  # [N, L, K, D, A]

    # brute force: level by level, the midpoint of the chosen intervals so far, one element at a time
    idx = codec.encode(actions, cfg.levels, cfg.bins)  # [L, N, K, D]
    prev = torch.zeros_like(actions)
    for level in range(cfg.levels):
        out = policy.critic(hws, prev[:, None], policy.level_ids[level : level + 1])[:, 0]  # [N, K, D, B, A]
        for n, k, d in torch.cartesian_prod(*(torch.arange(s) for s in actions.shape)).tolist():
            torch.testing.assert_close(fast[n, level, k, d], out[n, k, d, idx[level, n, k, d]])
        prev = codec.level_midpoint(prev, idx[level], level, cfg.bins)

    # and the TD loss values exactly these outputs: with a zero target (terminal, no reward) it is 0.5 x Q^2
    batch[bl.REWARD] = torch.zeros_like(batch[bl.REWARD])
    batch[bl.TERMINAL] = torch.ones(len(actions), dtype=torch.bool)
    _, info = policy.compute_losses(batch)
    torch.testing.assert_close(info["td_loss"], (0.5 * fast[..., 0] ** 2).mean())


def test_proposal_maps_into_the_critic_space_as_the_preprocessor_maps_actions(act_dir, stats):
    policy = prior_policy(act_dir, stats, action_margin=0.1)
    pre, _ = make_cqnas_pre_post_processors(policy.config, dataset_stats=stats)
    raw = torch.rand(5, 3, ACTION_DIM) * 4 - 2  # [N, K, D] in the dataset's units
    expected = pre({bl.ACTION: raw.reshape(-1, ACTION_DIM), bl.OBS_STATE: torch.zeros(15, STATE_DIM)})[
        bl.ACTION
    ]
    torch.testing.assert_close(policy.bc.to_critic(raw), expected.reshape(raw.shape))


@pytest.mark.parametrize("prior_rated_higher", [True, False])
def test_acting_executes_the_sequence_the_critic_rates_higher(act_dir, stats, prior_rated_higher):
    policy = prior_policy(
        act_dir, stats, execution="first_action", use_distributional=False, use_dueling=False
    )
    raw_state = torch.rand(4, STATE_DIM) * 2 - 1
    batch = {bl.OBS_STATE: raw_state.clone(), raw_key(bl.OBS_STATE): raw_state}
    proposal = policy.bc.proposal(batch)[:, 0]  # [N, K, D] in [-1, 1] (one sample of a deterministic ACT)
    away = torch.where(proposal >= 0, -0.9, 0.9)  # the greedy sequence heads for the other side
    critic = SteeredCritic(
        policy.config.levels, policy.config.bins, away, proposal if prior_rated_higher else away
    )
    policy.critic = policy.critic_target = critic
    action = policy.select_action(batch)
    if prior_rated_higher:
        torch.testing.assert_close(action, proposal[:, 0], rtol=0, atol=0)
    else:  # the critic's own: inside the coarse bin it heads for, on the other side of the proposal
        assert torch.all(action * away[:, 0] > 0)
    assert policy.bc.pop_share("greedy") == (1.0 if prior_rated_higher else 0.0)


@pytest.mark.parametrize("prior_rated_higher", [True, False])
def test_bootstrap_target_takes_the_better_candidate(act_dir, stats, prior_rated_higher):
    policy = prior_policy(act_dir, stats, use_distributional=False, use_dueling=False)
    proposal = torch.rand(6, 3, ACTION_DIM) * 2 - 1
    away = torch.where(proposal >= 0, -0.9, 0.9)
    policy.critic = policy.critic_target = critic = SteeredCritic(
        policy.config.levels, policy.config.bins, away, proposal if prior_rated_higher else away
    )
    state = torch.randn(6, STATE_DIM)
    target, taken = policy.bootstrap_logits(None, state, proposal[:, None])
    hws = critic.embed(None, state)
    offered = sequence_logits(critic, hws, proposal, policy.level_ids, policy.config.bins)
    assert bool(taken.all()) is prior_rated_higher and bool(taken.any()) is prior_rated_higher
    if prior_rated_higher:
        torch.testing.assert_close(target, offered)
    else:
        greedy = codec.decode(policy.greedy_bins(critic, hws).movedim(1, 0), policy.config.bins)
        own = sequence_logits(critic, hws, greedy, policy.level_ids, policy.config.bins)
        torch.testing.assert_close(target, own)
        assert torch.all(
            sequence_score(own, policy.support, False) > sequence_score(offered, policy.support, False)
        )


@pytest.mark.parametrize(
    "state_dim, action_dim, aliases, message",
    [
        (
            STATE_DIM + 1,
            ACTION_DIM,
            ALIASES,
            r"reads `observation.state` of shape \(4,\), the dataset's .* \(5,\)",
        ),
        (STATE_DIM, ACTION_DIM + 2, ALIASES, r"action is \(3,\), the dataset's is \(5,\)"),
        (
            STATE_DIM,
            ACTION_DIM,
            [],
            r"lacks; map it: --policy.bc_input_aliases='\[observation.environment_state=",
        ),
    ],
)
def test_bc_policy_that_does_not_fit_the_dataset_is_refused_in_one_line(act_dir, stats, state_dim, action_dim,
                                                                        aliases, message):  # fmt: skip
    cfg = make_config(state_dim, action_dim, image=False, frame_stack=1, bc_policy_path=str(act_dir),
                      bc_input_aliases=aliases)  # fmt: skip
    with pytest.raises(ValueError, match=message) as err:
        CQNASPolicy(cfg)
    assert "\n" not in str(err.value) and "--policy.bc_policy_path" in str(err.value)


def test_chunk_shorter_than_the_sequence_is_refused(tmp_path, stats):
    short = make_act_folder(tmp_path / "act2", STATE_DIM, ACTION_DIM, stats, chunk=2)
    with pytest.raises(ValueError, match=r"chunk has 2 steps, fewer than .*action_sequence=3"):
        prior_policy(short, stats)


def random_critic_policy(act_dir, stats, **kw) -> CQNASPolicy:
    policy = prior_policy(act_dir, stats, use_distributional=False, use_dueling=False, **kw)
    torch.manual_seed(11)
    critics = [policy.critic, policy.critic_target, *policy.choice_critics, *policy.choice_critics_target]
    for critic in critics:  # non-zero heads, online and target different
        for p in critic.parameters():
            torch.nn.init.normal_(p, std=0.5)
    return policy


def brute_score(policy, critic, state: Tensor, seq: Tensor) -> float:
    """One sequence [K, D] at one state [S], scored alone (batch of one)."""
    hws = critic.embed(None, state[None])
    out = sequence_logits(critic, hws, seq[None], policy.level_ids, policy.config.bins)
    return float(sequence_score(out, policy.support, False))


@pytest.mark.parametrize("preference", [0.0, 0.01])
def test_n_candidates_acting_and_target_are_the_brute_force_best(act_dir, stats, preference):
    """N candidates (the critic's greedy sequence, 2 BC samples, 3 perturbed copies): acting executes, and the
    TD target bootstraps, the one a candidate-by-candidate scoring picks (proposals raised by the preference)."""
    policy = random_critic_policy(act_dir, stats, execution="first_action", bc_perturbations=3,
                                  bc_perturbation_std=0.3, bc_preference=preference)  # fmt: skip
    n, k = 6, policy.config.action_sequence
    proposals = torch.rand(n, 2, k, ACTION_DIM) * 2 - 1
    state = torch.randn(n, STATE_DIM)
    torch.manual_seed(5)
    offered = policy.bc.candidates(proposals)  # [N, 2 + 3, K, D]: the proposals, then the perturbed copies
    assert offered.shape == (n, 5, k, ACTION_DIM) and torch.equal(offered[:, :2], proposals)
    assert (offered[:, 2:] - proposals[:, :1]).abs().max() > 0.05

    policy.bc.candidates = lambda p: offered  # these candidates (their noise drawn once) inside the choice
    target, taken = policy.bootstrap_logits(None, state, proposals)
    own_idx = policy.greedy_bins(policy.critic, policy.critic.embed(None, state))  # online critic's greedy
    own = codec.decode(own_idx.movedim(1, 0), policy.config.bins)
    for i in range(n):
        scores = [brute_score(policy, policy.critic_target, state[i], own[i])]
        scores += [brute_score(policy, policy.critic_target, state[i], c) + preference for c in offered[i]]
        best = max(range(1, 6), key=lambda j: scores[j])
        pick = best if scores[best] > scores[0] else 0
        seq = own[i] if pick == 0 else offered[i, pick - 1]
        hws = policy.critic_target.embed(None, state[i : i + 1])
        want = sequence_logits(policy.critic_target, hws, seq[None], policy.level_ids, policy.config.bins)
        torch.testing.assert_close(target[i : i + 1], want)
        assert bool(taken[i]) is (pick > 0)

    # acting: the acting (target) critic scores its greedy sequence and the same candidates
    policy.bc.proposal = lambda batch, slot=-1: proposals
    action = policy.select_action({bl.OBS_STATE: state})
    hws = policy.critic_target.embed(None, state)
    own = codec.decode(policy.greedy_bins(policy.critic_target, hws).movedim(1, 0), policy.config.bins)
    for i in range(n):
        scores = [brute_score(policy, policy.critic_target, state[i], own[i])]
        scores += [brute_score(policy, policy.critic_target, state[i], c) + preference for c in offered[i]]
        best = max(range(1, 6), key=lambda j: scores[j])
        seq = offered[i, best - 1] if scores[best] > scores[0] else own[i]
        torch.testing.assert_close(action[i], seq[0])


def test_the_choice_critics_minimum_picks_acting_and_target_as_a_brute_force_does(act_dir, stats):
    """choice_critics=3 (IBRL's ensemble minimum): every candidate, the greedy sequence included, scores the
    lowest of the three critics' scores; the pick is the brute-force best of those, the bootstrapped value
    and the greedy search stay the first critic's."""
    policy = random_critic_policy(
        act_dir, stats, execution="first_action", choice_critics=3, bc_preference=0.01
    )
    n, k = 8, policy.config.action_sequence
    proposals = torch.rand(n, 3, k, ACTION_DIM) * 2 - 1  # as 3 samples of a stochastic prior
    state = torch.randn(n, STATE_DIM)

    def brute_pick(critics, own, i):
        scores = [
            min(brute_score(policy, c, state[i], seq) for c in critics) for seq in [own[i], *proposals[i]]
        ]
        best = max(range(1, 4), key=lambda j: scores[j])  # the best proposal; then the preference 0.01
        return best if scores[best] + 0.01 > scores[0] else 0

    targets = [policy.critic_target, *policy.choice_critics_target]
    target, taken = policy.bootstrap_logits(None, state, proposals)
    own_idx = policy.greedy_bins(policy.critic, policy.critic.embed(None, state))  # online critic's greedy
    own = codec.decode(own_idx.movedim(1, 0), policy.config.bins)
    picks = [brute_pick(targets, own, i) for i in range(n)]
    for i, pick in enumerate(picks):
        seq = own[i] if pick == 0 else proposals[i, pick - 1]
        hws = policy.critic_target.embed(None, state[i : i + 1])
        want = sequence_logits(policy.critic_target, hws, seq[None], policy.level_ids, policy.config.bins)
        torch.testing.assert_close(target[i : i + 1], want)
        assert bool(taken[i]) is (pick > 0)
    assert picks != [brute_pick(targets[:1], own, i) for i in range(n)]  # the minimum changed some choices

    policy.bc.proposal = lambda batch, slot=-1: proposals
    action = policy.select_action({bl.OBS_STATE: state})
    own = codec.decode(
        policy.greedy_bins(policy.critic_target, policy.critic_target.embed(None, state)).movedim(1, 0),
        policy.config.bins,
    )
    for i in range(n):
        pick = brute_pick(targets, own, i)
        torch.testing.assert_close(action[i], (own[i] if pick == 0 else proposals[i, pick - 1])[0])


def test_the_choice_critics_learn_track_their_targets_and_are_saved(act_dir, stats, tmp_path):
    """Each choice critic is in the optimizer (its target is not), is moved by the update's loss, its target
    follows it on the critic's schedule, and a saved policy loads all of them back."""
    policy = prior_policy(
        act_dir, stats, choice_critics=2, critic_target_update_freq=2, critic_target_tau=1.0
    )
    policy.train()
    member, member_target = policy.choice_critics[0], policy.choice_critics_target[0]
    optimized = {id(p) for p in policy.get_optim_params()}
    assert all(id(p) in optimized for p in member.parameters())
    assert not any(id(p) in optimized for p in member_target.parameters())
    before = [p.detach().clone() for p in member.parameters()]
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    batch = make_batch(policy.config, 8)
    batch[raw_key(bl.OBS_STATE)] = batch[bl.OBS_STATE]
    for update in range(2):
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        policy.update()
        copied = all(torch.equal(a, b) for a, b in zip(member.parameters(), member_target.parameters()))
        assert copied is (update == 1)  # the hard copy at the second update only
    assert any(not torch.equal(a, b) for a, b in zip(before, member.parameters()))
    policy.save_pretrained(tmp_path / "saved")
    loaded = CQNASPolicy.from_pretrained(tmp_path / "saved")
    for a, b in zip(policy.state_dict().values(), loaded.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert len(loaded.choice_critics) == 1 and len(loaded.choice_critics_target) == 1


def test_choice_critics_without_a_prior_are_refused_in_one_line():
    with pytest.raises(ValueError, match=r"choice_critics=2.*set --policy.bc_policy_path"):
        make_config(STATE_DIM, ACTION_DIM, image=False, frame_stack=1, choice_critics=2)


def test_box_search_is_the_level_by_level_best_inside_the_box(act_dir, stats):
    """The critic's coarse-to-fine search restricted to [p - r, p + r]: at every level, per (step, dimension),
    the best bin among those meeting the box (checked element by element); the result lies within r (plus
    half a finest bin) of p."""
    policy = random_critic_policy(act_dir, stats, bc_box_radius=0.3)
    cfg, n = policy.config, 5
    state = torch.randn(n, STATE_DIM)
    centre = torch.rand(n, cfg.action_sequence, ACTION_DIM) * 2 - 1
    hws = policy.critic.embed(None, state)
    low, high = policy.bc.box(centre[:, None])
    idx = policy.greedy_bins(policy.critic, hws, (low, high))  # [N, L, K, D]
    prev = torch.zeros_like(centre)
    for level in range(cfg.levels):
        with torch.no_grad():
            out = policy.critic(hws, prev[:, None], policy.level_ids[level : level + 1])
        q = out[:, 0, ..., 0]  # [N, K, D, B]
        width = 2.0 / cfg.bins ** (level + 1)
        for i, kk, d in torch.cartesian_prod(*(torch.arange(s) for s in centre.shape)).tolist():
            lo = float(prev[i, kk, d]) - width * cfg.bins / 2
            meets = [b for b in range(cfg.bins)
                     if lo + (b + 1) * width > float(low[i, kk, d]) and lo + b * width < float(high[i, kk, d])]  # fmt: skip
            assert int(idx[i, level, kk, d]) == max(meets, key=lambda b: float(q[i, kk, d, b]))
        prev = codec.level_midpoint(prev, idx[:, level], level, cfg.bins)
    boxed = codec.decode(idx.movedim(1, 0), cfg.bins)
    assert ((boxed - centre).abs() <= 0.3 + 1.0 / cfg.bins**cfg.levels + 1e-6).all()
    assert (boxed - centre).abs().max() > 1e-3  # a search, not the centre itself


def test_bc_only_warm_up_executes_the_proposal(act_dir, stats):
    policy = random_critic_policy(act_dir, stats, execution="first_action")
    state = torch.rand(4, STATE_DIM) * 2 - 1
    batch = {bl.OBS_STATE: state.clone(), raw_key(bl.OBS_STATE): state}
    policy.bc.critic_may_override = False
    torch.testing.assert_close(
        policy.select_action(batch), policy.bc.proposal(batch)[:, 0, 0], rtol=0, atol=0
    )
    assert policy.bc.pop_share("greedy") == 1.0


@pytest.mark.parametrize("placement", ["executed", "critic_sequence"])
def test_exploration_noise_goes_where_the_config_says_with_a_prior_as_without(act_dir, stats, placement):
    """exploration_noise="executed" (the default, plain CQN-AS's): the action sent to the env is noised whatever
    was chosen, the BC chunk too; "critic_sequence": only the critic's own sequence is, so an executed chunk
    is ACT's exactly. The same holds without a prior: "executed" noises the greedy action."""
    state = torch.rand(4, STATE_DIM) * 2 - 1
    batch = {bl.OBS_STATE: state.clone(), raw_key(bl.OBS_STATE): state}
    policy = random_critic_policy(act_dir, stats, execution="first_action", exploration_std=0.3,
                                  exploration_noise=placement)  # fmt: skip
    policy.bc.critic_may_override = False  # the BC chunk is executed (the warm-up)
    chunk = policy.bc.proposal(batch)[:, 0, 0]
    noise = policy.select_action(batch, explore=True) - chunk
    if placement == "executed":
        assert noise.abs().min() > 0 and noise.std().item() == pytest.approx(0.3, rel=0.6)
    else:
        assert noise.abs().max() == 0
    plain = CQNASPolicy(make_config(STATE_DIM, ACTION_DIM, image=False, frame_stack=1, execution="first_action",
                                    exploration_std=0.3, exploration_noise=placement)).eval()  # fmt: skip
    for p in plain.critic_target.parameters():  # a random critic: its greedy action has no ties to break
        p.data.normal_(0.0, 0.3)
    greedy = plain.predict_action_chunk({bl.OBS_STATE: state})[:, 0]
    torch.testing.assert_close(plain.select_action({bl.OBS_STATE: state}), greedy, rtol=0, atol=0)
    assert (plain.select_action({bl.OBS_STATE: state}, explore=True) - greedy).abs().min() > 0  # either way


def test_stochastic_prior_gives_bc_samples_chunks_per_state(stats, tmp_path):
    """bc_samples=3 with a Diffusion Policy: three different chunks per state, cached per frame as [N, 3, K, D]."""
    import numpy as np

    folder = make_diffusion_folder(tmp_path / "diffusion3", STATE_DIM, ACTION_DIM, stats, n_action_steps=4)
    policy = prior_policy(folder, stats, bc_samples=3)
    frames = {bl.OBS_STATE: np.random.default_rng(0).normal(size=(5, STATE_DIM)).astype(np.float32)}
    cached = policy.bc.raw_proposals(frames)
    assert cached.shape == (5, 3, 3, ACTION_DIM)
    assert (cached[:, 0] - cached[:, 1]).abs().max() > 1e-3  # samples differ


@pytest.mark.parametrize("preference", [0.0, 0.01])
@pytest.mark.parametrize("candidates", [2, 5])
def test_choice_against_brute_force(preference, candidates):
    """The best proposal (columns 1..) is taken where its score plus the preference beats the critic's own
    (column 0; ties: the own), else the critic's own."""
    from cqnas_lerobot.policy.sequence_value import choose

    g = torch.Generator().manual_seed(3)
    scores = torch.rand(200, candidates, generator=g) * 0.05
    scores[:5, 1] = scores[:5, 0] + 0.0  # ties with the critic's own
    scores[:5, 2:] = -1.0
    picked = choose(scores, "argmax", 10.0, preference)
    for row, pick in zip(scores.tolist(), picked.tolist(), strict=True):
        best = max(range(1, candidates), key=lambda j: row[j])
        assert pick == (best if row[best] + preference > row[0] else 0)
    assert (not any(picked[:5].tolist())) if preference == 0 else all(p == 1 for p in picked[:5].tolist())


def test_softmax_choice_draws_in_proportion():
    """ "softmax": each candidate is drawn with probability softmax(beta * (scores + preference on proposals))."""
    from cqnas_lerobot.policy.sequence_value import choose

    torch.manual_seed(0)
    scores = torch.tensor([[0.0, 0.1, -0.1]]).expand(40_000, 3)
    counts = torch.bincount(choose(scores, "softmax", 10.0, 0.05), minlength=3).float() / 40_000
    expected = torch.softmax(10.0 * torch.tensor([0.0, 0.15, -0.05]), 0)
    torch.testing.assert_close(counts, expected, atol=0.01, rtol=0)


def test_hybrid_pulled_by_hub_id_brings_its_bc_policy(act_dir, stats, tmp_path, monkeypatch):
    """from_pretrained("<user>/<repo>") of a hybrid saved with bc_policy/ inside: its config, weights and BC
    policy all come through the hub client (here from its offline cache, in the hub's own layout)."""
    import numpy as np
    from huggingface_hub import constants
    from huggingface_hub.errors import LocalEntryNotFoundError

    from cqnas_lerobot.policy.bc_prior import BC_FOLDER

    policy = prior_policy(act_dir, stats)
    repo, commit = tmp_path / "hub" / "models--me--hybrid", "0123456789abcdef0123456789abcdef01234567"
    policy.save_pretrained(repo / "snapshots" / commit)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(commit)
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)  # never the network: the cache or an error
    pulled = CQNASPolicy.from_pretrained("me/hybrid", cache_dir=tmp_path / "hub")
    assert pulled.config.bc_policy_path == str(repo / "snapshots" / commit / BC_FOLDER)
    for key, value in policy.state_dict().items():
        assert torch.equal(pulled.state_dict()[key], value), key
    frames = {bl.OBS_STATE: np.random.default_rng(0).normal(size=(5, STATE_DIM)).astype(np.float32)}
    torch.testing.assert_close(pulled.bc.raw_proposals(frames), policy.bc.raw_proposals(frames))
    with pytest.raises(LocalEntryNotFoundError):  # a repo not in the cache: the hub client's error
        CQNASPolicy.from_pretrained("me/other", cache_dir=tmp_path / "hub")


def test_diffusion_policy_proposes_as_lerobot_samples_it(stats, tmp_path):
    """A LeRobot Diffusion Policy as the prior: its proposal is the first K steps of the chunk LeRobot's own
    predict_action_chunk samples from the same noise (one observation frame, the time axis its model wants),
    in the critic's space; the export carries it in bc_policy/ and the reloaded hybrid proposes the same."""
    folder = make_diffusion_folder(tmp_path / "diffusion", STATE_DIM, ACTION_DIM, stats, n_action_steps=4)
    policy = prior_policy(folder, stats)  # K = 3 of its 4-step chunk
    assert policy.bc.prior.chunk_size == 4
    state = torch.randn(5, STATE_DIM)
    torch.manual_seed(7)
    proposal = policy.bc.proposal({raw_key(bl.OBS_STATE): state})
    diffusion = DiffusionPolicy.from_pretrained(folder).eval()
    lerobot_pre = policy.bc.prior.preprocessor
    batch = lerobot_pre({bl.OBS_STATE: state, "observation.environment_state": state, "task": [""] * 5})
    batch = {k: v[:, None] for k, v in batch.items() if k.startswith("observation.")}  # [B, n_obs_steps=1, D]
    torch.manual_seed(7)
    with torch.no_grad():
        chunk = policy.bc.prior.postprocessor(diffusion.predict_action_chunk(batch))
    assert proposal.shape == (5, 1, 3, ACTION_DIM)  # [B, samples, K, D]
    torch.testing.assert_close(proposal[:, 0], policy.bc.to_critic(chunk))

    policy.save_pretrained(tmp_path / "export")
    again = CQNASPolicy.from_pretrained(tmp_path / "export")
    torch.manual_seed(7)
    torch.testing.assert_close(again.bc.proposal({raw_key(bl.OBS_STATE): state}), proposal)


def test_diffusion_policy_stacking_observations_is_refused(stats, tmp_path):
    folder = make_diffusion_folder(tmp_path / "diffusion2", STATE_DIM, ACTION_DIM, stats, n_obs_steps=2)
    with pytest.raises(ValueError, match=r"stacks n_obs_steps=2 observations; .*--policy.n_obs_steps=1"):
        prior_policy(folder, stats)
