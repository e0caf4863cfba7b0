"""cqnas-train with a BC prior (a LeRobot ACT folder) on reach-v3: proposals stored per frame, online episodes
with theirs, the export carrying the ACT inside it, and lerobot-eval running the hybrid from the export."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from bc_factory import make_act_folder, make_diffusion_folder

from cqnas_lerobot.batch_layout import BC_PROPOSAL
from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
from cqnas_lerobot.policy import CQNASConfig, CQNASPolicy
from cqnas_lerobot.policy.bc_prior import BC_FOLDER
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.trainer import Trainer

REPO = Path(__file__).resolve().parents[2]


def hybrid_config(dataset, bc: Path, out: Path, **policy) -> CQNASTrainConfig:
    """A small hybrid run on reach-v3 state: 10 offline updates, 70 online env steps, one evaluation episode;
    the BC policy at `bc` reads the state as its observation.environment_state too."""
    policy = CQNASConfig(frame_stack=1, action_sequence=4, hidden_dim=32, feature_dim=16, device="cpu",
                         push_to_hub=False, bc_policy_path=str(bc),
                         bc_input_aliases=["observation.environment_state=observation.state"], **policy)  # fmt: skip
    return CQNASTrainConfig(
        dataset=dataset, policy=policy, output_dir=out, offline_steps=10, online_steps=70, batch_size=16,
        eval_episodes=1, video_episodes=0, log_freq=10, seed=1,
        env=CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=60),
    )  # fmt: skip


@pytest.mark.timeout(1200)  # the suite's slowest test (training, export, a lerobot-eval subprocess)
def test_act_prior_trains_exports_and_runs_under_lerobot_eval(reach_state_dataset, tmp_path):
    stats = dataset_stats(reach_state_dataset)
    act = make_act_folder(tmp_path / "act", 39, 4, stats, chunk=8)
    cfg = hybrid_config(reach_state_dataset, act, tmp_path / "run")
    policy = cfg.policy
    trainer = Trainer(cfg)
    offline = trainer.replay.offline
    # every demo row has the ACT's first K actions, computed once at load (the target looks them up)
    expected = trainer.policy.bc.raw_proposals(offline.row_frames())
    torch.testing.assert_close(torch.from_numpy(offline.side_columns[BC_PROPOSAL]), expected)
    raw = trainer.replay.sample(8, np.random.default_rng(0))
    assert raw[BC_PROPOSAL].shape == (16, 1, 4, 4)  # [batch, samples, K, D]
    # lerobot-train's batches carry no stored proposal: it is proposed from o_{t+H}, the same numbers
    pre = trainer.pre({k: v for k, v in raw.items() if k != BC_PROPOSAL})
    slot = policy.frame_stack - 1 + policy.horizon
    torch.testing.assert_close(trainer.policy.bc.with_bootstrap_proposal(pre, slot)[BC_PROPOSAL],
                               trainer.policy.bc.to_critic(raw[BC_PROPOSAL]))  # fmt: skip
    summary = trainer.run()
    online = trainer.replay.online
    assert online.num_episodes >= 1  # its rows (frames and the final observation) have theirs too
    expected = trainer.policy.bc.raw_proposals(online.row_frames())
    torch.testing.assert_close(torch.from_numpy(online.side_columns[BC_PROPOSAL]), expected)

    export = Path(summary["policy_dir"])
    assert (export / BC_FOLDER / "model.safetensors").is_file() and (
        export / BC_FOLDER / "config.json"
    ).is_file()
    assert json.loads((export / "config.json").read_text())["bc_policy_path"] == BC_FOLDER
    loaded = CQNASPolicy.from_pretrained(export)
    frames = {"observation.state": np.random.default_rng(0).normal(size=(5, 39)).astype(np.float32)}
    torch.testing.assert_close(loaded.bc.raw_proposals(frames), trainer.policy.bc.raw_proposals(frames))
    metrics = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert any("bc_share_target" in m for m in metrics) and any("bc_share_acting" in m for m in metrics)

    assert lerobot_eval(export, tmp_path / "eval")["overall"]["n_episodes"] == 1


def lerobot_eval(export: Path, out: Path) -> dict:
    """lerobot-eval of the export in a fresh process, one reach-v3 episode; its eval_info.json."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-eval"), f"--policy.path={export}", "--env.type=cqnas_metaworld",
         "--env.task=reach-v3", "--env.episode_length=60", "--eval.n_episodes=1", "--eval.batch_size=1",
         f"--output_dir={out}", "--policy.device=cpu"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads((out / "eval_info.json").read_text())


def dataset_stats(dataset) -> dict:
    stats = json.loads((Path(dataset.root) / "meta" / "stats.json").read_text())
    return {
        k: {s: np.asarray(v, np.float32) for s, v in stats[k].items()}
        for k in ("action", "observation.state")
    }


@pytest.mark.timeout(1200)
def test_diffusion_prior_best_of_n_trains_exports_and_runs_under_lerobot_eval(reach_state_dataset, tmp_path):
    """A stochastic prior (LeRobot's Diffusion Policy, 2 DDIM steps): 4 chunks per stored frame, each a
    candidate, and the export runs under lerobot-eval with its Diffusion Policy inside."""
    bc = make_diffusion_folder(
        tmp_path / "diffusion", 39, 4, dataset_stats(reach_state_dataset), n_action_steps=4
    )
    trainer = Trainer(hybrid_config(reach_state_dataset, bc, tmp_path / "run", bc_samples=4))
    chunks = trainer.replay.offline.side_columns[BC_PROPOSAL]
    assert chunks.shape[1:] == (4, 4, 4)  # [rows, samples, K, D]
    assert not np.allclose(
        chunks[:, 0], chunks[:, 1]
    )  # samples of a stochastic policy, not one chunk 4 times
    export = Path(trainer.run()["policy_dir"])
    bc_config = json.loads((export / BC_FOLDER / "config.json").read_text())
    assert bc_config["type"] == "diffusion"
    assert lerobot_eval(export, tmp_path / "eval")["overall"]["n_episodes"] == 1


@pytest.mark.parametrize(
    "make_bc",
    [lambda *a: make_act_folder(*a, chunk=8), lambda *a: make_diffusion_folder(*a, n_action_steps=4)],
    ids=["act", "diffusion"],
)
def test_lerobot_train_offline_with_bc_prior(reach_state_dataset, tmp_path, make_bc):
    """lerobot-train --policy.type=cqnas --policy.bc_policy_path=<ACT or Diffusion Policy>: the offline phase with
    the prior (its proposals at o_{t+H} made per batch); the checkpoint carries the BC policy."""
    from lerobot.scripts import lerobot_train

    stats = dataset_stats(reach_state_dataset)
    bc = make_bc(tmp_path / "bc", 39, 4, stats)
    out = tmp_path / "lt"
    args = [
        "lerobot-train", "--policy.type=cqnas", f"--dataset.repo_id={reach_state_dataset.repo_id}",
        f"--dataset.root={reach_state_dataset.root}", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--policy.frame_stack=1", "--policy.action_sequence=4", "--policy.hidden_dim=32",
        f"--policy.bc_policy_path={bc}", "--policy.bc_input_aliases=[observation.environment_state=observation.state]",
        "--steps=3", "--batch_size=4", "--num_workers=0", "--save_freq=3", "--log_freq=1", f"--output_dir={out}",
    ]  # fmt: skip
    saved, sys.argv = sys.argv, args
    try:
        lerobot_train.main()
    finally:
        sys.argv = saved
    folder = out / "checkpoints" / "last" / "pretrained_model"
    assert (folder / BC_FOLDER / "model.safetensors").is_file()
    loaded = CQNASPolicy.from_pretrained(folder)
    assert loaded.bc.prior.policy.config.type == json.loads((bc / "config.json").read_text())["type"]
