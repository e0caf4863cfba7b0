"""The fixed-seed reference trace of cqnas-train: what a refactor of train/ or of the BC prior must not change.

Two runs on a 6-episode reach-v3 state dataset (cqnas-datagen), each 300 offline updates + 200 online env
steps: `plain` (the default critic: distributional, dueling, 1-step) and `bc_prior` (the campaign's state recipe:
scalar Q, 3-step, hard target copy every 100 updates, one update per two env steps, with a fixed-seed LeRobot
ACT as the BC prior, preference 0.01, the noise on the critic's own sequence as the campaign's hybrids). The trace is every metric cqnas-train logs every 10 updates and every
evaluation's per-episode outcomes.

Floating-point results depend on the CPU's instruction set (MKL and ATen pick kernels by it), so the trace is
made, and checked, in a subprocess with both pinned: MKL_CBWR=COMPATIBLE, ATEN_CPU_CAPABILITY=default.

    .venv/bin/python tests/train/reference_trace.py --write   # record (before a refactor), then commit
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TRACE_FILE = Path(__file__).with_name("reference_trace.json")
PINNED_ENV = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "default", "OMP_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}  # fmt: skip
TIMING_KEYS = {"updates_per_s", "env_steps_per_s", "wall_s", "time", "processes", "samples_per_update"}
CAMPAIGN_STATE_RECIPE = dict(use_dueling=False, use_distributional=False, backup="n_step", n_step=3,
                             critic_target_tau=1.0, critic_target_update_freq=100, padded_steps="mask")  # fmt: skip


def make_dataset(root: Path):
    from cqnas_lerobot.data.dataset_config import DatasetConfig
    from cqnas_lerobot.datagen.cli import generate
    from cqnas_lerobot.datagen.config import GenerateConfig

    dataset = DatasetConfig(
        repo_id="local/reach_state", root=str(root), camera_keys=[], success_from="column"
    )
    generate(GenerateConfig(task="reach-v3", num_episodes=6, noise="noisy", obs_type="state",
                            max_episode_steps=60, dataset=dataset))  # fmt: skip
    return dataset


def make_act(dataset, out: Path) -> Path:
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "policy"))
    from bc_factory import make_act_folder

    stats = json.loads((Path(dataset.root) / "meta" / "stats.json").read_text())
    stats = {
        k: {s: np.asarray(v, np.float32) for s, v in stats[k].items()}
        for k in ("action", "observation.state")
    }
    return make_act_folder(out, 39, 4, stats, chunk=8, seed=0)


def run_config(kind: str, dataset, work: Path):
    from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
    from cqnas_lerobot.policy import CQNASConfig
    from cqnas_lerobot.train.config import CQNASTrainConfig

    policy = dict(
        frame_stack=1, action_sequence=4, hidden_dim=64, feature_dim=32, device="cpu", push_to_hub=False
    )
    run = dict(utd_ratio=1.0)
    if kind == "bc_prior":
        policy |= CAMPAIGN_STATE_RECIPE | dict(
            bc_policy_path=str(make_act(dataset, work / "act")), bc_preference=0.01,
            bc_input_aliases=["observation.environment_state=observation.state"], exploration_noise="critic_sequence",
        )  # fmt: skip
        run = dict(utd_ratio=0.5)
    return CQNASTrainConfig(
        dataset=dataset, env=CQNASMetaWorldEnvConfig(task="reach-v3", obs_type="state", episode_length=60),
        policy=CQNASConfig(**policy), output_dir=work / kind, offline_steps=300, online_steps=200, batch_size=32,
        eval_freq=100, eval_episodes=2, video_episodes=0, save_freq=0, log_freq=10, seed=5, num_threads=1, **run,
    )  # fmt: skip


def trace_of_run(run_dir: Path) -> dict:
    from cqnas_lerobot.train.run_log import read_jsonl

    metrics = [
        {k: v for k, v in row.items() if k not in TIMING_KEYS}
        for row in read_jsonl(run_dir / "metrics.jsonl")
    ]
    evals = [
        {k: row.get(k) for k in ("phase", "update", "env_step", "success_rate", "successes", "bc_share")}
        for row in read_jsonl(run_dir / "eval.jsonl")
    ]
    return {"metrics": metrics, "evals": evals}


def make_trace(work: Path) -> dict:
    """Both runs in this process (call it under PINNED_ENV: see `pinned_trace`)."""
    import torch

    from cqnas_lerobot.train.cli import train

    torch.set_num_threads(1)
    dataset = make_dataset(work / "dataset")
    out = {}
    for kind in ("plain", "bc_prior"):
        train(run_config(kind, dataset, work))
        out[kind] = trace_of_run(work / kind)
    return out


def pinned_trace(work: Path) -> dict:
    """make_trace in a fresh interpreter with the instruction sets pinned; returns the trace."""
    out = work / "trace.json"
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import reference_trace as r, json, " \
           f"pathlib; json.dump(r.make_trace(pathlib.Path({str(work)!r})), open({str(out)!r}, 'w'))"  # fmt: skip
    env = {**os.environ, **PINNED_ENV}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=1500)
    if proc.returncode:
        raise RuntimeError(f"reference trace run failed:\n{proc.stderr[-4000:]}")
    return json.loads(out.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--write", action="store_true", help=f"write {TRACE_FILE.name} (else print the trace)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trace = pinned_trace(Path(tmp))
    text = json.dumps(trace, indent=1)
    if args.write:
        TRACE_FILE.write_text(text + "\n")
        print(f"wrote {TRACE_FILE}")
    else:
        print(text)


if __name__ == "__main__":
    main()
