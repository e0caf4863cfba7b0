"""gym-aloha transfer-cube demonstrations: the scripted expert, its joint-space replay, the noise tracker and
cqnas-datagen --suite=aloha writing a LeRobot v3 dataset in LeRobot's aloha layout."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from cqnas_lerobot.datagen.aloha import STEP_SCALE, NoisyJointTracker
from cqnas_lerobot.datagen.aloha_expert import EXPERT_STEPS, run_expert
from cqnas_lerobot.datagen.cli import main
from cqnas_lerobot.datagen.config import GenerateConfig
from cqnas_lerobot.datagen.noise import HumanNoise, get_preset
from cqnas_lerobot.envs.aloha_env import AlohaEnv

REPO = Path(__file__).resolve().parents[2]
PRESET = REPO / "datasets_cfg/aloha_transfer_cube_noisy.yaml"


def test_expert_solves_a_seeded_episode_and_its_joint_replay_does_too():
    expert = run_expert("transfer_cube", seed=4)
    assert expert.success and expert.success_step < 300, expert.success_step
    assert expert.joint_targets.shape == (EXPERT_STEPS, 14)
    grippers = expert.joint_targets[:, [6, 13]]
    assert grippers.min() >= 0.0 and grippers.max() <= 1.0 and grippers.min() < 0.05  # commands: closed = 0

    env = AlohaEnv("transfer_cube", image_size=16)
    env.reset(seed=4)
    np.testing.assert_allclose(env.object_pose(), expert.object_pose, atol=1e-9)  # same cube pose
    steps = 0
    for target in expert.joint_targets:
        _, reward, terminated, truncated, info = env.step(target)
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert terminated and info["is_success"] and reward == 1.0, (steps, info)
    assert abs(steps - expert.success_step) <= 10


def test_insertion_expert_inserts_the_peg_in_the_end_effector_sim():
    expert = run_expert("insertion", seed=1)
    assert expert.success and expert.success_step < EXPERT_STEPS, expert.success_step
    assert expert.object_pose.shape == (14,)  # peg and socket


def test_noise_tracker_is_exact_when_clean_and_corrects_its_drift_when_noisy():
    t = np.linspace(0, 1, 300)[:, None]
    targets = np.hstack([np.sin(3 * t + k) for k in range(14)])  # a smooth 14-dim joint trajectory
    for preset in ("clean", "noisy"):
        noise = HumanNoise(replace(get_preset(preset), motion_dims=12), action_dim=14)
        tracker = NoisyJointTracker(noise)
        noise.reset(np.random.default_rng(0))
        noise.skill = 0.3  # the worst operator of the noisy preset
        tracker.reset(targets[0])
        executed = np.stack([tracker(q) for q in targets])
        error = np.abs(executed - targets)[:, :12] / STEP_SCALE[0]  # in units of one full-speed step
        if preset == "clean":
            np.testing.assert_allclose(executed, targets, atol=1e-6)
        else:
            assert error.mean() > 0.1  # noticeably noisy ...
            # ... but it tracks the expert: errors stay those of a few steps (overshoots, hesitations), no
            # random-walk drift (integrating the same noise open loop ends ~10x further off)
            assert error.mean() < 0.5 and error[-50:].mean() < 0.5 and error.max() < 10, error.max()


def test_datagen_writes_a_lerobot_dataset_in_aloha_layout(tmp_path):
    root = tmp_path / "ds"
    summary = tmp_path / "summary.json"
    rc = main(
        [
            f"--config_path={PRESET}",
            "--num_episodes=1",
            "--image_size=32",
            "--use_videos=false",
            "--seed=2",
            f"--dataset.root={root}",
            "--dataset.repo_id=local/t",
            f"--summary_path={summary}",
        ]
    )
    assert rc == 0
    ds = LeRobotDataset("local/t", root=root)
    assert ds.fps == 50 and ds.num_episodes == 1 and ds.meta.robot_type == "aloha"
    assert ds.meta.features["observation.state"]["shape"] == (14,)
    assert ds.meta.features["action"]["shape"] == (14,)
    assert ds.meta.features["observation.images.top"]["shape"] == (32, 32, 3)
    for key in ("next.reward", "next.done", "next.success"):
        assert key in ds.meta.features
    last = ds[len(ds) - 1]
    assert tuple(last["observation.images.top"].shape) == (3, 32, 32)
    assert bool(last["next.success"]) and bool(last["next.done"]) and float(last["next.reward"]) == 1.0
    assert float(ds[0]["next.reward"]) == 0.0
    assert 150 < len(ds) < 300  # the expert hands the cube over at ~step 215
    assert '"expert_success_rate": 1.0' in summary.read_text()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(task="push-v3"), "--task"),
        (dict(cameras=["top", "angle"]), "--cameras"),
        (dict(suite="x"), "--suite"),
    ],
)
def test_bad_aloha_settings_fail_before_any_work(kwargs, field):
    with pytest.raises(ValueError, match=field):
        GenerateConfig(**{"suite": "aloha", "task": "transfer_cube", "cameras": ["top"], **kwargs})
