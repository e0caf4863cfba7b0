"""Evaluation cost of an exported CQN-AS policy: the same held-out episodes stepped by 1 env at a time (one
batch-1 forward per env step) or by N envs at once (one batch-N forward per step, `--eval_n_envs=N`; an env
whose episode ends starts the next pending one). Evaluation is a large part of a short run's wall-clock (20
episodes every eval_freq), so this is what a larger N buys (fewer, larger forwards) or costs (at the end,
envs with no episode left step idle until the last one ends); the last columns check that the episodes are
the same ones (per-episode success and return). They are, up to the random pick among tied bins: a batch
draws its tie-breaks for all envs at once (tests/train/test_evaluate.py breaks ties by the first bin and
finds the actions equal). Each N runs `--repeats` times, interleaved with the others, and its fastest wall
is kept, so that a change in the machine's load does not land on one row only.

    .venv/bin/python bench/eval_speed.py [--policy_dir outputs/.../policy] [--episodes 20] [--n_envs 1 5 10]

Without --policy_dir it trains one for a few updates on a small generated push-v3 state dataset (its
weights do not change the cost; its episodes are still a real policy's, so the check is meaningful).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from experiments.common import ROOT, evaluate_exported, launch


def small_policy(workdir: Path, task: str) -> Path:
    """cqnas-datagen 4 noisy push-v3 state episodes, cqnas-train 50 offline updates: the export folder."""
    data, run = workdir / "data", workdir / "run"
    launch.run_tool(
        "cqnas-datagen",
        [f"--config_path={ROOT / 'datasets_cfg/metaworld_state_noisy.yaml'}", f"--task={task}",
         "--num_episodes=4", f"--dataset.root={data}", "--dataset.repo_id=local/eval_speed"],
        workdir / "datagen.log", inprocess=True,
    )  # fmt: skip
    launch.run_tool(
        "cqnas-train",
        [f"--config_path={ROOT / 'policies/demo_state.json'}", f"--dataset.root={data}",
         "--dataset.repo_id=local/eval_speed", f"--env.task={task}", "--offline_steps=50", "--online_steps=0",
         "--eval_episodes=0", "--video_episodes=0", "--policy.hidden_dim=128", "--batch_size=64",
         f"--output_dir={run}"],
        workdir / "train.log", inprocess=True,
    )  # fmt: skip
    return run / "policy"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy_dir", type=Path, default=None, help="an export (cqnas-train's <run>/policy)")
    p.add_argument("--task", default="push-v3", help="env task when the policy is trained here")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--n_envs", type=int, nargs="+", default=[1, 3, 5, 10])
    p.add_argument("--repeats", type=int, default=2, help="runs per N (interleaved); the fastest is kept")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        policy_dir = args.policy_dir or small_policy(Path(tmp), args.task)
        best = {}
        for _ in range(args.repeats):
            for n in args.n_envs:
                r = evaluate_exported(
                    policy_dir, policy_dir / "train_config.json", args.episodes, {}, n_envs=n
                )
                if n not in best or r["eval_wall_s"] < best[n]["eval_wall_s"]:
                    best[n] = r
        rows = list(best.items())
    base = rows[0][1]
    print(
        f"\n{args.episodes} episodes of {policy_dir}, one thread (episode i: seed eval_seed + i in every row), "
        f"fastest of {args.repeats}\n"
    )
    print(
        "| eval_n_envs | wall (s) | s per episode | speed-up | success rate | same successes | max abs return diff |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for n, r in rows:
        diff = float(np.max(np.abs(np.subtract(r["returns"], base["returns"]))))
        print(
            f"| {n} | {r['eval_wall_s']:.1f} | {r['eval_wall_s'] / args.episodes:.2f} | "
            f"{base['eval_wall_s'] / r['eval_wall_s']:.2f}x | {r['success_rate']:.2f} | "
            f"{r['successes'] == base['successes']} | {diff:.3g} |"
        )


if __name__ == "__main__":
    main()
