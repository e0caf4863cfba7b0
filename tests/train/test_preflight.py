"""Dataset, policy and env are compared before any training (issue 13 item 1): a mismatch is refused in
seconds with one line naming both shapes and the flag; and an error after work began leaves a checkpoint
that `--resume=true` continues from."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dataset_factory import write_dataset
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.configs.policies import PreTrainedConfig

from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.train.cli import Trainer, train
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.preflight import FeatureMismatchError

REPO = Path(__file__).resolve().parents[2]
TINY_POLICY = dict(
    frame_stack=1, action_sequence=4, hidden_dim=64, feature_dim=32, device="cpu", push_to_hub=False
)


def own_dataset(root: Path, **kwargs) -> DatasetConfig:
    write_dataset(root, [6, 5], **kwargs)
    return DatasetConfig(repo_id="test/ds", root=str(root), success_from="all")


def no_update(self):
    raise AssertionError("an update ran before the mismatch was refused")


def refused(cfg: CQNASTrainConfig, *expected: str) -> None:
    """train(cfg) must refuse before any update (the old failure came after training), naming every
    `expected` piece."""
    with pytest.MonkeyPatch.context() as patch, pytest.raises(FeatureMismatchError) as err:
        patch.setattr(Trainer, "update", no_update)
        train(cfg)
    message = str(err.value)
    assert "\n" not in message
    for piece in expected:
        assert piece in message, (piece, message)
    assert not (Path(cfg.output_dir) / "checkpoints").exists()  # refused before training, nothing to keep


def config(dataset, out, env, **overrides) -> CQNASTrainConfig:
    kwargs = dict(dataset=dataset, env=env, policy=CQNASConfig(**TINY_POLICY), output_dir=out,
                  offline_steps=5000, online_steps=0, batch_size=16, eval_episodes=1,
                  video_episodes=0)  # fmt: skip
    return CQNASTrainConfig(**{**kwargs, **overrides})


def test_state_size_the_env_lacks(tmp_path):
    ds = own_dataset(tmp_path / "ds", state_dim=7, camera=None)  # a 7-dim state against Meta-World's 39
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state")
    refused(config(ds, tmp_path / "run", env), "observation.state", "(7,)", "(39,)", "--env.state_type")


def test_39_dim_state_against_the_hand_state(tmp_path):
    ds = own_dataset(tmp_path / "ds", state_dim=39, camera=None)
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", state_type="hand")
    refused(config(ds, tmp_path / "run", env), "(39,)", "(4,)", "--env.state_type=full")


def test_camera_the_env_lacks(tmp_path):
    ds = own_dataset(tmp_path / "ds", state_dim=39, camera="topcam")
    env = CQNASMetaWorldEnvConfig(task="reach-v3", cameras=["topcam"], image_size=32)
    refused(config(ds, tmp_path / "run", env), "topcam", "does not exist", "--env.")


def test_camera_the_dataset_has_but_the_env_does_not_give(tmp_path):
    ds = own_dataset(tmp_path / "ds", state_dim=39, camera="wrist")
    env = CQNASMetaWorldEnvConfig(task="reach-v3", cameras=["corner2"], image_size=32)
    refused(config(ds, tmp_path / "run", env), "observation.images.wrist", "--env.cameras=[wrist]")


def test_action_size_the_env_lacks(tmp_path):
    ds = own_dataset(tmp_path / "ds", state_dim=39, camera=None, action_dim=6)
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state")
    refused(config(ds, tmp_path / "run", env), "action", "(6,)", "(4,)")


def test_policy_path_whose_inputs_differ_from_the_dataset(tmp_path):
    features = {"observation.state": PolicyFeature(FeatureType.STATE, (39,))}
    policy_dir = tmp_path / "policy"
    CQNASPolicy(
        CQNASConfig(**TINY_POLICY, input_features=features,
                    output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))})
    ).save_pretrained(policy_dir)  # fmt: skip
    policy = PreTrainedConfig.from_pretrained(policy_dir)
    policy.pretrained_path = policy_dir
    ds = own_dataset(tmp_path / "ds", state_dim=7, camera=None)
    env = CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state")
    refused(config(ds, tmp_path / "run", env, policy=policy), f"--policy.path={policy_dir}", "(39,)", "(7,)")


def run_cli(args, **popen):
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    return subprocess.Popen(
        [sys.executable, "-m", "cqnas_lerobot.train.cli", *args],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen,
    )  # fmt: skip


def test_readme_pixel_preset_on_a_39_dim_dataset_is_refused_before_training(tmp_path):
    """The issue's case: policies/drawer_open_pixels.json (4-dim hand state) on cqnas-datagen's default
    39-dim pixel dataset trained the whole offline phase, then died at the first evaluation."""
    ds = own_dataset(tmp_path / "ds", state_dim=39, camera="corner2", image_hw=(84, 84))
    out = tmp_path / "run"
    t0 = time.perf_counter()
    proc = run_cli([
        "--config_path=policies/drawer_open_pixels.json", f"--dataset.root={ds.root}",
        f"--dataset.repo_id={ds.repo_id}", "--dataset.success_from=all", f"--output_dir={out}",
        "--offline_steps=20", "--online_steps=20", "--eval_episodes=1", "--video_episodes=0",
    ])  # fmt: skip
    output, _ = proc.communicate(timeout=300)
    seconds = time.perf_counter() - t0
    assert proc.returncode != 0
    line = next(x for x in output.splitlines() if "observation.state: the dataset" in x)
    assert "(39,)" in line and "(4,)" in line and "--env.state_type=full" in line, line
    assert "offline:" not in output  # not one update
    assert not (out / "checkpoints").exists()
    print(f"cqnas-train refused after {seconds:.1f} s (process start included): {line}")


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_a_stop_mid_run_leaves_a_checkpoint_that_resume_continues(reach_state_dataset, tmp_path, stop):
    """Ctrl-C, or SIGTERM (a scheduler's stop, `kill`, a timeout), saves the state reached."""
    out, ds = tmp_path / "run", reach_state_dataset
    args = [
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--env.task=reach-v3", "--env.obs_type=state",
        "--env.episode_length=60",
        "--policy.type=cqnas", *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items()],
        f"--output_dir={out}", "--offline_steps=1000000", "--online_steps=0", "--save_freq=0",
        "--batch_size=16", "--eval_episodes=1", "--video_episodes=0", "--log_freq=5",
    ]  # fmt: skip
    # A shell that starts pytest in the background ignores SIGINT for it, and children inherit that: give
    # the run the default handler back, as a terminal's Ctrl-C finds it.
    proc = run_cli(args, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    metrics, deadline = out / "metrics.jsonl", time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 3:  # >= 15 updates done
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.stdout.read()
    assert not (out / "checkpoints").exists()  # save_freq=0: no periodic checkpoint to fall back on
    proc.send_signal(stop)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert "--resume=true" in output, output[-3000:]

    from cqnas_lerobot.train.checkpoint import load_counters

    state = load_counters(out / "checkpoints" / "last")
    assert state["update"] >= 15 and state["env_step"] == 0
    resumed = run_cli([f"--config_path={out / 'train_config.json'}", "--resume=true",
                       f"--offline_steps={state['update'] + 5}"])  # fmt: skip
    output, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, output[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == state["update"] + 5  # continued from the saved update, not from 0
