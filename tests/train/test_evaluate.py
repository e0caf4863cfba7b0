"""Evaluation in lockstep batches (`--eval_n_envs=N`: one batched forward per step for N envs) must run the
same held-out episodes as one env at a time: episode i on seed eval_seed + i, the same greedy actions, so
the same successes, returns and lengths. The one thing batching changes is the random pick among tied bins
(a level whose bins are all within 1e-4 draws one, and a batch draws for all its envs at once), so the test
breaks ties by the first bin to compare the rest exactly."""

import numpy as np
import torch

from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.evaluate import evaluate
from cqnas_lerobot.train.trainer import Trainer

TINY_POLICY = dict(
    frame_stack=1, action_sequence=4, hidden_dim=64, feature_dim=32, device="cpu", push_to_hub=False
)


def test_lockstep_evaluation_runs_the_same_episodes_as_one_env(reach_state_dataset, tmp_path, monkeypatch):
    cfg = CQNASTrainConfig(
        dataset=reach_state_dataset,
        env=CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=40),
        policy=CQNASConfig(**TINY_POLICY), output_dir=tmp_path / "run", offline_steps=0, online_steps=0,
        batch_size=32, eval_episodes=5, video_episodes=0, seed=3,
    )  # fmt: skip
    trainer = Trainer(cfg)
    for _ in range(20):  # away from the zero-initialised critic
        trainer.update()
    trainer.policy.eval()
    monkeypatch.setattr(torch, "randint_like", lambda t, high: torch.zeros_like(t))  # ties: the first bin
    results, actions = {}, {}
    for n_envs in (1, 3):  # 5 episodes on 3 envs: a full batch, then a partial one (2 live, 1 idle)
        envs, actor = trainer._make_envs(n_envs), Recording(trainer.actor)
        torch.manual_seed(0)
        results[n_envs] = evaluate(actor, envs, 5, seed=cfg.eval_seed)
        envs.close()
        actions[n_envs] = per_episode(actor.calls, n_envs, results[n_envs]["lengths"])
    one, lockstep = results[1], results[3]
    assert lockstep["successes"] == one["successes"] and lockstep["lengths"] == one["lengths"]
    np.testing.assert_allclose(lockstep["returns"], one["returns"], rtol=0, atol=1e-6)
    for ep, (a, b) in enumerate(zip(actions[1], actions[3], strict=True)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-5, err_msg=f"episode {ep}")
    first_steps = {tuple(np.round(a[0], 4)) for a in actions[1]}
    assert len(first_steps) > 1  # the episodes start from different held-out states


class Recording:
    """The actor, recording the env actions it returns (one [n_envs, D] array per lockstep step)."""

    def __init__(self, actor):
        self.actor, self.calls = actor, []

    def reset(self, *args, **kwargs):
        return self.actor.reset(*args, **kwargs)

    def __call__(self, obs, **kwargs):
        out = self.actor(obs, **kwargs)
        self.calls.append(np.array(out))
        return out


def per_episode(calls: list[np.ndarray], n_envs: int, lengths: list[int]) -> list[np.ndarray]:
    """Each episode's actions: column j of its lockstep group's steps, up to its length."""
    out, t = [], 0
    for first in range(0, len(lengths), n_envs):
        group = lengths[first : first + n_envs]
        steps = np.stack(calls[t : t + max(group)])
        out += [steps[:length, j] for j, length in enumerate(group)]
        t += max(group)
    assert t == len(calls)
    return out
