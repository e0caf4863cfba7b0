"""CQNASPolicy end to end on small configs: training step, acting, save/load, processors, LeRobot factory."""

import pytest
import torch
from policy_factory import CAM, make_batch, make_config
from safetensors.torch import load_file

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy, make_cqnas_pre_post_processors


def _train(policy, batch, steps):
    opt = policy.config.get_optimizer_preset().build(policy.get_optim_params())
    opt.param_groups[0]["lr"] = 3e-3
    first = None
    for _ in range(steps):
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
        first = loss.item() if first is None else first
    return first, loss.item(), info


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"action_sequence": 1},  # the no-action-sequence ablation
        {"action_sequence": 1, "critic": "cqn"},  # the CQN baseline
        {"backup": "chunked"},
        {"backup": "n_step", "n_step": 2, "image": False, "use_dueling": False, "use_distributional": False},
    ],
)
def test_forward_loss_decreases_on_fixed_batch(kw):
    cfg = make_config(**kw)
    policy = CQNASPolicy(cfg).train()
    first, last, info = _train(policy, make_batch(cfg), 30)
    assert last < first
    assert all(isinstance(v, float) for v in info.values())


def test_target_critic_tracks_online_by_polyak():
    cfg = make_config(image=False)
    policy = CQNASPolicy(cfg)
    p, t = next(policy.critic.parameters()), next(policy.critic_target.parameters())
    with torch.no_grad():
        p.add_(1.0)
    before = t.clone()
    policy.update()
    assert torch.allclose(t, before + cfg.critic_target_tau * (p - before))
    assert all(not q.requires_grad for q in policy.critic_target.parameters())
    assert not any(q is t for q in policy.get_optim_params())


def test_hard_target_copy_every_n_updates():
    """The paper's state recipe: tau 1 every 100 updates (here every 3)."""
    cfg = make_config(image=False, critic_target_tau=1.0, critic_target_update_freq=3)
    policy = CQNASPolicy(cfg)
    p, t = next(policy.critic.parameters()), next(policy.critic_target.parameters())
    last_copy = t.clone()
    for step in range(1, 7):
        with torch.no_grad():
            p.add_(1.0)
        policy.update()
        if step % 3 == 0:
            assert torch.equal(t, p)
            last_copy = t.clone()
        else:
            assert torch.equal(t, last_copy) and not torch.equal(t, p)


def test_target_copy_schedule_survives_save_and_load(tmp_path):
    """lerobot-train --resume rebuilds the policy from the checkpoint's weights: the next hard copy must
    come when the saved run's schedule says: copies every 3 updates, 2 made before the save, so the first
    update after loading copies."""
    cfg = make_config(image=False, critic_target_tau=1.0, critic_target_update_freq=3)
    policy = CQNASPolicy(cfg)
    policy.update(), policy.update()
    policy.save_pretrained(tmp_path)
    resumed = CQNASPolicy.from_pretrained(tmp_path)
    p, t = next(resumed.critic.parameters()), next(resumed.critic_target.parameters())
    with torch.no_grad():
        p.add_(1.0)
    resumed.update()
    assert int(resumed.update_count) == 3 and torch.equal(t, p)


def test_cqn_critic_is_the_authors_mlp_not_the_k1_ablation():
    """critic='cqn': no GRU, no step input, ~5x less work than the K = 1 ablation at equal sizes."""
    from torch.utils.flop_counter import FlopCounterMode

    kw = dict(image=False, state_dim=39, action_dim=4, action_sequence=1, hidden_dim=256, levels=3, bins=5)
    flops = {}
    for critic in ("cqn", "action_sequence"):
        policy = CQNASPolicy(make_config(critic=critic, **kw))
        stream = policy.critic.advantage
        assert (stream.gru is None) == (critic == "cqn") and (stream.step_emb is None) == (critic == "cqn")
        with FlopCounterMode(display=False) as counter:
            policy.forward(make_batch(policy.config, n=32))[0].backward()
        flops[critic] = counter.get_total_flops()
    assert flops["action_sequence"] > 2 * flops["cqn"]
    with pytest.raises(ValueError, match="action_sequence=1"):
        make_config(critic="cqn", action_sequence=4)


def test_acting_critic_target_or_online():
    """The authors act with the target critic: once the two differ, so do the greedy actions."""
    cfg = make_config(image=False, action_sequence=2)
    policy = CQNASPolicy(cfg).eval()
    with torch.no_grad():  # make the online critic's advantage head differ from the target's
        policy.critic.advantage.head.weight.normal_()
    obs = {bl.OBS_STATE: torch.randn(64, 4)}
    target_q = policy.predict_action_chunk(obs)
    policy.config.acting_critic = "online"
    online_q = policy.predict_action_chunk(obs)
    assert not torch.equal(target_q, online_q)
    policy.critic_target.load_state_dict(policy.critic.state_dict())
    assert torch.equal(policy.predict_action_chunk(obs), online_q)


@pytest.mark.parametrize("padded_steps", ["train", "mask"])
def test_padded_sequence_steps_trained_as_the_authors_or_masked(padded_steps):
    """Steps past the episode end hold the last action. The authors train every head on them (so the heads k > 0
    also see the success at the episode end); "mask" leaves them out of every loss."""
    policy = CQNASPolicy(make_config(image=False, action_sequence=3, padded_steps=padded_steps)).eval()
    with torch.no_grad():  # an untrained head scores every bin alike
        policy.critic.advantage.head.weight.normal_()
    batch = make_batch(policy.config)
    batch[bl.ACTION + bl.PAD_SUFFIX][:, 1:] = True  # every sample ends after its first step
    changed = {k: v.clone() for k, v in batch.items()}
    changed[bl.ACTION][:, 2] = -changed[bl.ACTION][:, 2]  # what the padded step k = 2 holds
    loss, info = policy.forward(batch)
    changed_loss, changed_info = policy.forward(changed)
    if padded_steps == "train":
        assert changed_info["td_loss"] != info["td_loss"]
        assert changed_info["margin_loss"] != info["margin_loss"]
    else:
        assert changed_loss.item() == loss.item()
        assert all(changed_info[k] == info[k] for k in ("td_loss", "margin_loss", "dominance_loss"))


def test_acting_state_survives_an_interrupting_evaluation():
    """An evaluation in the middle of an online episode must not wipe its frame history and ensemble."""
    cfg = make_config(image=False, frame_stack=3, action_sequence=4)
    policy = CQNASPolicy(cfg).eval()
    with torch.no_grad():
        policy.critic.advantage.head.weight.normal_()
        policy.critic_target.load_state_dict(policy.critic.state_dict())
    frames = [{bl.OBS_STATE: torch.randn(2, 4)} for _ in range(6)]
    reference = [policy.select_action(f) for f in frames]
    policy.reset()
    for f in frames[:3]:
        policy.select_action(f)
    saved = policy.acting_state()
    policy.reset()  # the evaluation: its own episodes from scratch
    for _ in range(5):
        policy.select_action({bl.OBS_STATE: torch.randn(2, 4)})
    policy.restore_acting_state(saved)
    resumed = [policy.select_action(f) for f in frames[3:]]
    for a, b in zip(resumed, reference[3:]):
        assert torch.equal(a, b)


def test_batch_without_demos_and_episode_flags():
    cfg = make_config(image=False)
    policy = CQNASPolicy(cfg)
    batch = make_batch(cfg)
    batch[bl.DEMO][:] = False
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["margin_loss"] == 0.0
    del batch[bl.DEMO]  # no demo key, no metadata -> all demos
    assert policy.demo_flags(batch).all()


@pytest.mark.parametrize("execution", ["temporal_ensemble", "open_loop", "first_action"])
def test_select_action_modes_and_exploration(execution):
    cfg = make_config(execution=execution)
    policy = CQNASPolicy(cfg).eval()
    obs = {bl.OBS_STATE: torch.randn(3, 4), CAM: torch.rand(3, 3, 16, 16)}
    chunk = policy.predict_action_chunk(obs)
    assert chunk.shape == (3, cfg.action_sequence, 3) and chunk.abs().max() <= 1
    for _ in range(5):
        a = policy.select_action(obs)
        assert a.shape == (3, 3)
    assert len(policy._history[bl.OBS_STATE]) == cfg.frame_stack
    policy.exploration(True)
    b = policy.select_action(obs)
    assert b.shape == (3, 3) and b.abs().max() <= 1
    policy.reset()
    assert policy._history == {}


def test_with_one_action_per_sequence_every_execution_mode_runs_the_same_actions():
    """Why a K=1 run (CQN, the K=1 ablation) is evaluated once: its final evaluation is every mode's."""
    frames = [{bl.OBS_STATE: torch.randn(3, 4), CAM: torch.rand(3, 3, 16, 16)} for _ in range(6)]

    def rollout(k, execution, m=0.01):  # the same weights and the same random tie-breaks in every mode
        torch.manual_seed(0)
        config = make_config(action_sequence=k, execution=execution, temporal_ensemble_m=m)
        policy = CQNASPolicy(config).eval()
        return torch.stack([policy.select_action(f) for f in frames])

    first = rollout(1, "first_action")
    for execution, m in [("temporal_ensemble", 0.01), ("temporal_ensemble", 1.0), ("open_loop", 0.01)]:
        assert torch.equal(rollout(1, execution, m), first), execution
    assert not torch.equal(rollout(4, "open_loop"), rollout(4, "temporal_ensemble"))  # with K=4 they differ


def test_reset_envs_restarts_only_the_finished_env():
    cfg = make_config(execution="open_loop", frame_stack=2)
    policy = CQNASPolicy(cfg).eval()
    first = {bl.OBS_STATE: torch.randn(3, 4), CAM: torch.rand(3, 3, 16, 16)}
    second = {bl.OBS_STATE: torch.randn(3, 4), CAM: torch.rand(3, 3, 16, 16)}
    policy.select_action(first)
    policy.select_action(first)
    policy.reset_envs(torch.tensor([False, True, False]))
    policy.select_action(second)
    old, new = policy._history[bl.OBS_STATE]
    assert torch.equal(new, second[bl.OBS_STATE])
    assert torch.equal(old[1], second[bl.OBS_STATE][1])  # the reset env sees only its new episode
    assert torch.equal(old[[0, 2]], first[bl.OBS_STATE][[0, 2]])  # the others keep their history
    assert policy._open_loop.step.tolist() == [3, 1, 3]  # the reset env re-planned, the others run their plan


def test_save_load_identical_actions_and_strict_keys(tmp_path):
    cfg = make_config()
    policy = CQNASPolicy(cfg)
    _train(policy, make_batch(cfg), 3)  # move the target away from the online critic
    policy.save_pretrained(tmp_path)
    saved = set(load_file(str(tmp_path / "model.safetensors")))
    assert saved == set(policy.state_dict())
    assert any(k.startswith("critic_target.") for k in saved)
    loaded = CQNASPolicy.from_pretrained(tmp_path)
    assert set(loaded.state_dict()) == saved
    for k, v in policy.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    policy.eval()
    obs = {bl.OBS_STATE: torch.randn(2, 4), CAM: torch.rand(2, 3, 16, 16)}
    assert torch.equal(policy.predict_action_chunk(obs), loaded.predict_action_chunk(obs))


def _stats(cfg):
    return {
        bl.OBS_STATE: {"mean": torch.zeros(4) + 1, "std": torch.ones(4) * 2},
        bl.ACTION: {"min": torch.tensor([-2.0, 0.0, 1.0]), "max": torch.tensor([2.0, 1.0, 5.0])},
        CAM: {"mean": torch.zeros(3, 1, 1), "std": torch.ones(3, 1, 1)},
    }


def test_processors_round_trip_resize_and_save_load(tmp_path):
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action

    cfg = make_config(action_margin=0.2)
    pre, post = make_cqnas_pre_post_processors(cfg, dataset_stats=_stats(cfg))
    raw = torch.tensor([[-2.0, 0.0, 1.0], [2.0, 1.0, 5.0], [0.3, 0.5, 2.0]])
    out = pre({bl.OBS_STATE: torch.ones(3, 4) * 3, CAM: torch.rand(3, 3, 48, 48), bl.ACTION: raw})
    assert out[CAM].shape == (3, 3, 16, 16)
    assert torch.allclose(out[bl.OBS_STATE], torch.ones(3, 4), atol=1e-5)
    assert out[bl.ACTION].abs().max() <= 1 / 1.4 + 1e-5  # widened by 20% of the range on each side
    assert torch.allclose(post(out[bl.ACTION]), raw, atol=1e-5)
    window = pre(
        {
            bl.OBS_STATE: torch.ones(2, 5, 4),
            CAM: torch.randint(0, 255, (2, 5, 3, 480, 480), dtype=torch.uint8),
        }
    )
    assert window[CAM].shape == (2, 5, 3, 16, 16) and window[CAM].dtype == torch.uint8
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    pre2 = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    post2 = PolicyProcessorPipeline.from_pretrained(
        tmp_path, config_filename="policy_postprocessor.json",
        to_transition=policy_action_to_transition, to_output=transition_to_policy_action,
    )  # fmt: skip
    assert "cqnas_image_resize" in (tmp_path / "policy_preprocessor.json").read_text()
    out2 = pre2({bl.OBS_STATE: torch.ones(3, 4) * 3, CAM: torch.rand(3, 3, 48, 48), bl.ACTION: raw})
    assert torch.allclose(out2[bl.ACTION], out[bl.ACTION]) and out2[CAM].shape == (3, 3, 16, 16)
    assert torch.allclose(post2(out2[bl.ACTION]), raw, atol=1e-5)


def test_plugin_registration_and_lerobot_factory():
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import lerobot_policy_cqnas  # noqa: F401

    assert "cqnas" in PreTrainedConfig.get_known_choices()
    assert PreTrainedConfig.get_choice_class("cqnas") is CQNASConfig
    assert get_policy_class("cqnas") is CQNASPolicy
    cfg = make_config()
    pre, post = make_pre_post_processors(cfg, dataset_stats=_stats(cfg))
    assert any(type(s).__name__ == "ImageResizeProcessorStep" for s in pre.steps)


def test_config_delta_indices_and_validation():
    cfg = make_config(frame_stack=3, action_sequence=4, backup="chunked")
    assert cfg.observation_delta_indices == list(range(-2, 5))
    assert cfg.action_delta_indices == [0, 1, 2, 3] and cfg.reward_delta_indices == [0, 1, 2, 3]
    assert make_config(backup="n_step", n_step=3).reward_delta_indices == [0, 1, 2]
    assert make_config().horizon == 1
    with pytest.raises(ValueError, match="backup"):
        make_config(backup="two_step")
    with pytest.raises(ValueError, match="execution"):
        make_config(execution="closed_loop")
    with pytest.raises(ValueError, match="padded_steps"):
        make_config(padded_steps="drop")
    cfg = make_config()
    cfg.output_features = {}
    with pytest.raises(ValueError, match="action"):
        cfg.validate_features()
