"""`make demo`: the whole job on an embedded default, sized for a 2-core CPU (10.7 min measured with other jobs on the machine).

1. cqnas-datagen: 20 noisy drawer-open demonstrations (state) as a LeRobot v3 dataset;
2. cqnas-train: offline BC + Q pretraining, online fine-tuning in Meta-World, export (policies/demo_state.json);
3. lerobot-eval: LeRobot's own evaluation script on the exported policy, in a fresh process;
4. print where the dataset, the policy, the learning curve and the video are.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DATASET_PRESET = REPO / "datasets_cfg" / "metaworld_state_noisy.yaml"
TRAIN_PRESET = REPO / "policies" / "demo_state.json"


def run(cmd: list[str]) -> None:
    print("\n$ " + " ".join(cmd), flush=True)
    # One OpenMP thread: the demo's networks are small, and spinning threads cost up to 10x on a busy CPU.
    env = {"OMP_NUM_THREADS": "1", **os.environ, "HF_HUB_OFFLINE": "1"}
    subprocess.run(cmd, check=True, env=env)


def main() -> None:
    out = Path(os.environ.get("CQNAS_DEMO_DIR", "outputs/demo"))
    dataset_root = out / "datasets" / "metaworld_state_drawer-open_noisy"
    bin_dir = Path(sys.executable).parent
    if not (dataset_root / "meta" / "info.json").exists():
        run([str(bin_dir / "cqnas-datagen"), f"--config_path={DATASET_PRESET}", f"--dataset.root={dataset_root}",
             f"--summary_path={out / 'datasets' / 'summary.json'}"])  # fmt: skip
    run_dir = out / "runs" / dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run([str(bin_dir / "cqnas-train"), f"--config_path={TRAIN_PRESET}", f"--dataset.root={dataset_root}",
         f"--output_dir={run_dir}"])  # fmt: skip
    summary = json.loads((run_dir / "summary.json").read_text())
    eval_dir = run_dir / "lerobot_eval"
    run([str(bin_dir / "lerobot-eval"), f"--policy.path={summary['policy_dir']}", "--env.type=cqnas_metaworld",
         "--env.task=drawer-open-v3", "--env.obs_type=state", "--env.episode_length=200", "--eval.n_episodes=10",
         "--eval.batch_size=1", "--policy.device=cpu", f"--output_dir={eval_dir}"])  # fmt: skip
    lerobot_eval = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    print("\n=== cqnas_lerobot demo ===")
    print(f"dataset         {dataset_root}")
    print(
        f"success offline {summary['offline_success']:.2f}  (cqnas-train eval, {summary['eval_episodes']} episodes)"
    )
    print(f"success online  {summary['final_success']:.2f}  after {summary['online_steps']} online env steps")
    print(f"lerobot-eval    {lerobot_eval['pc_success']:.1f}% over {lerobot_eval['n_episodes']} episodes")
    print(f"policy          {summary['policy_dir']}  (lerobot-eval --policy.path=...)")
    print(f"learning curve  {summary['learning_curve']}")
    for video in summary["videos"]:
        print(f"video           {video}")


if __name__ == "__main__":
    main()
