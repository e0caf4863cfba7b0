"""An episode that its env ends on a failure gets no bootstrap past its end: the rollout records the
termination (not only successes), the online replay stores it, and the update's loss reads the sampler's
`terminal` flag through LeRobot's preprocessor (without it the loss would fall back to `demo`)."""

import gymnasium as gym
import numpy as np
import torch
from test_train_e2e import tiny_config

from cqnas_lerobot.batch_layout import DEMO, OBS_STATE, TERMINAL
from cqnas_lerobot.envs.lerobot_envs import OnlineEnvs
from cqnas_lerobot.train.replay import ONLINE_EPISODE_INDEX
from cqnas_lerobot.train.rollout import EpisodeRecord, rollout_step


def failed_episode() -> tuple[EpisodeRecord, bool]:
    """One episode of MuJoCo's InvertedPendulum under random pushes: it terminates when the pole falls."""
    envs = OnlineEnvs(
        gym.make_vec("InvertedPendulum-v5", num_envs=1, vectorization_mode="sync"),
        max_episode_steps=1000,
        sparse_success_reward=False,
    )
    obs, _ = envs.reset(seed=0)
    records, rng = [EpisodeRecord()], np.random.default_rng(0)
    for _ in range(1000):
        action = rng.uniform(-3, 3, size=(1, 1)).astype(np.float32)
        obs, finished, _ = rollout_step(envs, obs, action, records, to_frames=lambda o: {OBS_STATE: o})
        if finished:
            _, record, success = finished[0]
            return record, success
    raise AssertionError("the pendulum never fell")


def test_failure_termination_reaches_the_loss(reach_state_dataset, tmp_path):
    from cqnas_lerobot.train.cli import Trainer

    record, success = failed_episode()
    assert record.terminated and not success and record.final_frame is None and len(record) < 1000

    trainer = Trainer(tiny_config(reach_state_dataset, tmp_path / "r"))
    online = trainer.replay.online
    # the same termination on short episodes of the dataset's shapes (39-d state, 4-d action): every row's
    # bootstrap frame lies past the end, where terminal (no bootstrap) and time limit (bootstrap) differ
    rng = np.random.default_rng(1)
    for _ in range(30):
        failure = EpisodeRecord(terminated=True)
        for _ in range(2):
            failure.add({OBS_STATE: rng.normal(size=39).astype(np.float32)}, rng.uniform(-1, 1, 4), 0.0)
        trainer.store_episode(failure, success=False)
    assert online.gather(online.frames[:1])[TERMINAL].item()

    seen = {}
    sample, model = trainer.replay.sample, trainer.model

    def sample_spy(*a, **kw):
        seen["raw"] = sample(*a, **kw)
        return seen["raw"]

    def model_spy(batch, **kwargs):
        seen["batch"] = batch
        return model(batch, **kwargs)

    trainer.replay.sample, trainer.model = sample_spy, model_spy
    for _ in range(20):  # until a batch holds rows of the failed episode
        trainer.update()
        raw = seen["raw"]
        failed = raw["episode_index"] >= ONLINE_EPISODE_INDEX
        if failed.any():
            break
    assert failed.any()
    batch = seen["batch"]
    assert torch.equal(batch[TERMINAL].cpu(), raw[TERMINAL])
    assert batch[TERMINAL][failed].all() and not batch[DEMO][failed].any()  # terminal and demo disagree
    # and the loss depends on it: read as `demo` (the key dropped), those rows would be bootstrapped
    with torch.no_grad():
        trainer.policy.eval()
        torch.manual_seed(0)
        with_terminal = trainer.policy(batch)[1]["td_loss"]
        torch.manual_seed(0)
        without = trainer.policy({k: v for k, v in batch.items() if k != TERMINAL})[1]["td_loss"]
    assert with_terminal != without
