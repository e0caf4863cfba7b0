"""Real end-to-end cqnas-train runs on reach-v3 (state): offline, online, export, resume after kill -9, and a
2-process launch (torchrun, gloo on the CPU: the data-parallel offline phase `accelerate launch --multi_gpu` gives
on several GPUs, then the online phase on the main process)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.train.checkpoint import BUFFER_FILE, PRETRAINED_DIR, TRAINING_STATE_DIR, load_counters
from cqnas_lerobot.train.checkpoint_manifest import MANIFEST_FILE, damage
from cqnas_lerobot.train.cli import train
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.export import push_policy
from cqnas_lerobot.train.run_log import read_jsonl

TINY_POLICY = dict(
    frame_stack=1, action_sequence=4, hidden_dim=64, feature_dim=32, device="cpu", push_to_hub=False
)


def tiny_config(dataset, out: Path, **overrides) -> CQNASTrainConfig:
    kwargs = dict(
        dataset=dataset,
        env=CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=60),
        policy=CQNASConfig(**TINY_POLICY),
        output_dir=out,
        offline_steps=30,
        online_steps=120,
        batch_size=32,
        eval_episodes=2,
        video_episodes=1,
        log_freq=10,
        seed=3,
    )
    kwargs.update(overrides)
    return CQNASTrainConfig(**kwargs)


def test_offline_online_export_end_to_end(reach_state_dataset, tmp_path):
    out = tmp_path / "run"
    summary = train(tiny_config(reach_state_dataset, out, n_envs=2))  # 2 envs: per-env policy resets

    # what the user is told about exists: policy folder, curve, video, logs
    policy_dir = Path(summary["policy_dir"])
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json",
                 "train_config.json", "README.md"):  # fmt: skip
        assert (policy_dir / name).is_file(), name
    assert Path(summary["learning_curve"]).stat().st_size > 10_000
    assert summary["videos"] and Path(summary["videos"][0]).stat().st_size > 1000
    evals = read_jsonl(out / "eval.jsonl")
    assert [e["phase"] for e in evals] == ["offline", "online"] and all(e["final"] for e in evals)
    metrics = read_jsonl(out / "metrics.jsonl")
    assert {m["phase"] for m in metrics} == {"offline", "online"}
    assert summary["online_steps"] == 120 and summary["updates"] == 30 + 120
    assert summary["online_episodes"] >= 2  # 60-step episodes

    # no network here: pushing fails with a message that names the repo and where the policy is, and
    # leaves the export untouched
    before = {p.name: p.stat().st_size for p in policy_dir.iterdir()}
    with pytest.raises(RuntimeError, match=f"'user/cqnas-test'.*{policy_dir}"):
        push_policy(policy_dir, "user/cqnas-test")
    assert {p.name: p.stat().st_size for p in policy_dir.iterdir()} == before

    # export then import: same weights (target critic included) and the same greedy actions
    loaded = CQNASPolicy.from_pretrained(policy_dir).eval()
    saved = load_file(policy_dir / "model.safetensors")
    assert set(saved) == set(loaded.state_dict()) and any(k.startswith("critic_target.") for k in saved)
    ckpt_weights = load_file(out / "checkpoints" / "last" / PRETRAINED_DIR / "model.safetensors")
    for key, value in saved.items():
        torch.testing.assert_close(value, ckpt_weights[key], rtol=0, atol=0)
    obs = {"observation.state": torch.randn(3, 39)}
    twin = CQNASPolicy.from_pretrained(policy_dir).eval()
    torch.manual_seed(0)  # bins still tied after a few updates are broken at random (the paper's rule)
    expected = loaded.predict_action_chunk(obs)
    torch.manual_seed(0)
    torch.testing.assert_close(twin.predict_action_chunk(obs), expected, rtol=0, atol=0)


def test_success_relabels_online_episode_as_demo(reach_state_dataset, tmp_path):
    from cqnas_lerobot.train.cli import Trainer
    from cqnas_lerobot.train.rollout import EpisodeRecord

    trainer = Trainer(tiny_config(reach_state_dataset, tmp_path / "r"))
    for success in (False, True):
        record = EpisodeRecord()
        for t in range(5):
            record.add(
                {"observation.state": np.zeros(39, np.float32)},
                np.zeros(4, np.float32),
                float(success and t == 4),
            )
        trainer.store_episode(record, success)
    online = trainer.replay.online
    assert online.num_episodes == 2 and online.num_demo_episodes == 1
    assert set(online.demo_frames.tolist()) == set(range(5, 10))
    assert trainer.state.online_successes == 1


def run_cli(args, **popen):
    cmd = [sys.executable, "-m", "cqnas_lerobot.train.cli", *args]
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen
    )


def test_kill_9_during_online_phase_then_resume(reach_state_dataset, tmp_path):
    out = tmp_path / "run"
    ds = reach_state_dataset
    args = [
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--env.task=reach-v3", "--env.obs_type=state", "--env.episode_length=60",
        "--policy.type=cqnas", *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items()],
        f"--output_dir={out}", "--offline_steps=20", "--online_steps=100000", "--save_freq=40",
        "--batch_size=16", "--eval_episodes=1", "--video_episodes=0", "--log_freq=10",
    ]  # fmt: skip
    proc = run_cli(args)
    last = out / "checkpoints" / "last"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        # killed once a metrics row was logged after the checkpoint (the resume must not repeat it)
        if last.exists() and int(last.resolve().name.split("_")[1]) >= 120:
            logged = [m["update"] for m in read_jsonl(out / "metrics.jsonl")]
            if logged and logged[-1] > int(last.resolve().name.split("_")[0]):
                break
        time.sleep(0.2)
    assert proc.poll() is None, proc.stdout.read()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()

    # no half checkpoint: every checkpoint folder is complete, `last` points at one
    for folder in (out / "checkpoints").iterdir():
        if folder.name.startswith(".") or folder.name == "last":
            continue
        for name in (
            MANIFEST_FILE,
            f"{TRAINING_STATE_DIR}/run_state.json",
            f"{TRAINING_STATE_DIR}/optimizer_state.safetensors",
            BUFFER_FILE,
            f"{PRETRAINED_DIR}/model.safetensors",
            f"{PRETRAINED_DIR}/config.json",
        ):
            assert (folder / name).is_file(), (folder, name)
        assert damage(folder) is None, folder  # every file as its manifest says
    before = load_counters(last)
    buffer_before = int(np.load(last / BUFFER_FILE)["episode_lengths"].sum())
    assert before["env_step"] >= 120 and buffer_before > 0

    resumed = run_cli(
        [
            f"--config_path={out / 'train_config.json'}",
            "--resume=true",
            f"--online_steps={before['env_step'] + 40}",
        ]
    )
    output, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, output
    assert f"at update {before['update']}, env step {before['env_step']}" in output  # the restored counters
    updates = [m["update"] for m in read_jsonl(out / "metrics.jsonl")]
    assert updates == sorted(set(updates)), updates  # cut back to the checkpoint: no row repeated
    kept = [p for p in (out / "checkpoints").iterdir() if not p.name.startswith(".") and p.name != "last"]
    assert len(kept) == 2  # keep_checkpoints=2 (each holds the online buffer)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["online_steps"] == before["env_step"] + 40
    assert summary["updates"] == before["update"] + 40  # utd 1: the counter continued, no restart
    final_state = load_counters(last)
    assert final_state["online_episodes"] >= before["online_episodes"]
    assert int(np.load(last / BUFFER_FILE)["episode_lengths"].sum()) >= buffer_before
    # the evaluation history continued: the offline evaluation from before the kill is still first
    assert final_state["evals"][: len(before["evals"])] == before["evals"]
    assert final_state["evals"][-1]["phase"] == "online" and final_state["evals"][-1]["final"]


def test_state_dicts_equal_after_restore(reach_state_dataset, tmp_path):
    from cqnas_lerobot.train.cli import Trainer
    from cqnas_lerobot.train.run_log import RunLog

    cfg = tiny_config(reach_state_dataset, tmp_path / "r")
    first = Trainer(cfg)
    for _ in range(5):
        first.update()
    first.state.env_step = 17
    checkpoint = first.save()
    second = Trainer(tiny_config(reach_state_dataset, tmp_path / "r", resume=True))
    second.log = RunLog(tmp_path / "r", {}, False, False, "")
    second.restore(checkpoint)
    a, b = first.policy.state_dict(), second.policy.state_dict()
    assert set(a) == set(b)
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    opt_a, opt_b = first.optimizer.state_dict(), second.optimizer.state_dict()
    for index, state in opt_a["state"].items():
        torch.testing.assert_close(state["exp_avg"], opt_b["state"][index]["exp_avg"], rtol=0, atol=0)
    assert second.state == first.state  # counters and evaluations
    assert first.state.rng.random() == second.state.rng.random()


def test_two_process_offline_phase_then_online_on_main(reach_state_dataset, tmp_path):
    out, ds = tmp_path / "run", reach_state_dataset
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
        "-m", "cqnas_lerobot.train.cli",
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--env.task=reach-v3", "--env.obs_type=state", "--env.episode_length=60",
        "--policy.type=cqnas", *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items()],
        f"--output_dir={out}", "--offline_steps=20", "--online_steps=60", "--save_freq=10", "--eval_freq=10",
        "--keep_checkpoints=0",
        "--batch_size=8", "--eval_episodes=1", "--video_episodes=0", "--log_freq=5",
    ]  # fmt: skip
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=400)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output[-4000:]
    assert "2 processes, weights identical on all" in output

    # logs come from the main process only: one row per logged update, each saying 2 x (8 + 8) samples
    offline = [m for m in read_jsonl(out / "metrics.jsonl") if m["phase"] == "offline"]
    assert [m["update"] for m in offline] == [5, 10, 15, 20]
    assert all(m["processes"] == 2 and m["samples_per_update"] == 32 for m in offline)
    evals = read_jsonl(out / "eval.jsonl")
    online = [("online", 20 + step) for step in (10, 20, 30, 40, 50, 60)]  # every 10 env steps, utd 1
    assert [(e["phase"], e["update"]) for e in evals] == [("offline", 10), ("offline", 20), *online]

    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == 80 and summary["online_steps"] == 60
    checkpoints = sorted(p.name for p in (out / "checkpoints").iterdir() if p.name != "last")
    assert checkpoints == ["0000010_0000000", "0000020_0000000"] + [
        f"{20 + step:07d}_{step:07d}" for step in (10, 20, 30, 40, 50, 60)
    ]  # written once each, by the main process
    CQNASPolicy.from_pretrained(Path(summary["policy_dir"]))


def test_training_modules_leave_the_matplotlib_backend_alone(tmp_path):
    """A notebook imports the trainer and analysis code after choosing its own backend: importing them must
    not switch it to Agg (plt.show would then draw nothing), and the learning curve still draws."""
    code = (
        "import matplotlib; matplotlib.use('svg')\n"
        "import cqnas_lerobot.train.trainer, cqnas_lerobot.analysis.curves\n"
        "from cqnas_lerobot.train.run_log import plot_learning_curve\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
        f"plot_learning_curve([{{'phase': 'offline', 'update': 5, 'env_step': 0, 'success_rate': 0.5}}], "
        f"__import__('pathlib').Path({str(tmp_path / 'c.png')!r}))\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "MPLBACKEND": ""})
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
