"""A stop resumes to exactly the run an uninterrupted one makes (issue 27 item 4): a SIGINT / SIGTERM in the
online phase, async envs included, is taken at the end of the env step it came in, so the checkpoint holds
every update owed for the env steps taken; the resumed run ends with the same update count and env steps.
The stop's last line says what is saved and how to resume: no traceback, no progress bar after it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import cli
from cqnas_lerobot.train.run_log import read_jsonl

REPO = Path(__file__).resolve().parents[2]
TINY_POLICY = dict(
    frame_stack=1, action_sequence=2, hidden_dim=32, feature_dim=16, device="cpu", push_to_hub=False
)
OFFLINE = 30


def cli_args(dataset, out, online_steps: int) -> list[str]:
    ds = dataset
    return [
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.camera_keys=[]",
        "--dataset.success_from=column", "--env.task=reach-v3", "--env.obs_type=state",
        "--env.episode_length=15", "--policy.type=cqnas", *[f"--policy.{k}={v}" for k, v in TINY_POLICY.items()],
        f"--output_dir={out}", f"--offline_steps={OFFLINE}", f"--online_steps={online_steps}", "--n_envs=2",
        "--async_envs=true", "--batch_size=8", "--eval_episodes=1", "--video_episodes=0", "--log_freq=4",
        "--seed=5",
    ]  # fmt: skip


def non_empty(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_a_stop_between_the_updates_of_an_env_step_resumes_to_80_updates(
    reach_state_dataset, tmp_path, monkeypatch, capfd
):
    """The issue's run (--online_steps=50 --n_envs=2 --async_envs=true: 30 + 50 = 80 updates uninterrupted).
    SIGTERM arrives during the first of the two updates an env step owes (deterministically: sent from
    inside that update); it used to save the env step without its second update, and the resume ended at 78."""
    out = tmp_path / "run"
    original = cli.Trainer.update
    sent = []

    def update(self):
        if self.state.update == OFFLINE + 8 and not sent:  # env step 10 of 50: its updates 39 and 40
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)
        return original(self)

    monkeypatch.setattr(cli.Trainer, "update", update)
    monkeypatch.setattr(sys, "argv", ["cqnas-train", *cli_args(reach_state_dataset, out, 50)])
    with pytest.raises((SystemExit, KeyboardInterrupt)) as stopped:
        cli.main()
    err = capfd.readouterr().err
    stop_state = ckpt.load_counters(ckpt.latest_checkpoint(out))

    monkeypatch.setattr(cli.Trainer, "update", original)
    monkeypatch.setattr(
        sys, "argv", ["cqnas-train", f"--config_path={out / 'train_config.json'}", "--resume=true"]
    )
    cli.main()
    summary = json.loads((out / "summary.json").read_text())
    # as the uninterrupted run: 30 + 50 updates, 50 env steps
    assert (summary["updates"], summary["online_steps"]) == (80, 50), (stop_state, summary["updates"])
    assert (stop_state["update"], stop_state["env_step"]) == (40, 10)  # the env step with all its updates

    assert sent and isinstance(stopped.value, SystemExit) and stopped.value.code == 143, err[-3000:]
    last = non_empty(err)[-1]
    assert last.startswith("cqnas-train: stopped by SIGTERM at update 40, env step 10: saved in "), last
    assert last.endswith(f"resume with: cqnas-train --config_path={out / 'train_config.json'} --resume=true")
    assert "Traceback" not in err


def run_cli(args: list[str]) -> subprocess.Popen:
    """cqnas-train in its own process group (a terminal's Ctrl-C reaches the whole group: env workers too),
    with the default SIGINT handling (a shell that starts pytest in the background ignores SIGINT for it)."""
    return subprocess.Popen(
        [sys.executable, "-m", "cqnas_lerobot.train.cli", *args],
        env=dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1", PYTHONPATH=str(REPO)),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip


def test_ctrl_c_in_the_online_phase_with_async_envs_ends_with_the_resume_line(reach_state_dataset, tmp_path):
    """Ctrl-C as a terminal sends it, to the process group (the async env workers too), mid online phase.
    The online phase is long enough (~15 s idle) that a busy CI machine's scheduling cannot let it end first."""
    out, online_steps = tmp_path / "run", 1000
    proc = run_cli(cli_args(reach_state_dataset, out, online_steps))
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        rows = read_jsonl(out / "metrics.jsonl") if (out / "metrics.jsonl").exists() else []
        if any(r["phase"] == "online" for r in rows):
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.stdout.read()
    os.killpg(proc.pid, signal.SIGINT)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, output[-3000:]
    last = non_empty(output)[-1]
    assert last.startswith("cqnas-train: stopped by SIGINT at update "), output[-3000:]
    assert "--resume=true" in last
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output[-3000:]
    state = ckpt.load_counters(ckpt.latest_checkpoint(out))
    assert 0 < state["env_step"] < online_steps
    assert state["update"] == OFFLINE + state["env_step"]  # utd 1: every update owed is in the checkpoint

    resumed = run_cli([f"--config_path={out / 'train_config.json'}", "--resume=true"])
    output, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, output[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["updates"], summary["online_steps"]) == (OFFLINE + online_steps, online_steps)
