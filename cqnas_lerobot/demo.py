"""`make demo`: the whole job on an embedded default, sized for a 2-core CPU, showing what online fine-tuning
adds to the offline policy.

1. cqnas-datagen: 20 noisy push-v3 demonstrations (state) as a LeRobot v3 dataset (once per output folder);
2. cqnas-train: 300 offline BC + Q updates, then online fine-tuning in Meta-World with an evaluation every 500
   env steps, and the export (policies/demo_push_state.json: the campaign's state recipe);
3. lerobot-eval: LeRobot's own evaluation script on the exported policy, in a fresh process;
4. the offline and final online success with Wilson 95% intervals, the learning curve's points, the times,
   and where the dataset, the policy, the curve image and the videos are.

    make demo                                   # seed 0
    CQNAS_DEMO_SEED=1 make demo                 # another training seed, same demonstrations
    python -m cqnas_lerobot.demo --seed=2 --out=/tmp/demo --online_steps=4000   # other flags go to cqnas-train
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DATASET_PRESET = REPO / "datasets_cfg" / "metaworld_state_noisy.yaml"
TRAIN_PRESET = REPO / "policies" / "demo_push_state.json"
TASK = "push-v3"
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate: unlike the normal approximation it stays inside [0, 1] and
    is not zero-width at 0 / n or n / n, which 10-20 evaluation episodes often give."""
    if n == 0:
        return math.nan, math.nan
    p, z2 = successes / n, z * z
    center = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, center - half), min(1.0, center + half)


def rate_with_interval(successes: int, n: int) -> str:
    low, high = wilson_interval(successes, n)
    return f"{successes / n:.2f} [{low:.2f}, {high:.2f}]"


def eval_successes(row: dict) -> int:
    """Successful episodes of one eval.jsonl row (its per-episode list; the rate times n for older rows)."""
    if "successes" in row:
        return int(sum(row["successes"]))
    return round(row["success_rate"] * row["episodes"])


def curve_table(evals: list[dict]) -> list[str]:
    """The learning curve's points: one line per evaluation, offline ones first."""
    lines = ["  phase    updates  env steps  success [Wilson 95%]  episodes"]
    for row in evals:
        rate = rate_with_interval(eval_successes(row), row["episodes"])
        lines.append(
            f"  {row['phase']:<7}  {row['update']:>7}  {row['env_step']:>9}  {rate:<20}  {row['episodes']:>8}"
        )
    return lines


def minutes(seconds: float) -> str:
    whole = round(seconds)
    return f"{whole // 60} min {whole % 60:02d} s"


def report(summary: dict, evals: list[dict], lerobot_eval: dict, dataset: str, seed: int, times: dict) -> str:
    offline = next(e for e in evals if e["phase"] == "offline" and e.get("final"))
    final = next((e for e in evals if e["phase"] == "online" and e.get("final")), offline)
    le_n = lerobot_eval["n_episodes"]
    le_k = round(lerobot_eval["pc_success"] / 100 * le_n)
    lines = [
        f"=== cqnas_lerobot demo: {TASK}, seed {seed} ===",
        f"dataset         {dataset}  ({summary['episodes']} noisy demonstrations, {summary['demos']} successful)",
        f"success offline {rate_with_interval(eval_successes(offline), offline['episodes'])}  "
        f"after {offline['update']} offline updates  (Wilson 95%, {offline['episodes']} eval episodes)",
        f"success online  {rate_with_interval(eval_successes(final), final['episodes'])}  "
        f"after {final['env_step']} online env steps  (Wilson 95%, {final['episodes']} eval episodes)",
        "learning curve  (cqnas-train's held-out evaluations; the same episode seeds at every point)",
        *curve_table(evals),
        f"lerobot-eval    {rate_with_interval(le_k, le_n)}  over {le_n} episodes  (its own seeds)",
        f"policy          {summary['policy_dir']}  (lerobot-eval --policy.path=...)",
        f"learning curve  {summary['learning_curve']}",
        *(f"video           {video}" for video in summary["videos"]),
        "time            "
        + ", ".join(f"{k} {v:.0f} s" for k, v in times.items() if k != "total")
        + f"; total {minutes(times['total'])}"
        + ("" if "datagen" in times else "  (dataset present: no datagen)"),
    ]
    return "\n".join(lines)


def run(cmd: list[str]) -> float:
    """Runs one console tool; returns its wall-clock seconds."""
    print("\n$ " + " ".join(cmd), flush=True)
    # One OpenMP thread: the demo's networks are small, and spinning threads cost up to 10x on a busy CPU.
    env = {"OMP_NUM_THREADS": "1", **os.environ, "HF_HUB_OFFLINE": "1"}
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env)
    return time.perf_counter() - t0


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        allow_abbrev=False,  # a cqnas-train flag must not be taken for a prefix of the demo's own
        description="make demo: noisy demos -> pretrain -> online fine-tune -> export -> lerobot-eval. "
        "Flags it does not know go to cqnas-train (e.g. --online_steps=4000 --eval_episodes=10).",
    )
    parser.add_argument("--seed", type=int, default=int(os.environ.get("CQNAS_DEMO_SEED", 0)),
                        help="cqnas-train's seed (default: $CQNAS_DEMO_SEED or 0); the demonstrations stay")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path(os.environ.get("CQNAS_DEMO_DIR", "outputs/demo")))
    parser.add_argument("--episodes", type=int, default=20, help="demonstrations to generate")
    parser.add_argument("--lerobot_eval_episodes", type=int, default=10)
    parser.add_argument("--episode_length", type=int, default=200,
                        help="env steps per online / evaluation episode, in cqnas-train and lerobot-eval alike")  # fmt: skip
    return parser.parse_known_args(argv)


def main(argv: list[str] | None = None) -> str:
    args, train_flags = parse_args(argv)
    t_start = time.perf_counter()
    bin_dir = Path(sys.executable).parent
    name = f"metaworld_state_{TASK}_noisy_{args.episodes}ep"
    dataset_root = args.out / "datasets" / name
    data_summary = args.out / "datasets" / f"{name}.json"
    times = {}
    if not data_summary.exists():  # written last: a dataset cut short is completed (datagen continues it)
        times["datagen"] = run([
            str(bin_dir / "cqnas-datagen"), f"--config_path={DATASET_PRESET}", f"--task={TASK}",
            f"--num_episodes={args.episodes}", f"--dataset.root={dataset_root}",
            f"--dataset.repo_id=local/{name}", f"--summary_path={data_summary}",
        ])  # fmt: skip
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = args.out / "runs" / f"seed{args.seed}-{stamp}"
    times["cqnas-train"] = run([
        str(bin_dir / "cqnas-train"), f"--config_path={TRAIN_PRESET}", f"--dataset.root={dataset_root}",
        f"--dataset.repo_id=local/{name}", f"--env.episode_length={args.episode_length}", f"--seed={args.seed}",
        f"--output_dir={run_dir}", *train_flags,
    ])  # fmt: skip
    summary = json.loads((run_dir / "summary.json").read_text())
    evals = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines() if line.strip()]
    eval_dir = run_dir / "lerobot_eval"
    times["lerobot-eval"] = run([
        str(bin_dir / "lerobot-eval"), f"--policy.path={summary['policy_dir']}", "--env.type=cqnas_metaworld",
        f"--env.task={TASK}", "--env.obs_type=state", f"--env.episode_length={args.episode_length}",
        f"--eval.n_episodes={args.lerobot_eval_episodes}", "--eval.batch_size=1", "--policy.device=cpu",
        f"--output_dir={eval_dir}",
    ])  # fmt: skip
    lerobot_eval = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    times["total"] = time.perf_counter() - t_start
    text = report(summary, evals, lerobot_eval, str(dataset_root), args.seed, times)
    print("\n" + text, flush=True)
    return text


if __name__ == "__main__":
    main()
