"""Evaluation on N envs at once (`--eval_n_envs=N`: one batched forward per step, an env whose episode ends
starting the next pending one) must run the same held-out episodes as one env at a time: episode k on seed
eval_seed + k, the same greedy actions, so the same successes, returns and lengths. The one thing batching
changes is the random pick among tied bins (a level whose bins are all within 1e-4 draws one, and a batch
draws for all its envs at once), so the test breaks ties by the first bin to compare the rest exactly."""

import imageio.v3 as iio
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


def test_evaluation_on_n_envs_runs_the_same_episodes_as_one_env(reach_state_dataset, tmp_path, monkeypatch):
    cfg = CQNASTrainConfig(
        dataset=reach_state_dataset,
        env=CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=60),
        policy=CQNASConfig(**TINY_POLICY), output_dir=tmp_path / "run", offline_steps=0, online_steps=0,
        batch_size=32, eval_episodes=5, video_episodes=0, seed=3,
    )  # fmt: skip
    torch.manual_seed(0)  # the same network on every run: which episodes succeed early is fixed
    trainer = Trainer(cfg)
    for _ in range(100):  # away from the zero-initialised critic: some episodes succeed early
        trainer.update()
    trainer.policy.eval()
    monkeypatch.setattr(torch, "randint_like", lambda t, high: torch.zeros_like(t))  # ties: the first bin
    results, segments, steps = {}, {}, {}
    for n_envs in (1, 3):  # 5 episodes on 3 envs: 3 at once, then each env that finishes takes the next one
        envs, actor = trainer._make_envs(n_envs), Recording(trainer.actor, n_envs)
        torch.manual_seed(0)
        video = tmp_path / f"eval_{n_envs}.mp4"
        results[n_envs] = evaluate(actor, envs, 5, seed=cfg.eval_seed, video_path=video, video_episodes=2)
        envs.close()
        segments[n_envs], steps[n_envs] = actor.finished, len(actor.calls)
    one, refill = results[1], results[3]
    assert refill["successes"] == one["successes"] and refill["lengths"] == one["lengths"]
    np.testing.assert_allclose(refill["returns"], one["returns"], rtol=0, atol=1e-6)
    assert len(set(one["lengths"])) > 1  # some episodes end early: the refill order matters
    for ep, actions in enumerate(segments[1]):  # one env: its episodes in order
        matches = [s for s in segments[3] if len(s) == len(actions) and np.allclose(s, actions, atol=1e-5)]
        assert matches, f"episode {ep} was not run on the 3 envs"
    first_steps = {tuple(np.round(a[0], 4)) for a in segments[1]}
    assert len(first_steps) > 1  # the episodes start from different held-out states
    assert steps[1] == sum(one["lengths"])
    # the video: episodes 0 and 1 one after the other on one env; side by side (one per env) on 3
    frames = {n: iio.imread(tmp_path / f"eval_{n}.mp4", plugin="pyav") for n in (1, 3)}
    assert len(frames[1]) == sum(one["lengths"][:2]) and len(frames[3]) == max(one["lengths"][:2])
    assert frames[3].shape[2] == 2 * frames[1].shape[2]
    assert steps[3] == makespan(one["lengths"], 3)  # no env idles while an episode is pending


def makespan(lengths: list[int], n_envs: int) -> int:
    """Steps until the last episode ends when episode k goes to the first env that is free (lowest index)."""
    free_at = [0] * n_envs
    for length in lengths:
        env = min(range(n_envs), key=lambda i: (free_at[i], i))
        free_at[env] += length
    return max(free_at)


class Recording:
    """The actor, recording the env actions it returns, cut into each env's episodes at its resets."""

    def __init__(self, actor, n_envs: int):
        self.actor, self.calls, self.finished = actor, [], []
        self.running = [[] for _ in range(n_envs)]

    def reset(self, done=None):
        for i in range(len(self.running)) if done is None else np.flatnonzero(done):
            if self.running[i]:
                self.finished.append(np.stack(self.running[i]))
            self.running[i] = []
        return self.actor.reset(done)

    def __call__(self, obs, **kwargs):
        out = self.actor(obs, **kwargs)
        self.calls.append(np.array(out))
        for i, action in enumerate(out):
            self.running[i].append(np.array(action))
        return out
