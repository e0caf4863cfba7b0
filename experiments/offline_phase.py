"""How good a policy does the offline phase alone make, and what limits it? The critics' greedy policy after
offline training on the demos, evaluated along the way, against LeRobot's ACT trained on the same demos.

The campaign (experiments/campaign.py) found CQN-AS 0.29 behind ACT on pick-place-v3 after 300 offline
updates + 10k online env steps, with the critics starting the online phase at 0.10-0.35 against ACT's
0.70-0.85. This asks whether a longer offline phase closes that gap, and if not, which part of the critic's
training holds its greedy policy back: the learning rate (ACT's is raised 10x for short budgets, the
critic's is the paper's), the TD loss competing with the demo margin loss (critic_lambda 0: margin only),
the margin itself (the paper's BiGym value), the network's size (the CPU preset's 128 against the paper's
state recipe's 1024), or the action sequence's length (K=4 against ACT's chunk of 16, both ensembled).
Every setting is the campaign's recipe with one change (the setting name "state K=4" is that base); offline
only (no env steps but the evaluations), 20 held-out episodes every --eval_freq updates.

    .venv/bin/python experiments/offline_phase.py --seeds 2 --tasks pick-place-v3 \
        --records results/experiments/offline_phase
    .venv/bin/python experiments/offline_phase.py --seeds 1 --methods recipe margin_only --tasks push-v3
"""

from __future__ import annotations

from experiments import common, main_comparison
from experiments.common import Method, Run
from experiments.learning_sweep import RECIPE

# ------------------------------------------------------------------------------------ hyperparameters
SEEDS = 2
TASKS = ["pick-place-v3"]
NOISE = "noisy"
OFFLINE_STEPS = 3000  # 10x the campaign's offline phase
ONLINE_STEPS = 0
EVAL_FREQ = 500  # updates between evaluations: each run is an offline learning curve
EVAL_EPISODES = 20
DATASET_EPISODES = 20
K4 = {"policy.action_sequence": 4, **RECIPE}
METHODS = [
    Method("recipe", "CQN-AS K=4, the campaign's recipe (lr 5e-5)", overrides=K4),
    Method("lr3e-4", "recipe, lr 3e-4", overrides={**K4, "policy.optimizer_lr": 3e-4}),
    Method("margin_only", "recipe, critic_lambda 0 (demo margin loss only)", overrides={**K4, "policy.critic_lambda": 0.0}),
    Method("margin0.1", "recipe, bc_margin 0.1 (the paper's BiGym margin)", overrides={**K4, "policy.bc_margin": 0.1}),
    Method("hidden512", "recipe, hidden_dim 512", overrides={**K4, "policy.hidden_dim": 512}),
    Method("k16", "recipe, K=16 (ACT's chunk length)", overrides={**K4, "policy.action_sequence": 16}),
    Method("act", "ACT (BC, LeRobot), as many updates", kind="act"),
]  # fmt: skip


def extra_args(parser):
    parser.add_argument("--noise", default=NOISE, help="dataset noise preset")
    common.add_act_args(parser)


def curve_table(results: list[dict]) -> str:
    """Success at each offline evaluation, one row per run (ACT: its one evaluation at the end)."""
    steps = sorted({p["update"] for r in results for p in r.get("curve", [])})
    head = "| setting | seed | " + " / ".join(str(s) for s in steps) + " updates | wall-clock |"
    lines = [head, "| --- | --- | --- | --- |"]
    for r in results:
        at = {p["update"]: p["success_rate"] for p in r.get("curve", [])}
        if not at:  # ACT: offline only, evaluated once
            at = {r["updates"]: r["final_success"]}
        cells = " / ".join(common.fmt(at[s]) if s in at else "-" for s in steps)
        lines.append(f"| {r['label']} | {r['seed']} | {cells} | {r.get('wall_s') or 0:.0f} s |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    args = common.parse_args(
        __doc__, seeds=SEEDS, tasks=TASKS, offline_steps=OFFLINE_STEPS, online_steps=ONLINE_STEPS,
        eval_episodes=EVAL_EPISODES, out="outputs/experiments/offline_phase",
        dataset_episodes=DATASET_EPISODES, extra=extra_args, argv=argv,
    )  # fmt: skip
    if args.eval_freq == 0:
        args.eval_freq = EVAL_FREQ
    args.act_config = main_comparison.ACT
    runs = [
        Run("state K=4", m, task, seed, obs="state", noise=args.noise)
        for seed in args.seed_list
        for task in args.tasks
        for m in common.select_methods(METHODS, args.methods)
    ]
    return common.execute_and_report(
        args, runs, "offline_phase", f"The offline phase alone ({args.noise} demos)",
        f"offline only, {args.noise} demos",
        notes=lambda results, rows: (
            f"Success at each offline evaluation ({args.eval_episodes} held-out episodes):\n\n"
            f"{curve_table(results)}"
        ),
    )  # fmt: skip


if __name__ == "__main__":
    main()
