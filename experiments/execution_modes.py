"""Execution modes: how a trained CQN-AS policy runs its action sequences. Train once per (task, seed)
(offline then online, the paper's temporal ensemble m=0.01 online), then evaluate the same exported policy
under each mode: temporal ensemble with m in {0.01, 0.1, 1.0}, open loop (re-plan every K steps), first
action (re-plan every step, run a_t). Only acting changes, so the evaluations are cheap.

    .venv/bin/python experiments/execution_modes.py --seeds 5 --out outputs/experiments/execution_modes
    # evaluate the main comparison's CQN-AS K=16 policies (the same training runs) instead of training:
    .venv/bin/python experiments/execution_modes.py --reuse_from outputs/experiments/main_comparison
    # evaluate with lerobot-eval --policy.execution=... (a process per evaluation) instead of in-process:
    .venv/bin/python experiments/execution_modes.py --lerobot_eval

In-process evaluation is cqnas_lerobot.train.evaluate (what cqnas-train evaluates with; the same
observation conversion and held-out seeds as lerobot-eval).
"""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

from experiments import common
from experiments.common import Method, Run
from experiments.common.modes import CQNAS_MODES

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 5
TASKS = ["drawer-open-v3", "push-v3", "pick-place-v3"]
CQNAS_K = 16  # long sequences are where execution matters
OFFLINE_STEPS = 300
ONLINE_STEPS = 1500
EVAL_EPISODES = 10
DATASET_EPISODES = 20
NOISE = "noisy"
MODES = CQNAS_MODES  # folder-safe id -> CQNASConfig overrides
TRAINED = "cqnas-train"  # the setting name of the training runs (their own final evaluation)


def extra_args(parser):
    parser.add_argument("--cqnas_k", type=int, default=CQNAS_K, help="CQN-AS action sequence K")
    parser.add_argument("--modes", nargs="+", default=list(MODES), help=f"of {list(MODES)}")
    parser.add_argument("--noise", default=NOISE)
    parser.add_argument("--lerobot_eval", action="store_true", help="evaluate with lerobot-eval")


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/execution_modes",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    method = Method(f"cqnas_k{args.cqnas_k}", f"CQN-AS K={args.cqnas_k}",
                    overrides={"policy.action_sequence": args.cqnas_k})  # fmt: skip
    cells = [(seed, task) for seed in args.seed_list for task in args.tasks]
    train_runs = [Run(TRAINED, method, task, seed, noise=args.noise) for seed, task in cells]
    trained = {(r["seed"], r["task"]): r for r in common.execute(args, train_runs)}

    def evaluate(args, run: Run, run_dir: Path) -> dict:
        t = trained[run.seed, run.task]
        policy_dir = common.resolve(t["policy_dir"])
        overrides = MODES[run.setting]
        if args.lerobot_eval:
            success, successes, wall, command = lerobot_eval(args, policy_dir, overrides, run_dir)
        else:
            result = common.evaluate_exported(
                policy_dir, policy_dir / "train_config.json", args.eval_episodes, overrides
            )
            success, successes, wall = result["success_rate"], result["successes"], result["eval_wall_s"]
            command = (f"in-process cqnas_lerobot.train.evaluate of {policy_dir} with {overrides} "
                       f"({args.eval_episodes} episodes, seeds from {common.EVAL_SEED})")  # fmt: skip
        return {
            "offline_success": None, "final_success": success, "final_successes": successes, "wall_s": wall,
            "updates_per_s": t.get("updates_per_s"), "trained_final_success": t["final_success"],
            "policy_dir": str(policy_dir), "command": command, "overrides": overrides,
            "dataset": t.get("dataset"), "launcher": "lerobot-eval" if args.lerobot_eval else "inprocess",
        }  # fmt: skip

    modes = [m for m in args.modes if m in MODES]
    eval_runs = [Run(mode, method, task, seed, noise=args.noise) for seed, task in cells for mode in modes]
    evals = common.execute(args, eval_runs, train_fn=evaluate)
    results = [*trained.values(), *evals]
    rows = common.summarize(results)
    notes = (
        f"`{TRAINED}`: the training runs' own final evaluation (online phase, temporal ensemble m=0.01 "
        f"inside cqnas-train) -- te_m0.01 re-evaluates the same policy on the same seeds. Mode rows: "
        f"wall-clock = the evaluation only; updates/s = the training run's. Modes: {MODES}."
    )
    common.write_report(args, "execution_modes", "execution_modes.py", "Execution modes of CQN-AS",
                        results, rows, notes)  # fmt: skip
    common.plot_bars(rows, args.out / "execution_modes.png", f"{method.label}, {args.noise} demos")
    print((args.out / "summary.md").read_text())
    return rows


def lerobot_eval(args, policy_dir: Path, overrides: dict, run_dir: Path):
    """lerobot-eval of the exported policy with --policy.<override>s, on the run's env and eval seeds."""
    cfg = json.loads((policy_dir / "train_config.json").read_text())
    env = {k: cfg["env"][k] for k in ("task", "episode_length", "obs_type", "state_type") if k in cfg["env"]}
    options = {
        "policy.path": policy_dir, "policy.device": "cpu", **{f"policy.{k}": v for k, v in overrides.items()},
        "env.type": "cqnas_metaworld", **{f"env.{k}": v for k, v in env.items()},
        "eval.n_episodes": args.eval_episodes, "eval.batch_size": 1, "eval.use_async_envs": False,
        "seed": cfg.get("eval_seed", common.EVAL_SEED), "output_dir": run_dir,
    }  # fmt: skip
    eval_args = common.flags(options)
    shutil.rmtree(run_dir, ignore_errors=True)
    wall = common.launch.run_tool(
        "lerobot-eval", eval_args, run_dir.with_name(run_dir.name + ".log"), args.inprocess
    )
    info = json.loads((run_dir / "eval_info.json").read_text())
    successes = [bool(s) for t in info.get("per_task", []) for s in t["metrics"].get("successes", [])]
    return info["overall"]["pc_success"] / 100.0, successes, wall, shlex.join(["lerobot-eval", *eval_args])


if __name__ == "__main__":
    main()
